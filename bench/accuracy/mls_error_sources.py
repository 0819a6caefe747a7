"""Where the meshless cantilever's softness comes from: the MLS model's error isolated, piece
by piece, against scikit-fem on the geometry the phyxel lattice has (issue 26,
docs/accuracy_mls.md).

No dynamic relaxation stands between a variant of the model and its static state: each
variant's small-strain stiffness is assembled from its fit weights (``reference/meshless.py``'s
fit, sparse, float64) and the statics solved directly. The variants differ in the three
pieces the error was traced to:

- the clamp: in the fits of their free neighbours, the clamped phyxels stand at their centres,
  behind the clamp's face (the model before), or on the face (``sampling.clamp_anchors``);
- the quadrature: one point a phyxel (nodal), or with the cell term of ``elasticity.py``;
- Müller's stabilisation term in every row (the model before), or only in rows of linear fits.

Experiments:

1. the cantilever (``reference/cantilever.py``) at several resolutions: each variant's static
   tip against scikit-fem (P2 tetrahedra graded toward the clamp, on the lattice's clamp plane
   and free length), and its error split into a rotation at the root (an error a x along the
   beam) and a scaled curvature (b w_fem(x)): a soft clamp shows as the first, a soft body as
   the second;
2. the energy of the scikit-fem field as each variant counts it, layer by layer from the clamp;
3. patch tests: a uniaxial stretch and a pure bending field on a free box, their energy by
   phyxel class (interior, face, edge, corner) against the exact one;
4. soft modes: the lowest non-rigid eigenvalues of M^-1 K of a free 8 x 8 x 8 lattice.

    .venv/bin/python -m bench.accuracy.mls_error_sources [--across 4,5,8,10]
    # writes docs/results/mls_error_sources-cpu.md
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import warp as wp

from bench.machine import Progress, describe, write_doc
from surgical_cut.cut_surface import NodeCoupling
from surgical_cut.meshless import Model, Solver, sample_phyxels
from surgical_cut.meshless.sampling import PhyxelSamples
from surgical_cut.reference import meshless as ref
from surgical_cut.reference.cantilever import Cantilever
from surgical_cut.scene import load_scene

ACROSS = (4, 5, 8, 10)
#: scikit-fem: cells across the beam's height, and the grading x = L s^GRADE of its cells
#: along the beam (small at the clamp, where the stresses are singular at the edges)
FEM_CELLS = 4
FEM_GRADE = 2.0


class Variant(NamedTuple):
    """A version of the MLS model: clamped phyxels on the clamp face in the fits (else at their
    centres), the cell term (else one-point quadrature), Müller's stabilisation in every row
    (else only in rows of linear fits)."""

    name: str
    clamp_on_face: bool
    cell_term: bool
    stabilise_all: bool


VARIANTS = (
    Variant("before: clamp at centres, nodal, stabilised", False, False, True),
    Variant("clamp on its face", True, False, True),
    Variant("cell term", False, True, True),
    Variant("clamp on its face + cell term, stabilised", True, True, True),
    Variant("after: clamp on its face + cell term", True, True, False),
)


@dataclasses.dataclass
class Rows:
    """A model's rows on the host: rest positions [m] (N, 3), neighbour rows, the fit
    weights per row (``d``, ``hd``, ``ho`` (K_i, 3) [1/m], ``c`` (K_i,) [1/m^2]), volumes
    [m^3] (N,), fixed (N,) bool, masses [kg] (N,)."""

    rest: np.ndarray
    rows: list
    d: list
    hd: list
    ho: list
    c: list
    volume: np.ndarray
    fixed: np.ndarray
    mass: np.ndarray


def variant_rows(model: Model, variant: Variant) -> Rows:
    """``model``'s rows with the weights of ``variant`` (the oracle's fit)."""
    rest = model.rest.numpy().astype(np.float64)
    radii = model.radii.numpy().astype(np.float64)
    rows = model.rows(model.neighbours.numpy())
    volume = model.volume.numpy().astype(np.float64)
    fixed = model.fixed.numpy() != 0
    anchors = model.anchors.numpy().astype(np.float64) if variant.clamp_on_face else rest
    fit = ref.mls_vectors(rest, radii, rows, volume, anchors=anchors, fixed=fixed)
    hd, ho = fit.hd, fit.ho
    if not variant.cell_term:
        hd = ho = [np.zeros_like(h) for h in fit.hd]
    basis = np.ones(len(rest), int) if variant.stabilise_all else fit.basis
    c = ref.stabilisation_weights(rest, radii, rows, basis)
    return Rows(rest, rows, fit.d, hd, ho, c, volume, fixed,
                model.mass.numpy().astype(np.float64))


def elasticity_matrix(lam: float, mu: float) -> np.ndarray:
    """C [Pa] (9, 9) of linear elasticity acting on a displacement gradient's 9 entries."""
    eye = np.eye(3)
    c = mu * (np.einsum("ac,bd->abcd", eye, eye) + np.einsum("ad,bc->abcd", eye, eye)) \
        + lam * np.einsum("ab,cd->abcd", eye, eye)
    return c.reshape(9, 9)


