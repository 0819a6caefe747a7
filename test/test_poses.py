"""PoseValidator: PoseStamped / TransformStamped to samples; rejections counted by reason."""

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, TransformStamped
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import serialize_message

from msg_adapters import PoseValidator, decode_pose_stamped, decode_transform_stamped
from msg_adapters.poses import (REJECT_BACKWARDS, REJECT_DUPLICATE, REJECT_FRAME,
                                REJECT_MALFORMED, REJECT_NON_FINITE, REJECT_QUATERNION)


def _pose(p=(0.01, -0.02, 0.03), q=(0.0, 0.0, 0.0, 1.0), sec=3, nanosec=250_000_000):
    m = PoseStamped()
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
    m.pose.position.x, m.pose.position.y, m.pose.position.z = p
    o = m.pose.orientation
    o.x, o.y, o.z, o.w = q
    return m


def test_pose_stamped_becomes_a_sample():
    s = PoseValidator().from_pose_stamped(_pose())
    assert s.stamp_s == pytest.approx(3.25)
    np.testing.assert_array_equal(s.position, [0.01, -0.02, 0.03])
    np.testing.assert_array_equal(s.quat_xyzw, [0, 0, 0, 1])


def test_transform_stamped_becomes_the_same_sample():
    m = TransformStamped()
    m.header.stamp.sec = 3
    m.header.stamp.nanosec = 250_000_000
    m.transform.translation.x, m.transform.translation.y = 0.01, -0.02
    m.transform.translation.z = 0.03
    h = math.sqrt(0.5)
    m.transform.rotation.z, m.transform.rotation.w = h, h
    s = PoseValidator().from_transform_stamped(m)
    np.testing.assert_array_equal(s.position, [0.01, -0.02, 0.03])
    np.testing.assert_allclose(s.quat_xyzw, [0, 0, h, h])


def test_slightly_off_quaternion_is_normalised():
    s = PoseValidator(quaternion_tolerance=1e-2).from_pose_stamped(_pose(q=(0, 0, 0, 1.005)))
    assert np.linalg.norm(s.quat_xyzw) == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("p, q, reason", [
    ((math.nan, 0, 0), (0, 0, 0, 1), REJECT_NON_FINITE),
    ((0, math.inf, 0), (0, 0, 0, 1), REJECT_NON_FINITE),
    ((0, 0, 0), (0, 0, -math.inf, 1), REJECT_NON_FINITE),
    ((0, 0, 0), (0, 0, 0, 0), REJECT_QUATERNION),
    ((0, 0, 0), (0, 0, 0, 1.02), REJECT_QUATERNION),
    ((0, 0, 0), (0.5, 0.5, 0.5, 0.4), REJECT_QUATERNION),
])
def test_bad_pose_is_rejected_and_counted_by_reason(p, q, reason):
    v = PoseValidator(quaternion_tolerance=1e-2)
    assert v.from_pose_stamped(_pose(p, q)) is None
    assert v.rejected == {reason: 1} and v.accepted == 0


def test_counts_accumulate():
    v = PoseValidator()
    for i, m in enumerate([_pose(), _pose(q=(0, 0, 0, 0)), _pose(p=(math.nan, 0, 0)), _pose(),
                           _pose(q=(0, 0, 0, 3))]):
        m.header.stamp.nanosec = i  # increasing stamps: only the bad values count
        v.from_pose_stamped(m)
    assert v.accepted == 2
    assert v.rejected == {REJECT_QUATERNION: 2, REJECT_NON_FINITE: 1}


def test_tolerance_must_be_positive():
    with pytest.raises(ValueError, match="quaternion_tolerance"):
        PoseValidator(quaternion_tolerance=0.0)


def _transform(t=(0.01, -0.02, 0.03), q=(0.0, 0.0, 0.0, 1.0), frame="tissue", child="tool",
               sec=3, nanosec=250_000_000):
    m = TransformStamped()
    m.header.frame_id, m.child_frame_id = frame, child
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
    m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = t
    r = m.transform.rotation
    r.x, r.y, r.z, r.w = q
    return m


@settings(max_examples=60, deadline=None)
@given(p=st.tuples(*[st.floats(width=64)] * 3), q=st.tuples(*[st.floats(width=64)] * 4),
       frame=st.text(max_size=20).filter(lambda s: "\x00" not in s),
       child=st.text(max_size=20).filter(lambda s: "\x00" not in s),
       sec=st.integers(-2**31, 2**31 - 1), nanosec=st.integers(0, 10**9 - 1))
def test_cdr_decoders_read_what_rclpy_serialized(p, q, frame, child, sec, nanosec):
    for msg, decode in [(_pose(p, q, sec, nanosec), decode_pose_stamped),
                        (_transform(p, q, frame, child, sec, nanosec), decode_transform_stamped)]:
        msg.header.frame_id = frame
        got = decode(serialize_message(msg))
        assert got.stamp_ns == sec * 10**9 + nanosec and got.frame_id == frame
        np.testing.assert_array_equal(got.position, p)
        np.testing.assert_array_equal(got.quat_xyzw, q)


@pytest.mark.parametrize("data", [b"", b"\x00\x01\x00\x00", b"\x07\x07\x00\x00" + bytes(72),
                                  serialize_message(_pose())[:-1],
                                  serialize_message(_pose()) + b"\x00" * 8,
                                  serialize_message(_transform())])
def test_malformed_bytes_are_rejected_and_counted(data):
    v = PoseValidator()
    assert v.from_cdr(data, decode_pose_stamped) is None
    assert v.rejected == {REJECT_MALFORMED: 1}


def test_pose_in_another_frame_is_rejected():
    v = PoseValidator(frame_id="tissue")
    ok, other = _pose(), _pose(nanosec=300_000_000)
    ok.header.frame_id, other.header.frame_id = "tissue", "world"
    assert v.from_pose_stamped(ok) is not None
    assert v.from_pose_stamped(other) is None
    assert v.rejected == {REJECT_FRAME: 1}


def test_stamps_going_backwards_or_repeating_are_rejected_until_restart():
    v = PoseValidator()
    for nanosec in (250_000_000, 250_000_000, 100_000_000, 260_000_000, 255_000_000):
        v.from_pose_stamped(_pose(nanosec=nanosec))
    assert v.accepted == 2
    assert v.rejected == {REJECT_DUPLICATE: 1, REJECT_BACKWARDS: 2}
    v.restart()
    assert v.from_pose_stamped(_pose(nanosec=0)).stamp_ns == 3 * 10**9
