"""Watertight, outward-oriented triangle meshes of a scene's tissue shape.

These are the input surfaces of the tissue (the "one big cut" of §8): a box, sphere or
cylinder triangulated with edges about one grid cell long, or the scene's mesh file as is.
"""

from __future__ import annotations

import numpy as np

from .scene import BoxShape, CylinderShape, MeshShape, Scene, SphereShape

__all__ = ["shape_surface", "box_surface", "sphere_surface", "cylinder_surface"]


def shape_surface(scene: Scene, edge_length: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Surface of the scene's tissue at rest, in the tissue frame.

    Args:
        edge_length: target edge length [m] of the primitives' triangulation (default: the
            scene's grid cell); mesh files are used as they are.

    Returns:
        vertices [m], (V, 3) float64; triangles (T, 3) int32, counter-clockwise seen from
        outside; every edge is shared by exactly two triangles.
    """
    shape = scene.shape
    cell = scene.resolution.grid_cell if edge_length is None else edge_length
    if isinstance(shape, BoxShape):
        v, t = box_surface(np.asarray(shape.size), cell)
    elif isinstance(shape, SphereShape):
        v, t = sphere_surface(shape.radius, cell)
    elif isinstance(shape, CylinderShape):
        v, t = cylinder_surface(shape.radius, shape.height, cell)
    elif isinstance(shape, MeshShape):
        v, t = shape.vertices.copy(), shape.triangles.copy()
    else:  # the scene loader admits no other shape
        raise TypeError(f"unsupported shape {type(shape).__name__}")
    return v + np.asarray(scene.center), t.astype(np.int32)


def _weld(vertices: np.ndarray, triangles: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Merges vertices closer than ``tol`` (generated on shared edges twice)."""
    keys = np.round(vertices / tol).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    return vertices[first], inverse.reshape(-1)[triangles]


def _grid_quads(nu: int, nv: int) -> np.ndarray:
    """Triangles (2 nu nv, 3) of a (nu+1) x (nv+1) vertex grid indexed i * (nv+1) + j."""
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = (i * (nv + 1) + j).ravel()
    b, c, d = a + (nv + 1), a + (nv + 2), a + 1
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def box_surface(size: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Box of ``size`` [m] (3,) centred on the origin, edges at most ``cell`` [m] long."""
    n = np.maximum(1, np.ceil(size / cell - 1e-9).astype(int))
    half = 0.5 * size
    verts, tris, offset = [], [], 0
    for axis in range(3):
        u_ax, v_ax = (axis + 1) % 3, (axis + 2) % 3  # (u, v, axis) is right-handed
        for side in (-1.0, 1.0):
            us = np.linspace(-half[u_ax], half[u_ax], n[u_ax] + 1)
            vs = np.linspace(-half[v_ax], half[v_ax], n[v_ax] + 1)
            uu, vv = np.meshgrid(us, vs, indexing="ij")
            p = np.empty((uu.size, 3))
            p[:, u_ax], p[:, v_ax], p[:, axis] = uu.ravel(), vv.ravel(), side * half[axis]
            t = _grid_quads(n[u_ax], n[v_ax])
            if side < 0:  # u x v points along +axis: flip on the negative face
                t = t[:, ::-1]
            verts.append(p)
            tris.append(t + offset)
            offset += len(p)
    return _weld(np.concatenate(verts), np.concatenate(tris), 1e-3 * cell)


def sphere_surface(radius: float, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Icosphere of ``radius`` [m] about the origin, subdivided until its edges are at most
    about ``cell`` [m] long."""
    g = (1.0 + 5.0 ** 0.5) / 2.0
    v = np.array([[-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0], [0, -1, g], [0, 1, g],
                  [0, -1, -g], [0, 1, -g], [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1]], float)
    t = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9],
                  [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2],
                  [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
                  [8, 6, 7], [9, 8, 1]])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    while radius * np.linalg.norm(v[t[0, 0]] - v[t[0, 1]]) > cell:
        m01, m12, m20 = (v[t[:, 0]] + v[t[:, 1]]), (v[t[:, 1]] + v[t[:, 2]]), (v[t[:, 2]] + v[t[:, 0]])
        base = len(v)
        k = len(t)
        v = np.concatenate([v, m01, m12, m20])
        a, b, c = t[:, 0], t[:, 1], t[:, 2]
        i01, i12, i20 = base + np.arange(k), base + k + np.arange(k), base + 2 * k + np.arange(k)
        t = np.concatenate([np.stack([a, i01, i20], 1), np.stack([b, i12, i01], 1),
                            np.stack([c, i20, i12], 1), np.stack([i01, i12, i20], 1)])
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        v, t = _weld(v, t, 1e-9)
    return radius * v, t


def cylinder_surface(radius: float, height: float,
                     cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Cylinder along z centred on the origin: side grid plus caps of concentric rings,
    all welded."""
    n_theta = max(8, int(np.ceil(2 * np.pi * radius / cell)))
    n_z = max(1, int(np.ceil(height / cell - 1e-9)))
    n_r = max(1, int(np.ceil(radius / cell - 1e-9)))
    theta = np.linspace(0.0, 2 * np.pi, n_theta, endpoint=False)
    ring = np.stack([np.cos(theta), np.sin(theta)], 1)
    verts, tris = [], []

    def add(p: np.ndarray, t: np.ndarray) -> None:
        tris.append(t + sum(len(q) for q in verts))
        verts.append(p)

    # side: (theta, z) grid, closed in theta; outward normal = d/dtheta x d/dz
    zs = np.linspace(-height / 2, height / 2, n_z + 1)
    side = np.concatenate([np.column_stack([radius * ring, np.full(n_theta, z)]) for z in zs])
    i, j = np.meshgrid(np.arange(n_z), np.arange(n_theta), indexing="ij")
    a = (i * n_theta + j).ravel()
    b = (i * n_theta + (j + 1) % n_theta).ravel()
    c, d = b + n_theta, a + n_theta
    add(side, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]))

    # caps: centre point, rings at r_k = radius k / n_r with the same angular samples
    for z, up in ((height / 2, True), (-height / 2, False)):
        radii = radius * np.arange(1, n_r + 1) / n_r
        pts = np.concatenate([[[0.0, 0.0, z]]] + [np.column_stack([r * ring, np.full(n_theta, z)])
                                                  for r in radii])
        jj = np.arange(n_theta)
        fan = np.stack([np.zeros(n_theta, int), 1 + jj, 1 + (jj + 1) % n_theta], 1)
        quads = []
        for k in range(n_r - 1):
            a = 1 + k * n_theta + jj
            b = 1 + k * n_theta + (jj + 1) % n_theta
            quads += [np.stack([a, a + n_theta, b + n_theta], 1), np.stack([a, b + n_theta, b], 1)]
        cap = np.concatenate([fan] + quads)
        add(pts, cap if up else cap[:, ::-1])
    return _weld(np.concatenate(verts), np.concatenate(tris), 1e-3 * cell)
