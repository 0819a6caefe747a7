"""Cut surfaces as triangles for ``Simulation.cut``: a plane patch, a cylinder wall; and the
patches across bonds that tore (``meshless.tearing``)."""

from __future__ import annotations

import numpy as np

__all__ = ["plane_triangles", "cylinder_triangles", "tear_patches", "PATCH_HALF_SIZE"]

#: A tear's cut patch is a square of half side this fraction of its bond's rest length: it
#: spans the bond's occlusion disk (radius a quarter of its length) and, at the default
#: resolution, a grid cell either way, so the splitting cubes see the cut.
PATCH_HALF_SIZE = 0.5


def plane_triangles(point, normal, half_size: float) -> np.ndarray:
    """A square patch of the plane through ``point`` [m] with ``normal``, of half side
    ``half_size`` [m], as two triangles (2, 3, 3)."""
    n = np.asarray(normal, np.float64)
    n = n / np.linalg.norm(n)
    helper = np.eye(3)[np.argmin(np.abs(n))]
    u = np.cross(n, helper)
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    p = np.asarray(point, np.float64)
    c = [p + half_size * (su * u + sv * v) for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    return np.array([[c[0], c[1], c[2]], [c[0], c[2], c[3]]])


def cylinder_triangles(center, radius: float, z0: float, z1: float,
                       segments: int = 64) -> np.ndarray:
    """The wall of a vertical cylinder (axis along z through ``center`` [m] (x, y)),
    from height ``z0`` to ``z1`` [m], as 2 ``segments`` triangles (2 segments, 3, 3)."""
    theta = np.linspace(0.0, 2 * np.pi, segments + 1)
    ring = np.stack([center[0] + radius * np.cos(theta), center[1] + radius * np.sin(theta)], 1)
    lo = np.column_stack([ring, np.full(len(ring), z0)])
    hi = np.column_stack([ring, np.full(len(ring), z1)])
    a, b, c, d = lo[:-1], lo[1:], hi[1:], hi[:-1]
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def tear_patches(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The cut patches of torn bonds from rest positions ``a`` to ``b`` [m] (P, 3): a square
    across each bond's midpoint, perpendicular to it, of half side ``PATCH_HALF_SIZE`` of
    its length, two triangles a bond (2 P, 3, 3) [m]."""
    if len(a) == 0:
        return np.zeros((0, 3, 3))
    return np.concatenate([plane_triangles(0.5 * (p + q), q - p,
                                           PATCH_HALF_SIZE * float(np.linalg.norm(q - p)))
                           for p, q in zip(np.asarray(a, np.float64),
                                           np.asarray(b, np.float64))])

