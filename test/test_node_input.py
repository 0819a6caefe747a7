"""The node's pose input, in process: frames, fixed transforms, bad and stale streams,
lost poses, the stamps frame clock and the wrench that answers each pose."""

import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, TransformStamped, WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import serialize_message

from surgical_cut.ros.node import ParameterValueError
from surgical_cut.ros.qos import WRENCH_QOS

MS = 1_000_000
H = math.sqrt(0.5)


def _pose(stamp_ns, xyz=(0.0, 0.0, 0.1), frame="tissue", q=(0.0, 0.0, 0.0, 1.0)):
    m = PoseStamped()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = xyz
    o = m.pose.orientation
    o.x, o.y, o.z, o.w = q
    return m


def _send(node, msg, sequence_number=None):
    node.take_pose(serialize_message(msg), {"publication_sequence_number": sequence_number})


def _values(node):
    return dict(node.diagnostic_status().values)


@pytest.fixture
def base(coarse_scene):
    return {"device": "cpu", "scene": str(coarse_scene), "frame_rate": 10.0}


def test_pose_in_another_frame_is_rejected_and_counted(make_node, base):
    node = make_node(**base)
    _send(node, _pose(1 * MS, frame="world"))
    _send(node, _pose(2 * MS, frame=""))
    _send(node, _pose(3 * MS))
    assert _values(node)["poses_rejected_wrong_frame"] == "2"
    assert _values(node)["poses_accepted"] == "1"


def test_fixed_transform_maps_poses_of_its_frame_into_the_tissue(make_node, base):
    node = make_node(**base, pose_frame_id="psm1_base",
                     pose_frame_transform=[0.1, 0.0, 0.0, 0.0, 0.0, H, H])
    _send(node, _pose(1 * MS, xyz=(0.01, 0.0, 0.1), frame="psm1_base"))
    _send(node, _pose(2 * MS, frame="tissue"))  # now the wrong frame
    node.run_frames()
    np.testing.assert_allclose(node.sim.tool_pose.position, [0.1, 0.01, 0.1], atol=1e-12)
    np.testing.assert_allclose(node.sim.tool_pose.quat_xyzw, [0, 0, H, H])
    assert _values(node)["poses_rejected_wrong_frame"] == "1"


def test_transform_stamped_input_is_read_like_a_pose(make_node, base):
    node = make_node(**base, pose_type="TransformStamped")
    m = TransformStamped()
    m.header.frame_id, m.child_frame_id = "tissue", "tool"
    m.header.stamp.nanosec = 5 * MS
    m.transform.translation.z = 0.08
    m.transform.rotation.w = 1.0
    node.take_pose(serialize_message(m), {})
    node.run_frames()
    np.testing.assert_allclose(node.sim.tool_pose.position, [0, 0, 0.08])
    assert _values(node)["pose_type"] == "TransformStamped"


def test_stamps_backwards_and_duplicated_are_counted_not_used(make_node, base):
    node = make_node(**base)
    for stamp, x in [(10, 0.0), (10, 0.01), (5, 0.02), (11, 0.03)]:
        _send(node, _pose(stamp * MS, xyz=(x, 0.0, 0.1)))
    node.run_frames()
    v = _values(node)
    assert v["poses_rejected_stamp_duplicate"] == "1"
    assert v["poses_rejected_stamp_backwards"] == "1"
    assert v["poses_accepted"] == "2"
    assert node.sim.tool_pose.position[0] == pytest.approx(0.03)


def test_gaps_in_sequence_numbers_count_lost_poses(make_node, base):
    node = make_node(**base)
    for k, seq in enumerate([1, 2, 6, 7, 1, 3]):  # 3 lost, a new publisher, 1 lost
        _send(node, _pose((k + 1) * MS), seq)
    assert _values(node)["poses_lost"] == "4"


def test_a_stream_that_stops_holds_the_tool_and_turns_stale(make_node, base, fake_clock):
    node = make_node(**base, stale_timeout=0.05, stopwatch=fake_clock)
    assert _values(node)["stream"] == "waiting"
    _send(node, _pose(1 * MS, xyz=(0.0, 0.0, 0.1)))
    node.run_frames()
    assert _values(node)["stream"] == "live"
    fake_clock.advance(0.1)
    node.run_frames()
    node.run_frames()
    status = node.diagnostic_status()
    values = dict(status.values)
    assert values["stream"] == "stale" and values["stale_events"] == "1"
    assert status.level == 1 and status.message.startswith("tool stream stale")
    np.testing.assert_array_equal(node.sim.tool_pose.position, [0.0, 0.0, 0.1])  # held
    _send(node, _pose(2 * MS, xyz=(0.001, 0.0, 0.1)))
    assert _values(node)["stream"] == "live"


def test_stamps_clock_runs_a_frame_once_a_later_pose_closes_it(make_node, base):
    node = make_node(**base, frame_clock="stamps")  # 100 ms frames of stream time
    _send(node, _pose(1000 * MS))
    _send(node, _pose(1050 * MS, xyz=(0.001, 0.0, 0.1)))
    node.run_frames()
    assert node.frames == 0 and node.sim.tool_pose is None
    _send(node, _pose(1210 * MS, xyz=(0.002, 0.0, 0.1)))  # closes [1.0, 1.1) and [1.1, 1.2)
    node.run_frames()
    assert node.frames == 2 and node.sim.tool_pose.position[0] == pytest.approx(0.001)


