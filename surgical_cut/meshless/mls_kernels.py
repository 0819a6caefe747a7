"""Warp kernels of the MLS fit (Müller et al. 2004 §4): support radii and neighbour search
on a hash grid, the fit's weights of every row, and displacement gradients.

Forward-only kernels (no adjoints): they mutate locals in loops.

Conventions (used everywhere in ``meshless/`` and its oracle ``reference/meshless.py``):

- phyxel ``i`` has ``degree[i]`` neighbours ``j = neighbours[k]``, ``i`` itself excluded, at
  edge slots ``k = base[i] + s * stride``, s < degree[i] (sliced rows: with ``stride`` 32
  the rows of 32 consecutive phyxels are interleaved, so a GPU warp reads each slot
  coalesced; with stride 1 this is plain CSR); ``x_ij = rest[j] - rest[i]`` [m]; the
  reverse rows (``rev_base``, ``rev_degree``, ``rev_edge``: the edge slots of the rows that
  list each phyxel) have the same layout and stride;
- kernel weight ``w_ij = pair_weights[k] * (1 - |x_ij|^2 / h_i^2)^3`` for ``|x_ij| < h_i``;
  ``pair_weights`` is 1 unless a cut hides ``j`` from ``i`` (occlusion disks);
- moment matrix ``A_i = sum_j w_ij x_ij x_ij^T`` (eq. 4) and ``d_ij = A_i^-1 x_ij w_ij``, so the
  displacement gradient ``D_i = sum_j (u_j - u_i) d_ij^T`` (``D[a, b] = du_a / dx_b``, the
  transpose of the paper's ``grad u``) and the deformation gradient ``F_i = I + D_i``;
- ``d_ij`` comes from a quadratic least-squares fit (see ``compute_mls_matrices``), which
  extends eq. 4 so that faces, where neighbours are one-sided, bend as stiffly as they
  should; eq. 4's linear fit is the fallback where neighbours are too few. In the rows of
  phyxels that are not fixed, a clamped neighbour enters the fit at its anchor, on the face
  of the clamp (``sampling.clamp_anchors``), not at its centre;
- the fit's second derivatives, scaled by the radius of gyration ``r_i = vol_i^(1/3) /
  sqrt(12)`` of phyxel i's cell [m] (its second moment about its centre per axis is
  ``vol_i r_i^2``): ``G_d = sum_j (u_j - u_i) hd_ij^T``, ``G_o = sum_j (u_j - u_i) ho_ij^T``
  hold the columns ``r_i (u_xx, u_yy, u_zz)`` and ``r_i (u_xy, u_yz, u_zx)`` of each
  component of u [-]; zero for a linear fit (``elasticity.py``'s cell term);
- the stabilisation weights ``c_ij = w_ij / tr(A_i)`` (``elasticity.py``'s stabilisation
  energy), from the neighbours' own positions, in the rows of linear fits (no second
  derivatives, no cell term); 0 in a quadratic fit's row, whose cell term resists the
  zero-energy modes of nodal integration.
"""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def compute_kernel_weight(r: float, h: float):
    """Unnormalised poly6 shape (1 - r^2/h^2)^3 on [0, h): A^-1 cancels any scale."""
    if r >= h:
        return 0.0
    q = 1.0 - (r * r) / (h * h)
    return q * q * q


@wp.func
def compute_displacement_gradient(i: int, rest: wp.array(dtype=wp.vec3),
                                  x: wp.array(dtype=wp.vec3), base: wp.array(dtype=wp.int32),
                                  degree: wp.array(dtype=wp.int32), stride: int,
                                  neighbours: wp.array(dtype=wp.int32),
                                  d: wp.array(dtype=wp.vec3)):
    """D_i = sum_j (u_j - u_i) d_ij^T [-], mat33 (eq. 4)."""
    ui = x[i] - rest[i]
    grad = wp.mat33(0.0)
    for s in range(degree[i]):
        k = base[i] + s * stride
        j = neighbours[k]
        grad += wp.outer(x[j] - rest[j] - ui, d[k])
    return grad