class Operators(NamedTuple):
    """The linear maps of a model's rows at rest, from displacements u (N, 3) flattened:
    ``grad`` (9N, 3N) to each D_i, ``curv`` (27N, 3N) to each row's three dF_b, ``misses``
    (E, N) to each edge's e_ij (per component), with the edge's stabilisation weight
    ks vol_i c_ij [Pa m] in ``weights`` (E,) and its row in ``owner`` (E,)."""

    grad: sp.csr_matrix
    curv: sp.csr_matrix
    misses: sp.csr_matrix
    weights: np.ndarray
    owner: np.ndarray


def operators(r: Rows, ks: float) -> Operators:
    """``r``'s ``Operators``, ``ks`` [Pa] the stabilisation's stiffness."""
    n = len(r.rest)
    g_rows, g_cols, g_vals, h_rows, h_cols, h_vals = [], [], [], [], [], []
    s_rows, s_cols, s_vals, s_weights = [], [], [], []
    edge = 0
    for i, row in enumerate(r.rows):
        nodes = np.concatenate([[i], row])
        g = np.vstack([-r.d[i].sum(axis=0), r.d[i]])  # coefficient of u_k in D_i, (K+1, 3)
        hd = np.vstack([-r.hd[i].sum(axis=0), r.hd[i]])
        ho = np.vstack([-r.ho[i].sum(axis=0), r.ho[i]])
        dfs = (np.column_stack([hd[:, 0], ho[:, 0], ho[:, 2]]),
               np.column_stack([ho[:, 0], hd[:, 1], ho[:, 1]]),
               np.column_stack([ho[:, 2], ho[:, 1], hd[:, 2]]))  # coefficients in dF_b
        for a in range(3):
            for b in range(3):
                g_rows.append(np.full(len(nodes), 9 * i + 3 * a + b))
                g_cols.append(3 * nodes + a)
                g_vals.append(g[:, b])
                for axis, df in enumerate(dfs):
                    h_rows.append(np.full(len(nodes), 27 * i + 9 * axis + 3 * a + b))
                    h_cols.append(3 * nodes + a)
                    h_vals.append(df[:, b])
        # e_ij = u_j - u_i - D_i x_ij: a scalar map per edge, for each component
        miss = -((r.rest[row] - r.rest[i]) @ g.T)
        miss[:, 0] -= 1.0
        miss[np.arange(len(row)), 1 + np.arange(len(row))] += 1.0
        s_rows.append(np.repeat(edge + np.arange(len(row)), len(nodes)))
        s_cols.append(np.tile(nodes, len(row)))
        s_vals.append(miss.ravel())
        s_weights.append(ks * r.volume[i] * r.c[i])
        edge += len(row)

    def matrix(vals, rows, cols, shape):
        return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                     np.concatenate(cols))), shape=shape)

    return Operators(matrix(g_vals, g_rows, g_cols, (9 * n, 3 * n)),
                     matrix(h_vals, h_rows, h_cols, (27 * n, 3 * n)),
                     matrix(s_vals, s_rows, s_cols, (edge, n)), np.concatenate(s_weights),
                     np.repeat(np.arange(n), [len(row) for row in r.rows]))


