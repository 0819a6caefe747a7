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


# -- vertex placement (§6.1; the rules are described in placement.py) ---------------------------

INSET = wp.constant(1.0e-3)  # [cell] distance kept from the faces and edges of the cell


@wp.func
def compute_square_point(e: int, t: wp.float64) -> wp.vec2d:
    """Point at fraction t on square edge e (lut_generator.SQUARE_EDGES), face coordinates."""
    if e < 2:
        return wp.vec2d(t, wp.float64(e))
    return wp.vec2d(wp.float64(e - 2), t)


@wp.func
def compute_inward(e: int) -> wp.vec2d:
    if e == 0:
        return wp.vec2d(wp.float64(0.0), wp.float64(1.0))
    if e == 1:
        return wp.vec2d(wp.float64(0.0), wp.float64(-1.0))
    if e == 2:
        return wp.vec2d(wp.float64(1.0), wp.float64(0.0))
    return wp.vec2d(wp.float64(-1.0), wp.float64(0.0))


@wp.func
def compute_cross2(a: wp.vec2d, b: wp.vec2d) -> wp.float64:
    return a[0] * b[1] - a[1] * b[0]


@wp.func
def compute_tangent(e: int, n: wp.vec3d, u: int, v: int) -> wp.vec2d:
    """Unit tangent of the cut in the face, into the face; the inward direction when the cut
    is parallel to the face."""
    d = wp.vec2d(-n[v], n[u])
    length = wp.length(d)
    inward = compute_inward(e)
    if length <= wp.float64(1.0e-6):
        return inward
    d = d / length
    if wp.dot(d, inward) < wp.float64(0.0):
        d = -d
    return d


@wp.func
def compute_exit_distance(p: wp.vec2d, d: wp.vec2d) -> wp.float64:
    s = wp.float64(1.0e30)
    for k in range(2):
        if d[k] > wp.float64(1.0e-12):
            s = wp.min(s, (wp.float64(1.0) - p[k]) / d[k])
        elif d[k] < wp.float64(-1.0e-12):
            s = wp.min(s, -p[k] / d[k])
    return s


@wp.func
def compute_two_point_rule(p1: wp.vec2d, d1: wp.vec2d, n1: wp.vec3d, p2: wp.vec2d,
                           d2: wp.vec2d, n2: wp.vec3d, alpha: wp.float64) -> wp.vec2d:
    """Classes C and D: tangent intersection, clamped, then the Bezier midpoint unless sharp."""
    cross = compute_cross2(d1, d2)
    x = wp.float64(0.5) * (p1 + p2)
    if wp.abs(cross) > wp.float64(1.0e-6):
        x = p1 + (compute_cross2(p2 - p1, d2) / cross) * d1
    zero, one = wp.float64(0.0), wp.float64(1.0)
    if x[0] < zero or x[0] > one or x[1] < zero or x[1] > one:
        clamped = wp.vec2d(wp.clamp(x[0], zero, one), wp.clamp(x[1], zero, one))
        x = (clamped + p1 + p2) / wp.float64(3.0)
    cos = wp.min(wp.abs(wp.dot(n1, n2)), one)
    if wp.acos(cos) <= alpha:
        x = wp.float64(0.25) * p1 + wp.float64(0.5) * x + wp.float64(0.25) * p2
    return x


