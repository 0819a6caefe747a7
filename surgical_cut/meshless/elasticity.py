"""Warp kernels of the meshless body's elastic energy and its forces, after Müller et al.
2004: what both integrators integrate (launched by ``solver_base.SolverBase``).

Forward-only kernels (no adjoints): they mutate locals in loops.

Conventions (with ``mls_kernels.py``'s for the rows, the fit and ``D_i``, ``F_i``):

- energy of a phyxel ``vol_i * psi(F_i)`` with psi the St. Venant-Kirchhoff density of
  (``lam - kv``, ``mu``) plus Müller's volume term ``kv/2 (det F - 1)^2``: at small strain this
  is linear elasticity with (``lam``, ``mu``) exactly; the volume term keeps an inverted phyxel
  from resting (StVK alone has zero energy at a reflection);
- plus the cell term ``vol_i sum_b psi2(dE_b)``, psi2(e) = mu e:e + lam/2 tr(e)^2 with the
  whole ``lam``, ``dE_b = sym(F^T dF_b)`` from the scaled gradients ``dF_b = r_i dF/dx_b``
  of ``mls_kernels.py`` (b = x, y, z): the second-order term of the strain energy over the
  phyxel's cell, whose strain varies across it (a one-point, nodal, quadrature misses it:
  a beam bent over n phyxels across its height keeps (1 - 1/n^2) of its bending energy).
  It is the naturally stabilised nodal integration of Hillman & Chen 2016, with the fit's
  own second derivatives for the strain gradient; at small strain it makes the energy of a
  quadratic displacement field exact on every cell. Plastic strain does not enter it;
- plus, in the rows of linear fits (no second derivatives, no cell term), a stabilisation
  energy ``vol_i ks/2 sum_j c_ij |e_ij|^2`` with ``e_ij = u_j - u_i - D_i x_ij``, the part
  of the neighbours' motion an affine map misses, and ``c_ij = w_ij / tr(A_i)`` (0 in a
  quadratic fit's row): without it or the cell term, the zero-energy modes of nodal
  integration (a phyxel whose own displacement does not enter its gradient when
  ``sum_j d_ij = 0``) go unresisted. It vanishes for affine (and rigid) motion;
- forces are the exact gradient of that energy: with ``G_i = ks sum_j c_ij e_ij x_ij^T``,
  ``Q_i = vol_i (P_i + sum_b dF_b T_b - G_i)`` (``P = dpsi/dF``, first Piola-Kirchhoff
  stress, ``T_b = dpsi2/de`` at dE_b) and the cell term's derivatives ``R_d``, ``R_o`` by
  the G_d, G_o of ``mls_kernels.py`` (``compute_cell_terms``), ``f_j -= Q_i d_ij + vol_i
  (R_d hd_ij + R_o ho_ij) + vol_i ks c_ij e_ij`` for each neighbour and ``f_i`` gets the
  same with the row's sums, the other sign. They sum to zero and conserve energy under
  symplectic Euler.
"""

from __future__ import annotations

import warp as wp

from .mls_kernels import compute_displacement_gradient

wp.set_module_options({"enable_backward": False})


@wp.func
def compute_cofactor(f: wp.mat33):
    """d det(F) / dF: columns f1 x f2 style, [m^0], mat33."""
    c0 = wp.vec3(f[0, 0], f[1, 0], f[2, 0])
    c1 = wp.vec3(f[0, 1], f[1, 1], f[2, 1])
    c2 = wp.vec3(f[0, 2], f[1, 2], f[2, 2])
    return wp.matrix_from_cols(wp.cross(c1, c2), wp.cross(c2, c0), wp.cross(c0, c1))


@wp.func
def compute_cell_stress(f: wp.mat33, df: wp.mat33, lam: float, mu: float):
    """T = dpsi2/de [Pa] at e = sym(F^T dF_b) (the module docstring) and psi2(e) [Pa]."""
    m = wp.transpose(f) * df
    e = 0.5 * (m + wp.transpose(m))
    tr = wp.trace(e)
    t = (2.0 * mu) * e + (lam * tr) * wp.identity(n=3, dtype=float)
    return t, mu * wp.ddot(e, e) + 0.5 * lam * tr * tr


@wp.func
def compute_cell_gradients(gd: wp.mat33, go: wp.mat33):
    """The scaled gradients dF_x, dF_y, dF_z [-] of a row's G_d, G_o (``mls_kernels.py``)."""
    cd = wp.transpose(gd)  # row c: column c of G_d, r u_cc of each component
    co = wp.transpose(go)  # rows: r u_xy, r u_yz, r u_zx
    return (wp.matrix_from_cols(cd[0], co[0], co[2]), wp.matrix_from_cols(co[0], cd[1], co[1]),
            wp.matrix_from_cols(co[2], co[1], cd[2]))


@wp.func
def compute_cell_forces(f: wp.mat33, tx: wp.mat33, ty: wp.mat33, tz: wp.mat33):
    """R_d, R_o [Pa]: the derivatives of the cell term by G_d and G_o, from its derivatives
    F T_b by dF_b."""
    yx = wp.transpose(f * tx)  # rows: columns of F T_x
    yy = wp.transpose(f * ty)
    yz = wp.transpose(f * tz)
    return (wp.matrix_from_cols(yx[0], yy[1], yz[2]),
            wp.matrix_from_cols(yx[1] + yy[0], yy[2] + yz[1], yz[0] + yx[2]))