@wp.func
def compute_points_within(grid: wp.uint64, points: wp.array(dtype=wp.vec3), p: wp.vec3,
                          r: float, q: int, self_query: int):
    """How many points lie strictly within ``r`` [m] of ``p`` (point ``q`` not counted when
    ``self_query``)."""
    count = int(0)
    query = wp.hash_grid_query(grid, p, r)
    j = int(0)
    while wp.hash_grid_query_next(query, j):
        if (self_query == 0 or j != q) and wp.length(points[j] - p) < r:
            count += 1
    return count


#: Largest ``k_min`` that ``compute_support_radii`` can select (its list of nearest
#: distances is a fixed-size local vector).
MAX_SUPPORT_POINTS = 16


@wp.kernel
def compute_support_radii(grid: wp.uint64, points: wp.array(dtype=wp.vec3),
                          queries: wp.array(dtype=wp.vec3), k_min: int, r_max: float,
                          scale: float, self_query: int, radii: wp.array(dtype=float)):
    """radii[q] = scale * (distance of the ``k_min``-th nearest point), at most
    ``scale * r_max`` [m] where fewer points lie that close (thin or sparse). One pass over
    the points within r_max, keeping the k_min nearest distances sorted (an insertion)."""
    q = wp.tid()
    p = queries[q]
    nearest = wp.vector(length=MAX_SUPPORT_POINTS, dtype=float)
    for i in range(MAX_SUPPORT_POINTS):
        nearest[i] = r_max
    last = k_min - 1
    query = wp.hash_grid_query(grid, p, r_max)
    j = int(0)
    while wp.hash_grid_query_next(query, j):
        if self_query == 0 or j != q:
            d = wp.length(points[j] - p)
            if d < nearest[last]:
                i = last
                while i > 0:
                    if nearest[i - 1] <= d:
                        break
                    nearest[i] = nearest[i - 1]
                    i -= 1
                nearest[i] = d
    radii[q] = scale * nearest[last]


@wp.kernel
def count_neighbours(grid: wp.uint64, points: wp.array(dtype=wp.vec3),
                     queries: wp.array(dtype=wp.vec3), radii: wp.array(dtype=float),
                     self_query: int, counts: wp.array(dtype=wp.int32)):
    """counts[q] = points strictly within radii[q] of queries[q] (q itself excluded)."""
    q = wp.tid()
    counts[q] = compute_points_within(grid, points, queries[q], radii[q], q, self_query)


@wp.kernel
def fill_neighbours(grid: wp.uint64, points: wp.array(dtype=wp.vec3),
                    queries: wp.array(dtype=wp.vec3), radii: wp.array(dtype=float),
                    self_query: int, offsets: wp.array(dtype=wp.int32),
                    neighbours: wp.array(dtype=wp.int32)):
    """Writes the rows that ``count_neighbours`` counted into ``neighbours``."""
    q = wp.tid()
    p = queries[q]
    h = radii[q]
    k = offsets[q]
    query = wp.hash_grid_query(grid, p, h)
    j = int(0)
    while wp.hash_grid_query_next(query, j):
        if (self_query == 0 or j != q) and wp.length(points[j] - p) < h:
            neighbours[k] = j
            k += 1


@wp.func
def compute_row_weight_norm(d: wp.vec3, hd: wp.vec3, ho: wp.vec3):
    """|b| [1/m] of the coefficients b that one displacement component of a phyxel has in a
    row's D and in its scaled gradients of F (``d``, and ``hd``, ``ho`` as they enter the
    three dF_b): the row's stiffness per unit volume and modulus is bounded by the square of
    the sum of these norms over the row (Gershgorin)."""
    return wp.sqrt(wp.dot(d, d) + wp.dot(hd, hd) + 2.0 * wp.dot(ho, ho))


