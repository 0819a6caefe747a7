"""Time per frame while the blade cuts at 20 mm/s, and while idle, by stage.

The fake tool's incision (1 kHz poses into 60 Hz frames) runs through a scene; frames
with the blade inside the tissue count as cutting, the first frames after the tool
stopped as idle while the body settles (no poses: nothing to cut, no ray casts, but the
body still moves), and the frames once it sleeps at rest as asleep. Each stage's median
over those frames, and the whole frame's. Scenes: the default one, and on GPUs the same block at 100k phyxels.

    .venv/bin/python -m bench.cutting_speed [--device cuda:0] [--scenes default,100k]
    # writes docs/cutting_speed-<device>.md
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import warp as wp

from bench.machine import describe, device_bench, write_doc
from surgical_cut import Simulation, default_scene_path, load_scene
from surgical_cut.simulation import STAGES
from surgical_cut.trajectories import make_trajectory

FRAME = 1 / 60
RATE = 1000.0
IDLE_FRAMES = 20
SETTLE_FRAMES = 1200  # at most, for the body to come to rest and sleep


#: The scenes of the cutting benches' ``--scenes``: name -> (label, phyxels: None for the
#: default scene's own).
SCENES = {"default": ("default scene", None), "100k": ("100k block", 100_000)}


def chosen_scenes(text: str, bench: str) -> list[str]:
    """The names of ``SCENES`` in ``text`` (comma-separated); exits naming them when one
    is not."""
    wanted = text.split(",")
    if not set(wanted) <= set(SCENES):
        raise SystemExit(f"{bench}: --scenes takes {', '.join(SCENES)}")
    return wanted


def scene_with(phyxels: int | None):
    """The default scene, or its block at about ``phyxels`` phyxels."""
    import yaml

    data = yaml.safe_load(default_scene_path().read_text())
    if phyxels:
        size = np.prod(data["tissue"]["shape"]["size"])
        data["resolution"]["phyxel_spacing"] = float((size / phyxels) ** (1 / 3))
        data["fixed_region"]["depth"] = 1.01 * data["resolution"]["phyxel_spacing"]
    return load_scene(data)


def run(scene, device: str) -> dict:
    sim = Simulation(scene, device=device)
    sim.step(FRAME)  # loads the kernels; the first CUDA frame captures its graph
    traj = make_trajectory("incision", scene.bounds, speed=0.02)
    cutting, idle = [], []
    t = 0.0
    while t < traj.duration:
        for s in np.arange(t, t + FRAME, 1 / RATE):
            p, q = traj.pose(s)
            sim.push_tool_pose(s, p[0], q[0])
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        stats = sim.step(FRAME)
        wp.synchronize_device(device)
        stats.timings["frame"] = time.perf_counter() - t0
        if stats.occlusion is not None and stats.occlusion.pairs:
            cutting.append(stats)
        t += FRAME
    asleep = []
    for _ in range(SETTLE_FRAMES):
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        stats = sim.step(FRAME)
        wp.synchronize_device(device)
        stats.timings["frame"] = time.perf_counter() - t0
        (asleep if stats.solver.substeps == 0 else idle).append(stats)
        if len(asleep) == IDLE_FRAMES:
            break
    print(f"{sim.phyxel_count} phyxels: severed pairs {sim.occlusion.severed}, masks "
          f"{sim.occlusion.mask_count}, pieces {sim.solver.pieces.stats}")
    return {"phyxels": sim.phyxel_count, "substeps": idle[-1].solver.substeps,
            "integrator": scene.integrator,
            "cutting": cutting, "idle, settling": idle[:IDLE_FRAMES],
            "idle, asleep": asleep}


def median(frames, stage):
    values = [f.timings.get(stage, 0.0) for f in frames]
    return statistics.median(values) * 1e3 if values else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", default="", help="which of 'default' and '100k', comma-"
                    "separated (default: the default scene, and on a GPU the 100k block too)")
    args, kind = device_bench(ap)
    wanted = chosen_scenes(args.scenes, "bench.cutting_speed") if args.scenes else \
        ["default"] + (["100k"] if kind == "cuda" else [])
    scenes = dict(SCENES[w] for w in wanted)
    lines = ["# Cutting frames by stage", "",
             f"Machine: {describe()}; Warp device `{args.device}`. The incision at 20 mm/s, "
             f"{RATE:.0f} Hz poses into {1 / FRAME:.0f} Hz frames, the scene's integrator "
             f"({scene_with(None).integrator}); medians [ms] over the "
             "frames whose blade cut (ray casts ran) and over idle frames after it. "
             f"Regenerate: `.venv/bin/python -m bench.cutting_speed --device {args.device}`.",
             ""]
    stages = list(STAGES) + ["frame"]
    lines += ["| scene | phyxels | substeps per frame | frames | "
              + " | ".join(stages) + " |", "|---" * (4 + len(stages)) + "|"]
    goals = []
    for name, count in scenes.items():
        result = run(scene_with(count), args.device)
        frame, substeps = median(result["cutting"], "frame"), median(result["cutting"], "substeps")
        budget = 4.0 if count else 1e3 / 60  # [ms] issue 5: 100k on an H100; default on a CPU
        if (kind == "cuda") == bool(count):
            iterations = statistics.median(f.solver.iterations for f in result["cutting"])
            why = (f"one backward-Euler step, a median of {iterations:g} CG iterations"
                   if result["integrator"] == "implicit" else
                   f"{result['substeps']} a frame: the explicit stability limit at this "
                   "spacing and material")
            goals.append(f"- {name} while cutting: {frame:.1f} ms a frame against a goal of "
                         f"{budget:.1f} ms ({'met' if frame <= budget else f'{frame / budget:.1f}x over'}"
                         f"); the substeps take {substeps:.1f} ms of it ({why}).")
        for label in ("cutting", "idle, settling", "idle, asleep"):
            frames = result[label]
            lines.append(f"| {name}, {label} | {result['phyxels']} | {result['substeps']} | "
                         f"{len(frames)} | "
                         + " | ".join(f"{median(frames, s):.2f}" for s in stages) + " |")
        print(*lines[-3:], sep="\n")
    lines += ["", "Stages that did not run in a frame count 0 there (idle frames cast no ray; "
              "asleep ones run no substep either). Each stage is the host's time in it: the "
              "cut's surface part (splitting cubes, node coupling) runs while the substeps do "
              "and counts as the cut's; on a GPU it overlaps the device's solve.", "",
              "Against issue 5's goals (60 frames/s "
              "for the default scene on the 2-core CPU; 4 ms for the 100k block on an H100):",
              ""] + goals
    write_doc(f"cutting_speed-{kind}.md", lines)


if __name__ == "__main__":
    main()
