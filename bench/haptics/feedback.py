"""Haptic feedback between frames: the hold of a frame's force and the local model against a
1 kHz reference.

One press, hold, cut and withdraw (``press_cut_withdraw``) on the default scene, a
``HapticDevice`` at 1 kHz on the hand's spring, closed through ``closed_loop`` three ways,
each with a fresh ``Simulation`` and device:

- ``hold``: ``HapticRenderer("hold")``, a frame every 17 ticks (17 ms, the whole tick count
  nearest 60 Hz): the frame's force held until the next one;
- ``local``: ``HapticRenderer("local")``, the same frames: the frame's contact linearised at
  its tool pose, plus the blade's cutting drag, each frame's change faded in over a frame;
- ``reference``: ``HapticRenderer("local", ramp_s=0)`` with a frame every tick, the
  simulation stepped at 1 kHz (offline: slow).

The device closes the loop, so the three trajectories differ a little; forces are compared
tick by tick on the common 1 kHz grid (the same script, so the same ticks). Per method: the
RMS of |F - F_ref| over the cycle and by phase of the script, the largest change of the
force between consecutive ticks, the peak |F|, the work the rendered force did on the device
(``LoopTrace.work_in``; negative: it took energy out) and the wall time of the loop. Figure:
docs/results/haptic_feedback.png.

    .venv/bin/python -m bench haptic_feedback [--device cpu]
    # writes docs/results/haptic_feedback.md and haptic_feedback.png
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bench.machine import RESULTS, Progress, commit, describe, device_bench, write_doc

#: [m] the middle of the cut's start on the default block's upper face (z = +10 mm; the
#: cut runs 20 mm along +y from here, inside the block's y extent of +-20 mm).
TOP = np.array([0.0, -0.01, 0.010])
#: Ticks between frames of the two 60 Hz methods.
FRAME_TICKS = 17
#: The script's phases [s] (``press_cut_withdraw``'s defaults: 0.5 s down, 0.5 s hold, a
#: 20 mm cut at 20 mm/s, 0.25 s hold, 0.5 s up): name -> (start, end).
PHASES = {"press + hold": (0.0, 1.0), "cut": (1.0, 2.0), "hold + withdraw": (2.0, 2.75)}
#: [s] the zoom panel's window, in the press (the tool reaches the face at about 0.28 s).
ZOOM = (0.40, 0.50)
#: Reference frames between progress lines.
PROGRESS_FRAMES = 250


@dataclass
class Run:
    """One method's loop: its ``trace``, wall time of the loop [s], of which in
    ``Simulation.step`` [s], the kernels' warm-up of its ``Simulation`` [s], and per frame
    the substeps, the model's stiffness k [N/m] (0 off contact) and blade depth [m]."""

    name: str
    trace: object = None
    wall_s: float = 0.0
    step_s: float = 0.0
    kernels_s: float = 0.0
    phyxels: int = 0
    substeps: list = field(default_factory=list)
    stiffness: list = field(default_factory=list)
    depth: list = field(default_factory=list)


