"""FEM references of cut bodies: a box minus slits of the blade's thickness, made exactly
(manifold3d), tetrahedralised by TetGen and solved by scikit-fem (linear elasticity on
quadratic tetrahedra, gravity, clamped faces). Test and bench dependency only.

A slit is the slab the blade leaves, ``thickness`` wide across its plane, not a zero-width
crack: TetGen meshes a closed surface, and a crack would need its two faces split by hand
into duplicated nodes. The slab's width is the scene's ``tool.blade_thickness`` (0.4 mm);
``SlitBody.thinner`` makes the same body with a thinner slit, so a bench can show how much
the width moves the answer (the opening of a crack is the limit as it goes to 0).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from .cantilever import Cantilever

__all__ = ["Slit", "SlitBody", "FemMesh", "FemSolution", "slit_cantilever", "slit_block",
           "mesh_body", "solve_body", "versions"]


@dataclass(frozen=True)
class Slit:
    """A planar cut across x: the slab ``x - thickness/2 <= x' <= x + thickness/2`` [m] over
    the rectangle ``y`` (lo, hi) x ``z`` (lo, hi) [m]. Bounds past the body's faces cut
    through them; bounds inside it end the cut there (a partial cut)."""

    x: float
    y: tuple[float, float]
    z: tuple[float, float]
    thickness: float

    def triangles(self) -> np.ndarray:
        """The cut's mid-plane rectangle, two triangles (2, 3, 3) [m]: what the blade's
        sweep would leave, for ``Simulation.cut``."""
        (y0, y1), (z0, z1) = self.y, self.z
        a, b, c, d = ([self.x, y0, z0], [self.x, y1, z0], [self.x, y1, z1], [self.x, y0, z1])
        return np.array([[a, b, c], [a, c, d]], np.float64)

    def faces(self, y: float, z: float, inset: float = 1e-6) -> np.ndarray:
        """The points (2, 3) [m] on the slit's two faces at (y, z), ``inset`` [m] into the
        material: the low-x face first. Their x-displacements' difference is the opening."""
        half = 0.5 * self.thickness + inset
        return np.array([[self.x - half, y, z], [self.x + half, y, z]])


@dataclass(frozen=True)
class SlitBody:
    """An elastic box ``lo`` .. ``hi`` [m] (3,) with ``slits`` cut out, clamped (all three
    components) on its faces x = ``lo[0]`` and, when ``both_ends``, x = ``hi[0]``; material
    E [Pa], nu, rho [kg/m^3]; ``gravity`` [m/s^2] (3,)."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    slits: tuple[Slit, ...]
    youngs_modulus: float
    poisson_ratio: float
    density: float
    gravity: tuple[float, float, float]
    both_ends: bool

    def thinner(self, thickness: float) -> "SlitBody":
        """The same body with every slit ``thickness`` [m] wide."""
        return replace(self, slits=tuple(replace(s, thickness=thickness) for s in self.slits))

    def uncut(self) -> "SlitBody":
        """The same body with no slit."""
        return replace(self, slits=())

    def clamped(self, x: np.ndarray) -> np.ndarray:
        """Whether points x [m] (3, N) lie on a clamped face, (N,) bool."""
        tol = 1e-9 * max(np.subtract(self.hi, self.lo))
        on = np.abs(x[0] - self.lo[0]) < tol
        return on | (np.abs(x[0] - self.hi[0]) < tol) if self.both_ends else on


def slit_cantilever(beam: Cantilever, slit_x: float, thickness: float,
                    y: tuple[float, float] | None = None,
                    z: tuple[float, float] | None = None) -> SlitBody:
    """``beam`` (its free part, x = 0 .. length, clamped at x = 0) with a slit at
    ``slit_x`` [m], ``thickness`` [m] wide, over ``y`` and ``z`` [m] (default: through the
    whole width and the top half, from the axis up)."""
    hw, hh = 0.5 * beam.width, 0.5 * beam.height
    over = max(hw, hh)  # past the faces: the cut leaves through them
    slit = Slit(slit_x, y or (-hw - over, hw + over), z or (0.0, hh + over), thickness)
    return SlitBody((0.0, -hw, -hh), (beam.length, hw, hh), (slit,), beam.youngs_modulus,
                    beam.poisson_ratio, beam.density, (0.0, 0.0, -beam.gravity), False)


def slit_block(size: tuple[float, float, float], free_length: float, depth: float,
               thickness: float, material, gravity, y: tuple[float, float] | None = None
               ) -> SlitBody:
    """A block of ``size`` [m] centred on the origin, clamped at x = +-free_length / 2 [m]
    (the planes its clamped slabs end on), with a cut at x = 0 from the top face ``depth``
    [m] down (over ``y`` [m], default through the whole width): the default scene's
    incision. ``material`` a ``scene.Material``; ``gravity`` [m/s^2] (3,)."""
    hx, hy, hz = 0.5 * free_length, 0.5 * size[1], 0.5 * size[2]
    over = max(hy, hz)
    slit = Slit(0.0, y or (-hy - over, hy + over), (hz - depth, hz + over), thickness)
    return SlitBody((-hx, -hy, -hz), (hx, hy, hz), (slit,), material.youngs_modulus,
                    material.poisson_ratio, material.density, tuple(gravity), True)


@dataclass(frozen=True)
class FemMesh:
    """A linear tetrahedral mesh: ``points`` [m] (N, 3), ``tets`` (M, 4) int."""

    points: np.ndarray
    tets: np.ndarray

    @property
    def smallest_edge(self) -> float:
        """The shortest tetrahedron edge [m]."""
        p, t = self.points, self.tets
        pairs = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
        return float(min(np.linalg.norm(p[t[:, a]] - p[t[:, b]], axis=1).min()
                         for a, b in pairs))


def body_surface(body: SlitBody) -> tuple[np.ndarray, np.ndarray]:
    """The body's exact surface (manifold3d booleans): vertices [m] (V, 3) float64,
    triangles (T, 3) int32, outward."""
    import manifold3d as mf

    lo, hi = np.asarray(body.lo, float), np.asarray(body.hi, float)
    solid = mf.Manifold.cube(tuple(hi - lo)).translate(tuple(lo))
    for s in body.slits:
        a = np.array([s.x - 0.5 * s.thickness, s.y[0], s.z[0]])
        b = np.array([s.x + 0.5 * s.thickness, s.y[1], s.z[1]])
        solid = solid - mf.Manifold.cube(tuple(b - a)).translate(tuple(a))
    mesh = solid.to_mesh64()
    return np.asarray(mesh.vert_properties[:, :3], np.float64), np.asarray(mesh.tri_verts,
                                                                           np.int32)


def mesh_body(body: SlitBody, edge: float, quality: float = 1.5) -> FemMesh:
    """TetGen's quality tetrahedralisation of the body's exact surface: tetrahedra of at
    most the volume of a regular one of ``edge`` [m], radius-edge ratio at most
    ``quality``; near a slit they grade down to its width."""
    import tetgen

    vertices, triangles = body_surface(body)
    scale = 1e3  # TetGen in millimetres: its tolerances are relative, its volumes are not
    gen = tetgen.TetGen(vertices * scale, triangles)
    points, tets, *_ = gen.tetrahedralize(quality=True, minratio=quality, mindihedral=10.0,
                                          fixedvolume=True,
                                          maxvolume=(edge * scale) ** 3 / (6 * np.sqrt(2)))
    return FemMesh(np.asarray(points, np.float64) / scale, np.asarray(tets, np.int64))


@dataclass
class FemSolution:
    """The displacement of a solved body: ``displacement(points)`` [m] (P, 3) at points
    [m] (P, 3) inside the mesh; ``dofs`` the solve's unknowns, ``mesh`` what it ran on."""

    mesh: FemMesh
    dofs: int
    displacement: Callable[[np.ndarray], np.ndarray]


