"""Sessions over real DDS, in separate processes: fake tool -> node -> recorder, the bag read
back with the MCAP project's reader and with rosbags, replays that reproduce the surface
bit for bit, a recorder stopped by a signal, a 1 kHz stream over 30 s and a burst."""

import signal

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, WrenchStamped
from mcap.reader import make_reader
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from msg_adapters import PoseValidator, decode_pose_stamped, encode_mesh
from surgical_cut import Simulation, load_scene
from surgical_cut.ros.bag import TYPESTORE, read_messages
from surgical_cut.ros.qos import DIAGNOSTICS_QOS
from surgical_cut.stamp_frames import StampFrames

STARTUP_S = 90.0
TOPICS = {"/tool/measured_cp": "geometry_msgs/msg/PoseStamped",
          "/tissue/surface": "visualization_msgs/msg/Marker",
          "/tissue/mesh": "shape_msgs/msg/Mesh",
          "/tool/servo_cf": "geometry_msgs/msg/WrenchStamped",
          "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"}


class Checker:
    """The test's own rclpy node: the simulation node's latest diagnostic values."""

    def __init__(self, context, spin_until):
        import rclpy

        self.node = rclpy.create_node("checker", context=context)
        self.spin_until = spin_until
        self.status = {}
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics,
                                      DIAGNOSTICS_QOS)

    def _on_diagnostics(self, msg):
        for s in msg.status:
            if s.name.endswith(": simulation"):
                self.status = {kv.key: kv.value for kv in s.values}

    def wait(self, done, timeout_s, what, procs=()):
        ok = self.spin_until(self.node, lambda: done() or any(p.poll() is not None
                                                              for p in procs), timeout_s)
        for p in procs:
            assert p.poll() is None, f"{p.args[2]} exited: {p.stderr.read()[-3000:]}"
        assert ok, f"timed out waiting for {what}; last status {self.status}"

    def wait_node_done(self, proc, sent=None, timeout_s=120.0):
        """Until the node has simulated every pose it took (stream stale, no frame waits) and,
        on the stamps clock, published the result (no surface waits: on the wall clock a body
        in motion gives a surface every frame), and took or counted lost all ``sent`` poses
        when given (see ``_settled``)."""
        self.spin_until(self.node, lambda: False, 0.3)  # statuses queued from before
        self.status = {}
        self.wait(lambda: self.status.get("stream") == "stale"
                  and self.status.get("frames_queued") == "0"
                  and (self.status.get("frame_clock") == "wall"
                       or self.status.get("surfaces_queued") == "0")
                  and (sent is None or _settled(self.status, sent)), timeout_s, "the node",
                  [proc])


def _settled(status: dict, sent: int) -> bool:
    """The stream is stale and every one of ``sent`` poses is taken or counted lost. (The
    node can call a stream stale while its last poses still wait in the middleware behind a
    long frame: the counts catch up a status later.)"""
    return status.get("stream") == "stale" and \
        int(status["poses_accepted"]) + int(status["poses_lost"]) >= sent


def _stop(proc):
    proc.send_signal(signal.SIGINT)
    assert proc.wait(60) == 0, proc.stderr.read()[-3000:]


def _last(bag, topic):
    return [data for _, _, _, data in read_messages(bag, [topic])][-1]


def _node(processes, ros_env, scene, **params):
    return processes("surgical_cut.ros.node", {"device": "cpu", "scene": scene,
                                               "frame_clock": "stamps",
                                               "diagnostics_period": 0.3, **params}, env=ros_env)


def _simulated_mesh(scene_path, bag, frame_rate=60.0, stale_timeout=0.25):
    """The Mesh bytes a node on the stamps clock publishes last, computed here in process
    from the bag's poses: the same frames (StampFrames), the same simulation."""
    sim = Simulation(load_scene(scene_path), device="cpu")
    frames = StampFrames(int(round(1e9 / frame_rate)), int(stale_timeout * 1e9))
    validator = PoseValidator(frame_id="tissue")
    for _, _, _, data in read_messages(bag, ["/tool/measured_cp"]):
        sample = validator.from_cdr(data, decode_pose_stamped)
        if sample is not None:
            frames.push(sample.stamp_ns, sample)
    frames.close()
    mesh = encode_mesh(*sim.surface())
    while (poses := frames.next_frame()) is not None:
        for p in poses:
            sim.push_tool_pose(p.stamp_s, p.position, p.quat_xyzw)
        if sim.step(1.0 / frame_rate).surface_changed:
            mesh = encode_mesh(*sim.surface())
    return mesh, validator.accepted


