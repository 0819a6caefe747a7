"""What a frame asks of the device outside the solver's graph: kernel launches, graph
launches and read-backs (each a wait for the device), by stage.

On a GPU these cost time before any work: a launch from Python takes about 15.5 us on an
H100 (``shared/gpu/README.md``), a kernel inside a captured graph about 1 us, and a read-back
waits for everything queued before it. The counts do not depend on the device (the same
code path runs on both), so the CPU measures them. Scenes: the default one and, with
``--scenes 100k``, its block at 100k phyxels (``bench.scenes``). A call counts in the
stage the frame was in (``Simulation.step``'s stage timer, the innermost stage open).

    .venv/bin/python -m bench frame_overheads [--device cpu] [--scenes default,100k]
    # writes docs/results/frame_overheads.md
"""

from __future__ import annotations

import argparse
import collections
import statistics
from contextlib import contextmanager

from bench.machine import describe, device_bench, write_doc
from bench.scenes import (FRAME, FRAME_RATE, GOAL_100K_MS, POSE_RATE, SCENES, TOOL_SPEED,
                          chosen_scenes, cutting, push_poses, scene_with, tool_path)
from surgical_cut.simulation import STAGES

#: Launch cost from Python on an H100 [s] (shared/gpu/README.md, measured with this Warp).
H100_LAUNCH_S = 15.5e-6
#: Cutting frames counted per scene (the incision's first, after the blade enters), and at
#: most this many idle ones after them.
FRAMES = 40
IDLE_FRAMES = 10


class Counting:
    """Counts ``wp.launch``, ``wp.capture_launch`` and ``array.numpy`` calls by stage while
    on (``with``): the stage is the innermost one the frame's ``StageTimer`` has open,
    "other" outside them all."""

    def __init__(self):
        import warp as wp

        from surgical_cut.timing import StageTimer

        self._wp, self._timer = wp, StageTimer
        self.counts: collections.Counter = collections.Counter()
        self._open: list[str] = []

    def _stage(self) -> str:
        return self._open[-1] if self._open else "other"

    def __enter__(self) -> "Counting":
        wp, counts, stage, opened = self._wp, self.counts, self._stage, self._open
        launch, capture_launch, numpy = wp.launch, wp.capture_launch, wp.array.numpy
        timed = self._timer.__call__
        self._saved = launch, capture_launch, numpy, timed

        def counted_launch(*args, **kwargs):
            counts[stage(), "launches"] += 1
            return launch(*args, **kwargs)

        def counted_graph(*args, **kwargs):
            counts[stage(), "graphs"] += 1
            return capture_launch(*args, **kwargs)

        def counted_numpy(array):
            where = stage()
            counts[where, "read-backs"] += 1
            counts[where, "bytes"] += array.capacity if array.is_contiguous else 0
            return numpy(array)

        @contextmanager
        def tracked(timer, name: str):
            with timed(timer, name):
                opened.append(name)
                try:
                    yield
                finally:
                    opened.pop()

        wp.launch, wp.capture_launch, wp.array.numpy = (counted_launch, counted_graph,
                                                        counted_numpy)
        self._timer.__call__ = tracked
        return self

    def __exit__(self, *exc) -> None:
        wp = self._wp
        wp.launch, wp.capture_launch, wp.array.numpy, self._timer.__call__ = self._saved


def run(scene, device: str, frames: int) -> dict:
    """Per-frame counts over the incision's first ``frames`` cutting frames and the idle
    frames after them (the body settling)."""
    import warp as wp

    from surgical_cut import Simulation

    sim = Simulation(scene, device=device)
    sim.step(FRAME)
    traj = tool_path(scene)
    cut_frames, idle, t = [], [], 0.0
    while len(cut_frames) < frames and t < traj.duration:
        push_poses(sim, traj, t, t + FRAME)
        with Counting() as c:
            stats = sim.step(FRAME)
        if cutting(stats):
            cut_frames.append(c.counts)
        t += FRAME
    for _ in range(IDLE_FRAMES):  # the awake ones, until the body sleeps
        with Counting() as c:
            stats = sim.step(FRAME)
        if not stats.solver.substeps:
            break
        idle.append(c.counts)
    wp.synchronize_device(device)
    return {"phyxels": sim.phyxel_count, "triangles": len(sim.surface()[1]),
            "cutting": cut_frames, "idle": idle}


def _median(frames, stage, what) -> float:
    return statistics.median(f[stage, what] for f in frames)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", default="default", help="which of 'default' and '100k', "
                    "comma-separated")
    ap.add_argument("--frames", type=int, default=FRAMES, help="cutting frames per scene")
    args, _ = device_bench(ap)
    wanted = chosen_scenes(args.scenes, "bench frame_overheads")
    lines = ["# What a frame asks of the device, by stage", "",
             f"Machine: {describe()}; Warp device `{args.device}` (the counts are the same on "
             f"a GPU: one code path). The incision at {TOOL_SPEED * 1e3:g} mm/s, "
             f"{POSE_RATE:.0f} Hz poses into {FRAME_RATE:g} Hz frames; "
             f"medians per frame over its first {args.frames} cutting frames and up to "
             f"{IDLE_FRAMES} idle frames after (the body settling). Launches are `wp.launch` calls, graphs the "
             "solver's captured frames (one launch each, whatever they hold), read-backs "
             "`array.numpy()` calls: each waits for the device. Regenerate: "
             f"`.venv/bin/python -m bench frame_overheads --scenes {args.scenes}`.", "",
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
            for stage in tuple(STAGES) + ("other",):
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
              f"is a {GOAL_100K_MS:g} ms frame):", ""] + floors
    write_doc("frame_overheads.md", lines)


if __name__ == "__main__":
    main()
