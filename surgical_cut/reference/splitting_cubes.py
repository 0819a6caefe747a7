"""Numpy oracles of surgical_cut/splitting_cubes/kernels.py (brute force, no BVH)."""

from __future__ import annotations

import numpy as np


def label_inside_points(vertices: np.ndarray, triangles: np.ndarray,
                        points: np.ndarray) -> np.ndarray:
    """Inside test by the generalized winding number (solid angles, Van Oosterom-Strackee):
    w(p) = sum over triangles of Omega / (4 pi); inside where w > 0.5."""
    a, b, c = (vertices[triangles[:, k]][None] - points[:, None] for k in range(3))
    la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
    det = np.einsum("pti,pti->pt", a, np.cross(b, c))
    den = (la * lb * lc + np.einsum("pti,pti->pt", a, b) * lc
           + np.einsum("pti,pti->pt", b, c) * la + np.einsum("pti,pti->pt", c, a) * lb)
    winding = 2.0 * np.arctan2(det, den).sum(axis=1) / (4.0 * np.pi)
    return winding > 0.5


def intersect_grid_edges(vertices: np.ndarray, triangles: np.ndarray, origins: np.ndarray,
                         axes: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray]:
    """First crossing of each edge (origin, +axis, length) with any triangle (Moller-Trumbore).

    Returns t in [0, 1] (-1: none) and the unit normal of the hit triangle, (N,), (N, 3).
    """
    p0, p1, p2 = (vertices[triangles[:, k]] for k in range(3))
    e1, e2 = p1 - p0, p2 - p0
    normal = np.cross(e1, e2)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    d = np.eye(3)[axes]  # (N, 3)
    pvec = np.cross(d[:, None], e2[None])  # (N, T, 3)
    det = np.einsum("nti,ti->nt", pvec, e1)
    ok = np.abs(det) > 1e-20
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origins[:, None] - p0[None]
    u = np.einsum("nti,nti->nt", s, pvec) * inv
    q = np.cross(s, e1[None])
    v = np.einsum("ni,nti->nt", d, q) * inv
    t = np.einsum("nti,ti->nt", q, e2) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= length)
    t = np.where(hit, t, np.inf)
    first = np.argmin(t, axis=1)
    best = t[np.arange(len(t)), first]
    found = np.isfinite(best)
    return np.where(found, best / length, -1.0), np.where(found[:, None], normal[first], 0.0)


def interpolate_surface_vertices(rest, dependence, weights, node_rest, node_u, node_grad):
    """x + sum_j w_j (u_j + G_j (x - x_j)) / sum_j w_j over each vertex's dependencies."""
    used = dependence >= 0
    j = np.where(used, dependence, 0)
    first_order = node_u[j] + np.einsum("vkab,vkb->vka", node_grad[j], rest[:, None] - node_rest[j])
    w = np.where(used, weights, 0.0)
    return rest + (w[..., None] * first_order).sum(axis=1) / w.sum(axis=1, keepdims=True)
