"""Warp kernels of the surface's node coupling (eq. 5 and §7's surfel-phyxel bounds): the
kernel weights of node-phyxel pairs, the pairs a cut hides from a node, and the nodes'
displacements and gradients from the phyxels they see."""

from __future__ import annotations

import warp as wp

from ..meshless.mls_kernels import compute_kernel_weight
from ..occlusion.kernels import box_touches_mesh, ray_blocked

wp.set_module_options({"enable_backward": False})


@wp.kernel
def compute_node_weights(node_rest: wp.array(dtype=wp.vec3), rest: wp.array(dtype=wp.vec3),
                         radii: wp.array(dtype=float), offsets: wp.array(dtype=wp.int32),
                         phyxels: wp.array(dtype=wp.int32), weights: wp.array(dtype=float)):
    """Kernel weight of each node-phyxel pair, before visibility scales it [-]."""
    n = wp.tid()
    for k in range(offsets[n], offsets[n + 1]):
        weights[k] = compute_kernel_weight(wp.length(rest[phyxels[k]] - node_rest[n]), radii[n])


@wp.kernel
def hide_node_phyxels(mesh: wp.uint64, points: wp.array(dtype=wp.vec3),
                      rest: wp.array(dtype=wp.vec3), offsets: wp.array(dtype=wp.int32),
                      phyxels: wp.array(dtype=wp.int32), raw: wp.array(dtype=float),
                      weights: wp.array(dtype=float), blind: wp.array(dtype=wp.int32)):
    """§7 surfel-phyxel bounds: a point keeps only the phyxels it sees past the cut
    triangles. A point that would see none keeps them all, with their ``raw`` kernel
    weights, and is marked in ``blind[n]`` (a blind point is left as it is).

    Run again with more triangles, it hides what they hide among the phyxels a point still
    sees (``weights`` > 0): a cut only ever hides more, so rows hidden by the triangles one
    cut at a time equal rows hidden by all of them at once."""
    n = wp.tid()
    if blind[n] != 0:
        return
    # a triangle between the point and a phyxel overlaps the box of the point's row: most
    # points are far from a cut, and one box query spares their rays
    lower = points[n]
    upper = points[n]
    for k in range(offsets[n], offsets[n + 1]):
        lower = wp.min(lower, rest[phyxels[k]])
        upper = wp.max(upper, rest[phyxels[k]])
    near = box_touches_mesh(mesh, lower, upper)
    # one ray per pair still seen: hidden as it is met; a point left seeing none gets its
    # whole row back, as it was before any cut, below
    seen = int(0)
    for k in range(offsets[n], offsets[n + 1]):
        if weights[k] > 0.0:
            hidden = False
            if near:  # nested: a kernel's ``and`` evaluates both sides
                hidden = ray_blocked(mesh, points[n], rest[phyxels[k]], 0.0)
            if hidden:
                weights[k] = 0.0
            else:
                seen += 1
    if seen == 0 and offsets[n + 1] > offsets[n]:
        blind[n] = 1
        for k in range(offsets[n], offsets[n + 1]):
            weights[k] = raw[k]


@wp.kernel
def interpolate_node_displacements(node_rest: wp.array(dtype=wp.vec3),
                                   rest: wp.array(dtype=wp.vec3), x: wp.array(dtype=wp.vec3),
                                   gradients: wp.array(dtype=wp.mat33),
                                   offsets: wp.array(dtype=wp.int32),
                                   phyxels: wp.array(dtype=wp.int32),
                                   weights: wp.array(dtype=float),
                                   node_u: wp.array(dtype=wp.vec3),
                                   node_grad: wp.array(dtype=wp.mat33)):
    """Eq. 5: u_n = sum_i w_ni (u_i + D_i (x_n - x_i)) / sum_i w_ni [m], and the same mean of
    D_i as the node's gradient; zero for a node that sees no phyxel."""
    n = wp.tid()
    xn = node_rest[n]
    su = wp.vec3(0.0)
    sg = wp.mat33(0.0)
    sw = float(0.0)
    for k in range(offsets[n], offsets[n + 1]):
        i = phyxels[k]
        w = weights[k]
        g = gradients[i]
        su += w * (x[i] - rest[i] + g * (xn - rest[i]))
        sg += w * g
        sw += w
    if sw > 0.0:
        node_u[n] = su / sw
        node_grad[n] = sg / sw
    else:
        node_u[n] = wp.vec3(0.0)
        node_grad[n] = wp.mat33(0.0)


@wp.kernel
def copy_node_rows(rows: wp.array(dtype=wp.int32), src_points: wp.array(dtype=wp.vec3),
                   src_offsets: wp.array(dtype=wp.int32), src_phyxels: wp.array(dtype=wp.int32),
                   src_raw: wp.array(dtype=float), src_weights: wp.array(dtype=float),
                   src_blind: wp.array(dtype=wp.int32), dst_offsets: wp.array(dtype=wp.int32),
                   dst_points: wp.array(dtype=wp.vec3), dst_phyxels: wp.array(dtype=wp.int32),
                   dst_raw: wp.array(dtype=float), dst_weights: wp.array(dtype=float),
                   dst_blind: wp.array(dtype=wp.int32)):
    """Row ``rows[n]`` of a coupling copied to row n of another (its point, pairs, kernel
    and visible weights, blind flag); ``dst_offsets`` hold the copied rows' lengths."""
    n = wp.tid()
    r = rows[n]
    dst_points[n] = src_points[r]
    dst_blind[n] = src_blind[r]
    shift = dst_offsets[n] - src_offsets[r]
    for k in range(src_offsets[r], src_offsets[r + 1]):
        dst_phyxels[k + shift] = src_phyxels[k]
        dst_raw[k + shift] = src_raw[k]
        dst_weights[k + shift] = src_weights[k]
