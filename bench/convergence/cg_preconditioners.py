"""CG iterations of the implicit solver with a Jacobi preconditioner and with two-level ones.

The default scene's incision (implicit, CPU): every frame, the system the solver solves
(``A dv = b``, A = M (1 + c dt) + dt^2 K, contact-filtered) is taken as it stands and solved
again in numpy with each preconditioner, stopping as the solver does: when r.z (each
preconditioner's own) falls to the floor, or to CG_TOLERANCE^2 of Jacobi's r.z at the
start:

- ``jacobi``: B^-1 r, the solver's block-Jacobi preconditioner alone (B: A's 3 x 3
  diagonal blocks);
- ``two-level``: additive, B^-1 r + P (P^T A P)^-1 P^T r, P the translations of aggregates
  of 2 x 2 x 2 phyxels (fixed ones left out), the coarse operator probed from A this frame;
- ``two-level, stale``: the same with the coarse operator of the first frame, never rebuilt;
- ``the solver``: its own count (two-level, aggregates of ``COARSE_SIDES``, the operator of
  its first step; its tolerance relative to Jacobi's r.z, see ``implicit``).

Iteration counts only: what an iteration costs is in ``bench.speed.cutting_speed``.

    .venv/bin/python -m bench cg_preconditioners   # writes docs/results/cg_preconditioners-cpu.md
"""

from __future__ import annotations

import argparse
import statistics
import sys

import numpy as np
import scipy.sparse as sp
import warp as wp

from bench.machine import describe, write_doc
from bench.scenes import FRAME, cutting, default_scene, push_poses, tool_path
from surgical_cut import Simulation
from surgical_cut.meshless import ImplicitSolver
from surgical_cut.meshless.implicit.solver import SolveRecord

AGGREGATE = 2  # phyxels along each side of an aggregate
METHODS = ("jacobi", "two-level", "two-level, stale", "the solver")


def pcg(apply_a, b, x0, precondition, jacobi, filtered, tolerance2, floor,
        max_iterations=1000) -> int:
    """Iterations of filtered PCG from ``x0`` until r.z <= max(tolerance2 r0.J r0, floor),
    J the Jacobi preconditioner (``jacobi``, (3N, 3N))."""
    x = x0.copy()
    r = filtered(b - apply_a(x))
    z = filtered(precondition(r))
    p, rz = z.copy(), r @ z
    stop = max(tolerance2 * (r @ (jacobi @ r)), floor)
    for k in range(max_iterations + 1):
        if rz <= stop:
            return k
        ap = apply_a(p)
        alpha = rz / (p @ ap)
        x += alpha * p
        r -= alpha * ap
        z = filtered(precondition(r))
        rz, rz_old = r @ z, rz
        p = z + (rz / rz_old) * p
    return max_iterations


def block_jacobi(inverse: np.ndarray) -> sp.csr_matrix:
    """B^-1 (3N, 3N), block-diagonal, of its inverse 3 x 3 blocks ``inverse`` (N, 3, 3)."""
    n = len(inverse)
    return sp.bsr_matrix((inverse, np.arange(n), np.arange(n + 1)), shape=(3 * n, 3 * n)).tocsr()


