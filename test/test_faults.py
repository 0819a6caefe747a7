"""Faults while recording: a writer killed mid-session (the recorder, the node recording its
own bag) leaves what it had flushed, which surgical_cut_bag_repair finishes for rosbags and
the MCAP project's reader; a full disk stops the recording with a clear error while the
simulation goes on; a scene file changed under a running node changes nothing until a
reset or a restart."""

import resource
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import Point, PoseStamped
from mcap.reader import make_reader
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader
from shape_msgs.msg import Mesh
from std_srvs.srv import Trigger

from msg_adapters import decode_pose_stamped
from surgical_cut.ros.bag import TYPESTORE, BagWriter, read_messages
from surgical_cut.ros.bag_repair import RepairError, is_complete, repair
from surgical_cut.ros.recorder import WriteLoop
from surgical_cut.ros.qos import POSE_QOS
from test_sessions import STARTUP_S, Checker

KEEP_ALL = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
#: The size of the full disk [bytes]: three of rosbags' 1 MiB chunks, less a little.
DISK_BYTES = 3 * 2**20
MS = 1_000_000


def _pose_msg(k: int, x: float = 0.0, z: float = 0.1) -> PoseStamped:
    """A pose in the tissue's frame stamped ``k`` ms."""
    m = PoseStamped()
    m.header.frame_id = "tissue"
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * MS, 10**9)
    m.pose.position.x, m.pose.position.z, m.pose.orientation.w = x, z, 1.0
    return m


def _pose(k: int) -> bytes:
    return serialize_message(_pose_msg(k))


def _stamps(bag, topic=None):
    return [decode_pose_stamped(d).stamp_ns // MS for _, _, _, d in
            read_messages(bag, None if topic is None else [topic])]


def read_both(bag) -> dict[str, int]:
    """Messages per topic as rosbags and the MCAP project's reader see them (which agree);
    every message deserialises as its type."""
    with Reader(bag) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        for c, _, data in r.messages():
            TYPESTORE.deserialize_cdr(data, c.msgtype)
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.id: c.topic for c in summary.channels.values()}
        by_summary = {topics[k]: n for k, n in summary.statistics.channel_message_counts.items()
                      if n}
        read = {}
        for _, channel, _ in reader.iter_messages():
            read[channel.topic] = read.get(channel.topic, 0) + 1
    assert {t: n for t, n in counts.items() if n} == by_summary == read
    return counts


def _as_killed(bag, tmp_path):
    """The bag folder as the disk holds it now: what a writer killed now would leave."""
    copy = tmp_path / f"killed_{len(list(tmp_path.glob('killed_*')))}" / bag.name
    shutil.copytree(bag, copy)
    return copy


# -- the bag writer, in process ------------------------------------------------------------

def test_a_kill_leaves_every_message_written_before_the_last_flush(tmp_path):
    bag = BagWriter(tmp_path / "bag", flush_period=3600.0)
    bag.add_topic("/poses", "geometry_msgs/msg/PoseStamped", [POSE_QOS])
    for k in range(1, 101):
        bag.write("/poses", k * MS, _pose(k))
    bag.flush()
    for k in range(101, 151):
        bag.write("/poses", k * MS, _pose(k))  # in the chunk being filled only
    assert bag.flushed_counts == {"/poses": 100} and bag.counts == {"/poses": 150}
    killed = _as_killed(bag.path, tmp_path)
    assert not is_complete(killed)
    with pytest.raises(ValueError, match="cannot read a bag"):
        list(read_messages(killed))
    assert repair(killed) == {"/poses": 100}
    assert is_complete(killed) and read_both(killed) == {"/poses": 100}
    assert _stamps(killed) == list(range(1, 101))
    assert repair(killed) is None  # complete: left as it is
    bag.close()
    assert _stamps(bag.path) == list(range(1, 151)) and repair(bag.path) is None


def test_a_write_after_the_flush_period_flushes(tmp_path):
    bag = BagWriter(tmp_path / "bag", flush_period=1e-9)  # every write is past it
    bag.add_topic("/poses", "geometry_msgs/msg/PoseStamped", [POSE_QOS])
    for k in range(1, 11):
        bag.write("/poses", k * MS, _pose(k))
    assert bag.flushed_counts == {"/poses": 10}
    killed = _as_killed(bag.path, tmp_path)
    assert repair(killed) == {"/poses": 10}
    bag.close()
    with pytest.raises(RuntimeError, match="closed bag"):
        bag.write("/poses", 0, _pose(0))
    with pytest.raises(ValueError, match="flush_period"):
        BagWriter(tmp_path / "other", flush_period=0.0)


