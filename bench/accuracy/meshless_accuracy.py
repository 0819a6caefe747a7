"""Elastic accuracy of the meshless solver: the cantilever's static tip deflection against
scikit-fem (linear elasticity on quadratic tetrahedra, refined until it converged) and
Euler-Bernoulli, over phyxel spacings, with the cost of each.

The beam (``reference/cantilever.py``: 60 x 10 x 10 mm, E = 1 MPa, nu = 0.45, clamped at
x = 0) starts at rest and is relaxed dynamically: damping 175 /s (about twice its first
bending frequency) for SETTLE_S of simulated time, after which the tip moves by less than
0.1 % per frame. The tip is read at the centre of the free end through eq. 5. The meshless
body has the references' geometry at every resolution (a clamped slab of whole cells behind
x = 0); the table gives the clamp plane and free length measured on its phyxel lattice.
Each resolution runs under both integrators (explicit substeps, implicit backward-Euler
steps), the explicit one only up to EXPLICIT_ACROSS on the CPU (at 20 across it needs some
30,000 substeps of 52,000 phyxels).

    .venv/bin/python -m bench meshless_accuracy [--device cuda:0] [--across 4,5,8,10,20]
        [--output meshless_accuracy-cpu.md]
    # writes docs/results/meshless_accuracy-<device>.md (or --output)
"""

from __future__ import annotations

import argparse
import time

import warp as wp

from bench.machine import Progress, commit, describe, device_bench, write_doc
from surgical_cut.cut_surface import NodeCoupling
from surgical_cut.meshless import (Control, ImplicitSolver, Model, Solver, Substepper,
                                   sample_phyxels)
from surgical_cut.meshless.sampling import PhyxelSamples
from surgical_cut.reference.cantilever import (Cantilever, euler_bernoulli_tip_deflection,
                                               fem_tip_deflection)
from surgical_cut.scene import load_scene

SETTLE_S = 0.3
#: [s] a frame of the dynamic relaxation (the static tip it settles to does not depend on it)
FRAME_S = 0.01
ACROSS = {"cpu": (4, 5, 8, 10, 20), "cuda": (4, 5, 8, 10, 14, 20)}
#: the finest resolution the explicit integrator runs at, by device kind
EXPLICIT_ACROSS = {"cpu": 10, "cuda": 20}
INTEGRATORS = ("implicit", "explicit")
FEM_CELLS = (2, 4, 6)  # cells across the height; the last is the reference


def lattice_geometry(samples: PhyxelSamples) -> tuple[float, float]:
    """The clamp plane [m] of a sampled cantilever, between its last clamped and first free
    layer of phyxels, and its free length [m], from there to half a layer past the last."""
    x = samples.positions[:, 0]
    last_fixed, first_free = x[samples.fixed].max(), x[~samples.fixed].min()
    plane = 0.5 * (last_fixed + first_free)
    return plane, x.max() + 0.5 * (first_free - last_fixed) - plane


