"""Warp kernels of the meshless (MLS) elastic solver, after Müller et al. 2004.

Forward-only kernels (no adjoints): they mutate locals in loops.

Conventions (used everywhere in ``meshless/`` and its oracle ``reference/meshless.py``):

- phyxel ``i`` has ``degree[i]`` neighbours ``j = neighbours[k]``, ``i`` itself excluded, at
  edge slots ``k = base[i] + s * stride``, s < degree[i] (sliced rows: with ``stride`` 32
  the rows of 32 consecutive phyxels are interleaved, so a GPU warp reads each slot
  coalesced; with stride 1 this is plain CSR); ``x_ij = rest[j] - rest[i]`` [m];
- kernel weight ``w_ij = pair_weights[k] * (1 - |x_ij|^2 / h_i^2)^3`` for ``|x_ij| < h_i``;
  ``pair_weights`` is 1 unless a cut hides ``j`` from ``i`` (occlusion disks);
- moment matrix ``A_i = sum_j w_ij x_ij x_ij^T`` (eq. 4) and ``d_ij = A_i^-1 x_ij w_ij``, so the
  displacement gradient ``D_i = sum_j (u_j - u_i) d_ij^T`` (``D[a, b] = du_a / dx_b``, the
  transpose of the paper's ``grad u``) and the deformation gradient ``F_i = I + D_i``;
- energy of a phyxel ``vol_i * psi(F_i)`` with psi the St. Venant-Kirchhoff density of
  (``lam - kv``, ``mu``) plus Müller's volume term ``kv/2 (det F - 1)^2``: at small strain this
  is linear elasticity with (``lam``, ``mu``) exactly; the volume term keeps an inverted phyxel
  from resting (StVK alone has zero energy at a reflection);
- ``d_ij`` comes from a quadratic least-squares fit (see ``compute_mls_matrices``), which
  extends eq. 4 so that faces, where neighbours are one-sided, bend as stiffly as they
  should; eq. 4's linear fit is the fallback where neighbours are too few;
- plus a stabilisation energy ``vol_i ks/2 sum_j c_ij |e_ij|^2`` with ``e_ij = u_j - u_i -
  D_i x_ij``, the part of the neighbours' motion an affine map misses, and
  ``c_ij = w_ij / tr(A_i)``: without it the zero-energy modes of nodal integration (a phyxel
  whose own displacement does not enter its gradient when ``sum_j d_ij = 0``) go unresisted;
  it vanishes for affine (and rigid) motion;
- forces are the exact gradient of that energy: with ``G_i = ks sum_j c_ij e_ij x_ij^T`` and
  ``Q_i = vol_i (P_i - G_i)`` (``P = dpsi/dF``, first Piola-Kirchhoff stress),
  ``f_j -= Q_i d_ij + vol_i ks c_ij e_ij`` for each neighbour and
  ``f_i += Q_i sum_j d_ij + vol_i ks sum_j c_ij e_ij``. They sum to zero and conserve
  energy under symplectic Euler.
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
def compute_cofactor(f: wp.mat33):
    """d det(F) / dF: columns f1 x f2 style, [m^0], mat33."""
    c0 = wp.vec3(f[0, 0], f[1, 0], f[2, 0])
    c1 = wp.vec3(f[0, 1], f[1, 1], f[2, 1])
    c2 = wp.vec3(f[0, 2], f[1, 2], f[2, 2])
    return wp.matrix_from_cols(wp.cross(c1, c2), wp.cross(c2, c0), wp.cross(c0, c1))


@wp.func
def compute_closest_on_segment(p: wp.vec3, a: wp.vec3, b: wp.vec3):
    """Closest point to ``p`` on segment ``ab`` [m]."""
    ab = b - a
    denom = wp.dot(ab, ab)
    t = float(0.0)
    if denom > 0.0:
        t = wp.clamp(wp.dot(p - a, ab) / denom, 0.0, 1.0)
    return a + t * ab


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


# float64: the fit must reproduce linear fields to float32 round-off, which a float32
# factorisation of the 9 x 9 moment matrix does not (its errors reach 1e-4).
mat99 = wp.types.matrix(shape=(9, 9), dtype=wp.float64)
vec9 = wp.types.vector(length=9, dtype=wp.float64)
mat93 = wp.types.matrix(shape=(9, 3), dtype=wp.float64)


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
def compute_mls_matrices(rest: wp.array(dtype=wp.vec3), radii: wp.array(dtype=float),
                         base: wp.array(dtype=wp.int32),
                         degree: wp.array(dtype=wp.int32), stride: int,
                         neighbours: wp.array(dtype=wp.int32),
                         pair_weights: wp.array(dtype=float), rank_tolerance: float,
                         volume: wp.array(dtype=float), full_neighbours: float,
                         rows: wp.array(dtype=wp.int32),
                         d: wp.array(dtype=wp.vec3), d_sum: wp.array(dtype=wp.vec3),
                         c: wp.array(dtype=float), c_moment: wp.array(dtype=wp.mat33),
                         c_sum: wp.array(dtype=wp.vec3), basis: wp.array(dtype=wp.int32),
                         elastic_volume: wp.array(dtype=float), stiffness: wp.array(dtype=float),
                         stiffness_cap: float, rest_stiffness: wp.array(dtype=float)):
    """Gradient weights d_ij [1/m] per neighbour, their sum per phyxel, the stabilisation
    weights c_ij = w_ij / tr(A_i) [1/m^2] and their rest moments per phyxel,
    ``c_moment = sum_j c_ij x_ij x_ij^T`` [-] and ``c_sum = sum_j c_ij x_ij`` [1/m].

    The gradient is that of a weighted least-squares fit of u_j - u_i by a quadratic
    polynomial in x_ij (9 terms; the fit of eq. 4 extended, so that a bending field, quadratic,
    has the exact gradient even at a face where the neighbours are one-sided): d_ij holds the
    gradient rows of M^-1 q(x_ij) w_ij. Its Cholesky factorisation is checked pivot by pivot;
    a phyxel whose neighbours cannot carry a quadratic (``basis[i] = 1``) falls back to the
    linear fit of eq. 4, d_ij = A^+ x_ij w_ij, and where even A_i is not of full rank (e.g.
    one-phyxel sheet) its eigen pseudo-inverse drops the missing directions
    (``basis[i] = 2``). A phyxel without weighted neighbours has no gradient (``basis[i] = 2``).

    Only rows flagged in ``rows`` are recomputed (all when it is empty). A phyxel whose
    neighbours' pair weights sum to less than ``full = min(full_neighbours, degree)`` carries
    its energy on ``elastic_volume = volume * sum / full`` [m^3]: MLS normalises the weights, so
    without this a phyxel that a cut left a thread of weak bonds would still pull on them
    with its whole volume's stiffness. And a refitted row may not be stiffer than most rows
    of the uncut body: ``stiffness = (sum_j |d_ij| + |sum_j d_ij|)^2`` [1/m^2] bounds the
    largest eigenvalue of a row's stiffness per unit volume (a fit from a few one-sided
    neighbours extrapolates, its d_ij grow); where it exceeds both ``stiffness_cap`` and
    the row's own ``rest_stiffness`` (when given), the elastic volume shrinks by the ratio.
    """
    i = wp.tid()
    if rows.shape[0] > 0:
        if rows[i] == 0:
            return
    x = rest[i]
    h = radii[i]
    a = wp.mat33(0.0)
    m = mat99(0.0)
    for slot in range(degree[i]):
        k = base[i] + slot * stride
        xij = rest[neighbours[k]] - x
        w = compute_kernel_weight(wp.length(xij), h) * pair_weights[k]
        a += w * wp.outer(xij, xij)
        q = compute_quadratic_basis(xij, h)
        m += wp.float64(w) * wp.outer(q, q)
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
    # columns z_b = M^-1 e_b, b = 0..2 (the gradient rows, M symmetric)
    z = mat93()
    if quadratic == 1:
        for b in range(3):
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
        inv, flag = compute_linear_inverse(a, rank_tolerance)
        basis[i] = 1 + flag
    else:
        basis[i] = 0
    trace = wp.trace(a)
    present = float(0.0)
    spread = float(0.0)
    total = wp.vec3(0.0)
    cs = wp.vec3(0.0)
    for slot in range(degree[i]):
        k = base[i] + slot * stride
        xij = rest[neighbours[k]] - x
        w = compute_kernel_weight(wp.length(xij), h) * pair_weights[k]
        dk = inv * xij * w
        if quadratic == 1:
            q = compute_quadratic_basis(xij, h)
            dk = wp.vec3(wp.float64(w / h) * (wp.transpose(z) * q))
        d[k] = dk
        total += dk
        spread += wp.length(dk)
        present += pair_weights[k]
        c[k] = 0.0
        if trace > 0.0:
            c[k] = w / trace
            cs += c[k] * xij
    d_sum[i] = total
    c_sum[i] = cs
    c_moment[i] = wp.mat33(0.0)
    if trace > 0.0:
        c_moment[i] = a / trace
    full = wp.min(full_neighbours, float(degree[i]))
    scale = float(1.0)
    if present < full:
        scale = present / full
    stiff = (spread + wp.length(total)) * (spread + wp.length(total))
    stiffness[i] = stiff
    if rest_stiffness.shape[0] > 0:
        cap = wp.max(stiffness_cap, rest_stiffness[i])
        if stiff > cap:
            scale *= cap / stiff
    elastic_volume[i] = volume[i] * scale


@wp.kernel
def copy_reverse_rows(rev_edge: wp.array(dtype=wp.int32), d: wp.array(dtype=wp.vec3),
                      c: wp.array(dtype=float), rev_d: wp.array(dtype=wp.vec3),
                      rev_c: wp.array(dtype=float)):
    """d [1/m] and c [1/m^2] of each reverse-row slot's edge, in reverse-row order (a slot
    past a row's end copies edge 0's: never read)."""
    s = wp.tid()
    k = rev_edge[s]
    rev_d[s] = d[k]
    rev_c[s] = c[k]


@wp.kernel
def compute_phyxel_forces(rest: wp.array(dtype=wp.vec3), x: wp.array(dtype=wp.vec3),
                          base: wp.array(dtype=wp.int32),
                          degree: wp.array(dtype=wp.int32), stride: int,
                          neighbours: wp.array(dtype=wp.int32), d: wp.array(dtype=wp.vec3),
                          d_sum: wp.array(dtype=wp.vec3), c: wp.array(dtype=float),
                          c_moment: wp.array(dtype=wp.mat33), c_sum: wp.array(dtype=wp.vec3),
                          volume: wp.array(dtype=float), lam_stvk: float, mu: float, kv: float,
                          ks: float, plastic_yield: float, plastic_creep: float,
                          plastic_max: float, dt: float, plastic_in: wp.array(dtype=wp.mat33),
                          plastic_out: wp.array(dtype=wp.mat33),
                          own_force: wp.array(dtype=wp.vec3), pair_force: wp.array(dtype=wp.vec3),
                          counters: wp.array(dtype=wp.int32)):
    """Forces [N] of phyxel i's energy: on itself (``own_force[i]``) and, per neighbour edge
    k, ``pair_force[k]``, which the neighbour receives with a minus sign.

    Plasticity (Müller 2004) runs when ``plastic_in`` has one entry per phyxel: elastic
    strain above ``plastic_yield`` creeps into the plastic strain at ``plastic_creep`` [1/s],
    capped at ``plastic_max``. ``counters[0]`` counts inverted phyxels (det F <= 0).
    """
    i = wp.tid()
    ui = x[i] - rest[i]
    # one pass for D and for the sums the stabilisation needs (see the module docstring):
    # G = ks (B - D C), B = sum c du x^T, C = sum c x x^T; sum c e = sum c du - D sum c x
    grad = wp.mat33(0.0)
    moment = wp.mat33(0.0)
    moved = wp.vec3(0.0)
    for slot in range(degree[i]):
        k = base[i] + slot * stride
        nb = neighbours[k]
        du = x[nb] - rest[nb] - ui
        grad += wp.outer(du, d[k])
        moment += c[k] * wp.outer(du, rest[nb] - rest[i])
        moved += c[k] * du
    f = wp.identity(n=3, dtype=float) + grad
    strain = 0.5 * (wp.transpose(f) * f - wp.identity(n=3, dtype=float))
    if plastic_in.shape[0] > 0:
        ep = plastic_in[i]
        elastic = strain - ep
        norm = wp.sqrt(wp.ddot(elastic, elastic))
        if norm > plastic_yield:
            ep += (dt * plastic_creep) * elastic
        norm_p = wp.sqrt(wp.ddot(ep, ep))
        if norm_p > plastic_max:
            ep *= plastic_max / norm_p
        plastic_out[i] = ep
        strain -= ep
    s = (lam_stvk * wp.trace(strain)) * wp.identity(n=3, dtype=float) + (2.0 * mu) * strain
    j = wp.determinant(f)
    sv = volume[i] * (f * s + (kv * (j - 1.0)) * compute_cofactor(f))
    if j <= 0.0:
        wp.atomic_add(counters, 0, 1)
    ksv = ks * volume[i]
    sv -= ksv * (moment - grad * c_moment[i])
    own_force[i] = sv * d_sum[i] + ksv * (moved - grad * c_sum[i])
    for slot in range(degree[i]):
        k = base[i] + slot * stride
        nb = neighbours[k]
        xij = rest[nb] - rest[i]
        pair_force[k] = sv * d[k] + (ksv * c[k]) * (x[nb] - rest[nb] - ui - grad * xij)


@wp.func
def compute_speed_clamp(v: wp.vec3, speed_limit: float, counters: wp.array(dtype=wp.int32)):
    """``v`` [m/s] at most ``speed_limit`` long; a clamp is counted in ``counters[1]``."""
    speed = wp.length(v)
    if speed > speed_limit:
        wp.atomic_add(counters, 1, 1)
        return v * (speed_limit / speed)
    return v


@wp.func
def compute_capsule_normal(p: wp.vec3, tool: wp.array(dtype=wp.vec3), alpha: float):
    """For a point ``p`` [m] and the tool capsule's axis blended at ``alpha`` (see
    ``integrate_phyxels``): the closest point on the axis [m], the distance to it [m] and
    the outward unit normal (sideways off the axis for a point on it)."""
    a = wp.lerp(tool[0], tool[2], alpha)
    b = wp.lerp(tool[1], tool[3], alpha)
    c = compute_closest_on_segment(p, a, b)
    gap = p - c
    dist = wp.length(gap)
    n = wp.vec3(0.0)
    if dist > 1.0e-9:
        n = gap / dist
    else:  # on the axis: leave sideways
        n = wp.normalize(wp.cross(b - a, wp.vec3(0.577, 0.578, 0.577)))
    return c, dist, n


@wp.func
def compute_tool_contact(p: wp.vec3, v: wp.vec3, m: float, dt: float,
                         tool: wp.array(dtype=wp.vec3), tool_radius: float, alpha: float,
                         wrench: wp.array(dtype=wp.vec3), counters: wp.array(dtype=wp.int32)):
    """A phyxel of mass ``m`` [kg] that a step of ``dt`` [s] took to ``p`` [m] at velocity
    ``v`` [m/s], inside the tool capsule (see ``integrate_phyxels``), moves onto its
    surface with a velocity that matches; the impulse, with the sign of the tissue's push on
    the tool, is summed into ``wrench`` and ``counters[2]`` counts the contact. Returns the
    new (p, v)."""
    c, dist, n = compute_capsule_normal(p, tool, alpha)
    if dist < tool_radius:
        surface = c + tool_radius * n
        push = surface - p
        impulse = -(m / dt) * push
        wp.atomic_add(wrench, 0, impulse)
        wp.atomic_add(wrench, 1, wp.cross(surface - wp.lerp(tool[4], tool[5], alpha),
                                          impulse))
        wp.atomic_add(counters, 2, 1)
        return surface, v + push / dt
    return p, v


@wp.kernel
def integrate_phyxels(x_in: wp.array(dtype=wp.vec3), v_in: wp.array(dtype=wp.vec3),
                      mass: wp.array(dtype=float), fixed: wp.array(dtype=wp.int32),
                      own_force: wp.array(dtype=wp.vec3), pair_force: wp.array(dtype=wp.vec3),
                      rev_base: wp.array(dtype=wp.int32), rev_degree: wp.array(dtype=wp.int32),
                      stride: int, rev_edge: wp.array(dtype=wp.int32),
                      gravity: wp.vec3, damping: float, dt: float, speed_limit: float,
                      tool: wp.array(dtype=wp.vec3), alpha: float,
                      x_out: wp.array(dtype=wp.vec3), v_out: wp.array(dtype=wp.vec3),
                      wrench: wp.array(dtype=wp.vec3), counters: wp.array(dtype=wp.int32)):
    """One symplectic-Euler substep of a phyxel, with tool contact.

    The elastic force on ``j`` is its own term minus the pair forces of the rows that list it
    (reverse CSR: ``rev_edge`` in edge order), a sum in a fixed order (bit-reproducible runs).
    Damping is implicit (``v / (1 + c dt)``). Speeds above ``speed_limit`` [m/s] are clamped
    and counted in ``counters[1]``.

    ``tool`` holds the blade capsule's segment at the frame's start and end, the tool origin
    at both, (a0, b0, a1, b1, o0, o1) [m], and its radius [m] in ``tool[6][0]`` (0: no
    contact); this substep sees them blended at ``alpha``.
    A phyxel inside the capsule is moved onto its surface with a
    velocity that matches; the impulse, with the sign of the tissue's push on the tool, is
    summed into ``wrench`` (force impulse [N s], torque impulse about the tool origin [N m s])
    and ``counters[2]`` counts contacts.
    """
    j = wp.tid()
    if fixed[j] != 0:
        x_out[j] = x_in[j]
        v_out[j] = wp.vec3(0.0)
        return
    m = mass[j]
    force = m * gravity + own_force[j]
    for slot in range(rev_degree[j]):
        force -= pair_force[rev_edge[rev_base[j] + slot * stride]]
    v = compute_speed_clamp((v_in[j] + (dt / m) * force) / (1.0 + damping * dt), speed_limit,
                            counters)
    p = x_in[j] + dt * v
    tool_radius = tool[6][0]
    if tool_radius > 0.0:
        p, v = compute_tool_contact(p, v, m, dt, tool, tool_radius, alpha, wrench, counters)
    x_out[j] = p
    v_out[j] = v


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


@wp.kernel
def compute_strain_energy(rest: wp.array(dtype=wp.vec3), x: wp.array(dtype=wp.vec3),
                          base: wp.array(dtype=wp.int32),
                          degree: wp.array(dtype=wp.int32), stride: int,
                          neighbours: wp.array(dtype=wp.int32), d: wp.array(dtype=wp.vec3),
                          c: wp.array(dtype=float), volume: wp.array(dtype=float),
                          lam_stvk: float, mu: float, kv: float, ks: float,
                          energy: wp.array(dtype=float)):
    """energy[i] = vol_i (psi(F_i) + ks/2 sum_j c_ij |e_ij|^2) [J] (plastic strain ignored)."""
    i = wp.tid()
    grad = compute_displacement_gradient(i, rest, x, base, degree, stride, neighbours, d)
    f = wp.identity(n=3, dtype=float) + grad
    e = 0.5 * (wp.transpose(f) * f - wp.identity(n=3, dtype=float))
    tr = wp.trace(e)
    j = wp.determinant(f) - 1.0
    ui = x[i] - rest[i]
    stab = float(0.0)
    for slot in range(degree[i]):
        k = base[i] + slot * stride
        nb = neighbours[k]
        miss = x[nb] - rest[nb] - ui - grad * (rest[nb] - rest[i])
        stab += c[k] * wp.dot(miss, miss)
    energy[i] = volume[i] * (0.5 * lam_stvk * tr * tr + mu * wp.ddot(e, e) + 0.5 * kv * j * j
                             + 0.5 * ks * stab)


@wp.kernel
def compute_row_spread(base: wp.array(dtype=wp.int32), degree: wp.array(dtype=wp.int32),
                       stride: int, d: wp.array(dtype=wp.vec3), d_sum: wp.array(dtype=wp.vec3),
                       volume: wp.array(dtype=float), spread: wp.array(dtype=float)):
    """vol_i (sum_j |d_ij| + |sum_j d_ij|) [m^2]: the absolute row sum of phyxel i's gradient
    operator, times its elastic volume."""
    i = wp.tid()
    total = wp.length(d_sum[i])
    for s in range(degree[i]):
        total += wp.length(d[base[i] + s * stride])
    spread[i] = volume[i] * total


@wp.kernel
def compute_stiffness_bound(d: wp.array(dtype=wp.vec3), d_sum: wp.array(dtype=wp.vec3),
                            mass: wp.array(dtype=float), fixed: wp.array(dtype=wp.int32),
                            rev_base: wp.array(dtype=wp.int32),
                            rev_degree: wp.array(dtype=wp.int32), stride: int,
                            rev_edge: wp.array(dtype=wp.int32),
                            slot_owner: wp.array(dtype=wp.int32),
                            spread: wp.array(dtype=float), volume: wp.array(dtype=float),
                            bound: wp.array(dtype=float)):
    """Gershgorin bound of phyxel j's row of M^-1 K divided by the elastic modulus
    [1/(kg m)]: (1/m_j) times the sum, over the rows i that involve j, of |coefficient of j
    in D_i| times row i's spread. Its maximum over the body bounds omega_max^2 / modulus."""
    j = wp.tid()
    if fixed[j] != 0:
        bound[j] = 0.0
        return
    total = wp.length(d_sum[j]) * spread[j]
    for s in range(rev_degree[j]):
        k = rev_edge[rev_base[j] + s * stride]
        total += wp.length(d[k]) * spread[slot_owner[k]]
    bound[j] = total / mass[j]


