"""What a frame asks of the device outside the solver's graph: kernel launches, graph
launches and read-backs (each a wait for the device), by stage.

On a GPU these cost time before any work: a launch from Python takes about 15.5 us on an
H100 (``shared/gpu/README.md``), a kernel inside a captured graph about 1 us, and a read-back
waits for everything queued before it. The counts do not depend on the device (the same
code path runs on both), so the CPU measures them. Scenes: the default one and, with
``--scenes 100k``, its block at 100k phyxels (as in ``bench.cutting_speed``).

    .venv/bin/python -m bench.frame_overheads [--device cpu] [--scenes default,100k]
    # writes docs/frame_overheads.md
"""

from __future__ import annotations

import argparse
import collections
import statistics
import sys
from pathlib import Path

import numpy as np

from bench.cutting_speed import FRAME, RATE, SCENES, chosen_scenes, scene_with
from bench.machine import describe, device_bench, write_doc

#: Launch cost from Python on an H100 [s] (shared/gpu/README.md, measured with this Warp).
H100_LAUNCH_S = 15.5e-6
#: Cutting frames counted per scene (the incision's first, after the blade enters), and at
#: most this many idle ones after them.
FRAMES = 40
IDLE_FRAMES = 10
STAGES = ("cut", "occlusion", "model", "substeps", "surface")
SIMULATION = str(Path(__file__).resolve().parent.parent / "surgical_cut" / "simulation.py")


def _stage() -> str:
    """The stage of ``Simulation.step`` the caller is in, from the call stack: the innermost
    frame in simulation.py and the function it called."""
    frame, callee = sys._getframe(2), None
    while frame is not None and frame.f_code.co_filename != SIMULATION:
        frame, callee = frame.f_back, frame
    if frame is None or callee is None:
        return "other"
    name, called = frame.f_code.co_name, callee.f_code.co_name
    while name in ("_follow_cuts", "_all_cuts"):  # helpers: their caller's stage
        frame = frame.f_back
        name = frame.f_code.co_name
    if name in ("_sweep_to_rest", "_inside_grid", "_cut_surface"):
        return "cut"
    if name == "_weaken_bonds":
        return "occlusion" if "occlusion" in callee.f_code.co_filename else "model"
    if name == "_set_tool":
        return "substeps"
    if name == "_deform_surface":
        return "surface"
    if name == "step":
        return {"cut": "cut", "frame": "substeps", "park": "substeps"}.get(called, "other")
    return "other"


class Counting:
    """Counts ``wp.launch``, ``wp.capture_launch`` and ``array.numpy`` calls by stage while
    on (``with``)."""

    def __init__(self):
        import warp as wp
        from warp._src import types

        self._wp, self._array = wp, types.array
        self.counts: collections.Counter = collections.Counter()

    def __enter__(self) -> "Counting":
        wp, counts = self._wp, self.counts
        launch, capture_launch, numpy = wp.launch, wp.capture_launch, self._array.numpy
        self._saved = launch, capture_launch, numpy

        def counted_launch(*args, **kwargs):
            counts[_stage(), "launches"] += 1
            return launch(*args, **kwargs)

        def counted_graph(*args, **kwargs):
            counts[_stage(), "graphs"] += 1
            return capture_launch(*args, **kwargs)

        def counted_numpy(array):
            stage = _stage()
            counts[stage, "read-backs"] += 1
            counts[stage, "bytes"] += array.capacity if array.is_contiguous else 0
            return numpy(array)

        wp.launch, wp.capture_launch, self._array.numpy = (counted_launch, counted_graph,
                                                           counted_numpy)
        return self

    def __exit__(self, *exc) -> None:
        self._wp.launch, self._wp.capture_launch, self._array.numpy = self._saved


