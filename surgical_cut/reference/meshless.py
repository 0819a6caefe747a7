"""Plain-numpy oracles of the meshless kernels (``surgical_cut/meshless/``), in float64, for
tests and benches only. Same conventions as the docstrings of ``mls_kernels.py`` and
``elasticity.py``."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["MlsFit", "support_radii", "neighbour_rows", "kernel_weight", "mls_vectors",
           "stabilisation_weights", "displacement_gradients", "curvature_gradients",
           "stress_volume", "strain_energy", "elastic_forces",
           "tangent_stiffness_action", "integrate", "implicit_step", "node_displacements"]


class MlsFit(NamedTuple):
    """The fit's weights per row: gradient ``d`` (K_i, 3) [1/m], the scaled second-derivative
    weights ``hd`` and ``ho`` (K_i, 3) [1/m] (``mls_kernels.py``), and each phyxel's basis
    (N,): 0 quadratic fit, 1 linear fit (eq. 4), 2 linear with A_i's pseudo-inverse."""

    d: list
    hd: list
    ho: list
    basis: np.ndarray


def support_radii(points: np.ndarray, queries: np.ndarray, k_min: int, r_max: float,
                  scale: float, self_query: bool) -> np.ndarray:
    """``scale`` x the distance of each query's ``k_min``-th nearest point (capped at r_max)."""
    dist = np.linalg.norm(queries[:, None, :] - points[None, :, :], axis=2)
    if self_query:
        np.fill_diagonal(dist, np.inf)
    kth = np.sort(dist, axis=1)[:, k_min - 1] if dist.shape[1] >= k_min else np.full(
        len(queries), np.inf)
    return scale * np.minimum(kth, r_max)


def neighbour_rows(points: np.ndarray, queries: np.ndarray, radii: np.ndarray,
                   self_query: bool) -> list[np.ndarray]:
    """Sorted indices of the points strictly within each query's radius."""
    dist = np.linalg.norm(queries[:, None, :] - points[None, :, :], axis=2)
    if self_query:
        np.fill_diagonal(dist, np.inf)
    return [np.flatnonzero(row < r) for row, r in zip(dist, radii)]


def kernel_weight(r: np.ndarray, h: np.ndarray) -> np.ndarray:
    """(1 - r^2/h^2)^3 on [0, h), else 0."""
    q = np.clip(1.0 - (r / h) ** 2, 0.0, None)
    return np.where(r < h, q ** 3, 0.0)


def _quadratic_basis(xij: np.ndarray, h: float) -> np.ndarray:
    p = xij / h
    return np.column_stack([p, p ** 2, p[:, 0] * p[:, 1], p[:, 1] * p[:, 2], p[:, 2] * p[:, 0]])


def mls_vectors(rest: np.ndarray, radii: np.ndarray, rows: list[np.ndarray],
                volume: np.ndarray, pair_weights: list[np.ndarray] | None = None,
                rank_tolerance: float = 1e-3, anchors: np.ndarray | None = None,
                fixed: np.ndarray | None = None) -> MlsFit:
    """The fit of each row: the quadratic least-squares fit of u_j - u_i at the neighbours'
    positions (``anchors`` in the rows of phyxels not ``fixed``), or the linear one of
    eq. 4 where the quadratic one is singular; second-derivative weights scaled by the
    cell's radius of gyration vol^(1/3) / sqrt(12) (zero for a linear fit)."""
    anchors = rest if anchors is None else anchors
    fixed = np.zeros(len(rest), bool) if fixed is None else np.asarray(fixed, bool)
    d_out, hd_out, ho_out, basis = [], [], [], np.zeros(len(rest), int)
    for i, row in enumerate(rows):
        xij = (rest[row] if fixed[i] else anchors[row]) - rest[i]
        w = kernel_weight(np.linalg.norm(xij, axis=1), radii[i])
        if pair_weights is not None:
            w = w * pair_weights[i]
        q = _quadratic_basis(xij, radii[i])
        m = (w[:, None, None] * q[:, :, None] * q[:, None, :]).sum(axis=0)
        top = m.diagonal().max() if len(row) else 0.0
        lam_m = np.linalg.eigvalsh(m) if len(row) else np.zeros(1)
        if top > 0 and lam_m.min() > rank_tolerance ** 2 * top:
            coef = np.linalg.solve(m, (q * w[:, None]).T)  # (9, K)
            gyration = np.cbrt(volume[i]) / np.sqrt(12.0) / radii[i] ** 2
            d_out.append(coef[:3].T / radii[i])
            hd_out.append(2.0 * gyration * coef[3:6].T)
            ho_out.append(gyration * coef[6:9].T)
            continue
        a = (w[:, None, None] * xij[:, :, None] * xij[:, None, :]).sum(axis=0)
        lam, vec = np.linalg.eigh(a)
        keep = lam > rank_tolerance * max(lam.max(), 0.0) if len(row) else np.zeros(3, bool)
        basis[i] = 1 if keep.all() else 2
        inv = (vec[:, keep] / lam[keep]) @ vec[:, keep].T
        d_out.append((xij @ inv.T) * w[:, None])
        hd_out.append(np.zeros((len(row), 3)))
        ho_out.append(np.zeros((len(row), 3)))
    return MlsFit(d_out, hd_out, ho_out, basis)