def _replay(processes, ros_env, checker, scene, source, out, **params):
    # a fast replay is paced by the node's answers: the node answers as it takes the poses
    node = _node(processes, ros_env, scene, record_bag=out, haptic_process=False)
    checker.wait(lambda: checker.status.get("stream") == "waiting", STARTUP_S, "the node",
                 [node])
    replay = processes("surgical_cut.ros.replay", {"bag": source, **params}, env=ros_env)
    assert replay.wait(300) == 0, replay.stderr.read()[-3000:]
    checker.wait_node_done(node)
    _stop(node)
    return _last(out, "/tissue/mesh")


def _recorded(bag, published: int) -> bool:
    """Whether the recorder's counts (rewritten at each flush) say it has taken every pose,
    most wrenches (best effort: see below) and surfaces and meshes."""
    path = bag / "record_counts.yaml"
    if not path.exists():
        return False
    topics = yaml.safe_load(path.read_text())["topics"]
    received = {t: c["received"] for t, c in topics.items()}
    return received.get("/tool/measured_cp") == published and \
        received.get("/tool/servo_cf", 0) >= 0.8 * published and \
        received.get("/tissue/mesh", 0) >= 2 and received.get("/tissue/surface", 0) >= 2


def test_recorded_session_matches_the_simulation_and_replays_bit_for_bit(
        rclpy_context, ros_env, processes, spin_until, coarse_scene, tmp_path):
    checker = Checker(rclpy_context, spin_until)
    try:
        node = _node(processes, ros_env, coarse_scene)
        recorder = processes("surgical_cut.ros.recorder", {"output": tmp_path / "rec"},
                             env=ros_env)
        checker.wait(lambda: checker.status.get("stream") == "waiting", STARTUP_S, "the node",
                     [node, recorder])
        checker.wait(lambda: len(checker.node.get_subscriptions_info_by_topic(
            "/tissue/mesh")) >= 1, 30.0, "the recorder", [recorder])
        tool = processes("surgical_cut.ros.fake_tool", {
            "scene": coarse_scene, "trajectory": "incision", "duration": 1.0, "speed": 0.03,
            "lead_in": 0.5, "subscribers": 3}, env=ros_env)  # the node, its haptic process
        # and the recorder
        assert tool.wait(60) == 0, tool.stderr.read()
        published = 500 + 1000 + 1  # lead-in, 1 s of motion, the end pose at 1 kHz
        checker.wait_node_done(node, published)
        assert checker.status["poses_accepted"] == str(published)
        assert checker.status["poses_lost"] == "0"
        assert checker.status["wrenches_published"] == str(published)  # one answers each
        # the type hashes the middleware uses (the fake tool is gone: the node's subscription)
        g = checker.node
        hashes = {t: str((g.get_publishers_info_by_topic(t) or
                          g.get_subscriptions_info_by_topic(t))[0].topic_type_hash)
                  for t in TOPICS}
        checker.wait(lambda: _recorded(tmp_path / "rec", published), 60.0,
                     "the recorder's counts", [recorder])
        _stop(recorder)
        _stop(node)
    finally:
        checker.node.destroy_node()
    bag = tmp_path / "rec"

    # the MCAP project's reader: channels, schemas, counts, log times per topic
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.id: c for c in summary.channels.values()}
        assert {c.topic: summary.schemas[c.schema_id].name for c in channels.values()} == TOPICS
        assert all(c.message_encoding == "cdr" for c in channels.values())
        counts = {channels[k].topic: n for k, n in summary.statistics.channel_message_counts.items()}
        last_time = {}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            assert message.log_time >= last_time.get(channel.topic, 0)
            last_time[channel.topic] = message.log_time
    assert counts["/tool/measured_cp"] == published  # reliable, as the fake tool offers it
    # the wrenches go best effort: on a busy machine the recorder drops some (down to 95 % of
    # them with four busy processes on two cores); the surface's publisher keeps the latest
    # only, so the recorder may miss some between
    assert 0.8 * published <= counts["/tool/servo_cf"] <= published
    assert counts["/tissue/mesh"] >= 2 and counts["/tissue/surface"] >= 2

    # rosbags: types, QoS, hashes, and every message deserialises as its type
    from rosbags.rosbag2 import Reader

    with Reader(bag) as r:
        assert r.message_count == sum(counts.values())
        for c in r.connections:
            assert c.msgtype == TOPICS[c.topic] and c.digest == hashes[c.topic]
            assert c.ext.offered_qos_profiles, c.topic
        stamps = []
        for c, _, data in r.messages():
            msg = TYPESTORE.deserialize_cdr(data, c.msgtype)
            if c.topic == "/tool/measured_cp":
                stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    assert np.all(np.diff(stamps) > 0)

    # the recorded surface is the simulation's, byte for byte
    mesh, accepted = _simulated_mesh(coarse_scene, bag)
    assert accepted == published
    recorded = _last(bag, "/tissue/mesh")
    assert recorded == mesh

    # two replays of the bag (as fast as the node takes them; at 4x the original timing)
    checker = Checker(rclpy_context, spin_until)
    try:
        first = _replay(processes, ros_env, checker, coarse_scene, bag, tmp_path / "r1",
                        fast=True)
        second = _replay(processes, ros_env, checker, coarse_scene, bag, tmp_path / "r2",
                         factor=4.0)
    finally:
        checker.node.destroy_node()
    assert first == second == recorded


