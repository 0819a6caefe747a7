"""Checks on a CUDA device (the GPU machine has Warp but no ROS, pytest or trimesh).

The splitting-cubes kernels on CUDA against their numpy oracles, and the surfaces of the
default block before and after cuts: closed (every edge used twice, in opposite directions)
with the block's volume. Exits non-zero on a failure.

    python -m bench gpu_check --device cuda:0
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import warp as wp

from bench.scenes import BLOCK_SIZE, FRAME, default_resolution, default_scene, push_poses, tool_path
from surgical_cut.cutting import cylinder_triangles, plane_triangles
from surgical_cut.reference import splitting_cubes as oracle
from surgical_cut.reference.splitting_cubes import SparseGridOracle
from surgical_cut.shapes import box_surface, sphere_surface
from surgical_cut.splitting_cubes.body import SplittingCubes
from surgical_cut.splitting_cubes.grid import SparseGrid
from surgical_cut.splitting_cubes.kernels import (interpolate_surface_vertices,
                                                  intersect_grid_edges, label_inside_points)


def _closed(triangles: np.ndarray) -> bool:
    directed = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    forward = {tuple(e) for e in directed.tolist()}
    return len(forward) == len(directed) and all((b, a) in forward for a, b in forward)


def _volume(v: np.ndarray, t: np.ndarray) -> float:
    a, b, c = (v[t[:, k]].astype(np.float64) for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def check_device(device: str) -> int:
    """Runs every check on ``device``; 1 if one failed, else 0."""
    failures = []

    def check(name, ok):
        print(f"{'ok  ' if ok else 'FAIL'} {name}", flush=True)
        if not ok:
            failures.append(name)

    rng = np.random.default_rng(0)
    v, t = sphere_surface(0.01, 0.004)
    mesh = wp.Mesh(points=wp.array(v, dtype=wp.vec3, device=device),
                   indices=wp.array(t.ravel().astype(np.int32), dtype=wp.int32, device=device),
                   support_winding_number=True)
    pts = rng.uniform(-0.015, 0.015, size=(500, 3))
    inside = wp.zeros(500, dtype=wp.int32, device=device)
    wp.launch(label_inside_points, dim=500, inputs=[mesh.id, wp.array(pts, dtype=wp.vec3,
                                                                      device=device)],
              outputs=[inside], device=device)
    check("label_inside_points == oracle",
          np.array_equal(inside.numpy().astype(bool), oracle.label_inside_points(v, t, pts)))
    axes = rng.integers(0, 3, 500).astype(np.int32)
    tt = wp.zeros(500, dtype=float, device=device)
    nn = wp.zeros(500, dtype=wp.vec3, device=device)
    wp.launch(intersect_grid_edges, dim=500,
              inputs=[mesh.id, wp.array(pts, dtype=wp.vec3, device=device),
                      wp.array(axes, dtype=wp.int32, device=device), 0.004],
              outputs=[tt, nn], device=device)
    t_ref, _ = oracle.intersect_grid_edges(v, t, pts, axes, 0.004)
    got = tt.numpy()
    check("intersect_grid_edges == oracle", np.array_equal(got >= 0, t_ref >= 0) and
          np.allclose(got[t_ref >= 0], t_ref[t_ref >= 0], atol=1e-5))
    nv, nd = 64, 16
    args = (rng.normal(size=(nv, 3)), np.c_[rng.integers(0, nd, (nv, 1)),
                                            rng.integers(-1, nd, (nv, 7))].astype(np.int32),
            rng.uniform(0.01, 1, (nv, 8)).astype(np.float32), rng.normal(size=(nd, 3)),
            rng.normal(size=(nd, 3)), rng.normal(size=(nd, 3, 3)))
    out = wp.zeros(nv, dtype=wp.vec3, device=device)
    wp.launch(interpolate_surface_vertices, dim=nv,
              inputs=[wp.array(args[0], dtype=wp.vec3, device=device),
                      wp.array(args[1], dtype=wp.int32, device=device),
                      wp.array(args[2], dtype=float, device=device),
                      wp.array(args[3], dtype=wp.vec3, device=device),
                      wp.array(args[4], dtype=wp.vec3, device=device),
                      wp.array(args[5], dtype=wp.mat33, device=device)],
              outputs=[out], device=device)
    check("interpolate_surface_vertices == oracle",
          np.allclose(out.numpy(), oracle.interpolate_surface_vertices(*args), atol=1e-4))

    dims = np.array([40, 30, 20])
    grid = SparseGrid(np.zeros(3), 0.002, dims, device=device, capacity=16)
    ref = SparseGridOracle(np.zeros(3), 0.002, dims)
    for _ in range(4):  # parallel inserts into the hash table, through its growth
        edge = np.unique(rng.integers(0, int(np.prod(dims - 1)), 3000) * 3 + rng.integers(0, 3, 3000))
        low, axes = edge // 3, (edge % 3).astype(np.int32)
        keep = grid.ijk(low).max(axis=1) < dims.min() - 1
        args = (low[keep], axes[keep], rng.uniform(0.01, 0.99, keep.sum()),
                rng.normal(size=(keep.sum(), 3)), np.ones(keep.sum(), bool),
                np.ones(keep.sum(), bool), False)
        grid.add_cut_edges(*args)
        ref.add_cut_edges(*args)
    keys, t, _ = grid.nodes()
    order = np.argsort(keys)
    check(f"hash grid == oracle ({grid.node_count} nodes)",
          np.array_equal(keys[order], ref.keys) and np.array_equal(t[order], ref.t))

    size = BLOCK_SIZE
    cell = default_resolution()[1]
    body = SplittingCubes(*box_surface(size, cell / 4), cell, device=device)
    vv, tt2 = body.surface()
    # 17,600: the default block's surface at the default cell (2 mm)
    check(f"block closed, {len(tt2)} triangles", _closed(tt2) and len(tt2) == 17600)
    check("block volume", abs(_volume(vv, tt2) - size.prod()) < 1e-4 * size.prod())
    body.cut(plane_triangles([0.0031, 0, 0], [1, 0.05, 0.1], 0.1))
    body.cut(cylinder_triangles((-0.012, 0.0), 0.008, -0.03, 0.03))
    vv, tt2 = body.surface()
    check("cut block closed", _closed(tt2))
    check("cut block volume", abs(_volume(vv, tt2) - size.prod()) < 1e-3 * size.prod())
    _check_meshless(device, check)
    _check_occlusion(device, check)
    _check_overlap(device, check)
    return 1 if failures else 0


def _check_overlap(device: str, check) -> None:
    """The default scene's incision with the surface's part of each cut run while the
    frame's graph replays on the detached stream (``Substepper.frame``'s ``meanwhile``)
    equals the same frames with the graph on Warp's stream, to CG's round-off."""
    from surgical_cut import Simulation

    scene = default_scene()
    traj = tool_path(scene)
    runs = []
    for detached in (True, False):
        sim = Simulation(scene, device=device)
        if not detached:
            sim.body.substepper.overlap = False  # the graph on Warp's stream
        for frame in range(90):
            push_poses(sim, traj, frame * FRAME, (frame + 1) * FRAME)
            stats = sim.step(FRAME)
        runs.append((*sim.surface(), sim.body.state.x.numpy(), stats))
    (v, t, x, stats), (v2, t2, x2, _) = runs
    moved = np.abs(x - sim.body.model.rest.numpy()).max()
    check(f"cut beside the graph == cut before it ({len(t)} triangles, "
          f"{stats.solver.iterations} CG iterations)",
          np.array_equal(t, t2) and _closed(t) and np.abs(x - x2).max() <= 1e-3 * moved
          and np.abs(v - v2).max() <= 1e-3 * moved)


def _check_occlusion(device: str, check) -> None:
    """Occlusion disks on CUDA (atomics hand out masks and list the touched pairs) against
    the numpy oracle, per pair, within one sample."""
    from bench.accuracy.occlusion_compare import disks_against
    from surgical_cut.reference.occlusion import obscured

    got, want, disks, stats = disks_against(obscured, device, 30, limit=1500)
    check(f"occlusion on CUDA == oracle within 1 sample ({len(got)} of {stats.pairs} "
          f"disks, {(want > 0).sum()} obscured)", np.abs(got - want).max() <= 1)
    in_use = disks.mask_of_slot.numpy()
    check("occlusion masks: one per touched pair",
          stats.masks == len(np.unique(in_use[in_use >= 0])) == stats.new_masks)


def _check_meshless(device: str, check) -> None:
    """Both solvers on CUDA: frames replayed from a CUDA graph equal frames launched one by
    one (the implicit one's CG loop a conditional node; its dot products sum with atomics,
    so to round-off), and the cantilever sags."""
    from surgical_cut.meshless import (Control, ImplicitSolver, Model, Solver, Substepper,
                                       sample_phyxels)
    from surgical_cut.reference.cantilever import Cantilever
    from surgical_cut.scene import load_scene

    scene = load_scene(Cantilever().scene(0.0025, damping=20.0))
    for kind in (Solver, ImplicitSolver):
        runs = {}
        for graphs in (True, False):
            model = Model(sample_phyxels(scene, device=device), scene.material, 0.0025, device)
            stepper = Substepper(kind(model, scene.gravity, 20.0), use_graphs=graphs)
            control = Control(device)
            tool = np.array([[0.03, -0.01, 0.0055], [0.03, 0.01, 0.0055], [0.03, 0, 0.0055]])
            control.set_tool(tool, tool - [0, 0, 0.001], 0.001)
            for _ in range(5):
                stats = stepper.frame(control, FRAME)
            runs[graphs] = stepper.state.x.numpy(), stats, model.rest.numpy()
        (x, stats, rest), (x2, stats2, _) = runs[True], runs[False]
        moved = np.abs(x - rest).max()
        same = np.array_equal(x, x2) if kind is Solver else \
            np.abs(x - x2).max() <= 1e-3 * moved
        check(f"{kind.__name__}: graph frames == launched frames ({stats.substeps} steps, "
              f"{stats.iterations} CG iterations)",
              same and abs(stats.contacts - stats2.contacts) <= stats.contacts // 10)
        check(f"{kind.__name__}: frames finite, the beam sagging", np.isfinite(x).all()
              and (x - rest)[:, 2].min() < -1e-5)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda:0")
    args = ap.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    return check_device(args.device)


if __name__ == "__main__":
    sys.exit(main())