#: Unknowns past which the solve is iterative: SuperLU's fill on quadratic tetrahedra grows
#: too fast past this (minutes at 60,000 unknowns), Jacobi-preconditioned CG does not.
DIRECT_LIMIT = 40_000
#: CG's relative residual
CG_TOLERANCE = 1e-10


def linear_solver(matrix, rhs, **_):
    """The solution of the symmetric positive definite system ``matrix`` (sparse) x =
    ``rhs``: SuperLU up to ``DIRECT_LIMIT`` unknowns, else CG on the symmetrically
    Jacobi-scaled system. Raises RuntimeError where CG does not converge."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import cg, spsolve

    if matrix.shape[0] <= DIRECT_LIMIT:
        return spsolve(matrix.tocsc(), rhs)
    scale = 1.0 / np.sqrt(matrix.diagonal())
    scaled = (sp.diags(scale) @ matrix @ sp.diags(scale)).tocsr()
    x, info = cg(scaled, scale * rhs, rtol=CG_TOLERANCE, maxiter=50 * matrix.shape[0] // 100)
    if info:
        raise RuntimeError(f"CG did not converge on {matrix.shape[0]} unknowns")
    return scale * x


def solve_body(body: SlitBody, mesh: FemMesh) -> FemSolution:
    """Linear elasticity on ``mesh`` with quadratic tetrahedra (scikit-fem): the weight of
    the body as load, its clamped faces fixed."""
    from skfem import (Basis, ElementTetP2, ElementVector, LinearForm, MeshTet, asm, condense,
                       solve)
    from skfem.models.elasticity import lame_parameters, linear_elasticity

    tet = MeshTet(mesh.points.T, mesh.tets.T)
    basis = Basis(tet, ElementVector(ElementTetP2()))
    stiffness = asm(linear_elasticity(*lame_parameters(body.youngs_modulus,
                                                       body.poisson_ratio)), basis)
    g = body.density * np.asarray(body.gravity, np.float64)

    @LinearForm
    def weight(v, _):
        return g[0] * v[0] + g[1] * v[1] + g[2] * v[2]

    clamped = basis.get_dofs(body.clamped)
    u = solve(*condense(stiffness, asm(weight, basis), D=clamped), solver=linear_solver)

    def displacement(points: np.ndarray) -> np.ndarray:
        x = np.asarray(points, np.float64).reshape(-1, 3)
        return (basis.probes(x.T) @ u).reshape(3, -1).T

    return FemSolution(mesh, basis.N, displacement)


def versions() -> dict[str, str]:
    """The versions of the reference's tools: manifold3d, TetGen (its Python package),
    scikit-fem."""
    from importlib.metadata import version

    return {name: version(name) for name in ("manifold3d", "tetgen", "scikit-fem")}