@wp.func
def compute_cell_terms(f: wp.mat33, gd: wp.mat33, go: wp.mat33, lam: float, mu: float):
    """The cell term of the module docstring per unit volume, from F and the row's G_d, G_o
    [-]: its energy density [Pa], its derivative by F, sum_b dF_b T_b [Pa], and its
    derivatives R_d, R_o [Pa] by G_d and G_o (the matrices that the row's hd_ij, ho_ij turn
    into forces)."""
    fx, fy, fz = compute_cell_gradients(gd, go)
    tx, ex = compute_cell_stress(f, fx, lam, mu)
    ty, ey = compute_cell_stress(f, fy, lam, mu)
    tz, ez = compute_cell_stress(f, fz, lam, mu)
    rd, ro = compute_cell_forces(f, tx, ty, tz)
    return ex + ey + ez, fx * tx + fy * ty + fz * tz, rd, ro


@wp.func
def compute_cell_change(f: wp.mat33, dgd: wp.mat33, dgo: wp.mat33, lam: float, mu: float):
    """The Gauss-Newton change of ``compute_cell_terms``'s R_d, R_o [Pa] along a change dG_d,
    dG_o [-], F frozen: dT_b = C sym(F^T d dF_b) (the terms of T_b and of dF_b by F left out,
    as the main tangent leaves out the stress's negative part: symmetric, positive
    semi-definite, exact at rest)."""
    dx, dy, dz = compute_cell_gradients(dgd, dgo)
    tx, _ = compute_cell_stress(f, dx, lam, mu)
    ty, _ = compute_cell_stress(f, dy, lam, mu)
    tz, _ = compute_cell_stress(f, dz, lam, mu)
    return compute_cell_forces(f, tx, ty, tz)


@wp.kernel
def compute_phyxel_forces(rest: wp.array(dtype=wp.vec3), x: wp.array(dtype=wp.vec3),
                          base: wp.array(dtype=wp.int32),
                          degree: wp.array(dtype=wp.int32), stride: int,
                          neighbours: wp.array(dtype=wp.int32), d: wp.array(dtype=wp.vec3),
                          d_sum: wp.array(dtype=wp.vec3), hd: wp.array(dtype=wp.vec3),
                          hd_sum: wp.array(dtype=wp.vec3), ho: wp.array(dtype=wp.vec3),
                          ho_sum: wp.array(dtype=wp.vec3), c: wp.array(dtype=float),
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
    stabilised = wp.trace(c_moment[i]) > 0.0  # a linear fit's row (``compute_mls_matrices``)
    # one pass for D, the cell term's G_d, G_o and the sums the stabilisation needs (see the
    # module docstring): G = ks (B - D C), B = sum c du x^T, C = sum c x x^T;
    # sum c e = sum c du - D sum c x
    grad = wp.mat33(0.0)
    gd = wp.mat33(0.0)
    go = wp.mat33(0.0)
    moment = wp.mat33(0.0)
    moved = wp.vec3(0.0)
    for slot in range(degree[i]):
        k = base[i] + slot * stride
        nb = neighbours[k]
        du = x[nb] - rest[nb] - ui
        grad += wp.outer(du, d[k])
        gd += wp.outer(du, hd[k])
        go += wp.outer(du, ho[k])
        if stabilised:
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
    cell, by_f, rd, ro = compute_cell_terms(f, gd, go, lam_stvk + kv, mu)
    vol = volume[i]
    sv = vol * (f * s + (kv * (j - 1.0)) * compute_cofactor(f) + by_f)
    if j <= 0.0:
        wp.atomic_add(counters, 0, 1)
    rd *= vol
    ro *= vol
    ksv = ks * vol
    own = rd * hd_sum[i] + ro * ho_sum[i]
    if stabilised:
        sv -= ksv * (moment - grad * c_moment[i])
        own += ksv * (moved - grad * c_sum[i])
    own_force[i] = sv * d_sum[i] + own
    for slot in range(degree[i]):
        k = base[i] + slot * stride
        pair = sv * d[k] + rd * hd[k] + ro * ho[k]
        if stabilised:
            nb = neighbours[k]
            pair += (ksv * c[k]) * (x[nb] - rest[nb] - ui - grad * (rest[nb] - rest[i]))
        pair_force[k] = pair


@wp.kernel
def compute_strain_energy(rest: wp.array(dtype=wp.vec3), x: wp.array(dtype=wp.vec3),
                          base: wp.array(dtype=wp.int32),
                          degree: wp.array(dtype=wp.int32), stride: int,
                          neighbours: wp.array(dtype=wp.int32), d: wp.array(dtype=wp.vec3),
                          hd: wp.array(dtype=wp.vec3), ho: wp.array(dtype=wp.vec3),
                          c: wp.array(dtype=float), volume: wp.array(dtype=float),
                          lam_stvk: float, mu: float, kv: float, ks: float,
                          energy: wp.array(dtype=float)):
    """energy[i] = vol_i (psi(F_i) + sum_b psi2(dE_b) + ks/2 sum_j c_ij |e_ij|^2) [J]
    (plastic strain ignored)."""
    i = wp.tid()
    grad = compute_displacement_gradient(i, rest, x, base, degree, stride, neighbours, d)
    gd = compute_displacement_gradient(i, rest, x, base, degree, stride, neighbours, hd)
    go = compute_displacement_gradient(i, rest, x, base, degree, stride, neighbours, ho)
    f = wp.identity(n=3, dtype=float) + grad
    cell, by_f, rd, ro = compute_cell_terms(f, gd, go, lam_stvk + kv, mu)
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
                             + cell + 0.5 * ks * stab)