def test_a_writer_that_fails_otherwise_than_on_the_disk_says_so_and_stops(tmp_path):
    errors = []
    bag = BagWriter(tmp_path / "bag", flush_period=1e-6, on_error=errors.append)  # flushes
    bag.add_topic("/poses", "geometry_msgs/msg/PoseStamped", [POSE_QOS])  # at each write
    loop = WriteLoop(bag)
    loop.put("/poses", MS, _pose(1))
    loop.put("/never_added", 2 * MS, _pose(2))  # the bag refuses it: a KeyError, no OSError
    loop.put("/poses", 3 * MS, _pose(3))
    loop.stop()
    assert isinstance(loop.error, KeyError)
    assert len(errors) == 1 and "recording stopped" in errors[0] and "bag_repair" in errors[0]
    assert bag.error == errors[0] and bag.dropped == 2  # the refused one and the one after
    bag.close()  # the file stays as its last flush left it
    assert repair(tmp_path / "bag") == {"/poses": 1}
    assert _stamps(tmp_path / "bag") == [1]


def test_the_repair_refuses_what_it_cannot_repair_with_the_reason(tmp_path):
    with pytest.raises(RepairError, match="not a bag folder"):
        repair(tmp_path / "none")
    (tmp_path / "empty").mkdir()
    with pytest.raises(RepairError, match="0 .mcap files"):
        repair(tmp_path / "empty")
    (tmp_path / "garbage").mkdir()
    (tmp_path / "garbage" / "garbage.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(RepairError, match="does not start as an MCAP file"):
        repair(tmp_path / "garbage")
    started = BagWriter(tmp_path / "started")  # killed before its first flush
    started.add_topic("/poses", "geometry_msgs/msg/PoseStamped", [POSE_QOS])
    started.write("/poses", MS, _pose(1))
    with pytest.raises(RepairError, match="no complete chunk"):
        repair(_as_killed(started.path, tmp_path))
    started.close()
    cli = [sys.executable, "-m", "surgical_cut.ros.bag_repair"]
    done = subprocess.run(cli + [str(tmp_path / "garbage"), str(started.path)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 1 and "does not start as an MCAP file" in done.stderr
    assert "complete already" in done.stdout and "Traceback" not in done.stderr
    assert subprocess.run(cli, capture_output=True, timeout=120).returncode == 2


# -- killed writers ------------------------------------------------------------------------

def _counts_written(bag) -> int:
    """Messages the recorder's counts file says are in the file's chunks (0 before one)."""
    try:
        counts = yaml.safe_load((bag / "record_counts.yaml").read_text())
    except FileNotFoundError:
        return 0
    return sum(t["written"] for t in counts["topics"].values())


def test_a_killed_recorder_leaves_what_it_flushed_for_the_repair(
        rclpy_context, ros_env, processes, spin_until, tmp_path):
    import rclpy

    bag = tmp_path / "bag"
    recorder = processes("surgical_cut.ros.recorder", {"output": bag, "topics": "[poses]"},
                         env=ros_env)
    node = rclpy.create_node("publisher", context=rclpy_context)
    sent = 0
    try:
        pub = node.create_publisher(PoseStamped, "poses", KEEP_ALL)
        assert spin_until(node, lambda: pub.get_subscription_count() > 0 or
                          recorder.poll() is not None, STARTUP_S), recorder.stderr.read()

        def publish_until_flushed():  # 50 poses each time it is asked, about 1 kHz
            nonlocal sent
            for _ in range(50):
                sent += 1
                pub.publish(_pose_msg(sent))
            return _counts_written(bag) >= 1000 or recorder.poll() is not None

        assert spin_until(node, publish_until_flushed, 120.0)
        flushed = _counts_written(bag)
        recorder.kill()  # mid-stream: the poses keep coming
        recorder.wait()
        for _ in range(50):
            sent += 1
            pub.publish(_pose_msg(sent))
    finally:
        node.destroy_node()
    assert recorder.returncode == -9 and not is_complete(bag)
    done = subprocess.run([sys.executable, "-m", "surgical_cut.ros.bag_repair", str(bag)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "repaired" in done.stdout, done.stderr
    counts = read_both(bag)
    stamps = _stamps(bag)
    assert counts == {"/poses": len(stamps)}
    assert flushed <= len(stamps) < sent and stamps == list(range(1, len(stamps) + 1))
    assert yaml.safe_load((bag / "record_counts.yaml").read_text())["complete"] is False


def test_a_killed_node_leaves_its_session_bag_for_the_repair(
        rclpy_context, ros_env, processes, spin_until, coarse_scene, tmp_path):
    bag = tmp_path / "session"
    node = processes("surgical_cut.ros.node", {
        "device": "cpu", "scene": coarse_scene, "record_bag": bag, "haptic_process": False,
        "diagnostics_period": 0.3}, env=ros_env)
    checker = Checker(rclpy_context, spin_until)
    try:
        checker.wait(lambda: checker.status.get("stream") == "waiting", STARTUP_S, "the node",
                     [node])
        tool = processes("surgical_cut.ros.fake_tool", {  # streams past the wait's ceiling
            "scene": coarse_scene, "trajectory": "incision", "duration": 400.0, "speed": 0.005,
            "lead_in": 0.5, "subscribers": 1}, env=ros_env)
        checker.wait(lambda: int(checker.status.get("poses_accepted", 0)) >= 1000 and
                     int(checker.status.get("bag_messages_flushed", 0)) >= 1000, 300.0,
                     "the session bag", [node, tool])
        flushed = int(checker.status["bag_messages_flushed"])
        node.kill()
        node.wait()
        tool.kill()
        tool.wait()
    finally:
        checker.node.destroy_node()
    assert not is_complete(bag)
    recovered = repair(bag)
    assert sum(recovered.values()) >= flushed
    counts = read_both(bag)
    assert counts == recovered and counts["/tool/measured_cp"] > 0
    assert counts["/diagnostics"] > 0 and counts["/tissue/mesh"] > 0
    stamps = _stamps(bag, "/tool/measured_cp")
    assert np.all(np.diff(stamps) >= 0)  # every pose as it came, in order


# -- full disks ----------------------------------------------------------------------------

@pytest.fixture(params=["tmpfs", "file_size_limit"])
def full_disk(request, tmp_path):
    """A folder on a disk of ``DISK_BYTES``, either a tmpfs of that size (ENOSPC; skipped
    where this user may not mount one) or any folder with the writer's file size limited to
    it (EFBIG; by the ``preexec_fn`` for its process). Yields ``(folder, preexec_fn, the
    error's text)``."""
    folder = tmp_path / "disk"
    folder.mkdir()
    if request.param == "tmpfs":
        mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={DISK_BYTES}", "tmpfs",
                                  str(folder)], capture_output=True, text=True)
        if mounted.returncode:
            pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.strip()}")
        try:
            yield folder, None, "No space left on device"
        finally:
            subprocess.run(["umount", "--lazy", str(folder)], check=True)  # (a writer
            # still running after a failed test lets go of it when it ends)
    else:
        hard = resource.getrlimit(resource.RLIMIT_FSIZE)[1]
        yield (folder, lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (DISK_BYTES, hard)),
               "File too large")


def test_a_full_disk_stops_the_recorder_with_a_clear_error(
        rclpy_context, ros_env, processes, spin_until, tmp_path, full_disk):
    import rclpy

    disk, preexec, error = full_disk
    other = disk / "other.txt"  # a file on the disk before: the recorder leaves it alone
    other.write_text("untouched\n")
    bag = disk / "bag"
    recorder = processes("surgical_cut.ros.recorder", {"output": bag, "topics": "[mesh]"},
                         env=ros_env, preexec_fn=preexec)
    node = rclpy.create_node("publisher", context=rclpy_context)
    mesh = Mesh()
    mesh.vertices = [Point(x=float(i)) for i in range(8000)]  # 192 kB
    try:
        pub = node.create_publisher(Mesh, "mesh", KEEP_ALL)
        assert spin_until(node, lambda: pub.get_subscription_count() > 0 or
                          recorder.poll() is not None, STARTUP_S), recorder.stderr.read()
        sent = 0

        def publish_until_stopped():  # more than the disk holds, a few at a time
            nonlocal sent
            if sent < 3 * DISK_BYTES // 192_000:
                for _ in range(3):
                    pub.publish(mesh)
                    sent += 1
            return recorder.poll() is not None

        assert spin_until(node, publish_until_stopped, 120.0)
    finally:
        node.destroy_node()
    err = recorder.stderr.read()
    assert recorder.returncode == 1, err
    assert "writing the bag" in err and "recording stopped" in err and "Traceback" not in err
    assert error in err
    assert other.read_text() == "untouched\n"
    counts_file = bag / "record_counts.yaml"
    counts = yaml.safe_load(counts_file.read_text()) if counts_file.exists() else None
    if counts is not None:  # the last one written whole, or none
        assert counts["complete"] is False
    moved = tmp_path / "moved" / "bag"  # to a disk with room, to repair
    shutil.copytree(bag, moved)
    recovered = repair(moved)
    assert 0 < recovered["/mesh"] < sent
    if counts is not None and "/mesh" in counts["topics"]:  # it counts no more than is there
        assert counts["topics"]["/mesh"]["written"] <= recovered["/mesh"]
    assert read_both(moved) == recovered


def test_a_full_disk_stops_the_nodes_bag_and_the_simulation_goes_on(make_node, coarse_scene,
                                                                    tmp_path):
    """The file size limit of this process (EFBIG, as a full disk's ENOSPC): every write of
    the session bag past it fails."""
    bag = tmp_path / "session"
    node = make_node(device="cpu", scene=str(coarse_scene), frame_rate=10.0,
                     record_bag=str(bag))
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    k = 0

    def cut_on(until, limit_s=120.0):
        """Poses and frames until ``until()`` (a pose moving along x each)."""
        nonlocal k
        end = time.monotonic() + limit_s
        while not until() and time.monotonic() < end:
            for _ in range(20):
                k += 1
                node.take_pose(serialize_message(_pose_msg(k, x=-0.02 + 1e-5 * k, z=0.0)),
                               {"publication_sequence_number": k})
            node.run_frames()
        return until()

    values = lambda: dict(node.diagnostic_status().values)  # noqa: E731
    assert cut_on(lambda: int(values()["bag_messages_flushed"]) > 0)
    size = next(bag.glob("*.mcap")).stat().st_size
    resource.setrlimit(resource.RLIMIT_FSIZE, (size + 4096, hard))
    try:
        assert cut_on(lambda: "bag_error" in values())
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    status = node.diagnostic_status()
    assert status.level == 2 and "the simulation goes on" in status.message
    assert "File too large" in dict(status.values)["bag_error"]
    frames, accepted = node.frames, node.poses.accepted
    assert cut_on(lambda: node.frames >= frames + 5)  # it simulates on
    after = values()
    assert int(after["poses_accepted"]) > accepted and int(after["bag_messages_dropped"]) > 0
    node.close()  # finishing the bag that failed raises nothing
    recovered = repair(bag)
    assert read_both(bag) == recovered and recovered["/tool/measured_cp"] > 0


# -- a scene file changed under a running node ---------------------------------------------

def test_a_changed_scene_file_changes_nothing_until_a_reset_or_a_restart(
        make_node, coarse_scene, rclpy_context):
    """The node reads its scene at start and at ``~/reset``: frames go on with the scene it
    read; a reset builds the tissue from the changed file; a file that no longer loads
    resets nothing and says why; a new node reads the file as it is."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    node = make_node(device="cpu", scene=str(coarse_scene), frame_rate=10.0)
    before = node.sim.status()
    bounds = np.array(node.scene.bounds)
    scene = yaml.safe_load(coarse_scene.read_text())
    scene["tissue"]["shape"]["size"] = [0.03, 0.02, 0.01]  # a smaller block
    coarse_scene.write_text(yaml.safe_dump(scene))
    node.run_frames()
    assert node.sim.status().phyxels == before.phyxels  # the running node is unchanged
    np.testing.assert_array_equal(np.array(node.scene.bounds), bounds)
    client_node = rclpy.create_node("reset_client", context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)

    def reset():
        future = client.call_async(Trigger.Request())
        executor.spin_until_future_complete(future, timeout_sec=60.0)
        assert future.done()
        return future.result()

    try:
        client = client_node.create_client(Trigger, "/surgical_cut/reset")
        executor.add_node(node)
        executor.add_node(client_node)
        end = time.monotonic() + 30.0
        while not client.service_is_ready() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        result = reset()
        assert result.success and "changed scene file" in result.message
        rebuilt = node.sim.status().phyxels
        assert rebuilt < before.phyxels
        np.testing.assert_allclose(np.subtract(*node.scene.bounds[::-1]), [0.03, 0.02, 0.01])
        coarse_scene.write_text("tissue: [not, a, scene")  # broken YAML
        result = reset()
        assert not result.success and "could not be loaded" in result.message
        assert node.sim.status().phyxels == rebuilt  # nothing reset, nothing rebuilt
        node.run_frames()
    finally:
        executor.shutdown()
        client_node.destroy_node()
    coarse_scene.write_text(yaml.safe_dump(scene))
    restarted = make_node(device="cpu", scene=str(coarse_scene), frame_rate=10.0)
    assert restarted.sim.status().phyxels == rebuilt