def stabilisation_weights(rest, radii, rows, basis, pair_weights=None) -> list[np.ndarray]:
    """c_ij = w_ij / tr(A_i) per row of a linear fit (``basis`` (N,) not 0), 0 in a
    quadratic fit's row."""
    out = []
    for i, row in enumerate(rows):
        if basis[i] == 0:
            out.append(np.zeros(len(row)))
            continue
        xij = rest[row] - rest[i]
        w = kernel_weight(np.linalg.norm(xij, axis=1), radii[i])
        if pair_weights is not None:
            w = w * pair_weights[i]
        tr = (w * (xij ** 2).sum(axis=1)).sum()
        out.append(w / tr if tr > 0 else np.zeros_like(w))
    return out


def displacement_gradients(rest, x, rows, d) -> np.ndarray:
    """D_i = sum_j (u_j - u_i) d_ij^T, (N, 3, 3)."""
    u = x - rest
    return np.array([(u[row] - u[i]).T @ d[i] if len(row) else np.zeros((3, 3))
                     for i, row in enumerate(rows)])


def curvature_gradients(rest, x, rows, hd, ho) -> np.ndarray:
    """The scaled gradients of F along each axis, (N, 3, 3, 3): [i, b] = r_i dF_i/dx_b
    (r_i the cell's radius of gyration), from G_d = sum_j (u_j - u_i) hd_ij^T and
    G_o = sum_j (u_j - u_i) ho_ij^T: column c of [i, b] is r d^2 u / dx_b dx_c."""
    u = x - rest
    out = np.zeros((len(rows), 3, 3, 3))
    for i, row in enumerate(rows):
        if not len(row):
            continue
        gd, go = (u[row] - u[i]).T @ hd[i], (u[row] - u[i]).T @ ho[i]
        out[i, 0] = np.column_stack([gd[:, 0], go[:, 0], go[:, 2]])
        out[i, 1] = np.column_stack([go[:, 0], gd[:, 1], go[:, 1]])
        out[i, 2] = np.column_stack([go[:, 2], go[:, 1], gd[:, 2]])
    return out


def _cell_stress(f, df, lam: float, mu: float):
    """T_b = C sym(F^T dF_b) [Pa] (N, 3, 3, 3) and psi2 of each (N, 3), for ``f`` (N, 3, 3)
    and ``df`` (N, 3, 3, 3)."""
    e = np.einsum("nac,nbad->nbcd", f, df)
    e = 0.5 * (e + e.transpose(0, 1, 3, 2))
    tr = np.trace(e, axis1=2, axis2=3)
    return (2 * mu * e + lam * tr[:, :, None, None] * np.eye(3),
            mu * (e * e).sum(axis=(2, 3)) + 0.5 * lam * tr ** 2)


def _cell_derivatives(f, df, t):
    """The cell term's derivatives [Pa] by F (sum_b dF_b T_b) and by G_d, G_o (R_d, R_o)."""
    by_f = np.einsum("nbac,nbcd->nad", df, t)
    y = np.einsum("nac,nbcd->nbad", f, t)  # dpsi2/d(dF_b) = F T_b
    r_d = np.stack([y[:, 0, :, 0], y[:, 1, :, 1], y[:, 2, :, 2]], axis=2)
    r_o = np.stack([y[:, 0, :, 1] + y[:, 1, :, 0], y[:, 1, :, 2] + y[:, 2, :, 1],
                    y[:, 2, :, 0] + y[:, 0, :, 2]], axis=2)
    return by_f, r_d, r_o


