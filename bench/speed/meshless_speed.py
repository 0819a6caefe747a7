"""Speed of the meshless substep against phyxel count, beside its memory-bandwidth floor.

The default scene's block (3 x 2 x 1), clamped at its x ends, under gravity, is sampled at
the spacing that gives the target count (``bench.scenes.block_scene``). One frame of SUBSTEPS
substeps is timed (a CUDA graph on GPUs, launches on the CPU); the figure is the median
over repeated frames divided by SUBSTEPS. The floor is the bytes one substep must move (every
array the two kernels read or write once, per phyxel and per neighbour edge) divided by the
device's copy bandwidth measured in the same run (``wp.copy`` of a 256 MiB array: read plus
write). Ratio = time / floor.

    .venv/bin/python -m bench meshless_speed [--device cuda:0]
    # writes docs/results/meshless_speed-<device>.md
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import warp as wp

from bench.machine import describe, device_bench, write_doc
from bench.scenes import BLOCK_100K, GOAL_FLOOR, PHYXEL_COUNTS, block_scene, spacing_for
from surgical_cut.meshless import Control, Model, Solver, Substepper, sample_phyxels
from surgical_cut.scene import load_scene

SUBSTEPS = 20
# bytes per phyxel and per edge that one substep reads or writes once (see the kernels in
# meshless/elasticity.py and meshless/explicit/kernels.py), in a row of a quadratic fit (the
# stabilisation's c and c_sum are read only in rows of linear fits):
# forces: rest, x, edge_base, degree, d_sum, hd_sum, ho_sum, c_moment, volume in; own_force
# out; per edge neighbours, d, hd, ho in, pair_force out. Integrate: x, v, mass, fixed,
# own_force, rev_base, rev_degree in; x, v out; per edge rev_edge, pair_force in.
BYTES_PER_PHYXEL = (12 + 12 + 4 + 4 + 12 + 12 + 12 + 36 + 4 + 12) + (12 + 12 + 4 + 4 + 12 + 4
                                                                    + 4 + 12 + 12)
BYTES_PER_EDGE = (4 + 12 + 12 + 12 + 12) + (4 + 12)


def copy_bandwidth(device: str) -> float:
    """Bytes/s of a device-to-device copy (read + write counted)."""
    n = 64 * 1024 * 1024  # 256 MiB of float32
    a = wp.zeros(n, dtype=float, device=device)
    b = wp.zeros(n, dtype=float, device=device)
    wp.copy(b, a)
    times = []
    for _ in range(10):
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        wp.copy(b, a)
        wp.synchronize_device(device)
        times.append(time.perf_counter() - t0)
    return 2 * 4 * n / statistics.median(times)


def time_substep(count: int, device: str, repeats: int, edge_stride: int | None) -> dict:
    spacing = spacing_for(count)
    scene = load_scene(block_scene(spacing, spacing))
    t0 = time.perf_counter()
    model = Model(sample_phyxels(scene, device=device), scene.material, spacing, device,
                  edge_stride)
    solver = Solver(model, scene.gravity, scene.material.damping)
    dt = solver.stable_dt
    build = time.perf_counter() - t0
    stepper = Substepper(solver)
    control = Control(device)
    frame_dt = SUBSTEPS * dt * (1 - 1e-6)
    for _ in range(3):  # load the kernels, capture the graph, warm up
        stepper.frame(control, frame_dt)
    times = []
    for _ in range(repeats):
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        stats = stepper.frame(control, frame_dt)
        times.append(time.perf_counter() - t0)
    assert stats.substeps == SUBSTEPS and np.isfinite(stepper.state.x.numpy()).all()
    moved = model.count * BYTES_PER_PHYXEL + model.edge_count * BYTES_PER_EDGE
    return {"count": model.count, "edges": model.edge_count, "build_s": build,
            "stride": model.edge_stride,
            "substep_s": statistics.median(times) / SUBSTEPS, "bytes": moved, "dt": dt}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--edge-stride", type=int, default=None,
                        help="neighbour-row layout (1 = CSR; default: 32 on CUDA, 1 on CPU)")
    args, kind = device_bench(parser)
    bandwidth = copy_bandwidth(args.device)
    rows = []
    for count in PHYXEL_COUNTS[kind]:
        r = time_substep(count, args.device, args.repeats, args.edge_stride)
        r["floor_s"] = r["bytes"] / bandwidth
        rows.append(r)
        print(f"{r['count']:>9} phyxels: substep {r['substep_s'] * 1e3:8.3f} ms, floor "
              f"{r['floor_s'] * 1e3:8.4f} ms ({r['substep_s'] / r['floor_s']:.1f}x), build "
              f"{r['build_s']:.1f} s", flush=True)

    lines = [
        f"# Meshless substep speed ({kind})",
        "",
        f"Machine: {describe()}; device `{args.device}`. Written by `python -m "
        f"bench meshless_speed{' --device ' + args.device if kind == 'cuda' else ''}`.",
        "",
        f"Default-scene block (3:2:1, clamped ends, gravity), {SUBSTEPS} substeps per frame "
        f"({'one CUDA graph' if kind == 'cuda' else 'launched one by one'}); median of "
        f"{args.repeats} frames / {SUBSTEPS}; neighbour rows interleaved by "
        f"{rows[0]['stride']}. Floor: bytes one substep must move / copy "
        f"bandwidth measured in this run ({bandwidth / 1e9:.0f} GB/s).",
        "",
        "| phyxels | neighbour edges | substep ms | floor ms | ratio | stable dt us | "
        "build s |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r['count']:,} | {r['edges']:,} | {r['substep_s'] * 1e3:.4f} | "
                     f"{r['floor_s'] * 1e3:.4f} | {r['substep_s'] / r['floor_s']:.1f} | "
                     f"{r['dt'] * 1e6:.0f} | {r['build_s']:.1f} |")
    if kind == "cuda":
        near = min(rows, key=lambda r: abs(np.log(r["count"] / BLOCK_100K)))
        ratio = near["substep_s"] / near["floor_s"]
        verdict = "met" if ratio <= GOAL_FLOOR else f"missed by {ratio / GOAL_FLOOR:.1f}x"
        lines += ["", f"Goal: the substep within {GOAL_FLOOR:g}x of its floor at 100k phyxels "
                  f"(on an H100): {ratio:.1f}x at {near['count']:,} phyxels here, "
                  f"**{verdict}**. The floor counts each array once; the force kernel's two "
                  "passes over each neighbour row, its float math per pair and the scattered "
                  "reads of neighbours' positions are not in it."]
    lines += ["", "The stable substep shrinks with the spacing (dt ~ spacing / wave speed), so "
              "a frame of a finer body needs more substeps as well as more work per substep."]
    suffix = "" if args.edge_stride is None else f"-stride{args.edge_stride}"
    write_doc(f"meshless_speed-{kind}{suffix}.md", lines)


if __name__ == "__main__":
    main()