@wp.kernel
def place_face_vertices(t: wp.array2d(dtype=wp.float64), normals: wp.array2d(dtype=wp.vec3d),
                        axes_uv: wp.array2d(dtype=wp.int32), alpha: wp.float64,
                        out: wp.array(dtype=wp.vec2d)):
    """Face vertex of each face from its 4 square edges' crossings t (-1: not cut), (M, 4),
    and 3-D unit normals (M, 4); output in the face's (u, v) cell coordinates."""
    i = wp.tid()
    u, v = axes_uv[i, 0], axes_uv[i, 1]
    count = int(0)
    first, second, third = int(-1), int(-1), int(-1)
    for e in range(4):
        if t[i, e] >= wp.float64(0.0):
            if first < 0:
                first = e
            elif second < 0:
                second = e
            elif third < 0:
                third = e
            count += 1
    half = wp.float64(0.5)
    x = wp.vec2d(half, half)
    if count == 1:
        p = compute_square_point(first, wp.clamp(t[i, first], wp.float64(0.0), wp.float64(1.0)))
        d = compute_tangent(first, normals[i, first], u, v)
        if wp.dot(d, compute_inward(first)) <= wp.float64(1.0e-3):
            d = compute_inward(first)
        x = p + half * compute_exit_distance(p, d) * d
    elif count == 2 or count == 3:
        ea, eb = first, second
        if count == 3:  # the opposite pair, (0, 1) or (2, 3), then the third edge
            if t[i, 0] >= wp.float64(0.0) and t[i, 1] >= wp.float64(0.0):
                ea, eb = 0, 1
            else:
                ea, eb = 2, 3
        pa = compute_square_point(ea, wp.clamp(t[i, ea], wp.float64(0.0), wp.float64(1.0)))
        pb = compute_square_point(eb, wp.clamp(t[i, eb], wp.float64(0.0), wp.float64(1.0)))
        x = compute_two_point_rule(pa, compute_tangent(ea, normals[i, ea], u, v), normals[i, ea],
                                   pb, compute_tangent(eb, normals[i, eb], u, v), normals[i, eb],
                                   alpha)
        if count == 3:
            e3 = first + second + third - ea - eb
            p3 = compute_square_point(e3, wp.clamp(t[i, e3], wp.float64(0.0), wp.float64(1.0)))
            d3 = compute_tangent(e3, normals[i, e3], u, v)
            best, best_a = x, wp.float64(1.0e30)
            for side in range(2):
                a_end = pa
                if side == 1:
                    a_end = pb
                seg = x - a_end
                cross = compute_cross2(d3, seg)
                if wp.abs(cross) > wp.float64(1.0e-6):
                    a = compute_cross2(a_end - p3, seg) / cross
                    hit = p3 + a * d3
                    s = wp.dot(hit - a_end, seg) / wp.max(wp.dot(seg, seg), wp.float64(1.0e-12))
                    if a > wp.float64(1.0e-9) and s >= wp.float64(0.0) and s <= wp.float64(1.0) \
                            and a < best_a:
                        best, best_a = hit, a
            x = best
    elif count == 4:
        p0 = compute_square_point(0, wp.clamp(t[i, 0], wp.float64(0.0), wp.float64(1.0)))
        p1 = compute_square_point(1, wp.clamp(t[i, 1], wp.float64(0.0), wp.float64(1.0)))
        p2 = compute_square_point(2, wp.clamp(t[i, 2], wp.float64(0.0), wp.float64(1.0)))
        p3 = compute_square_point(3, wp.clamp(t[i, 3], wp.float64(0.0), wp.float64(1.0)))
        cross = compute_cross2(p1 - p0, p3 - p2)
        x = wp.float64(0.25) * (p0 + p1 + p2 + p3)
        if wp.abs(cross) > wp.float64(1.0e-6):
            x = p0 + (compute_cross2(p2 - p0, p3 - p2) / cross) * (p1 - p0)
    lo, hi = wp.float64(INSET), wp.float64(1.0) - wp.float64(INSET)
    out[i] = wp.vec2d(wp.clamp(x[0], lo, hi), wp.clamp(x[1], lo, hi))