# float64: the fit must reproduce linear fields to float32 round-off, which a float32
# factorisation of the 9 x 9 moment matrix does not (its errors reach 1e-4).
mat99 = wp.types.matrix(shape=(9, 9), dtype=wp.float64)
vec9 = wp.types.vector(length=9, dtype=wp.float64)


@wp.func
def compute_quadratic_basis(xij: wp.vec3, h: float):
    """Relative quadratic basis scaled by the support, so that M is well conditioned [-]."""
    p = wp.vec3d(xij) / wp.float64(h)
    return vec9(p[0], p[1], p[2], p[0] * p[0], p[1] * p[1], p[2] * p[2], p[0] * p[1],
                p[1] * p[2], p[2] * p[0])


@wp.func
def compute_linear_inverse(a: wp.mat33, rank_tolerance: float):
    """Eigen pseudo-inverse of a symmetric A: eigenvalues below ``rank_tolerance`` times the
    largest are dropped. Returns (A^+, 1 if any was dropped)."""
    q = wp.mat33()
    lam = wp.vec3()
    wp.eig3(a, q, lam)
    top = wp.max(lam[0], wp.max(lam[1], lam[2]))
    inv = wp.mat33(0.0)
    flag = int(0)
    for col in range(3):
        axis = wp.vec3(q[0, col], q[1, col], q[2, col])
        if top > 0.0 and lam[col] > rank_tolerance * top:
            inv += wp.outer(axis, axis) / lam[col]
        else:
            flag = 1
    return inv, flag


