"""The blade's sweep between tool poses, as cut triangles.

Between two consecutive poses the blade segment (tool frame) sweeps a ruled surface; it is
cut into steps no longer than ``max_step`` at the blade's faster end (positions
interpolated linearly, orientations by slerp), each step a quad of two triangles. So a fast
tool that jumps between two poses cuts the whole surface it swept, and every pose of a
1 kHz stream contributes.
"""

from __future__ import annotations

import numpy as np

__all__ = ["blade_sweep", "quat_to_matrix"]


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) of unit quaternions (N, 4), xyzw."""
    x, y, z, w = np.moveaxis(np.asarray(q, np.float64), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def _slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    dot = float(q0 @ q1)
    if dot < 0:  # the shorter way round
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + s[:, None] * (q1 - q0)
    else:
        theta = np.arccos(dot)
        q = (np.sin((1 - s) * theta)[:, None] * q0 + np.sin(s * theta)[:, None] * q1) / np.sin(theta)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def blade_sweep(positions: np.ndarray, quats: np.ndarray, blade_start, blade_end,
                max_step: float) -> np.ndarray:
    """Cut triangles swept by the blade through a sequence of tool poses.

    Args:
        positions: tool positions [m] (N, 3); quats: orientations (N, 4) xyzw, unit.
        blade_start, blade_end: the blade segment in the tool frame [m], (3,).
        max_step: longest blade-end travel of one quad [m] (e.g. half a grid cell).

    Returns:
        (K, 3, 3) triangles [m] in the frame of the poses; empty for fewer than 2 poses.
    """
    positions = np.asarray(positions, np.float64).reshape(-1, 3)
    quats = np.asarray(quats, np.float64).reshape(-1, 4)
    if len(positions) < 2:
        return np.zeros((0, 3, 3))
    ends = np.stack([np.asarray(blade_start, np.float64), np.asarray(blade_end, np.float64)])
    seg = positions[:, None] + np.einsum("nij,ej->nei", quat_to_matrix(quats), ends)  # (N, 2, 3)
    travel = np.linalg.norm(seg[1:] - seg[:-1], axis=2).max(axis=1)
    steps = np.maximum(1, np.ceil(travel / max_step).astype(np.int64))
    starts, stops = [seg[:-1][steps == 1]], [seg[1:][steps == 1]]
    for k in np.flatnonzero(steps > 1):  # long moves: follow the path, not just its ends
        s = np.linspace(0.0, 1.0, steps[k] + 1)
        p = positions[k] + s[:, None] * (positions[k + 1] - positions[k])
        sub = p[:, None] + np.einsum("sij,ej->sei",
                                     quat_to_matrix(_slerp(quats[k], quats[k + 1], s)), ends)
        starts.append(sub[:-1])
        stops.append(sub[1:])
    a0, b0 = np.concatenate(starts)[:, 0], np.concatenate(starts)[:, 1]
    a1, b1 = np.concatenate(stops)[:, 0], np.concatenate(stops)[:, 1]
    return np.concatenate([np.stack([a0, b0, b1], 1), np.stack([a0, b1, a1], 1)])
