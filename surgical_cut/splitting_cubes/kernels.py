"""Warp kernels of the splitting cubes: inside labels, grid-edge crossings, vertex interpolation.

Each has a numpy oracle in ``surgical_cut/reference/splitting_cubes.py``.
"""

from __future__ import annotations

import warp as wp


@wp.func
def compute_axis_direction(axis: wp.int32) -> wp.vec3:
    return wp.vec3(wp.where(axis == 0, 1.0, 0.0), wp.where(axis == 1, 1.0, 0.0),
                   wp.where(axis == 2, 1.0, 0.0))


@wp.kernel
def label_inside_points(mesh: wp.uint64, points: wp.array(dtype=wp.vec3),
                        inside: wp.array(dtype=wp.int32)):
    """inside[i] = 1 where points[i] [m] is inside the closed mesh (winding number > 0.5)."""
    i = wp.tid()
    q = wp.mesh_query_point_sign_winding_number(mesh, points[i], 1.0e10, 2.0, 0.5)
    inside[i] = wp.where(q.result and q.sign < 0.0, 1, 0)


@wp.kernel
def intersect_grid_edges(mesh: wp.uint64, origins: wp.array(dtype=wp.vec3),
                         axes: wp.array(dtype=wp.int32), length: float,
                         t: wp.array(dtype=float), normals: wp.array(dtype=wp.vec3)):
    """First crossing of each grid edge with the mesh triangles.

    The edge runs from ``origins[i]`` [m] along +``axes[i]`` for ``length`` [m]. Outputs the
    crossing as a fraction of the edge in [0, 1] (-1: none) and the unit face normal there.
    """
    i = wp.tid()
    q = wp.mesh_query_ray(mesh, origins[i], compute_axis_direction(axes[i]), length)
    if q.result:
        t[i] = q.t / length
        normals[i] = wp.normalize(q.normal)
    else:
        t[i] = -1.0
        normals[i] = wp.vec3(0.0, 0.0, 0.0)


@wp.kernel
def interpolate_surface_vertices(rest: wp.array(dtype=wp.vec3),
                                 dependence: wp.array2d(dtype=wp.int32),
                                 weights: wp.array2d(dtype=float),
                                 node_rest: wp.array(dtype=wp.vec3),
                                 node_u: wp.array(dtype=wp.vec3),
                                 node_grad: wp.array(dtype=wp.mat33),
                                 deformed: wp.array(dtype=wp.vec3)):
    """Deformed surface vertices from the grid nodes they depend on.

    Each dependency j contributes its first-order displacement u_j + (grad u)_j (x - x_j),
    weighted by w_vj; so any affine displacement field (a rigid motion in particular) is
    reproduced exactly whatever the dependency set.
    """
    v = wp.tid()
    x = rest[v]
    acc = wp.vec3(0.0, 0.0, 0.0)
    total = float(0.0)
    for k in range(dependence.shape[1]):
        j = dependence[v, k]
        if j >= 0:
            w = weights[v, k]
            acc += w * (node_u[j] + node_grad[j] * (x - node_rest[j]))
            total += w
    deformed[v] = x + acc / total
