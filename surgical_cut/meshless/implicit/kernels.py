"""Warp kernels of the implicit step (``solver.py``): backward Euler linearised at the step's
start, its tangent stiffness applied as kernels and never assembled, the right-hand side,
the block-Jacobi preconditioner, tool contact before and after the solve.

Forward-only kernels (no adjoints): they mutate locals in loops.
"""

from __future__ import annotations

import warp as wp

from ..contact import compute_capsule_normal, compute_speed_clamp, compute_tool_contact
from ..control import ToolCapsule
from ..elasticity import compute_cell_change, compute_cofactor
from ..launch import accumulate_in_block
from ..mls_kernels import compute_displacement_gradient

wp.set_module_options({"enable_backward": False})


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
                           hd: wp.array(dtype=wp.vec3), hd_sum: wp.array(dtype=wp.vec3),
                           ho: wp.array(dtype=wp.vec3), ho_sum: wp.array(dtype=wp.vec3),
                           c: wp.array(dtype=float), c_moment: wp.array(dtype=wp.mat33),
                           c_sum: wp.array(dtype=wp.vec3), volume: wp.array(dtype=float),
                           lam_stvk: float, mu: float, kv: float, ks: float,
                           deformation: wp.array(dtype=wp.mat33),
                           stress: wp.array(dtype=wp.mat33),
                           cofactor: wp.array(dtype=wp.mat33),
                           own_force: wp.array(dtype=wp.vec3),
                           stress_change: wp.array(dtype=wp.mat33),
                           gradient_change: wp.array(dtype=wp.mat33),
                           cell_change_d: wp.array(dtype=wp.mat33),
                           cell_change_o: wp.array(dtype=wp.mat33)):
    """The force change [N] of a displacement change ``p`` [m] (df = -K p): each phyxel's
    own term, and the matrices its pair terms are made of (``compute_gathered_stiffness``
    makes them where they are received, so that no per-pair array is written): the formulas
    of ``compute_phyxel_forces`` with each quantity replaced by its derivative along p, with
    the frozen tangents of ``compute_phyxel_tangents``:
    dD = sum_j (p_j - p_i) d_ij^T, dE = sym(F^T dD), dP = dD S+ + F ((lam - kv) tr dE I +
    2 mu dE) + kv (cof F : dD) cof F; the cell term's Gauss-Newton change with F frozen
    (``compute_cell_change``); the stabilisation term (a linear fit's row) is quadratic, its
    derivative exact. ``stress_change`` [N m] is vol_i (dP - dG), ``gradient_change`` [-] dD,
    ``cell_change_d``, ``cell_change_o`` [N m] vol_i dR_d, vol_i dR_o."""
    i = wp.tid()
    pi = p[i]
    stabilised = wp.trace(c_moment[i]) > 0.0  # a linear fit's row (``compute_mls_matrices``)
    grad = wp.mat33(0.0)
    gd = wp.mat33(0.0)
    go = wp.mat33(0.0)
    moment = wp.mat33(0.0)
    moved = wp.vec3(0.0)
    for slot in range(degree[i]):
        k = base[i] + slot * stride
        nb = neighbours[k]
        dp = p[nb] - pi
        grad += wp.outer(dp, d[k])
        gd += wp.outer(dp, hd[k])
        go += wp.outer(dp, ho[k])
        if stabilised:
            moment += c[k] * wp.outer(dp, rest[nb] - rest[i])
            moved += c[k] * dp
    f = deformation[i]
    cof = cofactor[i]
    de = 0.5 * (wp.transpose(f) * grad + wp.transpose(grad) * f)
    ds = (lam_stvk * wp.trace(de)) * wp.identity(n=3, dtype=float) + (2.0 * mu) * de
    vol = volume[i]
    sv = vol * (grad * stress[i] + f * ds + (kv * wp.ddot(cof, grad)) * cof)
    rd, ro = compute_cell_change(f, gd, go, lam_stvk + kv, mu)
    rd *= vol
    ro *= vol
    own = rd * hd_sum[i] + ro * ho_sum[i]
    if stabilised:
        ksv = ks * vol
        sv -= ksv * (moment - grad * c_moment[i])
        own += ksv * (moved - grad * c_sum[i])
    own_force[i] = sv * d_sum[i] + own
    stress_change[i] = sv
    gradient_change[i] = grad
    cell_change_d[i] = rd
    cell_change_o[i] = ro