@pytest.mark.parametrize("signal_name", ["SIGINT", "SIGTERM"])
def test_a_signal_leaves_a_complete_bag_with_every_message_received(
        rclpy_context, ros_env, processes, spin_until, tmp_path, signal_name):
    import rclpy

    recorder = processes("surgical_cut.ros.recorder", {"output": tmp_path / "bag",
                                                       "topics": "[poses]"}, env=ros_env)
    node = rclpy.create_node("publisher", context=rclpy_context)
    try:
        pub = node.create_publisher(PoseStamped, "poses", QoSProfile(
            history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE))
        assert spin_until(node, lambda: pub.get_subscription_count() > 0 or
                          recorder.poll() is not None, STARTUP_S), recorder.stderr.read()
        # reliable, keep all: what the recorder's reader has not acknowledged is sent again
        msg, n = PoseStamped(), 3000
        for k in range(n):
            msg.header.stamp.nanosec = k + 1
            pub.publish(msg)
        assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=30))  # all received
        recorder.send_signal(getattr(signal, signal_name))
        assert recorder.wait(60) == 0, recorder.stderr.read()
    finally:
        node.destroy_node()
    with open(next((tmp_path / "bag").glob("*.mcap")), "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == n
    assert [decode_pose_stamped(d).stamp_ns for _, _, _, d in
            read_messages(tmp_path / "bag")] == list(range(1, n + 1))


def test_1khz_stream_for_10_s_is_taken_whole_and_answered(
        rclpy_context, ros_env, processes, spin_until, coarse_scene):
    """Every pose of a 1 kHz stream is taken and answered by a wrench with its stamp. (The
    lag from pose to wrench is a speed, measured in ``bench/speed/latency.py``, not here.)"""
    node = processes("surgical_cut.ros.node", {"device": "cpu", "scene": coarse_scene,
                                               "diagnostics_period": 0.5}, env=ros_env)
    checker = Checker(rclpy_context, spin_until)
    stamps = []

    def on_wrench(msg):
        stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)

    # deep enough for the wrenches of a frame's poses, which come out together
    checker.node.create_subscription(WrenchStamped, "tool/servo_cf", on_wrench, QoSProfile(
        depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT))
    try:
        checker.wait(lambda: checker.status.get("stream") == "waiting", STARTUP_S, "the node",
                     [node])
        tool = processes("surgical_cut.ros.fake_tool", {
            "scene": coarse_scene, "trajectory": "random", "duration": 10.0, "speed": 0.01,
            "lead_in": 0.5, "rate": 1000.0}, env=ros_env)
        checker.wait(lambda: tool.poll() is not None, 90.0, "the fake tool", [node])
        assert tool.returncode == 0, tool.stderr.read()
        published = 500 + 10_000 + 1
        checker.wait(lambda: _settled(checker.status, published), 30.0, "the node", [node])
        accepted, lost = int(checker.status["poses_accepted"]), checker.status["poses_lost"]
        answered = int(checker.status["wrenches_published"])
    finally:
        checker.node.destroy_node()
    assert accepted == published and lost == "0"
    assert answered == published  # the haptic process answered every pose
    # best-effort wrenches at 1 kHz into this process's listener: a few may drop here, on a
    # machine busy with the node, its haptic process and the fake tool
    assert len(stamps) > 0.95 * published
    _stop(node)


