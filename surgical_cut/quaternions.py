"""Unit quaternions, xyzw (the ROS order), as numpy arrays: the one place the package does
quaternion maths."""

from __future__ import annotations

import numpy as np

__all__ = ["quat_to_matrix", "quat_product", "slerp", "yaw_quat", "shortest_arc"]


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) of unit quaternions (N, 4) (or (3, 3) of one (4,))."""
    x, y, z, w = np.moveaxis(np.asarray(q, np.float64), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def quat_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of quaternions (4,): the rotation b, then a."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


def slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Unit quaternions (S, 4) at fractions ``s`` (S,) of the shorter way from ``q0`` to
    ``q1`` (4,); linear, then normalised, where the two are within about 2 degrees."""
    dot = float(q0 @ q1)
    if dot < 0:  # the shorter way round
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + s[:, None] * (q1 - q0)
    else:
        theta = np.arccos(dot)
        q = (np.sin((1 - s) * theta)[:, None] * q0
             + np.sin(s * theta)[:, None] * q1) / np.sin(theta)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def yaw_quat(yaw: np.ndarray) -> np.ndarray:
    """Rotations about +z by ``yaw`` [rad] (N,), (N, 4)."""
    q = np.zeros((len(yaw), 4))
    q[:, 2], q[:, 3] = np.sin(yaw / 2), np.cos(yaw / 2)
    return q


def shortest_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The unit quaternion (4,) of the smallest rotation that turns direction ``a`` (3,) onto
    direction ``b`` (3,) (neither need be unit; a half turn about an axis normal to ``a``
    when they are opposite)."""
    a = np.asarray(a, np.float64) / np.linalg.norm(a)
    b = np.asarray(b, np.float64) / np.linalg.norm(b)
    axis = np.cross(a, b)
    w = 1.0 + float(a @ b)
    if w < 1e-12:  # opposite: any axis normal to a
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        w = 0.0
    q = np.append(axis, w)
    return q / np.linalg.norm(q)