def run(scene, device: str, frames: int) -> dict:
    """Per-frame counts over the incision's first ``frames`` cutting frames and the idle
    frames after them (the body settling)."""
    import warp as wp

    from surgical_cut import Simulation
    from surgical_cut.trajectories import make_trajectory

    sim = Simulation(scene, device=device)
    sim.step(FRAME)
    traj = make_trajectory("incision", scene.bounds, speed=0.02)
    cutting, idle, t = [], [], 0.0
    while len(cutting) < frames and t < traj.duration:
        for s in np.arange(t, t + FRAME, 1 / RATE):
            p, q = traj.pose(s)
            sim.push_tool_pose(s, p[0], q[0])
        with Counting() as c:
            stats = sim.step(FRAME)
        if stats.occlusion is not None and stats.occlusion.pairs:
            cutting.append(c.counts)
        t += FRAME
    for _ in range(IDLE_FRAMES):  # the awake ones, until the body sleeps
        with Counting() as c:
            stats = sim.step(FRAME)
        if not stats.solver.substeps:
            break
        idle.append(c.counts)
    wp.synchronize_device(device)
    return {"phyxels": sim.phyxel_count, "triangles": len(sim.surface()[1]),
            "cutting": cutting, "idle": idle}


def _median(frames, stage, what) -> float:
    return statistics.median(f[stage, what] for f in frames)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", default="default", help="which of 'default' and '100k', "
                    "comma-separated")
    ap.add_argument("--frames", type=int, default=FRAMES, help="cutting frames per scene")
    args, _ = device_bench(ap)
    wanted = chosen_scenes(args.scenes, "bench.frame_overheads")
    lines = ["# What a frame asks of the device, by stage", "",
             f"Machine: {describe()}; Warp device `{args.device}` (the counts are the same on "
             "a GPU: one code path). The incision at 20 mm/s, 1 kHz poses into 60 Hz frames; "
             f"medians per frame over its first {args.frames} cutting frames and up to "
             f"{IDLE_FRAMES} idle frames after (the body settling). Launches are `wp.launch` calls, graphs the "
             "solver's captured frames (one launch each, whatever they hold), read-backs "
             "`array.numpy()` calls: each waits for the device. Regenerate: "
             f"`.venv/bin/python -m bench.frame_overheads --scenes {args.scenes}`.", "",
             "| scene | frames | stage | launches | graphs | read-backs | read back [kB] |",
             "|---|---|---|---:|---:|---:|---:|"]
    floors = []
    for name in wanted:
        label, count = SCENES[name]
        result = run(scene_with(count), args.device, args.frames)
        for kind in ("cutting", "idle"):
            frames = result[kind]
            if not frames:
                continue
            total = {what: 0.0 for what in ("launches", "graphs", "read-backs", "bytes")}
            for stage in STAGES + ("other",):
                row = {what: _median(frames, stage, what) for what in total}
                if not any(row.values()):
                    continue
                for what in total:
                    total[what] += row[what]
                lines.append(f"| {label} ({result['phyxels']:,} phyxels) | {kind} | {stage} | "
                             f"{row['launches']:g} | {row['graphs']:g} | "
                             f"{row['read-backs']:g} | {row['bytes'] / 1e3:,.1f} |")
            lines.append(f"| {label} | {kind} | **all** (sum of medians) | "
                         f"{total['launches']:g} | {total['graphs']:g} | "
                         f"{total['read-backs']:g} | {total['bytes'] / 1e3:,.1f} |")
            floors.append(f"- {label}, {kind}: {total['launches'] + total['graphs']:g} "
                          f"launches a frame, {(total['launches'] + total['graphs']) * H100_LAUNCH_S * 1e3:.2f} ms "
                          f"on an H100 at {H100_LAUNCH_S * 1e6:g} us each before any kernel "
                          f"runs, and {total['read-backs']:g} waits for the device.")
        print("\n".join(lines[-12:]), flush=True)
    lines += ["", "What the launches alone cost on an H100 (issue 5's goal for the 100k block "
              "is a 4 ms frame):", ""] + floors
    write_doc("frame_overheads.md", lines)


if __name__ == "__main__":
    main()