def stiffness(r: Rows, ops: Operators, lam: float, mu: float) -> dict[str, sp.csr_matrix]:
    """The small-strain stiffness [N/m] (3N, 3N) of ``r``'s energy at rest, by part:
    ``nodal`` (vol psi(D)), ``cell`` (vol sum_b psi2(dF_b)) and ``stabilisation``."""
    c9 = sp.csr_matrix(elasticity_matrix(lam, mu))
    return {"nodal": (ops.grad.T @ sp.kron(sp.diags(r.volume), c9) @ ops.grad).tocsr(),
            "cell": (ops.curv.T @ sp.kron(sp.diags(np.repeat(r.volume, 3)), c9)
                     @ ops.curv).tocsr(),
            "stabilisation": sp.kron(ops.misses.T @ sp.diags(ops.weights) @ ops.misses,
                                     sp.identity(3)).tocsr()}


def row_energies(r: Rows, ops: Operators, u: np.ndarray, lam: float,
                 mu: float) -> dict[str, np.ndarray]:
    """Each row's small-strain energy [J] (N,) of displacements ``u`` [m] (N, 3), by part."""
    c9 = elasticity_matrix(lam, mu)
    n = len(r.rest)
    grad = (ops.grad @ u.ravel()).reshape(n, 9)
    curv = (ops.curv @ u.ravel()).reshape(n, 3, 9)
    miss = ops.misses @ u
    return {"nodal": 0.5 * r.volume * np.einsum("ni,ij,nj->n", grad, c9, grad),
            "cell": 0.5 * r.volume * np.einsum("nbi,ij,nbj->n", curv, c9, curv),
            "stabilisation": np.bincount(ops.owner, 0.5 * ops.weights * (miss ** 2).sum(axis=1),
                                         minlength=n)}


def static_displacement(r: Rows, k: sp.csr_matrix, gravity: float) -> np.ndarray:
    """u [m] (N, 3) of K u = M g (g along -z), fixed phyxels held."""
    free = np.repeat(~r.fixed, 3)
    load = np.zeros((len(r.rest), 3))
    load[:, 2] = -gravity * r.mass
    u = np.zeros(3 * len(r.rest))
    u[free] = spla.spsolve(k[free][:, free].tocsc(), load.ravel()[free])
    return u.reshape(-1, 3)


def probe(model: Model, u: np.ndarray, point: np.ndarray) -> np.ndarray:
    """The displacement [m] (3,) at ``point`` [m] by eq. 5 (``NodeCoupling``), as the
    accuracy bench reads the tip."""
    state = model.state()
    state.x.assign((model.rest.numpy().astype(np.float64) + u).astype(np.float32))
    coupling = NodeCoupling(model, np.asarray(point, np.float64)[None])
    return coupling.displacements(Solver(model, [0, 0, 0], 0.0), state)[0].numpy()[0]


def lattice_geometry(samples: PhyxelSamples) -> tuple[float, float]:
    """The clamp plane [m] of a sampled cantilever, between its last clamped and first free
    layer, and the free end [m], half a layer past the last."""
    x = samples.positions[:, 0]
    last_fixed, first_free = x[samples.fixed].max(), x[~samples.fixed].min()
    return 0.5 * (last_fixed + first_free), x.max() + 0.5 * (first_free - last_fixed)


class FemCantilever:
    """scikit-fem's cantilever (linear elasticity, P2 tetrahedra) clamped at x = ``plane`` to
    ``end`` [m], ``FEM_CELLS`` cells across its height, graded toward the clamp; ``field``
    evaluates its displacement [m] (P, 3) at points [m] (P, 3) inside it."""

    def __init__(self, beam: Cantilever, plane: float, end: float):
        from skfem import (Basis, ElementTetP2, ElementVector, LinearForm, MeshTet, asm,
                           condense, solve)
        from skfem.models.elasticity import lame_parameters, linear_elasticity

        cells = FEM_CELLS
        ny = max(2, 2 * round(cells * beam.width / beam.height / 2))
        nz = 2 * max(1, round(cells / 2))
        nx = max(2, round(cells * (end - plane) / beam.height))
        xs = plane + (end - plane) * np.linspace(0, 1, nx + 1) ** FEM_GRADE
        mesh = MeshTet.init_tensor(xs, np.linspace(-beam.width / 2, beam.width / 2, ny + 1),
                                   np.linspace(-beam.height / 2, beam.height / 2, nz + 1))
        self._basis = Basis(mesh, ElementVector(ElementTetP2()))
        stiff = asm(linear_elasticity(*lame_parameters(beam.youngs_modulus,
                                                       beam.poisson_ratio)), self._basis)
        weight = beam.density * beam.gravity

        @LinearForm
        def load(v, _):
            return -weight * v[2]

        clamped = self._basis.get_dofs(lambda p: np.isclose(p[0], plane))
        self._u = solve(*condense(stiff, asm(load, self._basis), D=clamped))
        self.tip = -float(self.field(np.array([[end, 0.0, 0.0]]))[0, 2])

    def field(self, points: np.ndarray) -> np.ndarray:
        return (self._basis.probes(np.asarray(points, np.float64).T) @ self._u).reshape(3, -1).T