@wp.kernel
def compute_max_speed(v: wp.array(dtype=wp.vec3), count: int, fastest: wp.array(dtype=float)):
    """The largest phyxel speed [m/s] into ``fastest[0]`` (zeroed by the caller): one atomic
    a block, of its largest (an atomic a phyxel, all on one address, would serialise every
    phyxel). Launched over whole blocks, as ``accumulate_in_block``."""
    j = wp.tid()
    speed = float(0.0)
    if j < count:
        speed = wp.length(v[j])
    fastest_in_block = wp.tile_extract(wp.tile_max(wp.tile(speed)), 0)
    if j % wp.block_dim() == 0:
        wp.atomic_max(fastest, 0, fastest_in_block)


@wp.kernel
def pack_frame_record(counters: wp.array(dtype=wp.int32), wrench: wp.array(dtype=wp.vec3),
                      fastest: wp.array(dtype=float), record: wp.array(dtype=wp.float64)):
    """What a frame of substeps tells the host, in one array so that it costs one copy:
    the four ``counters`` (inverted, clamped, contacts, CG iterations), force impulse
    [N s] (3), torque impulse [N m s] (3), largest speed [m/s]. float64: the counts
    (phyxel-substeps) pass 2^24 at 1M phyxels."""
    for k in range(4):
        record[k] = wp.float64(counters[k])
    for a in range(3):
        record[4 + a] = wp.float64(wrench[0][a])
        record[7 + a] = wp.float64(wrench[1][a])
    record[10] = wp.float64(fastest[0])