def _curvature_terms(f, df, lam: float, mu: float):
    """The cell's second-order energy density sum_b psi2(dE_b) [Pa] (N,), with
    dE_b = sym(F^T dF_b) and psi2(e) = mu e:e + lam/2 tr(e)^2, and its derivatives
    (``_cell_derivatives``)."""
    t, psi2 = _cell_stress(f, df, lam, mu)
    return (psi2.sum(axis=1),) + _cell_derivatives(f, df, t)


def _first_piola(f: np.ndarray, lam_stvk: float, mu: float, kv: float) -> np.ndarray:
    e = 0.5 * (f.transpose(0, 2, 1) @ f - np.eye(3))
    s = lam_stvk * np.trace(e, axis1=1, axis2=2)[:, None, None] * np.eye(3) + 2 * mu * e
    j = np.linalg.det(f)
    c = np.stack([np.cross(f[:, :, 1], f[:, :, 2]), np.cross(f[:, :, 2], f[:, :, 0]),
                  np.cross(f[:, :, 0], f[:, :, 1])], axis=2)
    return f @ s + (kv * (j - 1.0))[:, None, None] * c


def stress_volume(grad: np.ndarray, volume: np.ndarray, lam_stvk: float, mu: float,
                  kv: float) -> np.ndarray:
    """vol_i P(I + D_i) [N m], (N, 3, 3) (elastic material, no cell term)."""
    return volume[:, None, None] * _first_piola(np.eye(3) + grad, lam_stvk, mu, kv)


def _misses(rest, x, rows, grad):
    u = x - rest
    return [u[row] - u[i] - (rest[row] - rest[i]) @ grad[i].T for i, row in enumerate(rows)]


def strain_energy(rest, x, rows, d, hd, ho, c, volume, lam_stvk: float, mu: float,
                  kv: float, ks: float) -> float:
    """sum_i vol_i (psi(F_i) + sum_b psi2(dE_ib) + ks/2 sum_j c_ij |e_ij|^2) [J]."""
    grad = displacement_gradients(rest, x, rows, d)
    f = np.eye(3) + grad
    e = 0.5 * (f.transpose(0, 2, 1) @ f - np.eye(3))
    tr = np.trace(e, axis1=1, axis2=2)
    j = np.linalg.det(f) - 1.0
    cell, _, _, _ = _curvature_terms(f, curvature_gradients(rest, x, rows, hd, ho),
                                     lam_stvk + kv, mu)
    stab = np.array([(ci * (mi ** 2).sum(axis=1)).sum()
                     for ci, mi in zip(c, _misses(rest, x, rows, grad))])
    return float((volume * (0.5 * lam_stvk * tr ** 2 + mu * (e * e).sum(axis=(1, 2))
                            + 0.5 * kv * j ** 2 + cell + 0.5 * ks * stab)).sum())


def elastic_forces(rest, x, rows, d, hd, ho, c, volume, lam_stvk: float, mu: float,
                   kv: float, ks: float) -> np.ndarray:
    """-dE/dx of ``strain_energy`` [N], (N, 3)."""
    grad = displacement_gradients(rest, x, rows, d)
    f = np.eye(3) + grad
    _, by_f, r_d, r_o = _curvature_terms(f, curvature_gradients(rest, x, rows, hd, ho),
                                         lam_stvk + kv, mu)
    vol = volume[:, None, None]
    sv = stress_volume(grad, volume, lam_stvk, mu, kv) + vol * by_f
    return _assemble(rest, rows, d, hd, ho, c, volume, ks, sv, vol * r_d, vol * r_o,
                     _misses(rest, x, rows, grad))


def _assemble(rest, rows, d, hd, ho, c, volume, ks, sv, rd, ro, misses) -> np.ndarray:
    """Forces [N] (N, 3) of the stresses ``sv`` (vol dpsi/dF, (N, 3, 3)), the cell term's
    ``rd``, ``ro`` (vol R_d, vol R_o) and the stabilisation's ``misses`` (e_ij per row)."""
    f = np.zeros((len(rows), 3))
    for i, (row, miss) in enumerate(zip(rows, misses)):
        if not len(row):
            continue
        stab = ks * volume[i] * c[i][:, None] * miss
        q = sv[i] - stab.T @ (rest[row] - rest[i])
        f[i] += (q @ d[i].sum(axis=0) + stab.sum(axis=0) + rd[i] @ hd[i].sum(axis=0)
                 + ro[i] @ ho[i].sum(axis=0))
        np.add.at(f, row, -(d[i] @ q.T) - stab - hd[i] @ rd[i].T - ho[i] @ ro[i].T)
    return f