def cantilever(beam: Cantilever, across: int) -> tuple[Model, FemCantilever, float, float]:
    """The cantilever's model at ``across`` phyxels across its height, scikit-fem on its
    lattice's geometry, and that geometry: clamp plane and free end [m]."""
    spacing = beam.height / across
    scene = load_scene(beam.scene(spacing, damping=0.0))
    samples = sample_phyxels(scene)
    plane, end = lattice_geometry(samples)
    return Model(samples, scene.material, spacing), FemCantilever(beam, plane, end), plane, end


def split_error(r: Rows, u: np.ndarray, fem: FemCantilever, length: float) -> tuple[float, float]:
    """The error of the deflection along the beam, w_h - w_fem (means over each layer of free
    phyxels), fitted as a x/L + b w_fem, in units of the FEM tip: (a, b), a rotation at the
    root and a scaled curvature."""
    free = ~r.fixed
    x = r.rest[free, 0]
    w_h = -u[free, 2]
    w_fem = -fem.field(r.rest[free])[:, 2]
    layers = np.unique(np.round(x, 9))
    mean = [(w_h[np.abs(x - v) < 1e-9].mean(), w_fem[np.abs(x - v) < 1e-9].mean())
            for v in layers]
    w_h, w_fem = np.array(mean).T
    basis = np.column_stack([layers / length, w_fem / fem.tip])
    (a, b), *_ = np.linalg.lstsq(basis, (w_h - w_fem) / fem.tip, rcond=None)
    return float(a), float(b)


def layer_energies(model: Model, fem: FemCantilever, variants, layers: int = 4) -> list[str]:
    """Table rows: the FEM field's energy in each of the first ``layers`` free layers by the
    FEM (2 x 2 x 2 Gauss points a cell, gradients by central differences) and as each
    variant's rows count it (the clamped phyxels at u = 0)."""
    rest = model.rest.numpy().astype(np.float64)
    fixed = model.fixed.numpy() != 0
    s = model.spacing
    lam, mu = model.kv + model.lam_stvk, model.mu
    c9 = elasticity_matrix(lam, mu)
    free = rest[~fixed]
    gauss = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)]) * (
        s / (2 * np.sqrt(3)))
    h = 1e-6
    steps = np.concatenate([h * np.eye(3), -h * np.eye(3)])
    points = (free[:, None, None, :] + gauss[None, :, None, :] + steps[None, None]).reshape(-1, 3)
    near = fem.field(points).reshape(len(free), 8, 6, 3)
    grad = ((near[:, :, :3] - near[:, :, 3:]) / (2 * h)).transpose(0, 1, 3, 2).reshape(-1, 9)
    cell_fem = np.zeros(len(rest))
    cell_fem[~fixed] = 0.5 * np.einsum("pi,ij,pj->p", grad, c9, grad).reshape(
        len(free), 8).mean(axis=1) * s ** 3
    u = np.zeros_like(rest)
    u[~fixed] = fem.field(free)
    counted = []
    for v in variants:
        r = variant_rows(model, v)
        counted.append(row_energies(r, operators(r, model.ks), u, lam, mu))
    first = free[:, 0].min()
    lines = []
    for layer in range(layers):
        at = np.abs(rest[:, 0] - (first + layer * s)) < 1e-9
        own = cell_fem[at].sum()
        row = [f"{layer + 1}", f"{own / cell_fem.sum():.1%}"]
        for parts in counted:
            per = {name: e[at].sum() / own for name, e in parts.items()}
            row.append(f"{sum(per.values()):.3f} ({per['nodal']:.3f} + {per['cell']:.3f} + "
                       f"{per['stabilisation']:.3f})")
        lines.append("| " + " | ".join(row) + " |")
    behind = ["clamped", ""] + [f"{parts['nodal'][fixed].sum() / cell_fem.sum():.3f} of all"
                                for parts in counted]
    lines.append("| " + " | ".join(behind) + " |")
    return lines