# -- the implicit step (``implicit.py``): backward Euler, one Newton step, solved by CG ------


#: Threads of a block in the kernels that sum over it (``accumulate_in_block``, the
#: coarse space's ``launch_tiled`` kernels): one width, as Warp builds a module per width.
REDUCE_BLOCK = 256


@wp.func
def accumulate_in_block(part: wp.float64, scalars: wp.array(dtype=wp.float64), slot: int):
    """scalars[slot] += the sum of ``part`` over the thread block: one atomic a block, so
    that a dot product is a by-product of the kernel that makes one of its vectors (no pass
    of its own). Every thread of the block must call it (no return before), so the kernel
    is launched over whole blocks (``REDUCE_BLOCK``)."""
    wp.tile_atomic_add(scalars, wp.tile_sum(wp.tile(part)), offset=slot)


@wp.kernel
def compute_phyxel_tangents(rest: wp.array(dtype=wp.vec3), x: wp.array(dtype=wp.vec3),
                            base: wp.array(dtype=wp.int32), degree: wp.array(dtype=wp.int32),
                            stride: int, neighbours: wp.array(dtype=wp.int32),
                            d: wp.array(dtype=wp.vec3), plastic: wp.array(dtype=wp.mat33),
                            lam_stvk: float, mu: float,
                            deformation: wp.array(dtype=wp.mat33),
                            stress: wp.array(dtype=wp.mat33),
                            cofactor: wp.array(dtype=wp.mat33)):
    """What the stiffness of phyxel i at ``x`` needs, frozen for a step: F_i [-], the second
    Piola-Kirchhoff stress S_i [Pa] of its elastic strain, with its
    negative eigenvalues dropped, and cof(F_i) [-].

    Dropping them (and the volume term's (det F - 1) d cof F) keeps the stiffness positive
    semi-definite (a Gauss-Newton tangent), which CG needs; the step stays consistent, as
    the right-hand side uses the exact force."""
    i = wp.tid()
    f = wp.identity(n=3, dtype=float) + compute_displacement_gradient(
        i, rest, x, base, degree, stride, neighbours, d)
    strain = 0.5 * (wp.transpose(f) * f - wp.identity(n=3, dtype=float))
    if plastic.shape[0] > 0:
        strain -= plastic[i]
    s = (lam_stvk * wp.trace(strain)) * wp.identity(n=3, dtype=float) + (2.0 * mu) * strain
    q = wp.mat33()
    lam = wp.vec3()
    wp.eig3(s, q, lam)
    positive = wp.mat33(0.0)
    for col in range(3):
        if lam[col] > 0.0:
            axis = wp.vec3(q[0, col], q[1, col], q[2, col])
            positive += lam[col] * wp.outer(axis, axis)
    deformation[i] = f
    stress[i] = positive
    cofactor[i] = compute_cofactor(f)


