"""The cantilever of the elastic accuracy checks: a box clamped at its low-x end, sagging
under gravity. References: scikit-fem (linear elasticity, quadratic tetrahedra) and
Euler-Bernoulli beam theory. Test and bench dependency only (scikit-fem)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Cantilever", "fem_tip_deflection", "euler_bernoulli_tip_deflection"]


@dataclass(frozen=True)
class Cantilever:
    """Beam of free ``length`` x ``width`` x ``height`` [m] along +x from the clamp at x = 0,
    centred on the y and z axes; material E [Pa], nu, rho [kg/m^3]; gravity g [m/s^2] along
    -z. The meshless body adds a clamped slab of ``clamp`` [m] behind x = 0."""

    length: float = 0.06
    width: float = 0.01
    height: float = 0.01
    youngs_modulus: float = 1.0e6
    poisson_ratio: float = 0.45
    density: float = 1050.0
    gravity: float = 9.81
    clamp: float = 0.005

    def scene(self, spacing: float, damping: float) -> dict:
        """A scene dict of this beam at ``spacing`` [m] (cells fitting the clamp exactly)."""
        size = [self.length + self.clamp, self.width, self.height]
        return {
            "tissue": {"shape": {"type": "box", "size": size},
                       "center": [0.5 * (self.length - self.clamp), 0.0, 0.0]},
            "material": {"youngs_modulus": self.youngs_modulus,
                         "poisson_ratio": self.poisson_ratio, "density": self.density,
                         "damping": damping},
            "resolution": {"phyxel_spacing": spacing, "grid_cell": spacing},
            "fixed_region": {"type": "end_faces", "axis": "x", "depth": self.clamp,
                             "ends": "low"},
            "gravity": [0.0, 0.0, -self.gravity],
            "tool": {"blade": {"start": [0, 0, 0], "end": [0, 0, 0.01]},
                     "shaft_radius": 0.001},
        }

    @property
    def tip(self) -> np.ndarray:
        """Where the deflection is read: the centre of the free end face [m]."""
        return np.array([self.length, 0.0, 0.0])


def euler_bernoulli_tip_deflection(beam: Cantilever) -> float:
    """Downward tip deflection [m] of a uniformly loaded cantilever, q L^4 / (8 E I)."""
    q = beam.density * beam.gravity * beam.width * beam.height
    inertia = beam.width * beam.height ** 3 / 12.0
    return q * beam.length ** 4 / (8.0 * beam.youngs_modulus * inertia)


def fem_tip_deflection(beam: Cantilever, cells_per_height: int = 4) -> float:
    """Downward tip deflection [m] by linear elasticity on quadratic tetrahedra (scikit-fem),
    the face x = 0 clamped, the centre of the free end face read."""
    from skfem import (Basis, ElementTetP2, ElementVector, LinearForm, MeshTet, asm, condense,
                       solve)
    from skfem.models.elasticity import lame_parameters, linear_elasticity

    ny = max(2, 2 * round(cells_per_height * beam.width / beam.height / 2))
    nz = 2 * max(1, round(cells_per_height / 2))  # even: the axis is a row of nodes
    nx = max(2, round(cells_per_height * beam.length / beam.height))
    mesh = MeshTet.init_tensor(np.linspace(0, beam.length, nx + 1),
                               np.linspace(-beam.width / 2, beam.width / 2, ny + 1),
                               np.linspace(-beam.height / 2, beam.height / 2, nz + 1))
    basis = Basis(mesh, ElementVector(ElementTetP2()))
    stiffness = asm(linear_elasticity(*lame_parameters(beam.youngs_modulus,
                                                       beam.poisson_ratio)), basis)
    weight = beam.density * beam.gravity

    @LinearForm
    def load(v, _):
        return -weight * v[2]

    clamped = basis.get_dofs(lambda x: np.isclose(x[0], 0.0))
    u = solve(*condense(stiffness, asm(load, basis), D=clamped))
    node = int(np.argmin(np.linalg.norm(mesh.p.T - beam.tip, axis=1)))
    return float(-u[basis.nodal_dofs[2, node]])