def run_loop(name: str, device: str, mode: str, ramp_s: float | None, frame_ticks: int,
             progress: Progress) -> Run:
    """The closed loop of one method on a fresh default-scene ``Simulation`` and device."""
    from surgical_cut import Simulation, default_scene_path, load_scene
    from surgical_cut.haptics import HapticDevice, HapticRenderer, closed_loop, \
        press_cut_withdraw

    run = Run(name)
    sim = Simulation(load_scene(default_scene_path()), device=device)
    run.kernels_s, run.phyxels = sim.kernels_s, sim.phyxel_count
    renderer = HapticRenderer(mode) if ramp_s is None else HapticRenderer(mode, ramp_s=ramp_s)
    hand = HapticDevice(press_cut_withdraw(top=TOP))
    step, start = sim.step, [0.0]

    def timed_step(dt: float):  # the loop's own sim.step, timed and its models recorded
        t0 = time.perf_counter()
        stats = step(dt)
        run.step_s += time.perf_counter() - t0
        model = sim.local_model()
        run.substeps.append(stats.solver.substeps)
        run.stiffness.append(model.stiffness if model.in_contact else 0.0)
        run.depth.append(model.depth)
        frames = len(run.substeps)
        if frame_ticks == 1 and frames % PROGRESS_FRAMES == 0:
            progress.say(f"  {name}: {frames} frames ({frames * dt:.2f} s simulated) in "
                         f"{time.perf_counter() - start[0]:.0f} s")
        return stats

    sim.step = timed_step  # closed_loop calls the instance's step
    start[0] = time.perf_counter()
    run.trace = closed_loop(sim, renderer, hand, frame_ticks=frame_ticks)
    run.wall_s = time.perf_counter() - start[0]
    if not run.trace.finite:
        raise SystemExit(f"bench haptic_feedback: {name} rendered a non-finite force")
    return run


def render_times(trace) -> np.ndarray:
    """[s] the stamp each tick's force was rendered at (the device's time before its step)."""
    dt = trace.times[0]
    return trace.times - dt


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x ** 2))) if len(x) else float("nan")


