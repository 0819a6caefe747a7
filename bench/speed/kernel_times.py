"""Device time per kernel while the blade cuts: where a cutting frame's time goes.

The incision (1 kHz poses into 60 Hz frames) runs through a scene with the solver's graphs
off, so that every kernel is a launch of its own and is timed: on CUDA by Warp's activity
timing (``wp.timing_begin``, CUDA events around each kernel and copy), on the CPU by the
wall time of each ``wp.launch`` (CPU launches run before they return). Per kernel: launches
and device time per cutting frame (medians over the frames), and the time of one launch.
The sum of the kernels against the frame's wall time, uncaptured, says how much of the
frame is the host's.

    .venv/bin/python -m bench kernel_times [--device cuda:0] [--scenes default,100k]
    # writes docs/results/kernel_times-<device>.md
"""

from __future__ import annotations

import argparse
import collections
import statistics
import time

from bench.machine import describe, device_bench, write_doc
from bench.scenes import (FRAME, FRAME_RATE, POSE_RATE, SCENES, TOOL_SPEED, chosen_scenes,
                          cutting, push_poses, scene_with, tool_path)

#: Cutting frames timed per scene, after this many that load the kernels.
FRAMES = 30
WARM_FRAMES = 5
#: Rows of the table per scene (the dearest kernels).
ROWS = 24


class CpuTiming:
    """Times each ``wp.launch`` on the CPU by its wall time, while on (``with``);
    ``results`` are (kernel name, seconds)."""

    def __enter__(self) -> "CpuTiming":
        import warp as wp

        self._wp, self._launch = wp, wp.launch
        self.results: list[tuple[str, float]] = []

        def timed_launch(kernel, *args, **kwargs):
            t0 = time.perf_counter()
            out = self._launch(kernel, *args, **kwargs)
            self.results.append((kernel.key, time.perf_counter() - t0))
            return out

        wp.launch = timed_launch
        return self

    def __exit__(self, *exc) -> None:
        self._wp.launch = self._launch


def _timed_frame(sim, device: str) -> tuple:
    """One frame: its stats, the launches and device time [s] of each kernel (or copy),
    and its wall time [s]."""
    import warp as wp

    per = collections.defaultdict(lambda: [0, 0.0])
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    if device.startswith("cuda"):
        wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_MEMCPY | wp.TIMING_MEMSET)
        stats = sim.step(FRAME)
        wall = time.perf_counter() - t0
        results = [(r.name.removeprefix("forward kernel "), r.elapsed / 1e3)
                   for r in wp.timing_end()]
    else:
        with CpuTiming() as timing:
            stats = sim.step(FRAME)
        wall = time.perf_counter() - t0
        results = timing.results
    for name, seconds in results:
        per[name][0] += 1
        per[name][1] += seconds
    return stats, dict(per), wall


def run(scene, device: str, frames: int) -> dict:
    """Kernel times over the incision's cutting frames ``WARM_FRAMES`` .. + ``frames``."""
    from surgical_cut import Simulation

    sim = Simulation(scene, device=device)
    sim.body.substepper.use_graphs = False
    sim.step(FRAME)
    traj = tool_path(scene)
    timed, walls, iterations, seen, t = [], [], [], 0, 0.0
    while len(timed) < frames and t < traj.duration:
        push_poses(sim, traj, t, t + FRAME)
        stats, per, wall = _timed_frame(sim, device)
        if cutting(stats):
            seen += 1
            if seen > WARM_FRAMES:
                timed.append(per)
                walls.append(wall)
                iterations.append(stats.solver.iterations)
        t += FRAME
    return {"phyxels": sim.phyxel_count, "frames": timed, "walls": walls,
            "iterations": iterations}


def table(label: str, result: dict) -> list[str]:
    """The scene's rows: the dearest kernels by median device time per frame."""
    frames = result["frames"]
    names = {name for f in frames for name in f}
    rows = []
    for name in names:
        count = statistics.median(f.get(name, (0, 0.0))[0] for f in frames)
        seconds = statistics.median(f.get(name, (0, 0.0))[1] for f in frames)
        rows.append((seconds, count, name))
    rows.sort(reverse=True)
    device_total = statistics.median(sum(v[1] for v in f.values()) for f in frames)
    launches = statistics.median(sum(v[0] for v in f.values()) for f in frames)
    wall = statistics.median(result["walls"])
    lines = [f"### {label} ({result['phyxels']:,} phyxels), {len(frames)} cutting frames, "
             f"a median of {statistics.median(result['iterations']):g} CG iterations", "",
             f"Device time {device_total * 1e3:.2f} ms in {launches:g} kernels and copies a "
             f"frame; the uncaptured frame's wall time {wall * 1e3:.2f} ms.", "",
             "| kernel or copy | per frame | ms a frame | share | us a launch |",
             "|---|---:|---:|---:|---:|"]
    for seconds, count, name in rows[:ROWS]:
        lines.append(f"| `{name}` | {count:g} | {seconds * 1e3:.3f} | "
                     f"{seconds / device_total:.0%} | "
                     f"{seconds / max(count, 1) * 1e6:.1f} |")
    rest = sum(r[0] for r in rows[ROWS:])
    if rest:
        lines.append(f"| {len(rows) - ROWS} others | | {rest * 1e3:.3f} | "
                     f"{rest / device_total:.0%} | |")
    return lines + [""]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", default="default", help="which of 'default' and '100k', "
                    "comma-separated")
    ap.add_argument("--frames", type=int, default=FRAMES, help="cutting frames timed")
    args, kind = device_bench(ap)
    wanted = chosen_scenes(args.scenes, "bench kernel_times")
    how = ("CUDA events around each kernel and copy (`wp.timing_begin`)"
           if kind == "cuda" else "the wall time of each `wp.launch`")
    lines = ["# Device time per kernel while the blade cuts", "",
             f"Machine: {describe()}; Warp device `{args.device}`. The incision at "
             f"{TOOL_SPEED * 1e3:g} mm/s, {POSE_RATE:.0f} Hz poses into {FRAME_RATE:g} Hz "
             "frames, the solver's graphs off (every kernel its own "
             f"launch), timed by {how}; medians per frame over {args.frames} cutting frames "
             f"after the first {WARM_FRAMES}. Regenerate: `.venv/bin/python -m "
             f"bench kernel_times --device {args.device} --scenes {args.scenes}`.", ""]
    for name in wanted:
        label, count = SCENES[name]
        lines += table(label, run(scene_with(count), args.device, args.frames))
        print("\n".join(lines[-ROWS - 8:]), flush=True)
    write_doc(f"kernel_times-{kind}.md", lines)


if __name__ == "__main__":
    main()