@wp.kernel
def apply_phyxel_stiffness(rest: wp.array(dtype=wp.vec3), p: wp.array(dtype=wp.vec3),
                           base: wp.array(dtype=wp.int32), degree: wp.array(dtype=wp.int32),
                           stride: int, neighbours: wp.array(dtype=wp.int32),
                           d: wp.array(dtype=wp.vec3), d_sum: wp.array(dtype=wp.vec3),
                           c: wp.array(dtype=float), c_moment: wp.array(dtype=wp.mat33),
                           c_sum: wp.array(dtype=wp.vec3), volume: wp.array(dtype=float),
                           lam_stvk: float, mu: float, kv: float, ks: float,
                           deformation: wp.array(dtype=wp.mat33),
                           stress: wp.array(dtype=wp.mat33),
                           cofactor: wp.array(dtype=wp.mat33),
                           own_force: wp.array(dtype=wp.vec3),
                           stress_change: wp.array(dtype=wp.mat33),
                           gradient_change: wp.array(dtype=wp.mat33)):
    """The force change [N] of a displacement change ``p`` [m] (df = -K p): each phyxel's
    own term, and the two matrices its pair terms are made of (``compute_gathered_stiffness``
    makes them where they are received, so that no per-pair array is written): the formulas
    of ``compute_phyxel_forces`` with each quantity replaced by its derivative along p, with
    the frozen tangents of ``compute_phyxel_tangents``:
    dD = sum_j (p_j - p_i) d_ij^T, dE = sym(F^T dD), dP = dD S+ + F ((lam - kv) tr dE I +
    2 mu dE) + kv (cof F : dD) cof F; the stabilisation term is quadratic, its derivative
    exact. ``stress_change`` [N m] is vol_i (dP - dG), ``gradient_change`` [-] dD."""
    i = wp.tid()
    pi = p[i]
    grad = wp.mat33(0.0)
    moment = wp.mat33(0.0)
    moved = wp.vec3(0.0)
    for slot in range(degree[i]):
        k = base[i] + slot * stride
        nb = neighbours[k]
        dp = p[nb] - pi
        grad += wp.outer(dp, d[k])
        moment += c[k] * wp.outer(dp, rest[nb] - rest[i])
        moved += c[k] * dp
    f = deformation[i]
    cof = cofactor[i]
    de = 0.5 * (wp.transpose(f) * grad + wp.transpose(grad) * f)
    ds = (lam_stvk * wp.trace(de)) * wp.identity(n=3, dtype=float) + (2.0 * mu) * de
    sv = volume[i] * (grad * stress[i] + f * ds + (kv * wp.ddot(cof, grad)) * cof)
    ksv = ks * volume[i]
    sv -= ksv * (moment - grad * c_moment[i])
    own_force[i] = sv * d_sum[i] + ksv * (moved - grad * c_sum[i])
    stress_change[i] = sv
    gradient_change[i] = grad