def test_burst_of_30k_poses_is_counted_and_survived(rclpy_context, ros_env, processes,
                                                    spin_until, coarse_scene):
    node = processes("surgical_cut.ros.node", {"device": "cpu", "scene": coarse_scene,
                                               "diagnostics_period": 0.3}, env=ros_env)
    checker = Checker(rclpy_context, spin_until)
    try:
        checker.wait(lambda: checker.status.get("stream") == "waiting", STARTUP_S, "the node",
                     [node])
        pub = checker.node.create_publisher(PoseStamped, "tool/measured_cp", QoSProfile(
            history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE))
        checker.wait(lambda: pub.get_subscription_count() > 0 and
                     checker.status.get("pose_publishers") == "1", 30.0, "matching", [node])
        msg, n = PoseStamped(), 30_000  # six times what the queue holds
        msg.header.frame_id = "tissue"
        msg.pose.position.z, msg.pose.orientation.w = 0.1, 1.0
        for k in range(n):
            msg.header.stamp.sec, msg.header.stamp.nanosec = 1, 1000 * (k + 1)
            pub.publish(msg)
        # losses are counted from gaps in the sequence numbers, so a burst's last pose lost
        # in transit shows only when the stream goes on: one more pose, after a pause. Best
        # effort may lose that one too (a CI run did, its sockets still full of the burst),
        # so until one is seen; each lost one then shows as a gap before the next.
        for k in range(5):  # each after the node has taken what came and found it silent
            checker.wait(lambda: checker.status.get("stream") == "stale" and
                         checker.status.get("poses_queued") == "0", 30.0, "the node", [node])
            msg.header.stamp.sec, msg.header.stamp.nanosec = 2 + k, 0
            pub.publish(msg)
            n += 1
            if checker.spin_until(checker.node, lambda: _settled(checker.status, n), 10.0):
                break
        checker.wait(lambda: _settled(checker.status, n), 30.0, "the node", [node])
        s = checker.status
    finally:
        checker.node.destroy_node()
    # every pose is either taken or counted lost (the queue holds 5000)
    assert int(s["poses_accepted"]) + int(s["poses_lost"]) == n, s
    assert int(s["bursts"]) >= 1 and int(s["poses_lost"]) > 0, s
    _stop(node)


def test_recorder_and_replay_refuse_unusable_bags_with_the_reason(ros_env, processes,
                                                                  tmp_path):
    recorder = processes("surgical_cut.ros.recorder", {"output": tmp_path}, env=ros_env)
    _, err = recorder.communicate(timeout=60)
    assert recorder.returncode == 2 and "exists already" in err and "Traceback" not in err
    replay = processes("surgical_cut.ros.replay", {"bag": tmp_path / "none"}, env=ros_env)
    _, err = replay.communicate(timeout=60)
    assert replay.returncode == 2 and "cannot read a bag" in err and "Traceback" not in err
    # a bag without poses
    from surgical_cut.ros.bag import BagWriter
    from surgical_cut.ros.qos import DIAGNOSTICS_QOS

    bag = BagWriter(tmp_path / "diagnostics_only")
    bag.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", [DIAGNOSTICS_QOS])
    bag.close()
    replay = processes("surgical_cut.ros.replay", {"bag": tmp_path / "diagnostics_only"},
                       env=ros_env)
    _, err = replay.communicate(timeout=60)
    assert replay.returncode == 2 and "no PoseStamped or TransformStamped" in err