@wp.kernel
def place_centre_vertices(points: wp.array2d(dtype=wp.vec3d), normals: wp.array2d(dtype=wp.vec3d),
                          valid: wp.array2d(dtype=wp.int32), alpha: wp.float64,
                          out: wp.array(dtype=wp.vec3d)):
    """Centre vertex of each cell component from its edge crossings (M, 12) in cell units:
    the rank-truncated least-squares intersection of their tangent planes around their mean
    (eigenvalues of A^T A below 1% of the largest dropped: singular values below 10%),
    clamped into the cell, then the Bezier midpoint with the mean unless the normals make a
    sharp angle."""
    i = wp.tid()
    zero, one = wp.float64(0.0), wp.float64(1.0)
    mean = wp.vec3d()
    n = zero
    for k in range(12):
        if valid[i, k] != 0:
            mean += points[i, k]
            n += one
    mean = mean / wp.max(n, one)
    ata = wp.mat33d()
    atr = wp.vec3d()
    min_cos = one
    for k in range(12):
        if valid[i, k] != 0:
            nk = normals[i, k]
            ata += wp.outer(nk, nk)
            atr += nk * wp.dot(nk, points[i, k] - mean)
            for j in range(12):
                if valid[i, j] != 0:
                    min_cos = wp.min(min_cos, wp.abs(wp.dot(nk, normals[i, j])))
    q = wp.mat33d()
    lam = wp.vec3d()
    wp.eig3(ata, q, lam)
    top = wp.max(lam[0], wp.max(lam[1], lam[2]))
    x = mean
    for k in range(3):
        if lam[k] > wp.float64(0.01) * top and lam[k] > wp.float64(1.0e-300):
            axis = wp.vec3d(q[0, k], q[1, k], q[2, k])
            x += axis * (wp.dot(axis, atr) / lam[k])
    if wp.min(x[0], wp.min(x[1], x[2])) < zero or wp.max(x[0], wp.max(x[1], x[2])) > one:
        clamped = wp.vec3d(wp.clamp(x[0], zero, one), wp.clamp(x[1], zero, one),
                           wp.clamp(x[2], zero, one))
        x = wp.float64(0.5) * (clamped + mean)
    if wp.acos(wp.min(min_cos, one)) <= alpha:
        x = wp.float64(0.5) * x + wp.float64(0.5) * mean
    lo, hi = wp.float64(INSET), one - wp.float64(INSET)
    out[i] = wp.vec3d(wp.clamp(x[0], lo, hi), wp.clamp(x[1], lo, hi), wp.clamp(x[2], lo, hi))


# -- the sparse node grid: a hash table on the device (§6.2) -----------------------------------

@wp.func
def compute_hash_slot(key: wp.int64, mask: wp.int64) -> wp.int64:
    """Fibonacci hashing of a node key into a power-of-two table."""
    h = wp.uint64(key) * wp.uint64(0x9E3779B97F4A7C15)
    return wp.int64(h >> wp.uint64(24)) & mask


@wp.func
def compute_hash_find(key: wp.int64, table_keys: wp.array(dtype=wp.int64),
                      table_index: wp.array(dtype=wp.int32)) -> int:
    """Node index of ``key``, -1 when it is not stored (linear probing)."""
    mask = wp.int64(table_keys.shape[0] - 1)
    s = compute_hash_slot(key, mask)
    for _probe in range(table_keys.shape[0]):
        k = table_keys[int(s)]
        if k == key:
            return table_index[int(s)]
        if k == wp.int64(-1):
            return -1
        s = (s + wp.int64(1)) & mask
    return -1


@wp.kernel
def insert_grid_nodes(keys: wp.array(dtype=wp.int64), index: wp.array(dtype=wp.int32),
                      table_keys: wp.array(dtype=wp.int64),
                      table_index: wp.array(dtype=wp.int32)):
    """Puts distinct keys with their node indices into the table (a key already present
    keeps its index). Keys must be distinct within one launch."""
    i = wp.tid()
    key = keys[i]
    mask = wp.int64(table_keys.shape[0] - 1)
    s = compute_hash_slot(key, mask)
    for _probe in range(table_keys.shape[0]):
        prev = wp.atomic_cas(table_keys, int(s), wp.int64(-1), key)
        if prev == wp.int64(-1):
            table_index[int(s)] = index[i]
            return
        if prev == key:
            return
        s = (s + wp.int64(1)) & mask