@wp.func
def compute_received_stiffness(s: int, pj: wp.vec3, xj: wp.vec3, rest: wp.array(dtype=wp.vec3),
                               p: wp.array(dtype=wp.vec3), volume: wp.array(dtype=float),
                               ks: float, stress_change: wp.array(dtype=wp.mat33),
                               gradient_change: wp.array(dtype=wp.mat33),
                               rev_owner: wp.array(dtype=wp.int32),
                               rev_d: wp.array(dtype=wp.vec3), rev_c: wp.array(dtype=float)):
    """The pair term [N] of reverse-row slot ``s`` (row i listing j): vol_i (dP - dG)_i d_ij
    + vol_i ks c_ij (p_j - p_i - dD_i x_ij)."""
    i = rev_owner[s]
    e = pj - p[i] - gradient_change[i] * (xj - rest[i])
    return stress_change[i] * rev_d[s] + (ks * volume[i] * rev_c[s]) * e


@wp.func
def compute_gathered_stiffness(j: int, lane: int, lanes: int, rest: wp.array(dtype=wp.vec3),
                               p: wp.array(dtype=wp.vec3), volume: wp.array(dtype=float),
                               ks: float, own_force: wp.array(dtype=wp.vec3),
                               stress_change: wp.array(dtype=wp.mat33),
                               gradient_change: wp.array(dtype=wp.mat33),
                               rev_base: wp.array(dtype=wp.int32),
                               rev_degree: wp.array(dtype=wp.int32), stride: int,
                               rev_owner: wp.array(dtype=wp.int32),
                               rev_d: wp.array(dtype=wp.vec3), rev_c: wp.array(dtype=float)):
    """Phyxel j's force change [N] (-K p)_j from ``apply_phyxel_stiffness``, or the part of
    it that ``lane`` of ``lanes`` makes: its own term (lane 0) less the pair term of every
    ``lanes``-th row listing it from the ``lane``-th (``compute_received_stiffness``), made
    here from the reverse rows' copies of d and c (read in the order they are stored, where
    a per-pair force would be read scattered). Two slots a turn: a GPU's threads are few at
    100k phyxels (a few warps a scheduler), and two independent chains of reads wait
    together."""
    force = wp.vec3(0.0)
    if lane == 0:
        force = own_force[j]
    pj = p[j]
    xj = rest[j]
    n = (rev_degree[j] - lane + lanes - 1) // lanes
    s = rev_base[j] + lane * stride
    step = lanes * stride
    for _ in range(n // 2):
        force -= compute_received_stiffness(s, pj, xj, rest, p, volume, ks, stress_change,
                                            gradient_change, rev_owner, rev_d, rev_c) + \
            compute_received_stiffness(s + step, pj, xj, rest, p, volume, ks, stress_change,
                                       gradient_change, rev_owner, rev_d, rev_c)
        s += 2 * step
    if n % 2 == 1:
        force -= compute_received_stiffness(s, pj, xj, rest, p, volume, ks, stress_change,
                                            gradient_change, rev_owner, rev_d, rev_c)
    return force


@wp.func
def compute_gathered_force(j: int, own_force: wp.array(dtype=wp.vec3),
                           pair_force: wp.array(dtype=wp.vec3),
                           rev_base: wp.array(dtype=wp.int32),
                           rev_degree: wp.array(dtype=wp.int32), stride: int,
                           rev_edge: wp.array(dtype=wp.int32)):
    """Phyxel j's force [N]: its own term less the pair terms of the rows listing it."""
    force = own_force[j]
    for slot in range(rev_degree[j]):
        force -= pair_force[rev_edge[rev_base[j] + slot * stride]]
    return force


@wp.kernel
def apply_implicit_matrix(x: wp.array(dtype=wp.vec3), rest: wp.array(dtype=wp.vec3),
                          mass: wp.array(dtype=float), fixed: wp.array(dtype=wp.int32),
                          volume: wp.array(dtype=float), ks: float,
                          own_force: wp.array(dtype=wp.vec3),
                          stress_change: wp.array(dtype=wp.mat33),
                          gradient_change: wp.array(dtype=wp.mat33),
                          rev_base: wp.array(dtype=wp.int32),
                          rev_degree: wp.array(dtype=wp.int32), stride: int,
                          rev_owner: wp.array(dtype=wp.int32), rev_d: wp.array(dtype=wp.vec3),
                          rev_c: wp.array(dtype=float), mass_scale: float, dt2: float,
                          count: int, padded: int, lanes: int, dot_slot: int,
                          z: wp.array(dtype=wp.vec3), scalars: wp.array(dtype=wp.float64)):
    """z = A x with A = mass_scale M + dt2 K (the stiffness part: -df from
    ``apply_phyxel_stiffness`` of x, gathered here by ``compute_gathered_stiffness``);
    identity rows for fixed phyxels. In lanes: thread lane * ``padded`` + j makes that
    lane's part of (A x)_j into z at its own index, and (A x)_j is the sum of its lanes
    (``compute_lane_sum``; one lane: z[j] itself); ``padded`` >= ``count`` is a whole
    number of blocks. With ``dot_slot`` >= 0, also scalars[dot_slot] += x . A x
    (``accumulate_in_block``)."""
    t = wp.tid()
    lane = t // padded
    j = t - lane * padded
    part = wp.float64(0.0)
    if j < count:
        zj = wp.vec3(0.0)
        if fixed[j] != 0:
            if lane == 0:
                zj = x[j]
        else:
            if lane == 0:
                zj = (mass_scale * mass[j]) * x[j]
            zj -= dt2 * compute_gathered_stiffness(
                j, lane, lanes, rest, x, volume, ks, own_force,
                stress_change, gradient_change, rev_base, rev_degree, stride, rev_owner,
                rev_d, rev_c)
        z[t] = zj
        part = wp.float64(wp.dot(x[j], zj))
    if dot_slot >= 0:
        accumulate_in_block(part, scalars, dot_slot)


@wp.kernel
def compute_implicit_rhs(v: wp.array(dtype=wp.vec3), rest: wp.array(dtype=wp.vec3),
                         mass: wp.array(dtype=float), fixed: wp.array(dtype=wp.int32),
                         volume: wp.array(dtype=float), ks: float,
                         own_force: wp.array(dtype=wp.vec3),
                         pair_force: wp.array(dtype=wp.vec3), own_kv: wp.array(dtype=wp.vec3),
                         stress_kv: wp.array(dtype=wp.mat33),
                         gradient_kv: wp.array(dtype=wp.mat33),
                         rev_base: wp.array(dtype=wp.int32),
                         rev_degree: wp.array(dtype=wp.int32), stride: int,
                         rev_edge: wp.array(dtype=wp.int32),
                         rev_owner: wp.array(dtype=wp.int32), rev_d: wp.array(dtype=wp.vec3),
                         rev_c: wp.array(dtype=float), gravity: wp.vec3, damping: float,
                         dt: float, rhs: wp.array(dtype=wp.vec3)):
    """b = dt (f + M g - c M v) - dt^2 K v [N s]: backward Euler's
    (M (1 + c dt) + dt^2 K) dv = b linearised at the step's start (``own_kv``,
    ``stress_kv``, ``gradient_kv``: ``apply_phyxel_stiffness`` of v); 0 for fixed
    phyxels."""
    j = wp.tid()
    if fixed[j] != 0:
        rhs[j] = wp.vec3(0.0)
        return
    m = mass[j]
    f = compute_gathered_force(j, own_force, pair_force, rev_base, rev_degree, stride, rev_edge)
    kv = compute_gathered_stiffness(j, 0, 1, rest, v, volume, ks, own_kv, stress_kv,
                                    gradient_kv, rev_base, rev_degree, stride, rev_owner,
                                    rev_d, rev_c)
    rhs[j] = dt * (f + m * gravity - (damping * m) * v[j]) + (dt * dt) * kv


@wp.func
def compute_block_stiffness(g: wp.vec3, f: wp.mat33, stress: wp.mat33, cofactor: wp.mat33,
                            lam_stvk: float, mu: float, kv: float):
    """The 3 x 3 stiffness [Pa / m^2] (times the row's volume: [N/m]) that a row with
    frozen F, S+ and cof F (``compute_phyxel_tangents``) gives the phyxel whose coefficient
    in its dD is ``g`` [1/m]: dD : dP of ``apply_phyxel_stiffness`` for dD = e_a g^T,
    e_b g^T, i.e. (g.S+ g) I + (lam + mu) h h^T + mu |g|^2 F F^T + kv q q^T, h = F g,
    q = cof F g."""
    h = f * g
    q = cofactor * g
    return wp.dot(g, stress * g) * wp.identity(n=3, dtype=float) + \
        (lam_stvk + mu) * wp.outer(h, h) + (mu * wp.dot(g, g)) * (f * wp.transpose(f)) + \
        kv * wp.outer(q, q)


@wp.kernel
def compute_implicit_block_inverse(rest: wp.array(dtype=wp.vec3), mass: wp.array(dtype=float),
                                   fixed: wp.array(dtype=wp.int32),
                                   base: wp.array(dtype=wp.int32),
                                   degree: wp.array(dtype=wp.int32), stride: int,
                                   c: wp.array(dtype=float), d_sum: wp.array(dtype=wp.vec3),
                                   c_moment: wp.array(dtype=wp.mat33),
                                   c_sum: wp.array(dtype=wp.vec3),
                                   rev_base: wp.array(dtype=wp.int32),
                                   rev_degree: wp.array(dtype=wp.int32),
                                   rev_owner: wp.array(dtype=wp.int32),
                                   rev_d: wp.array(dtype=wp.vec3), rev_c: wp.array(dtype=float),
                                   volume: wp.array(dtype=float), lam_stvk: float, mu: float,
                                   kv: float, ks: float, deformation: wp.array(dtype=wp.mat33),
                                   stress: wp.array(dtype=wp.mat33),
                                   cofactor: wp.array(dtype=wp.mat33), mass_scale: float,
                                   dt2: float, inverse: wp.array(dtype=wp.mat33)):
    """Block-Jacobi preconditioner of the implicit matrix: the inverse [1/kg] of
    A_jj = mass_scale m_j I + dt2 K_jj, K_jj the exact 3 x 3 diagonal block of the
    stiffness ``apply_phyxel_stiffness`` applies [N/m]: phyxel j's own row (its coefficient
    -d_sum) and every row listing it (``compute_block_stiffness``), and the stabilisation's
    ks vol_i sum_k c_ik (dp_k - dD_i x_ik)^2 of a unit dp_j (isotropic); identity for fixed
    phyxels. (Exact blocks, not an isotropic estimate such as modulus sum vol |d|^2: on a
    cutting system such an estimate is off A's diagonal by up to several times its
    entries, and the exact blocks take CG to the same error in a fifth fewer
    iterations.)"""
    j = wp.tid()
    if fixed[j] != 0:
        inverse[j] = wp.identity(n=3, dtype=float)
        return
    g = d_sum[j]
    total = float(0.0)
    for slot in range(degree[j]):
        total += c[base[j] + slot * stride]
    k = volume[j] * compute_block_stiffness(g, deformation[j], stress[j], cofactor[j],
                                            lam_stvk, mu, kv)
    held = volume[j] * (total - 2.0 * wp.dot(g, c_sum[j]) + wp.dot(g, c_moment[j] * g))
    xj = rest[j]
    for slot in range(rev_degree[j]):
        s = rev_base[j] + slot * stride
        i = rev_owner[s]
        g = rev_d[s]
        k += volume[i] * compute_block_stiffness(g, deformation[i], stress[i], cofactor[i],
                                                 lam_stvk, mu, kv)
        held += volume[i] * (rev_c[s] * (1.0 - 2.0 * wp.dot(g, xj - rest[i]))
                             + wp.dot(g, c_moment[i] * g))
    a = (mass_scale * mass[j] + dt2 * ks * held) * wp.identity(n=3, dtype=float) + dt2 * k
    inverse[j] = wp.inverse(a)


@wp.kernel
def advance_implicit_phyxels(x_in: wp.array(dtype=wp.vec3), v_in: wp.array(dtype=wp.vec3),
                             dv: wp.array(dtype=wp.vec3), normal: wp.array(dtype=wp.vec3),
                             reaction: wp.array(dtype=wp.vec3), mass: wp.array(dtype=float),
                             fixed: wp.array(dtype=wp.int32), dt: float, speed_limit: float,
                             tool: wp.array(dtype=wp.vec3), alpha: float,
                             x_out: wp.array(dtype=wp.vec3), v_out: wp.array(dtype=wp.vec3),
                             pressing: wp.array(dtype=wp.int32),
                             wrench: wp.array(dtype=wp.vec3),
                             counters: wp.array(dtype=wp.int32)):
    """v' = v + dv, x' = x + dt v', with the speed clamp of ``integrate_phyxels``. A
    phyxel that CG held on the tool (``normal`` not 0) passes its ``reaction`` [N s], the
    tissue's impulse on the tool, to the wrench, and stays ``pressing`` while that pushes
    the tool (against the normal); one that the step took into the tool unforeseen is moved
    out as ``integrate_phyxels`` does, and is pressing from then on."""
    j = wp.tid()
    pressing[j] = 0
    if fixed[j] != 0:
        x_out[j] = x_in[j]
        v_out[j] = wp.vec3(0.0)
        return
    v = compute_speed_clamp(v_in[j] + dv[j], speed_limit, counters)
    p = x_in[j] + dt * v
    n = normal[j]
    if wp.dot(n, n) > 0.0:
        impulse = reaction[j]
        wp.atomic_add(wrench, 0, impulse)
        wp.atomic_add(wrench, 1, wp.cross(p - wp.lerp(tool[4], tool[5], alpha), impulse))
        wp.atomic_add(counters, 2, 1)
        if wp.dot(impulse, n) < 0.0:
            pressing[j] = 1
    elif tool[6][0] > 0.0:
        q, v = compute_tool_contact(p, v, mass[j], dt, tool, tool[6][0], alpha, wrench,
                                    counters)
        if wp.length(q - p) > 0.0:
            pressing[j] = 1
        p = q
    x_out[j] = p
    v_out[j] = v


# -- preconditioned conjugate gradients of the implicit step: scalars stay on the device --
#: slots of the CG scalars array (float64)
CG_RZ, CG_PAP, CG_RZ_NEW, CG_LIMIT = 0, 1, 2, 3


@wp.kernel
def clear_scalar(scalars: wp.array(dtype=wp.float64), slot: int):
    """scalars[slot] = 0, before a sum is taken again."""
    scalars[slot] = wp.float64(0.0)


@wp.kernel
def limit_conjugate_gradients(scalars: wp.array(dtype=wp.float64), relative2: float,
                              floor: float, count: wp.array(dtype=wp.int32),
                              going: wp.array(dtype=wp.int32)):
    """CG stops when r.z [J] falls to ``relative2`` times its start or to ``floor`` [J],
    whichever is larger (a body at rest must not chase round-off), but not before one
    iteration: a step that skipped a small force would let the body coast on undamped.
    ``count`` = 0 iterations, ``going`` = 1."""
    scalars[CG_LIMIT] = wp.max(wp.float64(relative2) * scalars[CG_RZ], wp.float64(floor))
    count[0] = 0
    going[0] = 1


@wp.func
def compute_filtered(r: wp.vec3, n: wp.vec3):
    """r less its component along the contact normal ``n`` (unit, or zero: no contact)."""
    return r - wp.dot(n, r) * n


@wp.kernel
def predict_tool_contact(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                         pressing: wp.array(dtype=wp.int32), fixed: wp.array(dtype=wp.int32),
                         dt: float, tool: wp.array(dtype=wp.vec3), alpha: float,
                         margin: float, normal: wp.array(dtype=wp.vec3),
                         dv: wp.array(dtype=wp.vec3)):
    """The phyxels that coasting (x + dt v) would take into the tool capsule (see
    ``integrate_phyxels``), and those that pressed on it last step and would stay within
    ``margin`` [m] of it, leave the step on its surface: their velocity change along the
    capsule's outward ``normal`` is prescribed (``dv`` = that change, the start of CG) and
    CG solves for the rest; ``normal`` = 0 and ``dv`` = 0 elsewhere. (A phyxel left to
    the after-step projection instead would push with the force a damped step gives it,
    far below its own.)"""
    j = wp.tid()
    normal[j] = wp.vec3(0.0)
    dv[j] = wp.vec3(0.0)
    tool_radius = tool[6][0]
    if tool_radius <= 0.0 or fixed[j] != 0:
        return
    c, dist, n = compute_capsule_normal(x[j] + dt * v[j], tool, alpha)
    reach = tool_radius
    if pressing[j] != 0:
        reach += margin
    if dist < reach:
        normal[j] = n
        dv[j] = ((tool_radius - dist) / dt) * n


@wp.func
def compute_lane_sum(z: wp.array(dtype=wp.vec3), j: int, lanes: int, padded: int):
    """(A x)_j from the lanes of ``apply_implicit_matrix``."""
    s = z[j]
    for lane in range(1, lanes):
        s += z[lane * padded + j]
    return s


@wp.kernel
def sum_lanes(z: wp.array(dtype=wp.vec3), lanes: int, padded: int,
              out: wp.array(dtype=wp.vec3)):
    """out = A x from the lanes of ``apply_implicit_matrix``."""
    j = wp.tid()
    out[j] = compute_lane_sum(z, j, lanes, padded)


@wp.kernel
def start_conjugate_gradients(rhs: wp.array(dtype=wp.vec3), a_dv: wp.array(dtype=wp.vec3),
                              normal: wp.array(dtype=wp.vec3),
                              inverse: wp.array(dtype=wp.mat33),
                              count: int, lanes: int, padded: int, r: wp.array(dtype=wp.vec3),
                              reaction: wp.array(dtype=wp.vec3), z: wp.array(dtype=wp.vec3),
                              p: wp.array(dtype=wp.vec3), scalars: wp.array(dtype=wp.float64)):
    """From the start ``dv`` (its A dv in ``a_dv``'s ``lanes``: ``compute_lane_sum``): the
    residual b - A dv, filtered (its part along a contact normal is the tool's reaction
    [N s], kept apart), z = p = S B^-1 r (B^-1 the block-Jacobi ``inverse`` of
    ``compute_implicit_block_inverse``, S the contact filter): Baraff and Witkin's filtered
    PCG; r.z into scalars[CG_RZ]. Over whole blocks of ``REDUCE_BLOCK``
    (``accumulate_in_block``)."""
    j = wp.tid()
    part = wp.float64(0.0)
    if j < count:
        u = rhs[j] - compute_lane_sum(a_dv, j, lanes, padded)
        r[j] = compute_filtered(u, normal[j])
        reaction[j] = u - r[j]
        z[j] = compute_filtered(inverse[j] * r[j], normal[j])
        p[j] = z[j]
        part = wp.float64(wp.dot(r[j], z[j]))
    accumulate_in_block(part, scalars, CG_RZ)


@wp.kernel
def step_conjugate_gradients(scalars: wp.array(dtype=wp.float64), going: wp.array(dtype=wp.int32),
                             inverse: wp.array(dtype=wp.mat33),
                             normal: wp.array(dtype=wp.vec3),
                             p: wp.array(dtype=wp.vec3), ap: wp.array(dtype=wp.vec3),
                             count: int, lanes: int, padded: int, dot: int,
                             x: wp.array(dtype=wp.vec3), r: wp.array(dtype=wp.vec3),
                             reaction: wp.array(dtype=wp.vec3), z: wp.array(dtype=wp.vec3)):
    """x += a p, r -= a S A p (S the contact filter; the filtered part goes to the
    reaction; A p in ``ap``'s ``lanes``), z = S B^-1 r with a = (r.z) / (p.A p); nothing
    once CG is done or where p.A p is not positive. With ``dot`` (Jacobi alone: z is final
    here), the new r.z into scalars[CG_RZ_NEW]. Over whole blocks of ``REDUCE_BLOCK``
    (``accumulate_in_block``)."""
    j = wp.tid()
    part = wp.float64(0.0)
    pap = scalars[CG_PAP]
    if j < count and going[0] != 0 and pap > wp.float64(0.0):
        a = float(scalars[CG_RZ] / pap)
        step = a * compute_lane_sum(ap, j, lanes, padded)
        kept = compute_filtered(step, normal[j])
        x[j] = x[j] + a * p[j]
        r[j] = r[j] - kept
        reaction[j] = reaction[j] - (step - kept)
        z[j] = compute_filtered(inverse[j] * r[j], normal[j])
        part = wp.float64(wp.dot(r[j], z[j]))
    if dot != 0:
        accumulate_in_block(part, scalars, CG_RZ_NEW)


@wp.kernel
def turn_conjugate_gradients(scalars: wp.array(dtype=wp.float64), going: wp.array(dtype=wp.int32),
                             z: wp.array(dtype=wp.vec3), p: wp.array(dtype=wp.vec3)):
    """p = z + (r.z new / r.z) p."""
    j = wp.tid()
    if going[0] == 0 or scalars[CG_PAP] <= wp.float64(0.0):
        return
    p[j] = z[j] + float(scalars[CG_RZ_NEW] / scalars[CG_RZ]) * p[j]


@wp.kernel
def fill_coarse_probe(aggregate: wp.array(dtype=wp.int32), colour: wp.array(dtype=wp.int32),
                      fixed: wp.array(dtype=wp.int32), c: int, axis: int,
                      x: wp.array(dtype=wp.vec3)):
    """x = the unit translation along ``axis`` of every aggregate of colour ``c`` (a sum of
    columns of P), 0 elsewhere and on fixed phyxels (those parked since the aggregates
    were made)."""
    j = wp.tid()
    v = wp.vec3(0.0)
    a = aggregate[j]
    if a >= 0 and fixed[j] == 0:
        if colour[a] == c:
            v[axis] = 1.0
    x[j] = v


@wp.kernel
def restrict_to_coarse(r: wp.array(dtype=wp.vec3), start: wp.array(dtype=wp.int32),
                       members: wp.array(dtype=wp.int32), coarse: wp.array(dtype=float)):
    """P^T r: each aggregate's sum of its members' r, (3 A,); a block an aggregate, its
    threads taking every block_dim-th member (``launch_tiled``: dim (A,))."""
    a, lane = wp.tid()
    s = wp.vec3(0.0)
    for k in range(start[a] + lane, start[a + 1], wp.block_dim()):
        s += r[members[k]]
    wp.tile_store(coarse, wp.tile_sum(wp.tile(s[0])), offset=3 * a + 0)
    wp.tile_store(coarse, wp.tile_sum(wp.tile(s[1])), offset=3 * a + 1)
    wp.tile_store(coarse, wp.tile_sum(wp.tile(s[2])), offset=3 * a + 2)


@wp.kernel
def apply_coarse_inverse(inverse: wp.array2d(dtype=wp.vec4), r: wp.array(dtype=float),
                         z: wp.array(dtype=float)):
    """z = A_c^-1 r, dense (C, C) times (C,), the rows in fours of columns (C, C4 / 4), r
    (C4,) padded with zeros: a block a row, its threads taking every block_dim-th four, so
    that they read neighbouring entries 16 bytes at a time (``launch_tiled``: dim (C,)): a
    thread a row would read one entry at a time over thousands, with a warp or so per
    multiprocessor to hide the wait."""
    k, lane = wp.tid()
    s = float(0.0)
    for q in range(lane, inverse.shape[1], wp.block_dim()):
        a = inverse[k, q]
        i = 4 * q
        s += a[0] * r[i] + a[1] * r[i + 1] + a[2] * r[i + 2] + a[3] * r[i + 3]
    wp.tile_store(z, wp.tile_sum(wp.tile(s)), offset=k)


@wp.kernel
def prolong_coarse_correction(scalars: wp.array(dtype=wp.float64),
                              going: wp.array(dtype=wp.int32), guarded: int, also_p: int,
                              coarse: wp.array(dtype=float), aggregate: wp.array(dtype=wp.int32),
                              fixed: wp.array(dtype=wp.int32),
                              normal: wp.array(dtype=wp.vec3), r: wp.array(dtype=wp.vec3),
                              count: int, dot_slot: int, z: wp.array(dtype=wp.vec3),
                              p: wp.array(dtype=wp.vec3)):
    """z += S P z_c (S the contact filter), and p = z when ``also_p`` (CG's start), and the
    new r.z into scalars[dot_slot]; when ``guarded``, nothing where
    ``step_conjugate_gradients`` did nothing. Fixed phyxels get no correction: a piece
    parked after the aggregates were made stays out of CG's search directions, where A's
    identity rows for it would make A unsymmetric. Over whole blocks of ``REDUCE_BLOCK``
    (``accumulate_in_block``)."""
    j = wp.tid()
    part = wp.float64(0.0)
    if j < count and (guarded == 0 or (going[0] != 0 and scalars[CG_PAP] > wp.float64(0.0))):
        a = aggregate[j]
        if a >= 0 and fixed[j] == 0:
            c = wp.vec3(coarse[3 * a + 0], coarse[3 * a + 1], coarse[3 * a + 2])
            z[j] = z[j] + compute_filtered(c, normal[j])
        if also_p != 0:
            p[j] = z[j]
        part = wp.float64(wp.dot(r[j], z[j]))
    accumulate_in_block(part, scalars, dot_slot)


@wp.kernel
def close_conjugate_gradients(scalars: wp.array(dtype=wp.float64), max_iterations: int,
                              count: wp.array(dtype=wp.int32), going: wp.array(dtype=wp.int32),
                              counters: wp.array(dtype=wp.int32)):
    """After an iteration: r.z takes its new value, the sums restart; ``count[0]`` and
    ``counters[3]`` count the iterations that moved x, ``going[0]`` turns 0 when CG is done
    (converged, p.A p not positive, or ``max_iterations``)."""
    if going[0] == 1 and scalars[CG_PAP] > wp.float64(0.0):
        count[0] = count[0] + 1
        counters[3] = counters[3] + 1
        scalars[CG_RZ] = scalars[CG_RZ_NEW]
    else:
        going[0] = 0
    if scalars[CG_RZ] <= scalars[CG_LIMIT] or count[0] >= max_iterations:
        going[0] = 0
    scalars[CG_PAP] = wp.float64(0.0)
    scalars[CG_RZ_NEW] = wp.float64(0.0)
