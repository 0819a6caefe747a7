"""Our meshless solver beside Newton's tetrahedral soft bodies (VBD and XPBD), the peer a user
would pick instead, on the same cantilever and the same clamped block, timed in one run.

Cantilever (``reference/cantilever.py``): Newton's ``add_soft_grid`` builds the beam from
hexahedral cells split into tetrahedra (Neo-Hookean, the same Lamé parameters), its x = 0
face fixed, and each solver runs SETTLE_S of simulated time from rest in frames of 1/60 s
with a grid of substeps x iterations; the tip deflection is the mean over the last
AVERAGE_S (a solver that still rings is averaged about its static value) and its error is
against scikit-fem. Frame time: wall time per 1/60 s of simulated time (CUDA graph per
frame on GPUs, for ours and Newton alike). Matched accuracy: the cheapest Newton setting
whose error is no larger than ours at the same resolution; the figure is the ratio of frame
times. The clamped block is the default scene's (60 x 40 x 20 mm, both x ends fixed;
``bench.scenes.block_scene``), at the same 4 mm resolution for all: frame time and the sag
of its middle after SETTLE_S.

    .venv/bin/python -m bench newton_peer [--device cuda:0]
    # writes docs/results/newton_peer-<device>.md
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import warp as wp

from bench.machine import Progress, describe, device_bench, write_doc
from bench.scenes import BLOCK_SIZE, FRAME, block_scene
from surgical_cut.cut_surface import NodeCoupling
from surgical_cut.meshless import Control, Model, Solver, Substepper, sample_phyxels
from surgical_cut.reference.cantilever import Cantilever, fem_tip_deflection
from surgical_cut.scene import load_scene

SETTLE_S = 0.5
AVERAGE_S = 0.1
ACROSS = {"cpu": (4,), "cuda": (4, 8)}
SETTINGS = {"cpu": {"vbd": ((10, 10), (40, 10)), "xpbd": ((10, 10), (40, 10))},
            "cuda": {"vbd": ((10, 10), (40, 10), (40, 40), (160, 10), (160, 40), (640, 10)),
                     "xpbd": ((10, 10), (40, 10), (40, 40), (160, 10), (160, 40), (640, 10))}}
BLOCK_CELL = 0.004


def _frames(step_frame, read, device: str) -> tuple[list[float], float]:
    """Runs SETTLE_S of frames; returns the readings of the last AVERAGE_S and the wall time
    per frame [s] (first frame, which compiles and captures, excluded)."""
    frames = round(SETTLE_S / FRAME)
    keep = round(AVERAGE_S / FRAME)
    values = []
    step_frame()
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    for k in range(1, frames):
        step_frame()
        if k >= frames - keep:
            values.append(read())
    wp.synchronize_device(device)
    return values, (time.perf_counter() - t0) / (frames - 1)


def ours(scene_dict: dict, spacing: float, probe: np.ndarray, device: str) -> dict:
    scene = load_scene(scene_dict)
    model = Model(sample_phyxels(scene, device=device), scene.material, spacing, device)
    solver = Solver(model, scene.gravity, scene.material.damping)
    stepper = Substepper(solver)
    coupling = NodeCoupling(model, probe[None])
    control = Control(device)
    values, frame_s = _frames(
        lambda: stepper.frame(control, FRAME),
        lambda: -float(coupling.displacements(solver, stepper.state)[0].numpy()[0, 2]), device)
    return {"solver": "ours (meshless MLS)", "setting": f"{model.count} phyxels",
            "value": float(np.mean(values)), "spread": float(np.ptp(values)),
            "frame_s": frame_s}


def newton_body(kind: str, substeps: int, iterations: int, origin, size, cell: float,
                material, fix: dict, probe: np.ndarray, device: str, damping: float) -> dict:
    import newton

    lam, mu = material
    dims = [max(1, round(s / cell)) for s in size]
    builder = newton.ModelBuilder()
    builder.add_soft_grid(pos=wp.vec3(*origin), rot=wp.quat_identity(), vel=wp.vec3(0.0),
                          dim_x=dims[0], dim_y=dims[1], dim_z=dims[2], cell_x=size[0] / dims[0],
                          cell_y=size[1] / dims[1], cell_z=size[2] / dims[2], density=1050.0,
                          k_mu=mu, k_lambda=lam, k_damp=damping, **fix)
    if kind == "vbd":
        builder.color()
    model = builder.finalize(device=device)
    if kind == "vbd":
        solver = newton.solvers.SolverVBD(model=model, iterations=iterations,
                                          particle_enable_self_contact=False,
                                          particle_enable_tile_solve=False)
    else:
        solver = newton.solvers.SolverXPBD(model=model, iterations=iterations)
    states = [model.state(), model.state()]
    control = model.control()
    rest = states[0].particle_q.numpy().copy()
    node = int(np.argmin(np.linalg.norm(rest - probe, axis=1)))
    dt = FRAME / substeps

    def simulate():
        for _ in range(substeps):
            states[0].clear_forces()
            solver.step(states[0], states[1], control, None, dt)
            states.reverse()

    graph = []

    def step_frame():
        if graph and graph[0] is not None:
            wp.capture_launch(graph[0])
        elif wp.get_device(device).is_cuda and substeps % 2 == 0 and graph == []:
            simulate()  # loads the kernels; an even count ends in states[0] again
            try:
                with wp.ScopedCapture(device=device) as capture:
                    simulate()
                graph.append(capture.graph)
            except Exception as exc:  # a solver that cannot be captured runs launch by launch
                print(f"no CUDA graph for Newton {kind}: {exc}", flush=True)
                graph.append(None)
        elif graph and graph[0] is None:
            simulate()
        else:
            simulate()

    values, frame_s = _frames(
        step_frame, lambda: -float(states[0].particle_q.numpy()[node, 2] - rest[node, 2]),
        device)
    return {"solver": f"Newton {kind.upper()} (tetrahedra)",
            "setting": f"{model.particle_count} particles, {model.tet_count} tets, "
                       f"{substeps} substeps x {iterations} iterations",
            "value": float(np.mean(values)), "spread": float(np.ptp(values)),
            "frame_s": frame_s}


def _finite(row: dict, limit: float) -> bool:
    return bool(np.isfinite(row["value"]) and abs(row["value"]) < limit)


def main() -> None:
    args, kind = device_bench(argparse.ArgumentParser(description=__doc__.split("\n")[0]))
    settings_count = sum(len(s) for s in SETTINGS[kind].values())
    progress = Progress(1 + len(ACROSS[kind]) * (1 + settings_count) + 1 + len(SETTINGS[kind]))
    beam = Cantilever()
    lam, mu = load_scene(beam.scene(beam.height / 4, damping=0.0)).material.lame
    progress.step("scikit-fem cantilever reference")
    reference = fem_tip_deflection(beam, 6)
    progress.say(f"scikit-fem: {reference * 1e3:.4f} mm")

    sections = []
    for across in ACROSS[kind]:
        h = beam.height / across
        progress.step(f"cantilever, {across} across: ours")
        rows = [ours(beam.scene(h, damping=175.0), h, beam.tip, args.device)]
        for solver_kind, settings in SETTINGS[kind].items():
            for substeps, iterations in settings:
                progress.step(f"cantilever, {across} across: Newton {solver_kind.upper()} "
                              f"{substeps} x {iterations}")
                rows.append(newton_body(
                    solver_kind, substeps, iterations, (0.0, -beam.width / 2, -beam.height / 2),
                    (beam.length, beam.width, beam.height), h, (lam, mu),
                    {"fix_left": True}, beam.tip, args.device, 0.0))
        for r in rows:
            r["error"] = r["value"] / reference - 1 if _finite(r, beam.length) else np.nan
            progress.say(f"{across} across: {r['solver']:>26} {r['setting']:>55}: "
                         f"{r['error']:+.1%} {r['frame_s'] * 1e3:9.1f} ms/frame")
        sections.append((across, rows))

    block_rows = []
    block = block_scene(BLOCK_CELL, BLOCK_CELL)
    lam_b, mu_b = load_scene(block).material.lame
    middle = np.array([0.0, 0.0, BLOCK_SIZE[2] / 2])
    progress.step("block: ours")
    block_rows.append(ours(block, BLOCK_CELL, middle, args.device))
    for solver_kind, settings in SETTINGS[kind].items():
        substeps, iterations = settings[1]
        progress.step(f"block: Newton {solver_kind.upper()} {substeps} x {iterations}")
        block_rows.append(newton_body(
            solver_kind, substeps, iterations, tuple(-BLOCK_SIZE / 2), tuple(BLOCK_SIZE),
            BLOCK_CELL, (lam_b, mu_b), {"fix_left": True, "fix_right": True}, middle,
            args.device, 0.0))
    progress.close()
    for r in block_rows:
        print(f"block: {r['solver']:>26} {r['setting']:>55}: sag {r['value'] * 1e3:.2f} mm "
              f"{r['frame_s'] * 1e3:9.1f} ms/frame", flush=True)

    lines = [f"# Ours beside Newton's soft bodies ({kind})", "",
             f"Machine: {describe()}; device `{args.device}`. Written by `python -m "
             f"bench newton_peer{' --device ' + args.device if kind == 'cuda' else ''}`, "
             "everything timed in the same run.", "",
             f"Cantilever tip against scikit-fem ({reference * 1e3:.4f} mm, P2 tetrahedra, 6 "
             f"cells across); mean over the last {AVERAGE_S} s of {SETTLE_S} s from rest, "
             f"spread = its range (a solver still ringing). Frame = 1/{1 / FRAME:g} s "
             "simulated.", ""]
    for across, rows in sections:
        lines += [f"## {across} cells / phyxels across the beam's height", "",
                  "| solver | setting | tip error | spread mm | ms per frame |",
                  "|---|---|---:|---:|---:|"]
        for r in rows:
            err = "diverged" if np.isnan(r["error"]) else f"{r['error']:+.1%}"
            lines.append(f"| {r['solver']} | {r['setting']} | {err} | "
                         f"{r['spread'] * 1e3:.3f} | {r['frame_s'] * 1e3:.1f} |")
        mine = rows[0]
        for label in ("VBD", "XPBD"):
            good = [r for r in rows[1:] if label in r["solver"] and not np.isnan(r["error"])
                    and abs(r["error"]) <= abs(mine["error"])]
            if good:
                best = min(good, key=lambda r: r["frame_s"])
                lines.append(f"\nMatched accuracy, Newton {label}: {best['setting']} is the "
                             f"cheapest at least as accurate as ours; its frame takes "
                             f"**{best['frame_s'] / mine['frame_s']:.1f}x** ours.")
            else:
                lines.append(f"\nMatched accuracy, Newton {label}: no setting tried reached our "
                             f"error ({mine['error']:+.1%}) at this resolution.")
                tried = [r for r in rows[1:] if label in r["solver"]
                         and not np.isnan(r["error"]) and abs(r["error"]) < 1]
                if tried:
                    best = min(tried, key=lambda r: abs(r["error"]))
                    lines.append(f"The closest, {best['setting']}, is {best['error']:+.1%} at "
                                 f"**{best['frame_s'] / mine['frame_s']:.1f}x** our frame time.")
        lines.append("")
    lines += ["## The default clamped block (4 mm cells, both x ends fixed, gravity)", "",
              "| solver | setting | sag of the top's middle mm | ms per frame |",
              "|---|---|---:|---:|"]
    for r in block_rows:
        sag = f"{r['value'] * 1e3:.3f}" if _finite(r, BLOCK_SIZE[0]) else "diverged"
        lines.append(f"| {r['solver']} | {r['setting']} | {sag} | {r['frame_s'] * 1e3:.1f} |")
    write_doc(f"newton_peer-{kind}.md", lines)


if __name__ == "__main__":
    main()
