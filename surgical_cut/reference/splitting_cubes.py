"""Numpy oracles of surgical_cut/splitting_cubes/kernels.py (brute force, no BVH)."""

from __future__ import annotations

import numpy as np

from surgical_cut.splitting_cubes.placement import DEFAULT_ALPHA, INSET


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


# -- vertex placement: the rules of surgical_cut/splitting_cubes/placement.py, vectorised ------

def _square_point(edge: int, t: np.ndarray) -> np.ndarray:
    """2-D point at fraction t on square edge 0..3 (see lut_generator.SQUARE_EDGES)."""
    p = np.empty(t.shape + (2,))
    if edge < 2:
        p[..., 0], p[..., 1] = t, float(edge)
    else:
        p[..., 0], p[..., 1] = float(edge - 2), t
    return p


def _inward(edge: int) -> np.ndarray:
    return np.array([[0.0, 1.0], [0.0, -1.0], [1.0, 0.0], [-1.0, 0.0]])[edge]


def _tangents(n2: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Unit 2-D tangents perpendicular to projected normals (..., 2); ``fallback`` where the
    cut is parallel to the face."""
    d = np.stack([-n2[..., 1], n2[..., 0]], axis=-1)
    length = np.linalg.norm(d, axis=-1, keepdims=True)
    return np.where(length > 1e-6, d / np.maximum(length, 1e-12), fallback)


def _intersect(p1, d1, p2, d2):
    """Intersection of lines p1 + a d1 and p2 + b d2 (..., 2); ok where not parallel."""
    cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
    ok = np.abs(cross) > 1e-6
    diff = p2 - p1
    a = (diff[..., 0] * d2[..., 1] - diff[..., 1] * d2[..., 0]) / np.where(ok, cross, 1.0)
    return p1 + a[..., None] * d1, ok, a


def _exit_distance(p, d):
    """Distance along unit d from p (inside the unit square) to its boundary."""
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(d > 1e-12, (1.0 - p) / d, np.where(d < -1e-12, -p / d, np.inf))
    return s.min(axis=-1)


def place_face_vertices(t: np.ndarray, normals: np.ndarray, axes_uv: np.ndarray,
                        alpha: float = DEFAULT_ALPHA) -> np.ndarray:
    """Oracle of placement.place_face_vertices: same arguments, same (M, 2) result."""
    m = len(t)
    cut = t >= 0
    rows = np.arange(m)
    n2 = np.stack([normals[rows, :, axes_uv[:, 0]], normals[rows, :, axes_uv[:, 1]]], axis=-1)
    pts = np.stack([_square_point(e, np.clip(t[:, e], 0, 1)) for e in range(4)], axis=1)
    inward = np.stack([np.broadcast_to(_inward(e), (m, 2)) for e in range(4)], axis=1)
    tang = _tangents(n2, inward)
    # orient every tangent into the face
    tang = np.where((tang * inward).sum(-1, keepdims=True) < 0, -tang, tang)
    out = np.full((m, 2), 0.5)
    count = cut.sum(axis=1)

    # B: one cut edge
    sel = np.flatnonzero(count == 1)
    if sel.size:
        e = np.argmax(cut[sel], axis=1)
        p, d = pts[sel, e], tang[sel, e]
        along = (d * inward[sel, e]).sum(-1, keepdims=True)
        d = np.where(along > 1e-3, d, inward[sel, e])
        out[sel] = p + 0.5 * _exit_distance(p, d)[:, None] * d

    def two_point_rule(idx, ea, eb):
        p1, p2 = pts[idx, ea], pts[idx, eb]
        x, ok, _ = _intersect(p1, tang[idx, ea], p2, tang[idx, eb])
        x = np.where(ok[:, None], x, 0.5 * (p1 + p2))
        outside = ((x < 0) | (x > 1)).any(axis=1)
        x = np.where(outside[:, None], (np.clip(x, 0, 1) + p1 + p2) / 3.0, x)
        cos = np.abs((normals[idx, ea] * normals[idx, eb]).sum(-1))
        smooth = (np.arccos(np.clip(cos, 0, 1)) <= alpha)[:, None]
        return np.where(smooth, 0.25 * p1 + 0.5 * x + 0.25 * p2, x)

    # C and D: two cut edges
    sel = np.flatnonzero(count == 2)
    if sel.size:
        pair = np.argsort(~cut[sel], axis=1, kind="stable")[:, :2]
        out[sel] = two_point_rule(sel, pair[:, 0], pair[:, 1])

    # E: three cut edges; the opposite pair is (0, 1) or (2, 3)
    sel = np.flatnonzero(count == 3)
    if sel.size:
        pair_01 = cut[sel, 0] & cut[sel, 1]
        ea, eb = np.where(pair_01, 0, 2), np.where(pair_01, 1, 3)
        third = np.where(pair_01, np.where(cut[sel, 2], 2, 3), np.where(cut[sel, 0], 0, 1))
        x = two_point_rule(sel, ea, eb)
        p3, d3 = pts[sel, third], tang[sel, third]
        best = x.copy()
        best_a = np.full(len(sel), np.inf)
        for a_end in (pts[sel, ea], pts[sel, eb]):
            seg = x - a_end
            hit, ok, a = _intersect(p3, d3, a_end, seg)
            # the hit must lie on the segment and ahead of p3
            s = ((hit - a_end) * seg).sum(-1) / np.maximum((seg * seg).sum(-1), 1e-12)
            good = ok & (a > 1e-9) & (s >= 0) & (s <= 1) & (a < best_a)
            best = np.where(good[:, None], hit, best)
            best_a = np.where(good, a, best_a)
        out[sel] = best

    # F: four cut edges
    sel = np.flatnonzero(count == 4)
    if sel.size:
        d01 = pts[sel, 1] - pts[sel, 0]
        d23 = pts[sel, 3] - pts[sel, 2]
        x, ok, _ = _intersect(pts[sel, 0], d01, pts[sel, 2], d23)
        out[sel] = np.where(ok[:, None], x, 0.25 * pts[sel].sum(axis=1))

    return np.clip(out, INSET, 1.0 - INSET)


def place_centre_vertices(points: np.ndarray, normals: np.ndarray, valid: np.ndarray,
                          alpha: float = DEFAULT_ALPHA) -> np.ndarray:
    """Oracle of placement.place_centre_vertices: same arguments, same (M, 3) result."""
    w = valid[..., None].astype(np.float64)
    mean = (points * w).sum(axis=1) / np.maximum(w.sum(axis=1), 1.0)
    a = normals * w
    r = (a * (points - mean[:, None])).sum(-1)  # residual of the planes at the mean
    u, s, vt = np.linalg.svd(a, full_matrices=False)
    s_inv = np.where(s > 0.1 * s[:, :1], 1.0 / np.maximum(s, 1e-30), 0.0)
    x = mean + np.einsum("mji,mj->mi", vt, s_inv * np.einsum("mkj,mk->mj", u, r))
    outside = ((x < 0) | (x > 1)).any(axis=1)
    x = np.where(outside[:, None], 0.5 * (np.clip(x, 0, 1) + mean), x)
    cos = np.abs(np.einsum("mki,mli->mkl", a, a))
    pair = valid[:, :, None] & valid[:, None, :]
    min_cos = np.where(pair, cos, 1.0).min(axis=(1, 2))
    smooth = (np.arccos(np.clip(min_cos, 0, 1)) <= alpha)[:, None]
    x = np.where(smooth, 0.5 * x + 0.5 * mean, x)
    return np.clip(x, INSET, 1.0 - INSET)


# -- the sparse node grid: sorted keys and numpy arrays ---------------------------------------

class SparseGridOracle:
    """The node store of splitting_cubes.grid.SparseGrid in numpy: keys kept sorted, lookups
    by binary search. Same geometry arguments and the same query methods."""

    def __init__(self, origin, cell, dims):
        from surgical_cut.splitting_cubes.grid import SparseGrid

        self._geometry = SparseGrid(origin, cell, dims)  # key/ijk/position arithmetic
        self.strides = self._geometry.strides
        self.keys = np.zeros(0, np.int64)
        self.t = np.zeros((0, 6), np.float32)
        self.normals = np.zeros((0, 6, 3), np.float32)
        self.from_cut = np.zeros((0, 6), bool)
        self.alive = np.zeros(0, bool)

    def lookup(self, keys):
        keys = np.asarray(keys, np.int64)
        if len(self.keys) == 0:
            return np.full(keys.shape, -1, np.int64)
        idx = np.minimum(np.searchsorted(self.keys, keys), len(self.keys) - 1)
        return np.where(self.keys[idx] == keys, idx, -1)

    def nodes(self):
        return self.keys, self.t, self.alive

    def cut_edges(self):
        node, axis = np.nonzero(self.t[:, 1::2] >= 0)
        return self.keys[node], axis.astype(np.int32), self.t[node, 2 * axis + 1]

    def add_cut_edges(self, low_keys, axes, t, normals, alive_low, alive_high, from_cut):
        low_keys, axes = np.asarray(low_keys, np.int64), np.asarray(axes, np.int64)
        high_keys = low_keys + self.strides[axes]
        ends, first = np.unique(np.concatenate([low_keys, high_keys]), return_index=True)
        alive = np.concatenate([alive_low, alive_high])[first]
        new = self.lookup(ends) < 0
        merged = np.concatenate([self.keys, ends[new]])
        order = np.argsort(merged, kind="stable")
        n_new = int(new.sum())
        self.keys = merged[order]
        self.t = np.concatenate([self.t, np.full((n_new, 6), -1.0, np.float32)])[order]
        self.normals = np.concatenate([self.normals, np.zeros((n_new, 6, 3), np.float32)])[order]
        self.from_cut = np.concatenate([self.from_cut, np.zeros((n_new, 6), bool)])[order]
        self.alive = np.concatenate([self.alive, alive[new]])[order]
        lo, hi = self.lookup(low_keys), self.lookup(high_keys)
        fresh = self.t[lo, 2 * axes + 1] < 0
        lo, hi, axes = lo[fresh], hi[fresh], axes[fresh]
        tt = np.asarray(t, np.float32)[fresh]
        n = np.asarray(normals, np.float32)[fresh]
        self.t[lo, 2 * axes + 1], self.normals[lo, 2 * axes + 1] = tt, n
        self.t[hi, 2 * axes], self.normals[hi, 2 * axes] = 1.0 - tt, n
        self.from_cut[lo, 2 * axes + 1] = self.from_cut[hi, 2 * axes] = from_cut
        return int(fresh.sum())

    def gather_cells(self, cells):
        from surgical_cut.splitting_cubes import cube

        corner_keys = np.asarray(cells, np.int64)[:, None] + cube.CORNER_OFFSETS @ self.strides
        idx = self.lookup(corner_keys)
        stored = idx >= 0
        safe = np.where(stored, idx, 0)
        c0, ax = cube.EDGES[:, 0], cube.EDGE_AXIS
        cut = stored[:, c0]
        t = np.where(cut, self.t[safe[:, c0], 2 * ax + 1], -1.0)
        normals = np.where(cut[..., None], self.normals[safe[:, c0], 2 * ax + 1], 0.0)
        from_cut = cut & self.from_cut[safe[:, c0], 2 * ax + 1]
        return idx, stored & self.alive[safe], t, normals, from_cut
