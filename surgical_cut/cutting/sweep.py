"""The blade's sweep between tool poses, as cut triangles.

Between two consecutive poses the blade segment (tool frame) sweeps a ruled surface; it is
cut into steps no longer than ``max_step`` at the blade's faster end (positions
interpolated linearly, orientations by slerp), and along the blade into strips no longer
than ``max_step``, each cell of that a quad of two triangles. So a fast tool that jumps
between two poses cuts the whole surface it swept, every pose of a 1 kHz stream
contributes, and the triangles are small enough to follow the tissue's deformation when
they are mapped back to rest space.
"""

from __future__ import annotations

import numpy as np

from ..quaternions import quat_to_matrix, slerp

__all__ = ["blade_sweep", "blade_stations", "strip_triangles"]


def _spaced(seg: np.ndarray, max_step: float) -> np.ndarray:
    """Indices of the poses to sweep through: the first, then each whose blade has moved at
    least ``max_step`` from the last one kept, and the last. A 1 kHz stream moves far less
    than a grid cell between poses; its poses lie on the path anyway."""
    keep = [0]
    for k in range(1, len(seg) - 1):
        if np.abs(seg[k] - seg[keep[-1]]).max() >= max_step:
            keep.append(k)
    if len(seg) > 1:
        keep.append(len(seg) - 1)
    return np.asarray(keep)


def blade_stations(positions: np.ndarray, quats: np.ndarray, blade_start, blade_end,
                   max_step: float) -> np.ndarray:
    """Points of the blade along its sweep through a sequence of tool poses.

    Args:
        positions: tool positions [m] (N, 3); quats: orientations (N, 4) xyzw, unit.
        blade_start, blade_end: the blade segment in the tool frame [m], (3,).
        max_step: longest blade-end travel between stations, and longest strip along the
            blade [m] (e.g. half a grid cell).

    Returns:
        (S, B + 1, 3) [m] in the frame of the poses: S stations (the first and last poses
        among them), B + 1 points from blade start to end at each; S = 0 for fewer than 2
        poses.
    """
    positions = np.asarray(positions, np.float64).reshape(-1, 3)
    quats = np.asarray(quats, np.float64).reshape(-1, 4)
    ends = np.stack([np.asarray(blade_start, np.float64), np.asarray(blade_end, np.float64)])
    strips = max(1, int(np.ceil(np.linalg.norm(ends[1] - ends[0]) / max_step)))
    if len(positions) < 2:
        return np.zeros((0, strips + 1, 3))
    seg = positions[:, None] + np.einsum("nij,ej->nei", quat_to_matrix(quats), ends)  # (N, 2, 3)
    keep = _spaced(seg, max_step)
    positions, quats, seg = positions[keep], quats[keep], seg[keep]
    travel = np.linalg.norm(seg[1:] - seg[:-1], axis=2).max(axis=1)
    steps = np.maximum(1, np.ceil(travel / max_step).astype(np.int64))
    stations = [seg[:1]]
    for k in range(len(seg) - 1):  # long moves: follow the path, not just its ends
        if steps[k] == 1:
            stations.append(seg[k + 1:k + 2])
            continue
        s = np.linspace(0.0, 1.0, steps[k] + 1)[1:]
        p = positions[k] + s[:, None] * (positions[k + 1] - positions[k])
        stations.append(p[:, None] + np.einsum(
            "sij,ej->sei", quat_to_matrix(slerp(quats[k], quats[k + 1], s)), ends))
    seg = np.concatenate(stations)
    t = np.linspace(0.0, 1.0, strips + 1)[None, :, None]
    return seg[:, :1] + t * (seg[:, 1:] - seg[:, :1])


def strip_triangles(stations: np.ndarray) -> np.ndarray:
    """The ruled surface between consecutive stations (S, B + 1, 3) [m], two triangles per
    cell, (2 (S - 1) B, 3, 3)."""
    p0, p1 = stations[:-1], stations[1:]
    a0, b0, a1, b1 = (p.reshape(-1, 3) for p in (p0[:, :-1], p0[:, 1:], p1[:, :-1], p1[:, 1:]))
    return np.concatenate([np.stack([a0, b0, b1], 1), np.stack([a0, b1, a1], 1)])


def blade_sweep(positions: np.ndarray, quats: np.ndarray, blade_start, blade_end,
                max_step: float) -> np.ndarray:
    """Cut triangles swept by the blade through a sequence of tool poses (the arguments of
    ``blade_stations``), (K, 3, 3) [m] in the frame of the poses; empty for fewer than 2
    poses."""
    return strip_triangles(blade_stations(positions, quats, blade_start, blade_end, max_step))
