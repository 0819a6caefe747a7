"""PoseValidator: PoseStamped / TransformStamped to samples; rejections counted by reason."""

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, TransformStamped

from msg_adapters import PoseValidator
from msg_adapters.poses import REJECT_NON_FINITE, REJECT_QUATERNION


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
    for m in [_pose(), _pose(q=(0, 0, 0, 0)), _pose(p=(math.nan, 0, 0)), _pose(), _pose(q=(0, 0, 0, 3))]:
        v.from_pose_stamped(m)
    assert v.accepted == 2
    assert v.rejected == {REJECT_QUATERNION: 2, REJECT_NON_FINITE: 1}


def test_tolerance_must_be_positive():
    with pytest.raises(ValueError, match="quaternion_tolerance"):
        PoseValidator(quaternion_tolerance=0.0)
