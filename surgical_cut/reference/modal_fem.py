"""The cantilever's dynamics by FEM and beam theory: the references of the dynamic accuracy
checks (``bench/accuracy/dynamics.py``). The beam is ``cantilever.Cantilever``'s: linear
elasticity on quadratic tetrahedra (scikit-fem) with the consistent mass matrix, the face
x = 0 clamped; its modes by shift-invert Lanczos (scipy's ``eigsh``) and its response to a
body force that varies in time by Newmark's average acceleration (no numerical damping) or
by backward Euler (the implicit meshless solver's scheme, for comparisons at its step).
Euler-Bernoulli and Timoshenko give the first bending frequency in closed form and by a
root of the clamped-free frequency equation. Test and bench dependency only (scikit-fem)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.sparse
import scipy.sparse.linalg

from .cantilever import Cantilever, fem_elasticity

__all__ = ["FemBeam", "fem_beam", "fem_modes", "fem_response", "euler_bernoulli_frequency",
           "timoshenko_frequency", "cowper_shear_coefficient"]

#: beta_1 L of a clamped-free Euler-Bernoulli beam's first mode (cos bL cosh bL = -1)
CLAMPED_FREE_BETA_L = 1.8751040687119611


@dataclass(frozen=True)
class FemBeam:
    """The clamped beam's system on its free degrees of freedom: ``stiffness`` K [N/m] and
    ``mass`` M [kg] (sparse, (n, n)), ``weight`` [N] (n,) the load of a body force of
    1 m/s^2 along -z, ``tip`` the index (into the free dofs) of the z displacement of the
    node at the centre of the free end face; ``dofs`` the total count before the clamp
    was condensed out, ``cells`` the tensor mesh's cells along x, y, z (6 tetrahedra each)."""

    stiffness: scipy.sparse.csr_matrix
    mass: scipy.sparse.csr_matrix
    weight: np.ndarray
    tip: int
    dofs: int
    cells: tuple[int, int, int]


def fem_beam(beam: Cantilever, cells_per_height: int) -> FemBeam:
    """K, M and the unit body load of ``beam`` on a tensor mesh of ``cells_per_height``
    cells across its height (even; as many per width, cubes along the length), P2
    tetrahedra."""
    from skfem import BilinearForm, LinearForm, asm
    from skfem.helpers import dot

    mesh, basis, stiffness, cells = fem_elasticity(beam, cells_per_height)
    rho = beam.density

    @BilinearForm
    def mass_form(u, v, _):
        return rho * dot(u, v)

    @LinearForm
    def unit_weight(v, _):
        return -rho * v[2]

    mass = asm(mass_form, basis)
    weight = asm(unit_weight, basis)
    clamped = basis.get_dofs(lambda x: np.isclose(x[0], 0.0)).flatten()
    free = np.setdiff1d(np.arange(basis.N), clamped)
    node = int(np.argmin(np.linalg.norm(mesh.p.T - beam.tip, axis=1)))
    tip = int(np.searchsorted(free, basis.nodal_dofs[2, node]))
    return FemBeam(stiffness[free][:, free].tocsr(), mass[free][:, free].tocsr(),
                   weight[free], tip, basis.N, cells)


