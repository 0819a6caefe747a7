"""CG iterations, and products with A a solve, of coarse spaces richer than the solver's.

Issue 5's 4 ms frame at 100k phyxels leaves CG about 30 products with A
(``docs/gpu_frame_budget.md``). This bench asks whether a better preconditioner buys that.
It takes one system of a cutting frame, a block of about ``--phyxels`` phyxels halfway
along the incision (``A dv = b`` of the frame's step: the solver's frozen tangents, its
right-hand side; no contact, since the incision's blade only cuts). It assembles A there,
its free rows and columns, by products with A, one colour of phyxels and one axis at a
time. Then it solves the system in numpy with each preconditioner, stopping as the solver
does (``bench.convergence.cg_preconditioners.pcg``; Jacobi here is the solver's, A's 3 x 3 diagonal
blocks B):

- ``jacobi``: B^-1 r;
- ``two-level``: additive, B^-1 r + P (P^T A P)^-1 P^T r, P of aggregates (cubes of
  ``side`` spacings: the solver's kind), with translations or also rotations (6 modes an
  aggregate), tentative or smoothed (P <- (I - 4 / (3 rho) B^-1 A) P, rho the largest
  eigenvalue of B^-1 A: smoothed aggregation);
- ``V(1,1)``: multiplicative, a damped Jacobi sweep, the smoothed coarse correction, a
  sweep; 3 products with A an iteration (the second sweep's, the coarse residual's and CG's
  own).

Iteration counts and products only: what a product costs on a GPU is in
``docs/results/kernel_times-cuda.md``.

    .venv/bin/python -m bench coarse_spaces [--phyxels 10000]
    # writes docs/results/coarse_spaces-cpu.md
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import scipy.sparse as sp
import warp as wp
from scipy.spatial import cKDTree

from bench.convergence.cg_preconditioners import block_jacobi, pcg
from bench.machine import Progress, describe, write_doc
from bench.scenes import FRAME, push_poses, scene_with, tool_path
from surgical_cut import Simulation
from surgical_cut.meshless.implicit.coarse import coarse_aggregates


def mid_incision(phyxels: int) -> Simulation:
    """The block after the first half of the incision's frames, on the CPU."""
    sim = Simulation(scene_with(phyxels), device="cpu")
    traj = tool_path(sim.scene)
    frames = int(traj.duration / FRAME)
    for f in range(frames // 2):
        push_poses(sim, traj, f * FRAME, (f + 1) * FRAME)
        sim.step(FRAME)
    return sim


def assemble(sim: Simulation) -> sp.csr_matrix:
    """A (3N, 3N) of the solver's last step, by products with A: phyxels of one colour lie
    more than A's reach (two support radii) apart, so a product with the unit vectors of a
    colour and axis is that many columns at once, each row's from the one phyxel of the
    colour in reach."""
    solver, model = sim.body.solver, sim.body.model
    rest = model.rest.numpy().astype(np.float64)
    reach = 2.0 * float(model.radii.numpy().max())
    lattice = np.round((rest - rest.min(axis=0)) / model.spacing).astype(np.int64)
    k = int(np.floor(reach / model.spacing)) + 1  # apart by k spacings along some axis
    colour = (lattice % (2 * k)) @ np.array([4 * k * k, 2 * k, 1])
    x = wp.zeros(model.count, dtype=wp.vec3)
    rows, cols, vals = [], [], []
    for c in np.unique(colour):
        members = np.flatnonzero(colour == c)
        near = cKDTree(rest[members])
        for axis in range(3):
            e = np.zeros((model.count, 3), np.float32)
            e[members, axis] = 1.0
            x.assign(e)
            y = solver.matrix_action(x)
            hit = np.flatnonzero(np.abs(y).sum(axis=1) > 0)
            dist, owner = near.query(rest[hit], distance_upper_bound=reach * (1 + 1e-6))
            hit, owner = hit[np.isfinite(dist)], owner[np.isfinite(dist)]
            for row in range(3):
                rows.append(3 * hit + row)
                cols.append(3 * members[owner] + axis)
                vals.append(y[hit, row])
    n = 3 * model.count
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(n, n))


