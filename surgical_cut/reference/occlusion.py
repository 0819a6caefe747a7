"""Occlusion disks in plain numpy, with Embree (embreex) ray casts: the reference the Warp
kernels of ``occlusion/`` are checked and charted against."""

from __future__ import annotations

import numpy as np

from ..occlusion.disks import disk_samples
from ..occlusion.kernels import DISK_RADIUS, RAY_OVERSHOOT

__all__ = ["disk_points", "segments_blocked", "obscured", "EmbreeOccluder"]


def disk_points(pa: np.ndarray, pb: np.ndarray, samples: int) -> np.ndarray:
    """The samples [m] (P, n, 3) of the disks of pairs (pa, pb) (P, 3), pa the lower index,
    as ``occlusion.kernels.compute_disk_frame`` places them."""
    pa, pb = np.atleast_2d(pa).astype(np.float64), np.atleast_2d(pb).astype(np.float64)
    axis = pb - pa
    length = np.linalg.norm(axis, axis=1, keepdims=True)
    n = axis / np.maximum(length, 1e-30)
    a = np.abs(n)
    helper = np.zeros_like(n)
    pick_y = (a[:, 1] <= a[:, 0]) & (a[:, 1] <= a[:, 2])
    pick_z = ~pick_y & (a[:, 2] < a[:, 0])
    helper[pick_y, 1] = 1.0
    helper[pick_z, 2] = 1.0
    helper[~pick_y & ~pick_z, 0] = 1.0
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(n, e1)
    radius = DISK_RADIUS * 0.5 * length
    uv = disk_samples(samples)
    return (0.5 * (pa + pb))[:, None] + radius[:, None] * (
        uv[None, :, :1] * e1[:, None] + uv[None, :, 1:] * e2[:, None])


def segments_blocked(start: np.ndarray, end: np.ndarray, triangles: np.ndarray,
                     overshoot: float = 0.0) -> np.ndarray:
    """Möller-Trumbore in numpy: whether a triangle (K, 3, 3) crosses each segment start ->
    end (M, 3) lengthened by ``overshoot`` times its length, (M,) bool."""
    start, end = np.asarray(start, np.float64), np.asarray(end, np.float64)
    tri = np.asarray(triangles, np.float64).reshape(-1, 3, 3)
    seg = (end - start) * (1 + overshoot)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    out = np.zeros(len(start), bool)
    for lo in range(0, len(start), 2048):
        o, d = start[lo:lo + 2048, None], seg[lo:lo + 2048, None]  # (m, 1, 3)
        p = np.cross(d, e2[None])
        det = (e1[None] * p).sum(-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            s = o - tri[None, :, 0]
            u = (s * p).sum(-1) * inv
            q = np.cross(s, e1[None])
            v = (d * q).sum(-1) * inv
            t = (e2[None] * q).sum(-1) * inv
        hit = (np.abs(det) > 1e-30) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= 1)
        out[lo:lo + 2048] = hit.any(axis=1)
    return out


def obscured(triangles: np.ndarray, pa: np.ndarray, pb: np.ndarray, samples: int) -> np.ndarray:
    """Obscured samples (P,) of the disks of pairs (pa, pb) (P, 3), numpy only (slow; for
    machines without Embree)."""
    points = disk_points(pa, pb, samples)
    p, n = points.shape[:2]
    flat = points.reshape(-1, 3)
    hidden = (segments_blocked(np.repeat(pa, n, axis=0), flat, triangles, RAY_OVERSHOOT)
              | segments_blocked(np.repeat(pb, n, axis=0), flat, triangles, RAY_OVERSHOOT))
    return hidden.reshape(p, n).sum(axis=1)


class EmbreeOccluder:
    """Embree's BVH of cut triangles [m] (K, 3, 3), on the CPU."""

    def __init__(self, triangles: np.ndarray):
        from embreex import mesh_construction, rtcore_scene

        tri = np.asarray(triangles, np.float32).reshape(-1, 3, 3)
        self._scene = rtcore_scene.EmbreeScene()
        mesh_construction.TriangleMesh(self._scene, tri.reshape(-1, 3),
                                       np.arange(3 * len(tri), dtype=np.int32).reshape(-1, 3))

    def blocked(self, start: np.ndarray, end: np.ndarray, overshoot: float = 0.0) -> np.ndarray:
        """Whether a triangle crosses each segment start -> end (M, 3), lengthened by
        ``overshoot`` times its length, (M,) bool."""
        seg = np.asarray(end, np.float64) - np.asarray(start, np.float64)
        length = np.linalg.norm(seg, axis=1)
        ok = length > 0
        out = np.zeros(len(seg), bool)
        if ok.any():
            hit = self._scene.run(np.asarray(start, np.float32)[ok],
                                  (seg[ok] / length[ok, None]).astype(np.float32),
                                  dists=(length[ok] * (1 + overshoot)).astype(np.float32))
            out[ok] = np.asarray(hit) >= 0
        return out

    def obscured(self, pa: np.ndarray, pb: np.ndarray, samples: int) -> np.ndarray:
        """Obscured samples of the disks of pairs (pa, pb) (P, 3), (P,) int: a sample is
        obscured when either of its rays from pa and pb meets a triangle."""
        points = disk_points(pa, pb, samples)  # (P, n, 3)
        p, n = points.shape[:2]
        flat = points.reshape(-1, 3)
        from_a = self.blocked(np.repeat(pa, n, axis=0), flat, RAY_OVERSHOOT)
        from_b = self.blocked(np.repeat(pb, n, axis=0), flat, RAY_OVERSHOOT)
        return (from_a | from_b).reshape(p, n).sum(axis=1)