def tangent_stiffness_action(rest, x, rows, d, hd, ho, c, volume, lam_stvk: float,
                             mu: float, kv: float, ks: float, p: np.ndarray) -> np.ndarray:
    """K p [N] (N, 3): the implicit solver's Gauss-Newton tangent of ``elastic_forces`` at
    ``x`` (the stress's negative eigenvalues and the volume term's (det F - 1) d cof F
    dropped; of the cell term only dT_b = C sym(F^T d dF_b), F frozen; exact at rest)
    applied to displacements ``p`` [m] (N, 3)."""
    f = np.eye(3) + displacement_gradients(rest, x, rows, d)
    dgrad = displacement_gradients(rest, rest + p, rows, d)
    e = 0.5 * (f.transpose(0, 2, 1) @ f - np.eye(3))
    s = lam_stvk * np.trace(e, axis1=1, axis2=2)[:, None, None] * np.eye(3) + 2 * mu * e
    lam, vec = np.linalg.eigh(s)
    s_plus = (vec * np.maximum(lam, 0.0)[:, None, :]) @ vec.transpose(0, 2, 1)
    cof = np.stack([np.cross(f[:, :, 1], f[:, :, 2]), np.cross(f[:, :, 2], f[:, :, 0]),
                    np.cross(f[:, :, 0], f[:, :, 1])], axis=2)
    de = 0.5 * (f.transpose(0, 2, 1) @ dgrad + dgrad.transpose(0, 2, 1) @ f)
    ds = lam_stvk * np.trace(de, axis1=1, axis2=2)[:, None, None] * np.eye(3) + 2 * mu * de
    dp = dgrad @ s_plus + f @ ds + (kv * (cof * dgrad).sum(axis=(1, 2)))[:, None, None] * cof
    ddf = curvature_gradients(rest, rest + p, rows, hd, ho)
    _, r_d, r_o = _cell_derivatives(f, ddf, _cell_stress(f, ddf, lam_stvk + kv, mu)[0])
    vol = volume[:, None, None]
    return -_assemble(rest, rows, d, hd, ho, c, volume, ks, vol * dp, vol * r_d, vol * r_o,
                      _misses(rest, rest + p, rows, dgrad))


def integrate(x, v, mass, fixed, force, gravity, damping, dt):
    """One symplectic-Euler substep without contact: returns (x', v')."""
    v2 = (v + dt * (force / mass[:, None] + gravity)) / (1.0 + damping * dt)
    x2 = x + dt * v2
    x2[fixed], v2[fixed] = x[fixed], 0.0
    return x2, v2


def implicit_step(x, v, mass, fixed, force, stiffness, gravity, damping, dt):
    """One backward-Euler step without contact, linearised at ``x``, solved exactly:
    (M (1 + c dt) + dt^2 K) dv = dt (f + M g - c M v) - dt^2 K v on the free phyxels,
    ``stiffness`` K the dense (3N, 3N) matrix of ``tangent_stiffness_action``. Returns
    (x', v')."""
    free = np.repeat(~np.asarray(fixed, bool), 3)
    m3 = np.repeat(mass, 3)
    a = np.diag((1.0 + damping * dt) * m3) + dt * dt * stiffness
    b = dt * ((force + mass[:, None] * gravity).ravel() - damping * m3 * v.ravel()) \
        - dt * dt * stiffness @ v.ravel()
    dv = np.zeros(len(m3))
    dv[free] = np.linalg.solve(a[np.ix_(free, free)], b[free])
    v2 = v + dv.reshape(-1, 3)
    x2 = x + dt * v2
    x2[fixed], v2[fixed] = x[fixed], 0.0
    return x2, v2


def node_displacements(node_rest, rest, x, grad, rows, weights):
    """Eq. 5 per node: (P, 3) displacements and (P, 3, 3) mean gradients."""
    u = x - rest
    out_u, out_g = np.zeros((len(node_rest), 3)), np.zeros((len(node_rest), 3, 3))
    for n, (row, w) in enumerate(zip(rows, weights)):
        if w.sum() > 0:
            pred = u[row] + np.einsum("kab,kb->ka", grad[row], node_rest[n] - rest[row])
            out_u[n] = (w[:, None] * pred).sum(axis=0) / w.sum()
            out_g[n] = (w[:, None, None] * grad[row]).sum(axis=0) / w.sum()
    return out_u, out_g