@wp.kernel
def lookup_grid_nodes(keys: wp.array(dtype=wp.int64), table_keys: wp.array(dtype=wp.int64),
                      table_index: wp.array(dtype=wp.int32), index: wp.array(dtype=wp.int32)):
    """index[i]: node index of keys[i], -1 where the node is not stored."""
    i = wp.tid()
    index[i] = compute_hash_find(keys[i], table_keys, table_index)


@wp.kernel
def write_cut_edges(low: wp.array(dtype=wp.int32), high: wp.array(dtype=wp.int32),
                    axes: wp.array(dtype=wp.int32), t: wp.array(dtype=float),
                    normals: wp.array(dtype=wp.vec3), from_cut: int,
                    node_t: wp.array2d(dtype=float), node_normals: wp.array2d(dtype=wp.vec3),
                    node_from_cut: wp.array2d(dtype=wp.int32), fresh: wp.array(dtype=wp.int32)):
    """Marks distinct edges (low node, +axis, high node) as cut at t (from the low node),
    unless already cut: an edge keeps its first crossing (fresh[i] = 0)."""
    i = wp.tid()
    a = axes[i]
    lo, hi = low[i], high[i]
    if node_t[lo, 2 * a + 1] >= 0.0:
        fresh[i] = 0
        return
    fresh[i] = 1
    node_t[lo, 2 * a + 1] = t[i]
    node_t[hi, 2 * a] = 1.0 - t[i]
    node_normals[lo, 2 * a + 1] = normals[i]
    node_normals[hi, 2 * a] = normals[i]
    node_from_cut[lo, 2 * a + 1] = from_cut
    node_from_cut[hi, 2 * a] = from_cut


@wp.kernel
def gather_cell_edges(cells: wp.array(dtype=wp.int64), corner_offsets: wp.array(dtype=wp.int64),
                      edge_corner: wp.array(dtype=wp.int32), edge_axis: wp.array(dtype=wp.int32),
                      table_keys: wp.array(dtype=wp.int64),
                      table_index: wp.array(dtype=wp.int32), node_t: wp.array2d(dtype=float),
                      node_normals: wp.array2d(dtype=wp.vec3),
                      node_from_cut: wp.array2d(dtype=wp.int32),
                      node_alive: wp.array(dtype=wp.int32),
                      corner_index: wp.array2d(dtype=wp.int32),
                      corner_alive: wp.array2d(dtype=wp.int32),
                      edge_t: wp.array2d(dtype=float), edge_normals: wp.array2d(dtype=wp.vec3),
                      edge_from_cut: wp.array2d(dtype=wp.int32)):
    """Per cell (key of its low corner): its 8 corners' node indices (-1: not stored) and
    alive flags, and per cube edge the crossing from the edge's low corner (-1: not cut),
    the normal and whether a cut (not the initial surface) made it."""
    c = wp.tid()
    for k in range(8):
        idx = compute_hash_find(cells[c] + corner_offsets[k], table_keys, table_index)
        corner_index[c, k] = idx
        corner_alive[c, k] = wp.where(idx >= 0, node_alive[wp.max(idx, 0)], 0)
    for e in range(12):
        idx = corner_index[c, edge_corner[e]]
        slot = 2 * edge_axis[e] + 1
        if idx >= 0:
            edge_t[c, e] = node_t[idx, slot]
            edge_normals[c, e] = node_normals[idx, slot]
            edge_from_cut[c, e] = node_from_cut[idx, slot]
        else:
            edge_t[c, e] = -1.0
            edge_normals[c, e] = wp.vec3(0.0, 0.0, 0.0)
            edge_from_cut[c, e] = 0