def diagonal_blocks(a: sp.csr_matrix) -> np.ndarray:
    """The 3 x 3 diagonal blocks (N, 3, 3) of ``a`` (3N, 3N)."""
    coo = a.tocoo()
    own = coo.row // 3 == coo.col // 3
    blocks = np.zeros((a.shape[0] // 3, 3, 3))
    blocks[coo.row[own] // 3, coo.row[own] % 3, coo.col[own] % 3] = coo.data[own]
    return blocks


def aggregate_modes(rest: np.ndarray, spacing: float, side: int,
                    rotations: bool) -> sp.csr_matrix:
    """Tentative P (3N, modes): each aggregate's translations (the solver's aggregates,
    ``coarse_aggregates``), and its rotations about its centroid (lever in spacings) when
    ``rotations``."""
    agg = coarse_aggregates(rest, np.zeros(len(rest), bool), spacing, side)[0]
    modes = 6 if rotations else 3
    n = len(rest)
    rows, cols, vals = [], [], []
    for axis in range(3):
        rows.append(3 * np.arange(n) + axis)
        cols.append(modes * agg + axis)
        vals.append(np.ones(n))
    if rotations:
        centre = np.zeros((agg.max() + 1, 3))
        np.add.at(centre, agg, rest)
        lever = (rest - (centre / np.bincount(agg)[:, None])[agg]) / spacing
        for about in range(3):
            turn = np.cross(np.eye(3)[about], lever)
            for axis in range(3):
                rows.append(3 * np.arange(n) + axis)
                cols.append(modes * agg + 3 + about)
                vals.append(turn[:, axis])
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(3 * n, modes * (agg.max() + 1)))


#: The two-level spaces tried: aggregate sides, then also the V-cycle's.
TWO_LEVEL_SIDES, CYCLE_SIDES = (3, 4, 5), (3, 5)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--phyxels", type=int, default=10_000)
    args = parser.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    progress = Progress(3 + 4 * len(TWO_LEVEL_SIDES) + 2 * len(CYCLE_SIDES), unit="step")
    progress.step(f"the incision's first half, {args.phyxels:,} phyxels")
    sim = mid_incision(args.phyxels)
    solver, model = sim.body.solver, sim.body.model
    free = np.flatnonzero(model.fixed.numpy() == 0)
    dof = (3 * free[:, None] + np.arange(3)).ravel()
    progress.step("A assembled by products")
    full = assemble(sim)
    asymmetry = abs(full[dof][:, dof] - full[dof][:, dof].T).max() / abs(full).max()
    a = (0.5 * (full + full.T))[dof][:, dof].tocsr()
    b = solver.right_hand_side.astype(np.float64).ravel()[dof]
    rest = model.rest.numpy().astype(np.float64)[free]
    jacobi = block_jacobi(np.linalg.inv(diagonal_blocks(a)))
    v = np.random.default_rng(0).normal(size=len(b))
    for _ in range(50):  # power iteration for rho(B^-1 A)
        v = jacobi @ (a @ v)
        rho = np.linalg.norm(v)
        v /= rho
    floor = solver.stop_floor

    def count(precondition) -> int:
        return pcg(lambda x: a @ x, b, np.zeros_like(b), precondition, jacobi, lambda r: r,
                   solver.tolerance ** 2, floor)

    def coarse(side: int, rotations: bool, smoothed: bool):
        p = aggregate_modes(rest, model.spacing, side, rotations)
        if smoothed:
            p = (p - (4.0 / (3.0 * rho)) * jacobi @ (a @ p)).tocsr()
        return p, p.T.tocsr(), np.linalg.inv((p.T @ a @ p).toarray())

    progress.step("CG with jacobi")
    rows = [("jacobi", "", 0, 0.0, count(lambda r: jacobi @ r), 1)]
    for side in TWO_LEVEL_SIDES:
        for rotations in (False, True):
            for smoothed in (False, True):
                progress.step(f"CG two-level, cubes of {side}")
                p, pt, inverse = coarse(side, rotations, smoothed)
                k = count(lambda r: jacobi @ r + p @ (inverse @ (pt @ r)))
                rows.append(("two-level", f"cubes of {side}, "
                             f"{'rotations' if rotations else 'translations'}, "
                             f"{'smoothed' if smoothed else 'tentative'}", p.shape[1],
                             p.nnz / p.shape[0], k, 1))
    for side in CYCLE_SIDES:
        for rotations in (False, True):
            progress.step(f"CG V(1,1), cubes of {side}")
            p, pt, inverse = coarse(side, rotations, True)
            omega = 1.0 / rho

            def cycle(r):
                x = omega * (jacobi @ r)
                x += p @ (inverse @ (pt @ (r - a @ x)))
                return x + omega * (jacobi @ (r - a @ x))

            rows.append(("V(1,1)", f"cubes of {side}, "
                         f"{'rotations' if rotations else 'translations'}, smoothed",
                         p.shape[1], p.nnz / p.shape[0], count(cycle), 3))
    progress.close()
    lines = ["# Coarse spaces richer than the solver's: CG iterations and products with A", "",
             f"Machine: {describe()}. Written by `.venv/bin/python -m bench coarse_spaces "
             f"--phyxels {args.phyxels}`. One system: the block of {model.count} phyxels "
             f"({len(free)} free) halfway along the incision, A assembled by products "
             f"({a.nnz / len(b):.0f} nonzeros a row; the free block symmetric to "
             f"{asymmetry:.1e} of the largest entry, then symmetrised), rho(B^-1 A) = "
             f"{rho:.2f}; the solver's stopping rule (see the module's docstring). The "
             f"solver's own coarse space here: {solver.coarse_size} unknowns (cubes of "
             f"{solver.coarse_side}). Products a solve = iterations x products an iteration; "
             "a smoothed P is not free either: P r and P^T r read its nonzeros (A has "
             f"{a.nnz / len(b):.0f} a row).",
             "", "| preconditioner | coarse space | coarse unknowns | P nonzeros a row | "
             "iterations | products with A a solve |", "|---|---|---:|---:|---:|---:|"]
    for name, space, size, fill, k, per in rows:
        lines.append(f"| {name} | {space} | {size} | {fill:.1f} | {k} | {k * per} |")
    print(*lines[-len(rows):], sep="\n")
    write_doc("coarse_spaces-cpu.md", lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