def tip_deflection(beam: Cantilever, across: int, device: str,
                   integrator: str = "explicit") -> dict:
    spacing = beam.height / across
    scene = load_scene(beam.scene(spacing, damping=175.0))
    t0 = time.perf_counter()
    samples = sample_phyxels(scene, device=device)
    clamp_plane, free_length = lattice_geometry(samples)
    model = Model(samples, scene.material, spacing, device)
    kind = ImplicitSolver if integrator == "implicit" else Solver
    solver = kind(model, scene.gravity, scene.material.damping)
    stepper = Substepper(solver)
    build = time.perf_counter() - t0
    probe = NodeCoupling(model, beam.tip[None])
    control = Control(device)
    substeps = 0
    t0 = time.perf_counter()
    last = 0.0
    for _ in range(round(SETTLE_S / FRAME_S)):
        stats = stepper.frame(control, FRAME_S)
        substeps += stats.substeps
        tip, _ = probe.displacements(solver, stepper.state)
        last, now = -float(tip.numpy()[0, 2]), last
    wp.synchronize_device(device)
    run = time.perf_counter() - t0
    return {"across": across, "spacing": spacing, "phyxels": model.count,
            "clamp_depth": beam.clamp_depth(spacing), "clamp_plane": clamp_plane,
            "free_length": free_length, "tip": last,
            "integrator": integrator,
            "drift": abs(last - now) / abs(last), "substeps": substeps, "run_s": run,
            "substep_s": run / substeps, "build_s": build}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--across", help="phyxels across the beam's height, comma separated "
                        "(default: 4,5,8,10,20 on the CPU, 4,5,8,10,14,20 on a GPU)")
    parser.add_argument("--output", help="the results file's name in docs/results/ "
                        "(default: meshless_accuracy-<device kind>.md)")
    args, kind = device_bench(parser)
    across_list = ([int(a) for a in args.across.split(",")] if args.across else
                   list(ACROSS[kind]))
    runs = [(n, integrator) for n in across_list for integrator in INTEGRATORS
            if integrator == "implicit" or n <= EXPLICIT_ACROSS[kind]]
    beam = Cantilever()
    fem = {}
    progress = Progress(len(FEM_CELLS) + len(runs))
    for cells in FEM_CELLS:
        progress.step(f"scikit-fem, {cells} cells across")
        t0 = time.perf_counter()
        fem[cells] = (fem_tip_deflection(beam, cells), time.perf_counter() - t0)
        progress.say(f"scikit-fem {cells} cells across: {fem[cells][0] * 1e3:.4f} mm")
    reference = fem[FEM_CELLS[-1]][0]
    beam_theory = euler_bernoulli_tip_deflection(beam)
    rows = []
    for across, integrator in runs:
        progress.step(f"meshless, {across} phyxels across, {integrator}")
        r = tip_deflection(beam, across, args.device, integrator)
        r["error"] = r["tip"] / reference - 1
        rows.append(r)
        progress.say(f"{across:>3} across ({r['phyxels']} phyxels), {integrator}: tip "
                     f"{r['tip'] * 1e3:.4f} mm, {r['error']:+.1%} vs scikit-fem, "
                     f"{r['run_s']:.1f} s")
    progress.close()

    command = " ".join(["python -m bench meshless_accuracy"]
                       + ([f"--device {args.device}"] if kind == "cuda" else [])
                       + ([f"--across {args.across}"] if args.across else [])
                       + ([f"--output {args.output}"] if args.output else []))
    lines = [
        f"# Meshless elastic accuracy: cantilever ({kind})",
        "",
        f"Machine: {describe()}; device `{args.device}`. Code: {commit()}. Written by "
        f"`{command}`.",
        "",
        f"Beam {beam.length * 1e3:.0f} x {beam.width * 1e3:.0f} x {beam.height * 1e3:.0f} mm, "
        f"E = {beam.youngs_modulus / 1e6:g} MPa, nu = {beam.poisson_ratio}, "
        f"rho = {beam.density:g} kg/m^3, g = {beam.gravity} m/s^2, clamped at x = 0; static tip "
        f"deflection after {SETTLE_S} s of dynamic relaxation.",
        "",
        "References (nobody here wrote them):",
        "",
        "| reference | tip deflection mm | time s |",
        "|---|---:|---:|",
    ]
    for cells, (value, secs) in fem.items():
        lines.append(f"| scikit-fem P2 tetrahedra, {cells} cells across | {value * 1e3:.4f} | "
                     f"{secs:.1f} |")
    lines += [f"| Euler-Bernoulli q L^4 / (8 E I) | {beam_theory * 1e3:.4f} | |", "",
              f"Meshless (ours), error against scikit-fem with {FEM_CELLS[-1]} cells across. The "
              "body has the references' geometry at every resolution: its lattice's cells are "
              f"the spacing and its clamped slab is {beam.clamp * 1e3:g} mm rounded up to whole "
              "cells behind x = 0. "
              "Clamp plane and free length are measured on the phyxel lattice (between the "
              "last clamped and the first free layer; from there to half a layer past the "
              "last):",
              "",
              "| phyxels across | spacing mm | phyxels | clamp slab mm | clamp plane mm | "
              "free length mm | integrator | tip mm | error | last-frame drift | steps | "
              "step ms | run s |",
              "|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['across']} | {r['spacing'] * 1e3:.3f} | {r['phyxels']:,} | "
                     f"{r['clamp_depth'] * 1e3:.3f} | "
                     f"{round(r['clamp_plane'] * 1e3, 3) + 0.0:.3f} | "
                     f"{r['free_length'] * 1e3:.3f} | {r['integrator']} | "
                     f"{r['tip'] * 1e3:.4f} | {r['error']:+.1%} | {r['drift']:.1e} | "
                     f"{r['substeps']:,} | {r['substep_s'] * 1e3:.3f} | {r['run_s']:.1f} |")
    skipped = [n for n in across_list if n > EXPLICIT_ACROSS[kind]]
    if skipped:
        lines += ["", f"Explicit not run at {', '.join(map(str, skipped))} across on this "
                  f"device (above {EXPLICIT_ACROSS[kind]}: tens of thousands of substeps of "
                  "the finest body)."]
    finest = max(rows, key=lambda r: r["across"])
    worst = max((r for r in rows if r["across"] == finest["across"]),
                key=lambda r: abs(r["error"]))
    goal = "met" if abs(worst["error"]) <= 0.05 else "missed"
    lines += ["", f"Goal (within 5 % of scikit-fem at the finest resolution here, "
              f"{finest['across']} across, every integrator run): **{goal}** "
              f"({worst['error']:+.1%}). Where the error comes from and what closed most of "
              "it: docs/accuracy_mls.md."]
    write_doc(args.output or f"meshless_accuracy-{kind}.md", lines)


if __name__ == "__main__":
    main()