def free_box(size, spacing: float) -> Model:
    """A free box of ``size`` [m] (3,) at ``spacing`` [m], E = 1 MPa, nu = 0.45."""
    scene = load_scene({
        "tissue": {"shape": {"type": "box", "size": list(size)}},
        "material": {"youngs_modulus": 1.0e6, "poisson_ratio": 0.45, "density": 1000.0},
        "resolution": {"phyxel_spacing": spacing, "grid_cell": spacing},
        "gravity": [0.0, 0.0, 0.0],
        "tool": {"blade": {"start": [0, 0, 0], "end": [0, 0, 0.01]}, "shaft_radius": 0.001}})
    return Model(sample_phyxels(scene), scene.material, spacing)


def patch_tests(across: int) -> list[str]:
    """Table rows: energies of a uniaxial stretch and of pure bending on a free box of
    ``across`` phyxels across its 10 mm height (40 mm long) over the exact energy: the
    model's nodal part and cell term, the stabilisation term it had before (in every row),
    and the model's energy by phyxel class (faces its cell touches) over the exact energy of
    those cells."""
    size = np.array([0.04, 0.01, 0.01])
    model = free_box(size, size[2] / across)
    lam, mu = model.kv + model.lam_stvk, model.mu
    after = variant_rows(model, VARIANTS[-1])
    before = variant_rows(model, VARIANTS[0])
    s = model.spacing
    faces = (np.abs(np.abs(after.rest) - (size / 2 - s / 2)) < 1e-3 * s).sum(axis=1)
    youngs, nu, strain, k = 1.0e6, 0.45, 1e-3, 1.0
    x, y, z = after.rest.T
    fields = {
        "stretch": (np.column_stack([strain * x, -nu * strain * y, -nu * strain * z]),
                    np.full(len(x), 0.5 * youngs * strain ** 2 * s ** 3)),
        "bending": (np.column_stack([-k * x * z, nu * k * y * z,
                                     0.5 * k * (x ** 2 + nu * (z ** 2 - y ** 2))]),
                    0.5 * youngs * k ** 2 * (z ** 2 + s ** 2 / 12) * s ** 3)}
    lines = []
    for name, (u, exact) in fields.items():
        e = row_energies(after, operators(after, model.ks), u, lam, mu)
        stab = row_energies(before, operators(before, model.ks), u, lam, mu)["stabilisation"]
        total = e["nodal"] + e["cell"]
        by_class = [f"{total[faces == c].sum() / exact[faces == c].sum():.4f}"
                    if (faces == c).any() else "-" for c in range(4)]
        lines.append(f"| {name}, {across} across | {e['nodal'].sum() / exact.sum():.4f} | "
                     f"{e['cell'].sum() / exact.sum():.4f} | {stab.sum() / exact.sum():.4f} | "
                     + " | ".join(by_class) + " |")
    return lines


