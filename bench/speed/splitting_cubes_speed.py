"""Speed of the splitting cubes: the initial surface and incremental cuts, beside Warp's own
marching cubes on the same grid (``warp.geometry.IsoSurfaceMarchingCubes``) as the peer.

Initial surface: the block's surface inserted as one big cut and triangulated, against
marching cubes of the block's signed distance sampled on the same nodes (field given, only
the extraction timed). Incremental cuts: blade-sized sweeps (a 10 mm deep vertical blade
advancing 1/3 mm, 20 mm/s at 60 frames/s) into the default block, one ``cut`` each; cells
touched are the cells around the newly cut edges. Medians of repeated runs, same device,
same run.

    .venv/bin/python -m bench splitting_cubes_speed [--device cuda:0]
    # writes docs/results/splitting_cubes_speed-<device>.md
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

from bench.machine import describe, write_doc
from bench.scenes import BLOCK_SIZE, FRAME_RATE, TOOL_SPEED, default_resolution
from surgical_cut.shapes import box_surface
from surgical_cut.splitting_cubes.body import SplittingCubes

CELLS_ACROSS = (16, 32, 64, 128)
#: cells [m] of the incremental cuts: the default scene's, and 128 across the block, a
#: surface near the size of the scaling chart's 100k-phyxel block's (cell = spacing / 2),
#: where the update of the whole surface after a cut shows
CUT_CELLS = (default_resolution()[1], BLOCK_SIZE[0] / 128)
SWEEPS = 90


def _median(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        wp.synchronize()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _marching_cubes_s(body: SplittingCubes, device: str, repeats: int) -> tuple[float, int]:
    import warp.geometry as geometry

    g = body.grid
    dims = [int(d) for d in g.dims]
    ijk = np.stack(np.meshgrid(*[np.arange(d) for d in dims], indexing="ij"), -1)
    x = g.origin + g.cell * ijk
    q = np.abs(x) - BLOCK_SIZE / 2
    sdf = np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)
    field = wp.array(sdf.astype(np.float32), device=device)
    mc = geometry.IsoSurfaceMarchingCubes(*dims, lower=tuple(g.origin),
                                          upper=tuple(g.origin + g.cell * (g.dims - 1)))
    mc.surface(field, 0.0)  # builds the kernels
    return _median(lambda: mc.surface(field, 0.0), repeats), int(mc.indices.shape[0] // 3)


def _blade_sweeps(n: int) -> list[np.ndarray]:
    step = TOOL_SPEED / FRAME_RATE
    y = -0.025 + step * np.arange(n + 1)
    top, bottom = 0.0101, 0.0001
    sweeps = []
    for a, b in zip(y[:-1], y[1:]):
        p = np.array([[0.0007, a, bottom], [0.0007, b, bottom], [0.0007, b, top], [0.0007, a, top]])
        sweeps.append(np.array([[p[0], p[1], p[2]], [p[0], p[2], p[3]]]))
    return sweeps


def _incremental(cell: float, device: str) -> dict:
    """Times the blade sweeps, one ``cut`` each, into the block at ``cell`` [m]."""
    v, t = box_surface(BLOCK_SIZE, cell / 4)
    body = SplittingCubes(v, t, cell, device=device)
    per_cut, new_edges, touched = [], [], 0
    for sweep in _blade_sweeps(SWEEPS):
        t0 = time.perf_counter()
        stats = body.cut(sweep)
        wp.synchronize()
        per_cut.append(time.perf_counter() - t0)
        new_edges.append(stats.new_edges)
        touched += 4 * stats.new_edges
    cutting = [s for s, n in zip(per_cut, new_edges) if n]
    cuts = {"cell": cell, "cuts": len(per_cut), "median_ms": statistics.median(per_cut) * 1e3,
            "cutting_median_ms": statistics.median(cutting) * 1e3 if cutting else 0.0,
            "cutting": len(cutting),
            "max_ms": max(per_cut) * 1e3, "touched": touched,
            "cells_per_s": touched / sum(per_cut), "triangles": len(body.surface()[1])}
    print(f"incremental at {cell * 1e3:.2f} mm: {cuts['median_ms']:.2f} ms per cut (median), "
          f"{cuts['cutting_median_ms']:.2f} ms when it cuts new edges", flush=True)
    return cuts


def run(device: str) -> dict:
    rows = []
    for across in CELLS_ACROSS:
        cell = BLOCK_SIZE[0] / across
        v, t = box_surface(BLOCK_SIZE, cell / 4)
        SplittingCubes(v, t, cell, device=device)  # kernels built and loaded
        repeats = 3 if across < 128 else 1
        ours = _median(lambda: SplittingCubes(v, t, cell, device=device), repeats)
        body = SplittingCubes(v, t, cell, device=device)
        mc_s, mc_tris = _marching_cubes_s(body, device, 5)
        rows.append({"cells_across": across, "nodes": int(np.prod(body.grid.dims)),
                     "stored": body.grid.node_count, "triangles": len(body.surface()[1]),
                     "ours_s": ours, "mc_s": mc_s, "mc_triangles": mc_tris})
        print(f"{across:4d} cells across: ours {ours * 1e3:9.2f} ms, marching cubes "
              f"{mc_s * 1e3:8.3f} ms", flush=True)

    cuts = [_incremental(cell, device) for cell in CUT_CELLS]
    return {"initial": rows, "cuts": cuts}


def write(result: dict, device: str, machine: str) -> Path:
    lines = [
        f"# Splitting cubes speed on {device}",
        "",
        "Written by `.venv/bin/python -m bench splitting_cubes_speed --device " + device + "`.",
        f"Machine: {machine}. Medians of repeated runs; the peer runs in the same process.",
        "",
        f"## Initial surface ({' x '.join(f'{s * 1e3:g}' for s in BLOCK_SIZE)} mm block)",
        "",
        "| cells across | grid nodes | stored nodes | triangles | ours [ms] | "
        "marching cubes [ms] | MC triangles | ours / MC |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in result["initial"]:
        lines.append(f"| {r['cells_across']} | {r['nodes']:,} | {r['stored']:,} | "
                     f"{r['triangles']:,} | {r['ours_s'] * 1e3:.2f} | {r['mc_s'] * 1e3:.3f} | "
                     f"{r['mc_triangles']:,} | {r['ours_s'] / r['mc_s']:.0f}x |")
    lines += [
        "",
        "Ours includes what marching cubes is given: the inside labels of every grid node "
        "(winding numbers) and the edge crossings (ray casts), then the table look-up, vertex "
        "placement and welding; marching cubes gets the sampled signed distance.",
        "",
        f"## Incremental cuts ({SWEEPS} blade sweeps of one frame each)",
        "",
        "| cell [mm] | triangles after | median per sweep [ms] | max [ms] | sweeps that cut new "
        "grid edges | their median [ms] | cells touched | cells touched per second |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for c in result["cuts"]:
        lines.append(f"| {c['cell'] * 1e3:.2f} | {c['triangles']:,} | {c['median_ms']:.2f} | "
                     f"{c['max_ms']:.2f} | {c['cutting']} | {c['cutting_median_ms']:.2f} | "
                     f"{c['touched']:,} | {c['cells_per_s']:,.0f} |")
    lines += [
        "",
        "A cut re-triangulates only the cells around its new cut edges (§6.3), on the host "
        "(numpy); the update of the assembled surface after it (a splice of the triangles, the "
        "vertex rows copied in runs, the triangles' indices renumbered) and its upload to the "
        "device still follow the surface size. Sweeps that cut no new grid edge cost only the "
        "ray casts.",
    ]
    return write_doc(f"splitting_cubes_speed-{device.split(':')[0]}.md", lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    write(run(args.device), args.device, describe())
    return 0


if __name__ == "__main__":
    sys.exit(main())
