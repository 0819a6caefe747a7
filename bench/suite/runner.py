"""The benchmark suite: speed against accuracy, scaling, where a frame's time goes, the
paper's scene, and the cost of publishing a big surface. One command, with a progress bar.

    .venv/bin/python -m bench suite                     # CPU: measure, then write the report
    python -m bench suite --device cuda:0 --measure     # on a GPU machine (no ROS needed;
    #                                     --parts sweep,paper then --parts scaling: two calls)
    .venv/bin/python -m bench suite --report            # report from docs/results/*.json

Both integrators are measured (``--integrators``): the explicit one into
``docs/results/benchmarks-<cpu|cuda>.json``, the implicit one into
``benchmarks-<cpu|cuda>-implicit.json`` (the machine's name inside); the report
(``docs/benchmarks.md``, its four PNG charts in ``docs/results/``) is drawn from every such
file present, so the GPU figures come from a real GPU run and the CPU ones from here, each
labelled with its machine. Accuracy does not depend on the device (the same kernels): it is
measured on the CPU, against manifold3d (cut surfaces) and scikit-fem (the cantilever).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from bench.machine import RESULTS, Progress, commit
from bench.scenes import (BLOCK_SIZE, FRAME, block_scene, cutting, default_scene, push_poses,
                          spacing_for, tool_path)
from bench.suite.points import (BLOCK_HEIGHT, CUTTING_FRAMES, DEFAULT, IDLE_FRAMES, INTEGRATORS,
                                PAPER, PARTS, SCALING, SWEEP, result_path)


def time_frames(scene_dict: dict, device: str, trajectory: str,
                budget_s: float = 120.0) -> dict:
    """Frame timings by stage [ms] while the blade cuts (``trajectory`` at ``TOOL_SPEED``,
    poses at ``POSE_RATE``) and right after (idle: no poses, the body settling). Fewer
    frames (at least 3 of each) when they would take longer than ``budget_s`` [s] in all."""
    import warp as wp

    from msg_adapters import encode_marker_triangles, encode_mesh
    from surgical_cut import Simulation, load_scene

    scene = load_scene(scene_dict)
    sim = Simulation(scene, device=device)
    sim.step(FRAME)  # kernels loaded, the first graph captured
    traj = tool_path(scene, trajectory)
    cut_frames, idle, t = [], [], 0.0

    def frame(push_until: float | None) -> tuple[dict, object]:
        nonlocal t
        if push_until is not None:
            push_poses(sim, traj, t, push_until)
            t = push_until
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        stats = sim.step(FRAME)
        wp.synchronize_device(device)
        ms = {k: 1e3 * v for k, v in stats.timings.items()}
        ms["frame"] = 1e3 * (time.perf_counter() - t0)
        ms["substep_count"] = stats.solver.substeps
        ms["iterations"] = stats.solver.iterations
        return ms, stats

    start = time.monotonic()
    while t < traj.duration and len(cut_frames) < CUTTING_FRAMES and \
            (len(cut_frames) < 3 or time.monotonic() - start < budget_s):
        ms, stats = frame(t + FRAME)
        if cutting(stats):
            cut_frames.append(ms)
    for _ in range(IDLE_FRAMES):
        idle.append(frame(None)[0])
        if len(idle) >= 3 and time.monotonic() - start > 1.5 * budget_s:
            break
    v, tri = sim.surface()
    t0 = time.perf_counter()
    encode_marker_triangles(v, tri, stamp_ns=0, frame_id="tissue")
    encode_mesh(v, tri)
    encode_ms = 1e3 * (time.perf_counter() - t0)
    return {"phyxels": sim.phyxel_count, "edges": sim.body.model.edge_count,
            "triangles": int(len(tri)), "cubes": int(sim.cut_surface.cubes.rest_surface.cells),
            "cutting": cut_frames, "idle": idle, "encode_ms": encode_ms,
            "substep_ms": 1e3 * sim.body.solver.stable_dt}


def cut_error(cell: float) -> dict:
    """The plane and cylinder cuts of the default block at ``cell`` [m] against manifold3d:
    two-sided Hausdorff distance / block length (needs trimesh and manifold3d)."""
    from bench.accuracy.splitting_cubes_accuracy import measure as measure_cut

    shape = {"type": "box", "size": BLOCK_SIZE.tolist()}
    return {case: measure_cut(shape, float(BLOCK_SIZE[0]), cell, case)["hausdorff_body"]
            for case in ("plane", "cylinder")}


def elastic_error(spacing: float, fem_tip: float, device: str, integrator: str) -> dict:
    """The cantilever's tip against scikit-fem at as many phyxels across its height as the
    default block has at ``spacing`` [m] across its own."""
    from bench.accuracy.meshless_accuracy import tip_deflection
    from surgical_cut.reference.cantilever import Cantilever

    across = max(2, round(BLOCK_HEIGHT / spacing))
    tip = tip_deflection(Cantilever(), across, device, integrator)["tip"]
    return {"across": across, "error": abs(tip / fem_tip - 1)}


def paper_cell(device: str) -> tuple[float, int]:
    """The grid cell [m] at which the default block has about the paper's 2400 splitting
    cubes (cells the surface passes through), and that count."""
    from surgical_cut import Simulation, load_scene

    best = None
    for cell in np.linspace(0.0015, 0.003, 7):
        cubes = Simulation(load_scene(block_scene(DEFAULT[0], float(cell))),
                           device=device).cut_surface.cubes.rest_surface.cells
        if best is None or abs(cubes - PAPER["cubes"]) < abs(best[1] - PAPER["cubes"]):
            best = (float(cell), int(cubes))
    return best


def measure(device: str, out: Path, parts=PARTS, integrator: str = "explicit") -> None:
    """Runs the ``parts`` of this device's measurements with the ``integrator`` and writes
    them into ``out`` (JSON; parts measured earlier and not run again are kept, so a GPU run
    can be split across calls). Cut errors and the cost of publishing do not depend on the
    integrator: the explicit run measures them."""
    import warp as wp

    from bench.machine import describe
    from bench.speed.meshless_speed import copy_bandwidth

    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    kind = "cuda" if device.startswith("cuda") else "cpu"
    cpu = kind == "cpu"
    # no ROS on the GPU machine; publishing does not depend on the integrator
    parts = [p for p in parts if p != "publish" or (cpu and integrator == "explicit")]
    sweep, counts = SWEEP[kind], SCALING[kind]
    # cut errors (trimesh, manifold3d) are measured on the CPU machine for the cells of both
    # sweeps; the cantilever runs on the measuring device
    cells = sorted({cell for k in SWEEP for _, cell in SWEEP[k]}, reverse=True)
    cut_errors = cpu and integrator == "explicit"
    progress = Progress(("sweep" in parts) * (1 + cut_errors * len(cells) + 3 * len(sweep))
                        + ("scaling" in parts) * len(counts) + ("paper" in parts)
                        + ("publish" in parts))
    result = json.loads(out.read_text()) if out.is_file() else {}
    # the parts kept from an earlier run keep the commit they measured
    at = result.get("part_commits") or {part: result["commit"] for part in PARTS
                                        if part in result and "commit" in result}
    measured = commit()
    at.update({part: measured for part in parts})
    result.update({"machine": describe(), "device": device, "kind": kind,
                   "integrator": integrator, "commit": measured, "part_commits": at})
    if "scaling" in parts or "bandwidth" not in result:  # the scaling's floors use it
        result["bandwidth"] = copy_bandwidth(device)

    def save() -> None:  # after each measurement: a run cut short keeps what it measured
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=1) + "\n")

    if "sweep" in parts:
        from surgical_cut.reference.cantilever import Cantilever, fem_tip_deflection

        progress.step("scikit-fem cantilever reference")
        fem_tip = fem_tip_deflection(Cantilever(), 6)
        if cut_errors:
            result["cut_error"] = []
            for cell in cells:
                progress.step(f"cut error at a {cell * 1e3:g} mm cell")
                result["cut_error"].append({"cell": cell, **cut_error(cell)})
        result["sweep"] = []
        for spacing, cell in sweep:
            row = {"spacing": spacing, "cell": cell}
            for trajectory, scene in (("incision", "default"), ("circle", "cylinder")):
                progress.step(f"{scene} scene at {spacing * 1e3:g} / {cell * 1e3:g} mm")
                row[scene] = time_frames(block_scene(spacing, cell, integrator), device,
                                         trajectory)
            progress.step(f"cantilever at {spacing * 1e3:g} mm")
            row["elastic"] = elastic_error(spacing, fem_tip, device, integrator)
            result["sweep"].append(row)
            save()
    if "scaling" in parts:
        result["scaling"] = []
        for count in counts:
            spacing = spacing_for(count)
            progress.step(f"scaling: {count:,} phyxels")
            try:
                frames = time_frames(block_scene(spacing, spacing / 2, integrator), device,
                                     "incision", budget_s=30.0)
            except (MemoryError, RuntimeError) as exc:  # Warp: RuntimeError out of memory
                result["scaling"].append({"count": count, "error": str(exc)[:200]})
                break
            result["scaling"].append({"count": count, **frames})
            save()
    if "paper" in parts:
        progress.step("the paper's scene")
        cell, cubes = paper_cell(device)
        scene = block_scene(DEFAULT[0], cell, integrator)
        scene["occlusion"] = {"samples_per_side": 16}
        result["paper"] = {"cell": cell, "cubes": cubes,
                           **time_frames(scene, device, "incision")}
    if "publish" in parts:
        progress.step("publishing surfaces over DDS")
        result["publish"] = publish_cost(device)
    progress.close()
    save()
    print(f"wrote {out}")


def publish_cost(device: str, repeats: int = 10) -> list[dict]:
    """Encode and publish surfaces as the node does (Marker with vertex colours + Mesh) to
    a subscriber in a second process over DDS: the default scene's, and 327,680 triangles
    (an icosphere subdivided 7 times). Median ms of encoding, of the two ``publish`` calls,
    and of the Mesh's arrival there after its publish started."""
    import os
    import subprocess

    import rclpy
    import trimesh
    from shape_msgs.msg import Mesh
    from visualization_msgs.msg import Marker

    from msg_adapters import encode_marker_triangles, encode_mesh
    from surgical_cut import Simulation
    from surgical_cut.viewers.style import TISSUE_RGBA
    from surgical_cut.ros.qos import SURFACE_QOS

    sphere = trimesh.creation.icosphere(subdivisions=7, radius=0.02)
    surfaces = [Simulation(default_scene(), device=device).surface(),
                (sphere.vertices.astype(np.float32), sphere.faces.astype(np.int32))]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_DOMAIN_ID=str(160 + os.getpid() % 60))
    os.environ.update(env)
    listener = subprocess.Popen([sys.executable, "-m", "bench.suite.surface_listener"],
                                env=env, stdout=subprocess.PIPE, text=True)
    rclpy.init()
    node = rclpy.create_node("publish_bench")
    marker_pub = node.create_publisher(Marker, "tissue/surface", SURFACE_QOS)
    mesh_pub = node.create_publisher(Mesh, "tissue/mesh", SURFACE_QOS)
    rows = []
    try:
        end = time.monotonic() + 60
        while mesh_pub.get_subscription_count() == 0 and time.monotonic() < end:
            time.sleep(0.05)
        time.sleep(0.5)
        for v, t in surfaces:
            colors = np.tile(np.float32(TISSUE_RGBA), (len(v), 1))
            encode, publish, sent = [], [], []
            for k in range(repeats):
                t0 = time.perf_counter()
                marker = encode_marker_triangles(v, t, stamp_ns=k, frame_id="tissue",
                                                 vertex_colors=colors)
                mesh = encode_mesh(v, t)
                t1 = time.perf_counter()
                sent.append(time.time_ns())
                marker_pub.publish(marker)
                mesh_pub.publish(mesh)
                publish.append(time.perf_counter() - t1)
                encode.append(t1 - t0)
                time.sleep(0.5)  # each one arrives before the next
            rows.append({"triangles": int(len(t)), "vertices": int(len(v)),
                         "marker_mb": len(marker) / 1e6, "mesh_mb": len(mesh) / 1e6,
                         "encode_ms": 1e3 * statistics.median(encode),
                         "publish_ms": 1e3 * statistics.median(publish), "sent": sent})
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        listener.terminate()
        arrived = [int(line) for line in listener.communicate(timeout=30)[0].split()]
    for row in rows:  # the listener printed the arrivals of both sizes in order
        sent = row.pop("sent")
        mine, arrived = arrived[:len(sent)], arrived[len(sent):]
        delays = [a - s for s, a in zip(sent, mine)]
        row["delivery_ms"] = 1e-6 * statistics.median(delays) if delays else None
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--measure", action="store_true", help="measure only (no report)")
    ap.add_argument("--report", action="store_true",
                    help="report only, from docs/results/benchmarks-*.json")
    ap.add_argument("--parts", default=",".join(PARTS),
                    help=f"what to measure, of {','.join(PARTS)} (default all)")
    ap.add_argument("--integrators", default=",".join(INTEGRATORS),
                    help=f"which solvers, of {','.join(INTEGRATORS)} (default both)")
    args = ap.parse_args()
    kind = "cuda" if args.device.startswith("cuda") else "cpu"
    parts, integrators = args.parts.split(","), args.integrators.split(",")
    if set(parts) - set(PARTS):
        ap.error(f"--parts: unknown {', '.join(sorted(set(parts) - set(PARTS)))}")
    if set(integrators) - set(INTEGRATORS):
        ap.error(f"--integrators: unknown {', '.join(sorted(set(integrators) - set(INTEGRATORS)))}")
    if not args.report:
        for integrator in integrators:
            measure(args.device, result_path(kind, integrator), parts, integrator)
    if not args.measure:
        from bench.suite.report import write_report

        write_report(RESULTS)
    return 0


if __name__ == "__main__":
    sys.exit(main())
