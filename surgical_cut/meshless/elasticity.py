"""Warp kernels of the meshless body's elastic energy and its forces, after Müller et al.
2004: what both integrators integrate (launched by ``solver_base.SolverBase``).

Forward-only kernels (no adjoints): they mutate locals in loops.

Conventions (with ``mls_kernels.py``'s for the rows, the fit and ``D_i``, ``F_i``):

- energy of a phyxel ``vol_i * psi(F_i)`` with psi the St. Venant-Kirchhoff density of
  (``lam - kv``, ``mu``) plus Müller's volume term ``kv/2 (det F - 1)^2``: at small strain this
  is linear elasticity with (``lam``, ``mu``) exactly; the volume term keeps an inverted phyxel
  from resting (StVK alone has zero energy at a reflection);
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

from .mls_kernels import compute_displacement_gradient

wp.set_module_options({"enable_backward": False})


@wp.func
def compute_cofactor(f: wp.mat33):
    """d det(F) / dF: columns f1 x f2 style, [m^0], mat33."""
    c0 = wp.vec3(f[0, 0], f[1, 0], f[2, 0])
    c1 = wp.vec3(f[0, 1], f[1, 1], f[2, 1])
    c2 = wp.vec3(f[0, 2], f[1, 2], f[2, 2])
    return wp.matrix_from_cols(wp.cross(c1, c2), wp.cross(c2, c0), wp.cross(c0, c1))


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