@wp.kernel
def compute_mls_matrices(rest: wp.array(dtype=wp.vec3), anchors: wp.array(dtype=wp.vec3),
                         fixed: wp.array(dtype=wp.int32), radii: wp.array(dtype=float),
                         base: wp.array(dtype=wp.int32),
                         degree: wp.array(dtype=wp.int32), stride: int,
                         neighbours: wp.array(dtype=wp.int32),
                         pair_weights: wp.array(dtype=float), rank_tolerance: float,
                         volume: wp.array(dtype=float), full_neighbours: float,
                         rows: wp.array(dtype=wp.int32),
                         d: wp.array(dtype=wp.vec3), d_sum: wp.array(dtype=wp.vec3),
                         hd: wp.array(dtype=wp.vec3), hd_sum: wp.array(dtype=wp.vec3),
                         ho: wp.array(dtype=wp.vec3), ho_sum: wp.array(dtype=wp.vec3),
                         c: wp.array(dtype=float), c_moment: wp.array(dtype=wp.mat33),
                         c_sum: wp.array(dtype=wp.vec3), basis: wp.array(dtype=wp.int32),
                         elastic_volume: wp.array(dtype=float), stiffness: wp.array(dtype=float),
                         stiffness_cap: float, rest_stiffness: wp.array(dtype=float)):
    """Gradient weights d_ij [1/m] per neighbour, the scaled second-derivative weights hd_ij,
    ho_ij [1/m] (module docstring), their sums per phyxel, the stabilisation weights
    c_ij = w_ij / tr(A_i) [1/m^2] of a row with a linear fit (0 in a quadratic fit's) and
    their rest moments per phyxel, ``c_moment = sum_j c_ij x_ij x_ij^T`` [-] (its trace 1
    in a stabilised row, else 0) and ``c_sum = sum_j c_ij x_ij`` [1/m].

    The weights are those of a weighted least-squares fit of u_j - u_i by a quadratic
    polynomial in the neighbour's offset (9 terms; the fit of eq. 4 extended, so that a
    bending field, quadratic, has the exact gradient even at a face where the neighbours are
    one-sided): rows of M^-1 q(x_ij) w_ij. The offset is ``anchors[j] - rest[i]`` in the row
    of a phyxel not ``fixed`` (a clamped neighbour on its clamp's face), ``rest[j] - rest[i]``
    in a fixed one's. Its Cholesky factorisation is checked pivot by pivot; a phyxel whose
    neighbours cannot carry a quadratic (``basis[i] = 1``) falls back to the linear fit of
    eq. 4, d_ij = A^+ x_ij w_ij (no second derivatives), and where even A_i is not of full
    rank (e.g. one-phyxel sheet) its eigen pseudo-inverse drops the missing directions
    (``basis[i] = 2``). A phyxel without weighted neighbours has no gradient
    (``basis[i] = 2``).

    Only rows flagged in ``rows`` are recomputed (all when it is empty). A phyxel whose
    neighbours' pair weights sum to less than ``full = min(full_neighbours, degree)`` carries
    its energy on ``elastic_volume = volume * sum / full`` [m^3]: MLS normalises the weights, so
    without this a phyxel that a cut left a thread of weak bonds would still pull on them
    with its whole volume's stiffness. And a refitted row may not be stiffer than most rows
    of the uncut body: ``stiffness = (sum_j |b_ij| + |b_ii|)^2`` [1/m^2]
    (``compute_row_weight_norm``) bounds the largest eigenvalue of a row's stiffness per unit
    volume and modulus (a fit from a few one-sided neighbours extrapolates, its weights
    grow); where it exceeds both ``stiffness_cap`` and the row's own ``rest_stiffness``
    (when given), the elastic volume shrinks by the ratio.
    """
    i = wp.tid()
    if rows.shape[0] > 0:
        if rows[i] == 0:
            return
    x = rest[i]
    h = radii[i]
    a = wp.mat33(0.0)  # of the neighbours' own offsets: the stabilisation's weights
    a_fit = wp.mat33(0.0)  # of the fit's offsets: its linear fallback
    m = mat99(0.0)
    for slot in range(degree[i]):
        k = base[i] + slot * stride
        nb = neighbours[k]
        xij = rest[nb] - x
        w = compute_kernel_weight(wp.length(xij), h) * pair_weights[k]
        a += w * wp.outer(xij, xij)
        xf = xij
        if fixed[i] == 0:
            xf = anchors[nb] - x
        wf = compute_kernel_weight(wp.length(xf), h) * pair_weights[k]
        a_fit += wf * wp.outer(xf, xf)
        q = compute_quadratic_basis(xf, h)
        m += wp.float64(wf) * wp.outer(q, q)
    # Cholesky m = L L^T in place (lower triangle), with a relative pivot test
    top = wp.float64(0.0)
    for r in range(9):
        top = wp.max(top, m[r, r])
    tol = wp.float64(rank_tolerance * rank_tolerance) * top
    quadratic = int(1)
    if top <= wp.float64(0.0):
        quadratic = 0
    for col in range(9):
        if quadratic == 1:
            piv = m[col, col]
            for t in range(col):
                piv -= m[col, t] * m[col, t]
            if piv <= tol:
                quadratic = 0
            else:
                piv = wp.sqrt(piv)
                m[col, col] = piv
                for r in range(col + 1, 9):
                    v = m[r, col]
                    for t in range(col):
                        v -= m[r, t] * m[col, t]
                    m[r, col] = v / piv
    # z = M^-1, column by column (M symmetric: its rows too)
    z = mat99()
    if quadratic == 1:
        for b in range(9):
            y = vec9()
            for r in range(9):
                v = wp.float64(0.0)
                if r == b:
                    v = wp.float64(1.0)
                for t in range(r):
                    v -= m[r, t] * y[t]
                y[r] = v / m[r, r]
            for rr in range(9):
                r = 8 - rr
                v = y[r]
                for t in range(r + 1, 9):
                    v -= m[t, r] * z[t, b]
                z[r, b] = v / m[r, r]
    inv = wp.mat33(0.0)
    flag = int(0)
    if quadratic == 0:
        inv, flag = compute_linear_inverse(a_fit, rank_tolerance)
        basis[i] = 1 + flag
    else:
        basis[i] = 0
    gyration = wp.pow(volume[i], 1.0 / 3.0) / wp.sqrt(12.0)
    trace = float(0.0)  # a quadratic fit's row: its cell term stabilises it
    if quadratic == 0:
        trace = wp.trace(a)
    present = float(0.0)
    total = wp.vec3(0.0)
    total_d = wp.vec3(0.0)
    total_o = wp.vec3(0.0)
    cs = wp.vec3(0.0)
    for slot in range(degree[i]):
        k = base[i] + slot * stride
        nb = neighbours[k]
        xij = rest[nb] - x
        w = compute_kernel_weight(wp.length(xij), h) * pair_weights[k]
        xf = xij
        if fixed[i] == 0:
            xf = anchors[nb] - x
        wf = compute_kernel_weight(wp.length(xf), h) * pair_weights[k]
        dk = inv * xf * wf
        hdk = wp.vec3(0.0)
        hok = wp.vec3(0.0)
        if quadratic == 1:
            coef = z * compute_quadratic_basis(xf, h)  # M^-1 q: the fit's coefficients / w
            dk = wp.vec3(wp.float64(wf / h) * wp.vec3d(coef[0], coef[1], coef[2]))
            s2 = wp.float64(wf * gyration / (h * h))
            hdk = wp.vec3(s2 * wp.vec3d(coef[3], coef[4], coef[5]) * wp.float64(2.0))
            hok = wp.vec3(s2 * wp.vec3d(coef[6], coef[7], coef[8]))
        d[k] = dk
        hd[k] = hdk
        ho[k] = hok
        total += dk
        total_d += hdk
        total_o += hok
        present += pair_weights[k]
        c[k] = 0.0
        if trace > 0.0:
            c[k] = w / trace
            cs += c[k] * xij
    d_sum[i] = total
    hd_sum[i] = total_d
    ho_sum[i] = total_o
    c_sum[i] = cs
    c_moment[i] = wp.mat33(0.0)
    if trace > 0.0:
        c_moment[i] = a / trace
    spread = compute_row_weight_norm(total, total_d, total_o)
    for slot in range(degree[i]):
        k = base[i] + slot * stride
        spread += compute_row_weight_norm(d[k], hd[k], ho[k])
    full = wp.min(full_neighbours, float(degree[i]))
    scale = float(1.0)
    if present < full:
        scale = present / full
    stiff = spread * spread
    stiffness[i] = stiff
    if rest_stiffness.shape[0] > 0:
        cap = wp.max(stiffness_cap, rest_stiffness[i])
        if stiff > cap:
            scale *= cap / stiff
    elastic_volume[i] = volume[i] * scale


