"""Tool pose messages -> ``(stamp_s, position, quat_xyzw)``, validated, rejections counted.

Works on geometry_msgs/PoseStamped and TransformStamped objects (duck-typed: only their
fields are read), so it needs the message packages but not rclpy.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any, NamedTuple

import numpy as np

__all__ = ["ToolPoseSample", "PoseValidator", "REJECT_NON_FINITE", "REJECT_QUATERNION"]

REJECT_NON_FINITE = "non_finite"
REJECT_QUATERNION = "non_unit_quaternion"


class ToolPoseSample(NamedTuple):
    """``stamp_s`` [s], ``position`` [m] (3,) float64, ``quat_xyzw`` unit (4,) float64."""

    stamp_s: float
    position: np.ndarray
    quat_xyzw: np.ndarray


def _stamp_s(header: Any) -> float:
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


class PoseValidator:
    """Converts pose messages, rejecting non-finite values and non-unit quaternions.

    Args:
        quaternion_tolerance: largest accepted | |q| - 1 |; accepted quaternions are
            normalised, others rejected (a quaternion that far off is a broken driver,
            not round-off).

    ``rejected`` counts rejections by reason (``REJECT_*``); ``accepted`` counts the rest.
    """

    def __init__(self, quaternion_tolerance: float = 1e-2):
        if not quaternion_tolerance > 0:
            raise ValueError(f"quaternion_tolerance must be > 0, got {quaternion_tolerance!r}")
        self.quaternion_tolerance = quaternion_tolerance
        self.rejected: Counter[str] = Counter()
        self.accepted = 0

    def from_pose_stamped(self, msg: Any) -> ToolPoseSample | None:
        """geometry_msgs/PoseStamped -> sample, or None (counted) when it is rejected."""
        p, q = msg.pose.position, msg.pose.orientation
        return self._check(_stamp_s(msg.header), (p.x, p.y, p.z), (q.x, q.y, q.z, q.w))

    def from_transform_stamped(self, msg: Any) -> ToolPoseSample | None:
        """geometry_msgs/TransformStamped -> sample (translation, rotation), or None."""
        t, q = msg.transform.translation, msg.transform.rotation
        return self._check(_stamp_s(msg.header), (t.x, t.y, t.z), (q.x, q.y, q.z, q.w))

    def _check(self, stamp_s: float, position: tuple, quat: tuple) -> ToolPoseSample | None:
        p = np.array(position, dtype=np.float64)
        q = np.array(quat, dtype=np.float64)
        if not (np.isfinite(p).all() and np.isfinite(q).all() and math.isfinite(stamp_s)):
            self.rejected[REJECT_NON_FINITE] += 1
            return None
        norm = float(np.sqrt(q @ q))
        if abs(norm - 1.0) > self.quaternion_tolerance:
            self.rejected[REJECT_QUATERNION] += 1
            return None
        self.accepted += 1
        return ToolPoseSample(stamp_s, p, q / norm)