class Probe:
    """Hooks the solver's solves (``ImplicitSolver.on_solve``): each solve runs as the
    solver does, then is solved again with every preconditioner; ``counts[method]`` lists
    the iterations per solve."""

    def __init__(self, sim: Simulation):
        self.model = m = sim.body.model
        rest = m.rest.numpy().astype(np.float64)
        fixed = m.fixed.numpy() != 0
        cells = np.floor((rest - rest.min(axis=0)) / (AGGREGATE * m.spacing) + 1e-6).astype(int)
        _, aggregate = np.unique(cells[~fixed], axis=0, return_inverse=True)
        count = int(aggregate.max()) + 1
        self.prolong = np.zeros((3 * m.count, 3 * count))  # P: aggregate translations
        rows = np.flatnonzero(~fixed)
        for axis in range(3):
            self.prolong[3 * rows + axis, 3 * aggregate.ravel() + axis] = 1.0
        self.coarse_dofs = 3 * count
        self.counts = {name: [] for name in METHODS}
        self._stale = None
        self._x = wp.zeros(m.count, dtype=wp.vec3, device=m.device)

    def install(self, solver: ImplicitSolver) -> None:
        def solved(record: SolveRecord) -> None:
            self.counts["the solver"].append(record.iterations)
            self.compare(solver, record.rhs.astype(np.float64).ravel(),
                         record.start.astype(np.float64).ravel(),
                         record.normal.astype(np.float64),
                         record.block_inverse.astype(np.float64))

        solver.on_solve = solved

    def _apply(self, solver: ImplicitSolver, x: np.ndarray) -> np.ndarray:
        self._x.assign(x.reshape(-1, 3).astype(np.float32))
        return solver.matrix_action(self._x).ravel()

    def compare(self, solver, rhs, dv0, normal, inverse) -> None:
        def apply_a(x):
            return self._apply(solver, x)

        def filtered(r):
            r3 = r.reshape(-1, 3)
            return (r3 - (r3 * normal).sum(axis=1, keepdims=True) * normal).ravel()

        p = self.prolong
        coarse = p.T @ np.stack([apply_a(p[:, c]) for c in range(p.shape[1])], axis=1)
        fresh = np.linalg.inv(coarse)
        if self._stale is None:
            self._stale = fresh
        floor = solver.stop_floor
        tolerance2 = solver.tolerance ** 2
        jacobi = block_jacobi(inverse)
        for name, inverse_coarse in (("jacobi", None), ("two-level", fresh),
                                     ("two-level, stale", self._stale)):
            def precondition(r, ci=inverse_coarse):
                z = jacobi @ r
                return z if ci is None else z + p @ (ci @ (p.T @ r))
            self.counts[name].append(pcg(apply_a, rhs, dv0, precondition, jacobi, filtered,
                                         tolerance2, floor))


def main() -> int:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    scene = default_scene()
    sim = Simulation(scene, device="cpu")
    sim.body.substepper.use_graphs = False  # each solve runs through Python, to be probed
    probe = Probe(sim)
    probe.install(sim.body.solver)
    traj = tool_path(scene)
    t, solves = 0.0, []
    while t < traj.duration:
        push_poses(sim, traj, t, t + FRAME)
        t += FRAME
        before = len(probe.counts["the solver"])
        stats = sim.step(FRAME)
        if cutting(stats):
            solves += range(before, len(probe.counts["the solver"]))
    spikes = [k for k in solves if probe.counts["jacobi"][k] >= 60]
    lines = ["# CG preconditioners of the implicit solver", "",
             f"Machine: {describe()}. Written by `.venv/bin/python -m bench cg_preconditioners`"
             f". The default scene ({sim.phyxel_count} phyxels, implicit) along the incision: "
             f"{len(solves)} cutting frames, each frame's system solved again in numpy "
             "with each preconditioner, stopping as the solver does (see the module's "
             f"docstring). Coarse space: {probe.coarse_dofs} dofs (translations of "
             f"{AGGREGATE} x {AGGREGATE} x {AGGREGATE}-phyxel aggregates); the solver's own: "
             f"{sim.body.solver.coarse_size} dofs. Jacobi is the solver's own, its 3 x 3 "
             "diagonal blocks. The systems are those along the solver's own path. A count is "
             "not an accuracy: r.z with a coarse "
             "part weighs the smooth residual that Jacobi's leaves out, so at the floor a "
             "two-level solve is the more accurate. Iterations only: what an iteration "
             "costs is in `cutting_speed-cpu.md`.", "",
             "| preconditioner | median | p95 | max | median of the spike frames "
             f"({len(spikes)} with Jacobi >= 60) |", "|---|---:|---:|---:|---:|"]
    for name in METHODS:
        c = [probe.counts[name][k] for k in solves]
        s = [probe.counts[name][k] for k in spikes]
        lines.append(f"| {name} | {statistics.median(c):g} | {np.percentile(c, 95):.0f} | "
                     f"{max(c)} | {statistics.median(s) if s else float('nan'):g} |")
    print(*lines[-3:], sep="\n")
    write_doc("cg_preconditioners-cpu.md", lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