@wp.kernel
def copy_reverse_rows(rev_edge: wp.array(dtype=wp.int32), d: wp.array(dtype=wp.vec3),
                      hd: wp.array(dtype=wp.vec3), ho: wp.array(dtype=wp.vec3),
                      c: wp.array(dtype=float), rev_d: wp.array(dtype=wp.vec3),
                      rev_hd: wp.array(dtype=wp.vec3), rev_ho: wp.array(dtype=wp.vec3),
                      rev_c: wp.array(dtype=float)):
    """d, hd, ho [1/m] and c [1/m^2] of each reverse-row slot's edge, in reverse-row order (a
    slot past a row's end copies edge 0's: never read)."""
    s = wp.tid()
    k = rev_edge[s]
    rev_d[s] = d[k]
    rev_hd[s] = hd[k]
    rev_ho[s] = ho[k]
    rev_c[s] = c[k]


@wp.kernel
def compute_displacement_gradients(rest: wp.array(dtype=wp.vec3), x: wp.array(dtype=wp.vec3),
                                   base: wp.array(dtype=wp.int32),
                                   degree: wp.array(dtype=wp.int32), stride: int,
                                   neighbours: wp.array(dtype=wp.int32),
                                   d: wp.array(dtype=wp.vec3),
                                   gradients: wp.array(dtype=wp.mat33)):
    """D_i per phyxel [-], mat33 (for the surface coupling and the strain energy)."""
    i = wp.tid()
    gradients[i] = compute_displacement_gradient(i, rest, x, base, degree, stride, neighbours, d)