def test_each_accepted_pose_is_answered_by_a_wrench_with_its_stamp(make_node, base,
                                                                   rclpy_context, spin_until):
    node = make_node(**base, pose_frame_id="psm1_base",
                     pose_frame_transform=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    checker = __import__("rclpy").create_node("checker", context=rclpy_context)
    got = []
    sub = checker.create_subscription(WrenchStamped, "tool/servo_cf", got.append, WRENCH_QOS)
    try:
        assert spin_until(checker, lambda: node.wrench_pub.get_subscription_count() > 0 and
                          sub.get_publisher_count() > 0, 10.0)  # matched on both sides
        for k in range(1, 4):
            _send(node, _pose(k * MS, frame="psm1_base"))
        _send(node, _pose(4 * MS, xyz=(math.nan, 0, 0), frame="psm1_base"))  # no answer
        assert spin_until(checker, lambda: len(got) >= 3, 10.0)
        spin_until(checker, lambda: False, 0.2)
        assert [w.header.stamp.nanosec for w in got] == [MS, 2 * MS, 3 * MS]
        assert {w.header.frame_id for w in got} == {"psm1_base"}
    finally:
        checker.destroy_node()


@pytest.mark.parametrize("params, words", [
    ({"pose_type": "Odometry"}, "pose_type must be one of"),
    ({"frame_clock": "gps"}, "frame_clock must be one of"),
    ({"pose_frame_transform": [0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]}, "name the frame"),
    ({"pose_frame_id": "w", "pose_frame_transform": [0.0] * 6}, "pose_frame_transform"),
    ({"pose_frame_id": "w", "pose_frame_transform": [0.0] * 7}, "quaternion is zero"),
    ({"wrench_rate": -1.0}, "wrench_rate must be a number in [0"),
    ({"stale_timeout": 0.0}, "stale_timeout"),
])
def test_unusable_input_parameters_are_refused_with_the_reason(make_node, base, params, words):
    with pytest.raises(ParameterValueError, match=__import__("re").escape(words)):
        make_node(**base, **params)


def test_record_bag_refuses_an_existing_folder(make_node, base, tmp_path):
    with pytest.raises(ParameterValueError, match="exists already"):
        make_node(**base, record_bag=str(tmp_path))


def test_wrench_rate_sends_the_latest_wrench_at_that_rate(make_node, base, spin_until,
                                                         rclpy_context):
    node = make_node(**base, wrench_rate=50.0)
    checker = __import__("rclpy").create_node("checker", context=rclpy_context)
    got = []
    sub = checker.create_subscription(WrenchStamped, "tool/servo_cf", got.append, WRENCH_QOS)
    try:
        assert spin_until(checker, lambda: node.wrench_pub.get_subscription_count() > 0 and
                          sub.get_publisher_count() > 0, 10.0)
        _send(node, _pose(7 * MS))
        _send(node, _pose(8 * MS))
        assert node.wrenches == 0  # nothing per pose
        assert node.wrench_timer.timer_period_ns == 20_000_000  # 50 Hz
        executor = SingleThreadedExecutor(context=rclpy_context)  # the node and the checker
        executor.add_node(node)
        executor.add_node(checker)
        deadline = time.monotonic() + 10.0
        while len(got) < 5 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        executor.shutdown()
        assert len(got) >= 5 and {w.header.stamp.nanosec for w in got} == {8 * MS}  # latest
    finally:
        checker.destroy_node()


def test_two_publishers_on_the_pose_topic_warn_and_their_numbers_count_no_loss(
        make_node, base, rclpy_context, spin_until):
    """A device and a replay (or a test injector) on one topic: their sequence numbers
    interleave, so gaps between them are no losses; the status says how many publish."""
    node = make_node(**base)
    other = __import__("rclpy").create_node("publishers", context=rclpy_context)
    try:
        for _ in range(2):
            other.create_publisher(PoseStamped, "tool/measured_cp", 10)
        assert spin_until(node, lambda: node.run_frames() or
                          _values(node)["pose_publishers"] == "2", 10.0)
        for k, seq in enumerate([1, 1, 2, 2, 3, 7, 4, 8]):  # two streams, interleaved
            _send(node, _pose((k + 1) * MS), seq)
        status = node.diagnostic_status()
        values = dict(status.values)
        assert values["poses_accepted"] == "8" and values["poses_lost"] == "0"
        assert status.level == 1 and "2 publishers on the pose topic" in status.message
    finally:
        other.destroy_node()


def test_an_executor_that_spins_on_after_the_node_is_destroyed_goes_on(make_node, base,
                                                                      rclpy_context):
    import rclpy

    node = make_node(**base)
    other = rclpy.create_node("still_spinning", context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    executor.add_node(other)
    try:
        node.destroy_node()  # its pose subscription goes, the executor keeps the node
        executor.spin_once(timeout_sec=0.01)
    finally:
        executor.shutdown()
        other.destroy_node()