@wp.func
def compute_received_stiffness(s: int, pj: wp.vec3, xj: wp.vec3, rest: wp.array(dtype=wp.vec3),
                               p: wp.array(dtype=wp.vec3), volume: wp.array(dtype=float),
                               ks: float, stress_change: wp.array(dtype=wp.mat33),
                               gradient_change: wp.array(dtype=wp.mat33),
                               cell_change_d: wp.array(dtype=wp.mat33),
                               cell_change_o: wp.array(dtype=wp.mat33),
                               rev_owner: wp.array(dtype=wp.int32),
                               rev_d: wp.array(dtype=wp.vec3), rev_hd: wp.array(dtype=wp.vec3),
                               rev_ho: wp.array(dtype=wp.vec3), rev_c: wp.array(dtype=float)):
    """The pair term [N] of reverse-row slot ``s`` (row i listing j): vol_i (dP - dG)_i d_ij
    + vol_i (dR_d hd_ij + dR_o ho_ij) + vol_i ks c_ij (p_j - p_i - dD_i x_ij), the last
    where c_ij is not 0 (a stabilised row)."""
    i = rev_owner[s]
    force = stress_change[i] * rev_d[s] + cell_change_d[i] * rev_hd[s] + \
        cell_change_o[i] * rev_ho[s]
    cs = rev_c[s]
    if cs != 0.0:  # a stabilised row
        force += (ks * volume[i] * cs) * (pj - p[i] - gradient_change[i] * (xj - rest[i]))
    return force


@wp.func
def compute_gathered_stiffness(j: int, lane: int, lanes: int, rest: wp.array(dtype=wp.vec3),
                               p: wp.array(dtype=wp.vec3), volume: wp.array(dtype=float),
                               ks: float, own_force: wp.array(dtype=wp.vec3),
                               stress_change: wp.array(dtype=wp.mat33),
                               gradient_change: wp.array(dtype=wp.mat33),
                               cell_change_d: wp.array(dtype=wp.mat33),
                               cell_change_o: wp.array(dtype=wp.mat33),
                               rev_base: wp.array(dtype=wp.int32),
                               rev_degree: wp.array(dtype=wp.int32), stride: int,
                               rev_owner: wp.array(dtype=wp.int32),
                               rev_d: wp.array(dtype=wp.vec3), rev_hd: wp.array(dtype=wp.vec3),
                               rev_ho: wp.array(dtype=wp.vec3), rev_c: wp.array(dtype=float)):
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
                                            gradient_change, cell_change_d, cell_change_o,
                                            rev_owner, rev_d, rev_hd, rev_ho, rev_c) + \
            compute_received_stiffness(s + step, pj, xj, rest, p, volume, ks, stress_change,
                                       gradient_change, cell_change_d, cell_change_o,
                                       rev_owner, rev_d, rev_hd, rev_ho, rev_c)
        s += 2 * step
    if n % 2 == 1:
        force -= compute_received_stiffness(s, pj, xj, rest, p, volume, ks, stress_change,
                                            gradient_change, cell_change_d, cell_change_o,
                                            rev_owner, rev_d, rev_hd, rev_ho, rev_c)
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


@wp.func
def compute_lane_sum(z: wp.array(dtype=wp.vec3), j: int, lanes: int, padded: int):
    """(A x)_j from the lanes of ``apply_implicit_matrix``."""
    s = z[j]
    for lane in range(1, lanes):
        s += z[lane * padded + j]
    return s


