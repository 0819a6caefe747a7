"""The cantilever of the elastic accuracy checks: a box clamped at its low-x end, sagging
under gravity. References: scikit-fem (linear elasticity, quadratic tetrahedra) and
Euler-Bernoulli beam theory. Test and bench dependency only (scikit-fem)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Cantilever", "fem_tip_deflection", "euler_bernoulli_tip_deflection"]


@dataclass(frozen=True)
class Cantilever:
    """Beam of free ``length`` x ``width`` x ``height`` [m] along +x from the clamp at x = 0,
    centred on the y and z axes; material E [Pa], nu, rho [kg/m^3]; gravity g [m/s^2] along
    -z. The meshless body adds a clamped slab of at least ``clamp`` [m] behind x = 0
    (``clamp_depth``)."""

    length: float = 0.06
    width: float = 0.01
    height: float = 0.01
    youngs_modulus: float = 1.0e6
    poisson_ratio: float = 0.45
    density: float = 1050.0
    gravity: float = 9.81
    clamp: float = 0.005

    def clamp_depth(self, spacing: float) -> float:
        """Depth [m] of the clamped slab at phyxel ``spacing`` [m]: ``clamp`` rounded up to
        whole cells, so that the clamp plane falls between two layers of phyxels."""
        return max(1, math.ceil(self.clamp / spacing - 1e-9)) * spacing

    def scene(self, spacing: float, damping: float) -> dict:
        """A scene dict of this beam at phyxel ``spacing`` [m], whose body has the geometry
        stated here at every spacing: the lattice's cells are ``spacing`` long, the first
        ``clamp_depth / spacing`` layers are clamped, so the clamp plane is x = 0 and the free
        length ``length``. Raises ValueError where ``length`` is not whole cells (no lattice
        has both)."""
        cells = self.length / spacing
        if abs(cells - round(cells)) > 1e-6 * cells:
            raise ValueError(f"the beam's length {self.length} m is not whole cells of "
                             f"{spacing} m")
        depth = self.clamp_depth(spacing)
        size = [self.length + depth, self.width, self.height]
        return {
            "tissue": {"shape": {"type": "box", "size": size},
                       "center": [0.5 * (self.length - depth), 0.0, 0.0]},
            "material": {"youngs_modulus": self.youngs_modulus,
                         "poisson_ratio": self.poisson_ratio, "density": self.density,
                         "damping": damping},
            "resolution": {"phyxel_spacing": spacing, "grid_cell": spacing},
            "fixed_region": {"type": "end_faces", "axis": "x", "depth": depth, "ends": "low"},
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


def fem_elasticity(beam: Cantilever, cells_per_height: int):
    """``beam`` on a tensor mesh of about ``cells_per_height`` cells across its height
    (rounded up to even: the axis is a row of nodes; as many per width, cubes along the
    length), P2 tetrahedra (scikit-fem): ``(mesh, basis, stiffness, (nx, ny, nz))``, the
    stiffness of linear elasticity, nothing clamped."""
    from skfem import Basis, ElementTetP2, ElementVector, MeshTet, asm
    from skfem.models.elasticity import lame_parameters, linear_elasticity

    ny = max(2, 2 * round(cells_per_height * beam.width / beam.height / 2))
    nz = 2 * max(1, round(cells_per_height / 2))
    nx = max(2, round(cells_per_height * beam.length / beam.height))
    mesh = MeshTet.init_tensor(np.linspace(0, beam.length, nx + 1),
                               np.linspace(-beam.width / 2, beam.width / 2, ny + 1),
                               np.linspace(-beam.height / 2, beam.height / 2, nz + 1))
    basis = Basis(mesh, ElementVector(ElementTetP2()))
    stiffness = asm(linear_elasticity(*lame_parameters(beam.youngs_modulus,
                                                       beam.poisson_ratio)), basis)
    return mesh, basis, stiffness, (nx, ny, nz)


def fem_tip_deflection(beam: Cantilever, cells_per_height: int = 4) -> float:
    """Downward tip deflection [m] by linear elasticity on quadratic tetrahedra (scikit-fem),
    the face x = 0 clamped, the centre of the free end face read."""
    from skfem import LinearForm, asm, condense, solve

    mesh, basis, stiffness, _ = fem_elasticity(beam, cells_per_height)
    weight = beam.density * beam.gravity

    @LinearForm
    def load(v, _):
        return -weight * v[2]

    clamped = basis.get_dofs(lambda x: np.isclose(x[0], 0.0))
    u = solve(*condense(stiffness, asm(load, basis), D=clamped))
    node = int(np.argmin(np.linalg.norm(mesh.p.T - beam.tip, axis=1)))
    return float(-u[basis.nodal_dofs[2, node]])
