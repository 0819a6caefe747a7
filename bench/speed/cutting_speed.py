"""Time per frame while the blade cuts at 20 mm/s, and while idle, by stage.

The fake tool's incision (1 kHz poses into 60 Hz frames) runs through a scene; frames
with the blade inside the tissue count as cutting, the first frames after the tool
stopped as idle while the body settles (no poses: nothing to cut, no ray casts, but the
body still moves), and the frames once it sleeps at rest as asleep. Each stage's median
over those frames, and the whole frame's. Scenes: the default one, and on GPUs the same block
at 100k phyxels (``bench.scenes``).

    .venv/bin/python -m bench cutting_speed [--device cuda:0] [--scenes default,100k]
    # writes docs/results/cutting_speed-<device>.md
"""

from __future__ import annotations

import argparse
import statistics
import time

import warp as wp

from bench.machine import describe, device_bench, write_doc
from bench.scenes import (FRAME, FRAME_RATE, GOAL_100K_MS, POSE_RATE, SCENES, TOOL_SPEED,
                          chosen_scenes, cutting, push_poses, scene_with, tool_path)
from surgical_cut import Simulation
from surgical_cut.simulation import STAGES

IDLE_FRAMES = 20
SETTLE_FRAMES = 1200  # at most, for the body to come to rest and sleep


def run(scene, device: str) -> dict:
    sim = Simulation(scene, device=device)
    sim.step(FRAME)  # loads the kernels; the first CUDA frame captures its graph
    traj = tool_path(scene)
    cut_frames, idle = [], []
    t = 0.0
    while t < traj.duration:
        push_poses(sim, traj, t, t + FRAME)
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        stats = sim.step(FRAME)
        wp.synchronize_device(device)
        stats.timings["frame"] = time.perf_counter() - t0
        if cutting(stats):
            cut_frames.append(stats)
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
    body = sim.body
    print(f"{sim.phyxel_count} phyxels: severed pairs {body.occlusion.severed}, masks "
          f"{body.occlusion.mask_count}, pieces {body.pieces.stats}")
    return {"phyxels": sim.phyxel_count, "substeps": idle[-1].solver.substeps,
            "integrator": scene.integrator,
            "cutting": cut_frames, "idle, settling": idle[:IDLE_FRAMES],
            "idle, asleep": asleep}


def median(frames, stage):
    values = [f.timings.get(stage, 0.0) for f in frames]
    return statistics.median(values) * 1e3 if values else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", default="", help="which of 'default' and '100k', comma-"
                    "separated (default: the default scene, and on a GPU the 100k block too)")
    args, kind = device_bench(ap)
    wanted = chosen_scenes(args.scenes, "bench cutting_speed") if args.scenes else \
        ["default"] + (["100k"] if kind == "cuda" else [])
    scenes = dict(SCENES[w] for w in wanted)
    lines = ["# Cutting frames by stage", "",
             f"Machine: {describe()}; Warp device `{args.device}`. The incision at "
             f"{TOOL_SPEED * 1e3:g} mm/s, {POSE_RATE:.0f} Hz poses into {FRAME_RATE:g} Hz "
             f"frames, the scene's integrator ({scene_with(None).integrator}); medians [ms] "
             "over the frames whose blade cut (ray casts ran) and over idle frames after it. "
             f"Regenerate: `.venv/bin/python -m bench cutting_speed --device {args.device}`.",
             ""]
    stages = list(STAGES) + ["frame"]
    lines += ["| scene | phyxels | substeps per frame | frames | "
              + " | ".join(stages) + " |", "|---" * (4 + len(stages)) + "|"]
    goals = []
    for name, count in scenes.items():
        result = run(scene_with(count), args.device)
        frame, substeps = median(result["cutting"], "frame"), median(result["cutting"], "substeps")
        # [ms] the goal: the 100k block on an H100; the default scene a frame's period on a CPU
        budget = GOAL_100K_MS if count else 1e3 / FRAME_RATE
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
              f"Against issue 5's goals ({FRAME_RATE:g} frames/s for the default scene on "
              f"the 2-core CPU; {GOAL_100K_MS:g} ms for the 100k block on an H100):",
              ""] + goals
    write_doc(f"cutting_speed-{kind}.md", lines)


if __name__ == "__main__":
    main()