@wp.kernel
def apply_implicit_matrix(x: wp.array(dtype=wp.vec3), rest: wp.array(dtype=wp.vec3),
                          mass: wp.array(dtype=float), fixed: wp.array(dtype=wp.int32),
                          volume: wp.array(dtype=float), ks: float,
                          own_force: wp.array(dtype=wp.vec3),
                          stress_change: wp.array(dtype=wp.mat33),
                          gradient_change: wp.array(dtype=wp.mat33),
                          cell_change_d: wp.array(dtype=wp.mat33),
                          cell_change_o: wp.array(dtype=wp.mat33),
                          rev_base: wp.array(dtype=wp.int32),
                          rev_degree: wp.array(dtype=wp.int32), stride: int,
                          rev_owner: wp.array(dtype=wp.int32), rev_d: wp.array(dtype=wp.vec3),
                          rev_hd: wp.array(dtype=wp.vec3), rev_ho: wp.array(dtype=wp.vec3),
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
                stress_change, gradient_change, cell_change_d, cell_change_o, rev_base,
                rev_degree, stride, rev_owner, rev_d, rev_hd, rev_ho, rev_c)
        z[t] = zj
        part = wp.float64(wp.dot(x[j], zj))
    if dot_slot >= 0:
        accumulate_in_block(part, scalars, dot_slot)


@wp.kernel
def sum_lanes(z: wp.array(dtype=wp.vec3), lanes: int, padded: int,
              out: wp.array(dtype=wp.vec3)):
    """out = A x from the lanes of ``apply_implicit_matrix``."""
    j = wp.tid()
    out[j] = compute_lane_sum(z, j, lanes, padded)


@wp.kernel
def compute_implicit_rhs(v: wp.array(dtype=wp.vec3), rest: wp.array(dtype=wp.vec3),
                         mass: wp.array(dtype=float), fixed: wp.array(dtype=wp.int32),
                         volume: wp.array(dtype=float), ks: float,
                         own_force: wp.array(dtype=wp.vec3),
                         pair_force: wp.array(dtype=wp.vec3), own_kv: wp.array(dtype=wp.vec3),
                         stress_kv: wp.array(dtype=wp.mat33),
                         gradient_kv: wp.array(dtype=wp.mat33),
                         cell_kv_d: wp.array(dtype=wp.mat33),
                         cell_kv_o: wp.array(dtype=wp.mat33),
                         rev_base: wp.array(dtype=wp.int32),
                         rev_degree: wp.array(dtype=wp.int32), stride: int,
                         rev_edge: wp.array(dtype=wp.int32),
                         rev_owner: wp.array(dtype=wp.int32), rev_d: wp.array(dtype=wp.vec3),
                         rev_hd: wp.array(dtype=wp.vec3), rev_ho: wp.array(dtype=wp.vec3),
                         rev_c: wp.array(dtype=float), gravity: wp.vec3, damping: float,
                         dt: float, rhs: wp.array(dtype=wp.vec3)):
    """b = dt (f + M g - c M v) - dt^2 K v [N s]: backward Euler's
    (M (1 + c dt) + dt^2 K) dv = b linearised at the step's start (``own_kv``,
    ``stress_kv``, ``gradient_kv``, ``cell_kv_d``, ``cell_kv_o``: ``apply_phyxel_stiffness``
    of v); 0 for fixed phyxels."""
    j = wp.tid()
    if fixed[j] != 0:
        rhs[j] = wp.vec3(0.0)
        return
    m = mass[j]
    f = compute_gathered_force(j, own_force, pair_force, rev_base, rev_degree, stride, rev_edge)
    kv = compute_gathered_stiffness(j, 0, 1, rest, v, volume, ks, own_kv, stress_kv,
                                    gradient_kv, cell_kv_d, cell_kv_o, rev_base, rev_degree,
                                    stride, rev_owner, rev_d, rev_hd, rev_ho, rev_c)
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


@wp.func
def compute_cell_block(hd: wp.vec3, ho: wp.vec3, f: wp.mat33, lam: float, mu: float):
    """The 3 x 3 stiffness [Pa / m^2] (times the row's volume: [N/m]) that a row's cell term
    gives the phyxel whose coefficients in its G_d, G_o are ``hd``, ``ho`` [1/m], with F
    frozen (``compute_cell_change``): its coefficients in the three dF_b are the rows g_b of
    the symmetric H = [[hd.x, ho.x, ho.z], [ho.x, hd.y, ho.y], [ho.z, ho.y, hd.z]], each
    giving mu |g_b|^2 F F^T + (lam + mu) (F g_b)(F g_b)^T (``compute_block_stiffness``
    without stress or volume term); summed, mu |H|^2 F F^T + (lam + mu) (F H)(F H)^T."""
    h = wp.mat33(hd[0], ho[0], ho[2], ho[0], hd[1], ho[1], ho[2], ho[1], hd[2])
    fh = f * h
    return (mu * wp.ddot(h, h)) * (f * wp.transpose(f)) + (lam + mu) * (fh * wp.transpose(fh))