def figure(runs: dict[str, Run], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {"hold": "tab:red", "local": "tab:blue", "reference": "black"}
    widths = {"hold": 1.0, "local": 1.2, "reference": 0.9}
    ref = runs["reference"].trace
    t = render_times(ref)
    fig = plt.figure(figsize=(11, 9), constrained_layout=True)
    grid = fig.add_gridspec(3, 1, height_ratios=[1.2, 0.8, 1.0])
    top, err, zoom = (fig.add_subplot(grid[i]) for i in range(3))
    shades = ("#f2f2f2", "#e0ecf8", "#f8efe0")
    for ax in (top, err):
        for (label, (a, b)), shade in zip(PHASES.items(), shades):
            ax.axvspan(a, b, color=shade, zorder=0)
    for label, (a, b) in PHASES.items():
        top.text(0.5 * (a + b), 1.01, label, transform=top.get_xaxis_transform(),
                 ha="center", va="bottom", fontsize=9)
    for name, r in runs.items():
        f = np.linalg.norm(r.trace.forces, axis=1)
        top.plot(t, f, color=colours[name], lw=widths[name], label=name,
                 drawstyle="steps-post")
        if name != "reference":
            e = np.linalg.norm(r.trace.forces - ref.forces, axis=1)
            err.plot(t, e, color=colours[name], lw=0.8, label=name, drawstyle="steps-post")
        w = (t >= ZOOM[0]) & (t <= ZOOM[1])
        zoom.plot(t[w] * 1e3, f[w], color=colours[name], lw=widths[name] + 0.3, label=name,
                  drawstyle="steps-post", marker="." if name == "hold" else None, ms=2)
    top.axvspan(*ZOOM, color="grey", alpha=0.25, lw=0, zorder=1)
    top.set_ylabel("|F| [N]")
    top.set_xlim(t[0], t[-1])
    top.legend(loc="upper left", fontsize=9)
    err.set_ylabel("|F - F_ref| [N]")
    err.set_xlabel("t [s]")
    err.set_xlim(t[0], t[-1])
    err.legend(loc="upper left", fontsize=9)
    zoom.set_title(f"zoom: {ZOOM[0] * 1e3:.0f} to {ZOOM[1] * 1e3:.0f} ms, pressing "
                   f"(frames every {FRAME_TICKS} ms for hold and local)", fontsize=10)
    zoom.set_xlabel("t [ms]")
    zoom.set_ylabel("|F| [N]")
    zoom.legend(loc="upper left", fontsize=9)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    print(f"wrote {path}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args, kind = device_bench(parser)
    from surgical_cut.haptics.renderer import DEFAULT_MAX_STIFFNESS

    methods = {"hold": ("hold", None, FRAME_TICKS), "local": ("local", None, FRAME_TICKS),
               "reference": ("local", 0.0, 1)}
    progress = Progress(len(methods))
    runs: dict[str, Run] = {}
    for name, (mode, ramp_s, ticks) in methods.items():
        progress.step(f"{name} (a frame every {ticks} tick{'s' * (ticks > 1)})")
        runs[name] = run_loop(name, args.device, mode, ramp_s, ticks, progress)
        r = runs[name]
        progress.say(f"{name}: {r.trace.frames} frames, {len(r.trace.forces)} ticks in "
                     f"{r.wall_s:.1f} s ({r.step_s:.1f} s in Simulation.step)")
    progress.close()

    ticks_of = {name: m[2] for name, m in methods.items()}
    ref = runs["reference"].trace
    ticks = {len(r.trace.forces) for r in runs.values()}
    if len(ticks) != 1:
        raise SystemExit(f"bench haptic_feedback: the runs have different tick counts {ticks}")
    t = render_times(ref)
    masks = {label: (t >= a) & (t < b) for label, (a, b) in PHASES.items()}
    masks[list(PHASES)[-1]] |= t >= PHASES[list(PHASES)[-1]][1]  # the last tick or two
    from surgical_cut import default_scene_path, load_scene

    scene = load_scene(default_scene_path())

    header = ("| method | frames | RMS error [N] | " + " | ".join(PHASES) +
              " | largest jump [N] | peak abs(F) [N] | work_in [mJ] | "
              "max abs(x - x_ref) [mm] | wall [s] |")
    lines = [
        "# Haptic feedback between frames: hold and local model against a 1 kHz reference",
        "",
        f"Machine: {describe()}; Warp device `{args.device}`; code at commit {commit()}. "
        "Regenerate: `.venv/bin/python -m bench haptic_feedback` "
        "(bench/haptics/feedback.py; the reference alone takes about a minute on this CPU).",
        "",
        f"One run each of `surgical_cut.haptics.closed_loop` on the default scene "
        f"({runs['reference'].phyxels} phyxels, `{scene.integrator}` integrator) with a "
        "fresh `Simulation` and `HapticDevice` "
        f"(1 kHz, 0.08 kg on the hand's 300 N/m, 3 N s/m) following "
        f"`press_cut_withdraw(top=({TOP[0]:g}, {TOP[1]:g}, {TOP[2]:g}) m)`: from 5 mm above "
        "the block's upper face (z = 10 mm) 4 mm into it in 0.5 s, hold 0.5 s, cut 20 mm "
        "along +y at 20 mm/s, hold 0.25 s, back up in 0.5 s; "
        f"{len(t)} ticks. `hold`: `HapticRenderer(\"hold\")`, a frame every {FRAME_TICKS} "
        f"ticks ({FRAME_TICKS} ms, {1e3 / FRAME_TICKS:.1f} Hz), its model reaching the "
        f"renderer {FRAME_TICKS} ticks after the frame starts; `local`: "
        f"`HapticRenderer(\"local\")` (fade over 1/60 s), the same frames; `reference`: "
        "`HapticRenderer(\"local\", ramp_s=0)`, a frame every tick (the simulation stepped "
        f"at 1 kHz). Renderer stiffness cap {DEFAULT_MAX_STIFFNESS:g} N/m (contact and "
        "cutting proxy).",
        "",
        "Errors are the RMS over ticks of abs(F - F_ref), F the rendered force (3-vector) at "
        "the same tick; phases by the script's clock (press + hold 0 to 1 s, cut 1 to 2 s, "
        "hold + withdraw 2 to 2.75 s). Largest jump: the largest abs(F(k+1) - F(k)) between "
        "consecutive ticks. work_in: the work the rendered force did on the device over the "
        "cycle (`LoopTrace.work_in`; negative: the rendering took energy out). "
        "max abs(x - x_ref): the device's largest distance from the reference run's device "
        "at the same tick. Wall: the loop (`closed_loop`), the simulation's kernels already "
        "loaded.",
        "",
        header,
        "|" + "---|" * (header.count("|") - 1),
    ]
    for name, r in runs.items():
        f = r.trace.forces
        e = np.linalg.norm(f - ref.forces, axis=1)
        dx = np.linalg.norm(r.trace.positions - ref.positions, axis=1).max()
        cells = ["—"] * (1 + len(PHASES)) if name == "reference" else \
            [f"{rms(e):.3f}"] + [f"{rms(e[m]):.3f}" for m in masks.values()]
        lines.append(f"| {name} | {r.trace.frames} | " + " | ".join(cells) +
                     f" | {r.trace.largest_jump:.3f} | {np.linalg.norm(f, axis=1).max():.3f} "
                     f"| {r.trace.work_in * 1e3:.2f} | {dx * 1e3:.2f} | {r.wall_s:.1f} |")
    fref = np.linalg.norm(ref.forces, axis=1)
    lines += ["", "The reference's own force, for scale:", "",
              "| | whole cycle | " + " | ".join(PHASES) + " |",
              "|---|" + "---|" * (1 + len(PHASES)),
              f"| RMS abs(F_ref) [N] | {rms(fref):.3f} | "
              + " | ".join(f"{rms(fref[m]):.3f}" for m in masks.values()) + " |",
              f"| mean abs(F_ref) [N] | {fref.mean():.3f} | "
              + " | ".join(f"{fref[m].mean():.3f}" for m in masks.values()) + " |", ""]

    lines += ["Where each differs most from the reference, and what the frames' models held "
              "(k: `LocalModel.stiffness` over frames in contact, the renderer caps it at "
              f"{DEFAULT_MAX_STIFFNESS:g} N/m; depth: `LocalModel.depth`; substeps: the "
              "solver's steps per frame):", "",
              "| method | largest abs(F - F_ref) [N] | at t [s] | frames in contact | "
              "median k [N/m] | frames k > cap | max depth [mm] | substeps per frame | "
              "in Simulation.step [s] |",
              "|---|---|---|---|---|---|---|---|---|"]
    for name, r in runs.items():
        e = np.linalg.norm(r.trace.forces - ref.forces, axis=1)
        k = np.array(r.stiffness)
        contact = k > 0
        worst = int(np.argmax(e))
        sub = sorted(set(r.substeps))
        where = "— | —" if name == "reference" else f"{e[worst]:.3f} | {t[worst]:.3f}"
        lines.append(
            f"| {name} | {where} | {int(contact.sum())} | "
            f"{np.median(k[contact]) if contact.any() else 0:.0f} | "
            f"{int((k > DEFAULT_MAX_STIFFNESS).sum())} | {max(r.depth) * 1e3:.2f} | "
            f"{', '.join(map(str, sub))} | {r.step_s:.1f} |")
    steps = {name: (sorted(set(r.substeps)), r.trace.frames) for name, r in runs.items()}
    lines += ["", "Frames and solver steps: " + "; ".join(
        f"{name} {frames} frames of {ticks_of[name]} ms, "
        f"{'/'.join(map(str, sub))} implicit step(s) each"
        for name, (sub, frames) in steps.items()) + " (the solver's longest step is 1/60 s).",
        "", "![force against time](haptic_feedback.png)", "",
              "Top: abs(F) rendered at each tick for the three, the script's phases shaded; "
              f"grey: the zoom window. Middle: abs(F - F_ref). Bottom: {ZOOM[0]:.2f} to "
              f"{ZOOM[1]:.2f} s of the press, tick by tick.", ""]
    suffix = "" if kind == "cpu" else f"-{kind}"
    figure(runs, RESULTS / f"haptic_feedback{suffix}.png")
    if suffix:
        lines = [line.replace("(haptic_feedback.png)", f"(haptic_feedback{suffix}.png)")
                 for line in lines]
    write_doc(f"haptic_feedback{suffix}.md", lines)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