def fem_modes(system: FemBeam, count: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """The ``count`` lowest natural frequencies [Hz] (count,) and mass-normalised mode
    shapes (n, count) of ``system``: K phi = omega^2 M phi by shift-invert Lanczos about 0."""
    lam, phi = scipy.sparse.linalg.eigsh(system.stiffness, k=count, M=system.mass, sigma=0.0,
                                         which="LM")
    order = np.argsort(lam)
    return np.sqrt(np.maximum(lam[order], 0.0)) / (2 * math.pi), phi[:, order]


def fem_response(system: FemBeam, load: Callable[[float], float], dt: float, duration: float,
                 scheme: str = "newmark") -> tuple[np.ndarray, np.ndarray]:
    """Times [s] (steps + 1,) and the tip's z displacement [m] (steps + 1,) from rest under
    the body force ``load(t)`` [m/s^2] along -z, undamped, steps of ``dt`` [s] over
    ``duration`` [s].

    ``scheme``: "newmark" (average acceleration: second order, no numerical damping) or
    "backward_euler" as the implicit meshless solver takes it ((M + dt^2 K) v'
    = M v + dt (F - K x), x' = x + dt v', the load F of the step's middle: a meshless
    solver holds its gravity over a step)."""
    k, m, f = system.stiffness, system.mass, system.weight
    steps = int(round(duration / dt))
    t = dt * np.arange(steps + 1)
    x, v = np.zeros(len(f)), np.zeros(len(f))
    tip = np.zeros(steps + 1)
    if scheme == "newmark":
        a = scipy.sparse.linalg.spsolve(m.tocsc(), load(0.0) * f - k @ x)
        lhs = scipy.sparse.linalg.splu((k + (4 / dt ** 2) * m).tocsc())
        for n in range(steps):
            rhs = load(t[n + 1]) * f + m @ ((4 / dt ** 2) * x + (4 / dt) * v + a)
            x_new = lhs.solve(rhs)
            v_new = (2 / dt) * (x_new - x) - v
            a = (4 / dt ** 2) * (x_new - x) - (4 / dt) * v - a
            x, v = x_new, v_new
            tip[n + 1] = x[system.tip]
    elif scheme == "backward_euler":
        lhs = scipy.sparse.linalg.splu((m + dt ** 2 * k).tocsc())
        for n in range(steps):
            v = lhs.solve(m @ v + dt * (load(t[n] + 0.5 * dt) * f - k @ x))
            x = x + dt * v
            tip[n + 1] = x[system.tip]
    else:
        raise ValueError(f"scheme must be 'newmark' or 'backward_euler', got {scheme!r}")
    return t, tip


def euler_bernoulli_frequency(beam: Cantilever) -> float:
    """First bending frequency [Hz] of a clamped-free Euler-Bernoulli beam,
    (beta_1 L)^2 / (2 pi L^2) sqrt(E I / (rho A))."""
    radius_sq = beam.height ** 2 / 12.0  # I / A, bending about the width's axis
    return (CLAMPED_FREE_BETA_L ** 2 / (2 * math.pi * beam.length ** 2)
            * math.sqrt(beam.youngs_modulus * radius_sq / beam.density))


def cowper_shear_coefficient(poisson_ratio: float) -> float:
    """Timoshenko's shear coefficient of a rectangular section (Cowper 1966),
    10 (1 + nu) / (12 + 11 nu)."""
    return 10 * (1 + poisson_ratio) / (12 + 11 * poisson_ratio)


def timoshenko_frequency(beam: Cantilever) -> float:
    """First bending frequency [Hz] of a clamped-free Timoshenko beam (shear and rotary
    inertia, Cowper's coefficient): the lowest root of the frequency equation, the
    determinant of the free end's moment and shear over the clamped end's two free
    unknowns, through the transfer matrix of (w, w', psi, psi')."""
    e, rho, length = beam.youngs_modulus, beam.density, beam.length
    shear = cowper_shear_coefficient(beam.poisson_ratio) * e / (2 * (1 + beam.poisson_ratio))
    radius_sq = beam.height ** 2 / 12.0

    def end_determinant(omega: float) -> float:
        w2 = omega * omega
        a = np.array([[0, 1, 0, 0],
                      [-rho * w2 / shear, 0, 0, 1],  # w'' = psi' - rho w^2 / (k G) w
                      [0, 0, 0, 1],
                      [0, -shear / (e * radius_sq), shear / (e * radius_sq) - rho * w2 / e,
                       0]])
        t = scipy.linalg.expm(a * length)[:, [1, 3]]  # from (w'(0), psi'(0)); w = psi = 0
        ends = np.array([t[3], t[1] - t[2]])  # moment ~ psi', shear ~ w' - psi at x = L
        return float(np.linalg.det(ends / np.abs(ends).max()))

    guess = 2 * math.pi * euler_bernoulli_frequency(beam)
    grid = np.linspace(0.5 * guess, 1.05 * guess, 56)
    values = [end_determinant(w) for w in grid]
    for lo, hi, vlo, vhi in zip(grid, grid[1:], values, values[1:]):
        if vlo * vhi < 0:
            return scipy.optimize.brentq(end_determinant, lo, hi, xtol=1e-10) / (2 * math.pi)
    raise RuntimeError("no Timoshenko root below 1.05 x Euler-Bernoulli's frequency")