@wp.kernel
def compute_implicit_block_inverse(rest: wp.array(dtype=wp.vec3), mass: wp.array(dtype=float),
                                   fixed: wp.array(dtype=wp.int32),
                                   base: wp.array(dtype=wp.int32),
                                   degree: wp.array(dtype=wp.int32), stride: int,
                                   c: wp.array(dtype=float), d_sum: wp.array(dtype=wp.vec3),
                                   hd_sum: wp.array(dtype=wp.vec3),
                                   ho_sum: wp.array(dtype=wp.vec3),
                                   c_moment: wp.array(dtype=wp.mat33),
                                   c_sum: wp.array(dtype=wp.vec3),
                                   rev_base: wp.array(dtype=wp.int32),
                                   rev_degree: wp.array(dtype=wp.int32),
                                   rev_owner: wp.array(dtype=wp.int32),
                                   rev_d: wp.array(dtype=wp.vec3), rev_hd: wp.array(dtype=wp.vec3),
                                   rev_ho: wp.array(dtype=wp.vec3), rev_c: wp.array(dtype=float),
                                   volume: wp.array(dtype=float), lam_stvk: float, mu: float,
                                   kv: float, ks: float, deformation: wp.array(dtype=wp.mat33),
                                   stress: wp.array(dtype=wp.mat33),
                                   cofactor: wp.array(dtype=wp.mat33), mass_scale: float,
                                   dt2: float, inverse: wp.array(dtype=wp.mat33)):
    """Block-Jacobi preconditioner of the implicit matrix: the inverse [1/kg] of
    A_jj = mass_scale m_j I + dt2 K_jj, K_jj the exact 3 x 3 diagonal block of the
    stiffness ``apply_phyxel_stiffness`` applies [N/m]: phyxel j's own row (its coefficient
    -d_sum) and every row listing it (``compute_block_stiffness``, and the cell term's
    ``compute_cell_block``), and the stabilisation's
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
    lam = lam_stvk + kv
    k = volume[j] * (compute_block_stiffness(g, deformation[j], stress[j], cofactor[j],
                                             lam_stvk, mu, kv)
                     + compute_cell_block(-hd_sum[j], -ho_sum[j], deformation[j], lam, mu))
    held = volume[j] * (total - 2.0 * wp.dot(g, c_sum[j]) + wp.dot(g, c_moment[j] * g))
    xj = rest[j]
    for slot in range(rev_degree[j]):
        s = rev_base[j] + slot * stride
        i = rev_owner[s]
        g = rev_d[s]
        k += volume[i] * (compute_block_stiffness(g, deformation[i], stress[i], cofactor[i],
                                                  lam_stvk, mu, kv)
                          + compute_cell_block(rev_hd[s], rev_ho[s], deformation[i], lam, mu))
        held += volume[i] * (rev_c[s] * (1.0 - 2.0 * wp.dot(g, xj - rest[i]))
                             + wp.dot(g, c_moment[i] * g))
    a = (mass_scale * mass[j] + dt2 * ks * held) * wp.identity(n=3, dtype=float) + dt2 * k
    inverse[j] = wp.inverse(a)


@wp.kernel
def predict_tool_contact(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                         pressing: wp.array(dtype=wp.int32), fixed: wp.array(dtype=wp.int32),
                         dt: float, tool: wp.array(dtype=ToolCapsule), alpha: float,
                         margin: float, normal: wp.array(dtype=wp.vec3),
                         dv: wp.array(dtype=wp.vec3)):
    """The phyxels that coasting (x + dt v) would take into the tool's capsule ``tool[0]``
    (blended at ``alpha``), and those that pressed on it last step and would stay within
    ``margin`` [m] of it, leave the step on its surface: their velocity change along the
    capsule's outward ``normal`` is prescribed (``dv`` = that change, the start of CG) and
    CG solves for the rest; ``normal`` = 0 and ``dv`` = 0 elsewhere. (A phyxel left to
    the after-step projection instead would push with the force a damped step gives it,
    far below its own.)"""
    j = wp.tid()
    normal[j] = wp.vec3(0.0)
    dv[j] = wp.vec3(0.0)
    capsule = tool[0]
    tool_radius = capsule.radius
    if tool_radius <= 0.0 or fixed[j] != 0:
        return
    c, dist, n = compute_capsule_normal(x[j] + dt * v[j], capsule, alpha)
    reach = tool_radius
    if pressing[j] != 0:
        reach += margin
    if dist < reach:
        normal[j] = n
        dv[j] = ((tool_radius - dist) / dt) * n


@wp.kernel
def advance_implicit_phyxels(x_in: wp.array(dtype=wp.vec3), v_in: wp.array(dtype=wp.vec3),
                             dv: wp.array(dtype=wp.vec3), normal: wp.array(dtype=wp.vec3),
                             reaction: wp.array(dtype=wp.vec3), mass: wp.array(dtype=float),
                             fixed: wp.array(dtype=wp.int32), dt: float, speed_limit: float,
                             tool: wp.array(dtype=ToolCapsule), alpha: float,
                             x_out: wp.array(dtype=wp.vec3), v_out: wp.array(dtype=wp.vec3),
                             pressing: wp.array(dtype=wp.int32),
                             wrench: wp.array(dtype=wp.vec3),
                             counters: wp.array(dtype=wp.int32)):
    """v' = v + dv, x' = x + dt v', with the speed clamp of the explicit substep. A
    phyxel that CG held on the tool (``normal`` not 0) passes its ``reaction`` [N s], the
    tissue's impulse on the tool, to the wrench, and stays ``pressing`` while that pushes
    the tool (against the normal); one that the step took into the tool's capsule
    ``tool[0]`` unforeseen is moved out onto its surface (``compute_tool_contact``), and is
    pressing from then on."""
    j = wp.tid()
    pressing[j] = 0
    if fixed[j] != 0:
        x_out[j] = x_in[j]
        v_out[j] = wp.vec3(0.0)
        return
    v = compute_speed_clamp(v_in[j] + dv[j], speed_limit, counters)
    p = x_in[j] + dt * v
    n = normal[j]
    capsule = tool[0]
    if wp.dot(n, n) > 0.0:
        impulse = reaction[j]
        wp.atomic_add(wrench, 0, impulse)
        wp.atomic_add(wrench, 1, wp.cross(p - wp.lerp(capsule.origin_start,
                                                      capsule.origin_end, alpha), impulse))
        wp.atomic_add(counters, 2, 1)
        if wp.dot(impulse, n) < 0.0:
            pressing[j] = 1
    elif capsule.radius > 0.0:
        q, v = compute_tool_contact(p, v, mass[j], dt, capsule, capsule.radius, alpha,
                                    wrench, counters)
        if wp.length(q - p) > 0.0:
            pressing[j] = 1
        p = q
    x_out[j] = p
    v_out[j] = v


@wp.kernel
def prescribe_contact_probe(normal: wp.array(dtype=wp.vec3), direction: wp.vec3, speed: float,
                            rhs: wp.array(dtype=wp.vec3), dv: wp.array(dtype=wp.vec3)):
    """The system of a probe of the contact's stiffness: no load (``rhs`` = 0) and each
    phyxel held on the tool (``normal`` not 0) moved along its normal as the tool moving at
    ``speed`` [m/s] along ``direction`` (unit) would move it; ``dv`` [m/s] 0 elsewhere (CG's
    start, which it keeps along the normals)."""
    j = wp.tid()
    n = normal[j]
    rhs[j] = wp.vec3(0.0)
    dv[j] = (speed * wp.dot(n, direction)) * n


@wp.kernel
def sum_vectors(values: wp.array(dtype=wp.vec3), total: wp.array(dtype=wp.vec3)):
    """total[0] += the sum of ``values`` (the contact normals or the tool's reactions,
    0 off contact)."""
    j = wp.tid()
    wp.atomic_add(total, 0, values[j])