def soft_modes(side: int = 8, spacing: float = 0.004) -> list[str]:
    """Table rows: the lowest non-rigid eigenvalues of M^-1 K of a free cubic lattice of
    ``side`` phyxels a side, over its largest, with each energy's parts."""
    model = free_box([side * spacing] * 3, spacing)
    lam, mu = model.kv + model.lam_stvk, model.mu
    r = variant_rows(model, VARIANTS[-1])
    parts = stiffness(r, operators(r, model.ks), lam, mu)
    before = variant_rows(model, VARIANTS[0])
    stab = stiffness(before, operators(before, model.ks), lam, mu)
    scale = 1.0 / np.sqrt(np.repeat(r.mass, 3))
    lines = []
    for name, k in (("nodal alone", parts["nodal"]),
                    ("nodal + stabilisation (before)", parts["nodal"] + stab["stabilisation"]),
                    ("nodal + cell term (after)", parts["nodal"] + parts["cell"])):
        dense = (k.toarray() * scale[:, None]) * scale[None, :]
        values = np.linalg.eigvalsh(dense)
        top = values[-1]
        rigid = int((values < 1e-8 * top).sum())
        lowest = values[rigid:rigid + 3] / top
        lines.append(f"| {name} | {rigid} | " + " | ".join(f"{v:.2e}" for v in lowest)
                     + f" | {np.sqrt(top):.0f} |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--across", default=",".join(map(str, ACROSS)),
                    help="phyxels across the cantilever's height, comma separated")
    args = ap.parse_args()
    wp.config.quiet = True
    across = [int(a) for a in args.across.split(",")]
    beam = Cantilever()
    progress = Progress(len(across) + 3)
    tips, audit = [], None
    for n in across:
        progress.step(f"cantilever, {n} across")
        t0 = time.perf_counter()
        model, fem, plane, end = cantilever(beam, n)
        row = [f"{n}", f"{model.count:,}", f"{plane * 1e3:+.3f}", f"{(end - plane) * 1e3:.3f}",
               f"{fem.tip * 1e3:.4f}"]
        for v in VARIANTS:
            r = variant_rows(model, v)
            parts = stiffness(r, operators(r, model.ks), model.kv + model.lam_stvk, model.mu)
            u = static_displacement(r, sum(parts.values()), beam.gravity)
            tip = -float(probe(model, u, np.array([end, 0.0, 0.0]))[2])
            a, b = split_error(r, u, fem, end - plane)
            row.append(f"{tip / fem.tip - 1:+.1%} ({a:+.1%}, {b:+.1%})")
        tips.append("| " + " | ".join(row) + " |")
        progress.say(f"{n} across: {tips[-1]} ({time.perf_counter() - t0:.0f} s)")
        if n == 5:
            audit = layer_energies(model, fem, (VARIANTS[0], VARIANTS[1], VARIANTS[-1]))
    progress.step("patch tests")
    patches = [line for n in (4, 5, 8) for line in patch_tests(n)]
    progress.step("soft modes")
    modes = soft_modes()
    progress.close()

    names = [v.name for v in VARIANTS]
    lines = [
        "# Where the meshless cantilever's error comes from (cpu)",
        "",
        f"Machine: {describe()}. Written by `python -m bench.accuracy.mls_error_sources`. "
        "Each variant's small-strain statics solved directly (no dynamic relaxation); "
        "docs/accuracy_mls.md reads these tables.",
        "",
        f"Cantilever {beam.length * 1e3:.0f} x {beam.width * 1e3:.0f} x "
        f"{beam.height * 1e3:.0f} mm, E = {beam.youngs_modulus / 1e6:g} MPa, "
        f"nu = {beam.poisson_ratio}, under gravity. Reference: scikit-fem, P2 tetrahedra, "
        f"{FEM_CELLS} cells across, graded as x = L s^{FEM_GRADE:g} toward the clamp, on the "
        "lattice's geometry (clamp plane between the last clamped and first free layer, free "
        "end half a layer past the last). Each cell: the tip's error, and in brackets its "
        "split into a rotation at the root and a scaled curvature (w_h - w_fem = a x / L + "
        "b w_fem, a and b in units of the FEM tip).",
        "",
        "| across | phyxels | clamp plane mm | free length mm | FEM tip mm | "
        + " | ".join(names) + " |",
        "|---:|---:|---:|---:|---:|" + "---:|" * len(names),
        *tips,
    ]
    if audit:
        lines += ["", "The FEM field's energy as the model counts it, layer by layer from the "
                  "clamp, 5 across: the layer's share of the FEM energy, then each variant's "
                  "count over the FEM's (nodal + cell + stabilisation):", "",
                  "| free layer | share | " + " | ".join(
                      (VARIANTS[0].name, VARIANTS[1].name, VARIANTS[-1].name)) + " |",
                  "|---:|---:|---:|---:|---:|", *audit,
                  "", "(the last row: the nodal energy of the clamped phyxels' own rows, over "
                  "the FEM's whole)"]
    lines += ["", "Patch tests on a free 40 x 10 x 10 mm box: energy over the exact one, the "
              "model's nodal part and cell term, the stabilisation term it had before (every "
              "row), and the model's energy (nodal + cell) by phyxel class (faces touched) "
              "over the exact energy of their cells:", "",
              "| field | nodal | cell | stabilisation (before) | interior | face | edge | "
              "corner |", "|---|---:|---:|---:|---:|---:|---:|---:|", *patches,
              "", "Soft modes of a free 8 x 8 x 8 lattice (4 mm): rigid modes found, the "
              "three lowest other eigenvalues of M^-1 K over the largest, and omega_max "
              "[rad/s]:", "",
              "| energy | rigid | 1st | 2nd | 3rd | omega_max |", "|---|---:|---:|---:|---:|---:|",
              *modes]
    write_doc("mls_error_sources-cpu.md", lines)


if __name__ == "__main__":
    main()
