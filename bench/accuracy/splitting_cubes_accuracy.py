"""Accuracy of the splitting-cubes surface against exact booleans (manifold3d).

For the default block and a sphere: (a) the initial surface, (b) a planar through-cut,
(c) a cylinder cut out (the paper's Fig. 9), at several cell sizes. Reported: the two-sided
Hausdorff distance between our surface and the exact one (vertices, points along the edges
and area samples of each, drawn independently of the triangles' order; closest points on
the other by Warp's BVH query ``mesh_query_point_no_sign``; trimesh's
``closest_point`` missed the nearest face on large flat meshes) as a fraction of the cell and
of the body, and the largest relative volume error over the pieces (matched by volume rank).

    .venv/bin/python -m bench splitting_cubes_accuracy
    # writes docs/results/splitting_cubes_accuracy.md
"""

from __future__ import annotations

import argparse
import sys
import time

import manifold3d as m3
import numpy as np
import trimesh
import warp as wp

from bench.machine import Progress, describe, write_doc
from bench.scenes import BLOCK_SIZE, default_scene_dict
from surgical_cut import Simulation, load_scene
from surgical_cut.cutting import cylinder_triangles, plane_triangles

CELLS_ACROSS = (8, 16, 32, 64)
CASES = ("initial", "plane", "cylinder")
PLANE_POINT, PLANE_NORMAL = np.array([0.0031, 0.0, 0.0]), np.array([1.0, 0.05, 0.1])
CYLINDER_RADIUS, SEGMENTS = 0.012, 64
#: name -> (shape of the scene's tissue, its extent [m] that the cells divide)
SHAPES = {
    "block": ({"type": "box", "size": BLOCK_SIZE.tolist()}, float(BLOCK_SIZE[0])),
    "sphere": ({"type": "sphere", "radius": 0.02}, 0.04),
}


def _reference(shape: dict, case: str) -> list[m3.Manifold]:
    if shape["type"] == "box":
        body = m3.Manifold.cube(shape["size"], True)
    else:
        body = m3.Manifold.sphere(shape["radius"], 256)
    if case == "initial":
        return [body]
    if case == "plane":
        n = PLANE_NORMAL / np.linalg.norm(PLANE_NORMAL)
        return list(body.split_by_plane(n.tolist(), float(n @ PLANE_POINT)))
    cylinder = m3.Manifold.cylinder(0.2, CYLINDER_RADIUS, CYLINDER_RADIUS, SEGMENTS, True)
    return [body - cylinder, body ^ cylinder]


def _trimesh(manifold: m3.Manifold) -> trimesh.Trimesh:
    mesh = manifold.to_mesh()
    return trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts))


def _cut(sim: Simulation, case: str) -> None:
    if case == "plane":
        sim.cut(plane_triangles(PLANE_POINT, PLANE_NORMAL, 0.1))
    elif case == "cylinder":
        sim.cut(cylinder_triangles((0.0, 0.0), CYLINDER_RADIUS, -0.1, 0.1, SEGMENTS))


@wp.kernel
def _closest_distance(mesh: wp.uint64, points: wp.array(dtype=wp.vec3),
                      distance: wp.array(dtype=float)):
    i = wp.tid()
    q = wp.mesh_query_point_no_sign(mesh, points[i], 1.0e6)
    distance[i] = wp.length(points[i] - wp.mesh_eval_position(mesh, q.face, q.u, q.v))


def _distances(target: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    mesh = wp.Mesh(points=wp.array(target.vertices, dtype=wp.vec3),
                   indices=wp.array(target.faces.ravel().astype(np.int32), dtype=wp.int32))
    out = wp.zeros(len(points), dtype=float)
    wp.launch(_closest_distance, dim=len(points), inputs=[mesh.id, wp.array(points, dtype=wp.vec3)],
              outputs=[out])
    return out.numpy()


def _samples(mesh: trimesh.Trimesh, n: int, per_edge: int = 8) -> np.ndarray:
    """Points of ``mesh`` [m] for the Hausdorff estimate, the same whatever the order of its
    triangles and of their corners: its vertices, ``per_edge`` points along each edge (the
    creases, where two surfaces part most) and ``n`` area-weighted samples drawn with a fixed
    seed from the triangles sorted by their sorted corners."""
    tri = mesh.vertices[mesh.faces]  # (T, 3, 3)
    corners = np.lexsort((tri[..., 2], tri[..., 1], tri[..., 0]), axis=-1)  # (T, 3)
    tri = np.take_along_axis(tri, corners[..., None], axis=1)
    tri = tri[np.lexsort(tri.reshape(len(tri), 9).T[::-1])]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    rng = np.random.default_rng(0)
    pick = rng.choice(len(tri), size=n, p=area / area.sum())
    r1, r2 = np.sqrt(rng.random(n))[:, None], rng.random(n)[:, None]
    on_faces = (1 - r1) * tri[pick, 0] + r1 * (1 - r2) * tri[pick, 1] + r1 * r2 * tri[pick, 2]
    ends = mesh.vertices[mesh.edges_unique]  # (E, 2, 3)
    t = ((np.arange(per_edge) + 0.5) / per_edge)[None, :, None]
    on_edges = ((1 - t) * ends[:, :1] + t * ends[:, 1:]).reshape(-1, 3)
    return np.concatenate([mesh.vertices, on_edges, on_faces])


def _hausdorff(a: trimesh.Trimesh, b: trimesh.Trimesh, n: int = 50000) -> float:
    worst = 0.0
    for x, y in ((a, b), (b, a)):
        worst = max(worst, float(_distances(y, _samples(x, n)).max()))
    return worst


def _volume_error(ours: list[trimesh.Trimesh], exact: list[trimesh.Trimesh]) -> tuple[float, float]:
    """Largest relative volume error of the len(exact) largest pieces, matched by volume rank;
    and the total volume of any further (extra) pieces."""
    mine = sorted((p.volume for p in ours), reverse=True)
    ref = sorted((p.volume for p in exact), reverse=True)
    error = max(abs(m - e) / e for m, e in zip(mine, ref))
    return error, float(sum(mine[len(ref):]))


def measure(shape: dict, size: float, cell: float, case: str) -> dict:
    """One case ('initial', 'plane', 'cylinder') of a shape (scene dict, extent ``size`` [m])
    at a cell of ``cell`` [m]: our surface against the exact boolean."""
    d = default_scene_dict()
    d["tissue"]["shape"] = shape
    d["fixed_region"] = {"type": "none"}
    d["resolution"] = {"phyxel_spacing": cell, "grid_cell": cell}
    sim = Simulation(load_scene(d), device="cpu")
    t0 = time.perf_counter()
    _cut(sim, case)
    seconds = time.perf_counter() - t0
    v, t = sim.surface()
    ours = trimesh.Trimesh(v.astype(np.float64), t, process=False)
    pieces = [p for p in ours.split(only_watertight=False) if abs(p.volume) > 1e-9 * cell ** 3]
    exact = [_trimesh(m) for m in _reference(shape, case)]
    h = _hausdorff(ours, trimesh.util.concatenate(exact))
    volume_error, extra = _volume_error(pieces, exact)
    return {"case": case, "cells_across": round(size / cell), "cell_mm": cell * 1e3,
            "triangles": len(t), "pieces": len(pieces), "exact_pieces": len(exact),
            "hausdorff_cells": h / cell, "hausdorff_body": h / size,
            "volume_error": volume_error, "extra_volume_cells": extra / cell ** 3,
            "watertight": bool(ours.is_watertight and ours.is_winding_consistent),
            "cut_s": seconds}


def run() -> list[dict]:
    rows = []
    progress = Progress(len(SHAPES) * len(CELLS_ACROSS) * len(CASES))
    for name, (shape, size) in SHAPES.items():
        for across in CELLS_ACROSS:
            for case in CASES:
                progress.step(f"{name}, {case}, {across} cells across")
                rows.append({"shape": name, **measure(shape, size, size / across, case)})
                r = rows[-1]
                progress.say(f"{name:6s} {case:8s} {across:3d} cells: Hausdorff "
                             f"{r['hausdorff_cells']:.3f} cell, volume error "
                             f"{100 * r['volume_error']:.3f} %, {r['triangles']} triangles")
    progress.close()
    return rows


def write(rows: list[dict], machine: str) -> None:
    lines = [
        "# Splitting-cubes surface against exact booleans",
        "",
        "Written by `.venv/bin/python -m bench splitting_cubes_accuracy`. Reference: manifold3d "
        "(a 256-segment sphere, the block as is, a 64-segment cylinder matching the cut's). "
        "Hausdorff: two-sided, over all vertices of each surface, 8 points along each of its "
        "edges and 50k area samples (closest points by Warp's BVH): an estimate from below, "
        "the same whatever the order of the triangles. Volume error: largest over "
        "the exact pieces, matched "
        "with ours by volume rank. Where the cut plane meets the sphere at a grazing angle, a "
        "grid node can lie in a wedge whose connection to its piece passes between nodes: it "
        "becomes a piece of its own; such extra pieces and their volume (in cells) are listed.",
        f"Machine: {machine}. Goal (issue 3): Hausdorff <= 0.5 cell and volume error <= 1 % "
        "at 32 cells across the body.",
        "",
        "| shape | case | cells across | cell [mm] | triangles | pieces (exact) | "
        "Hausdorff [cell] | Hausdorff [body] | volume error | extra pieces [cell^3] | closed | goal |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|---|",
    ]
    for r in rows:
        goal = ""
        if r["cells_across"] == 32:
            goal = "met" if r["hausdorff_cells"] <= 0.5 and r["volume_error"] <= 0.01 else "MISSED"
        lines.append(
            f"| {r['shape']} | {r['case']} | {r['cells_across']} | {r['cell_mm']:.3f} | "
            f"{r['triangles']:,} | {r['pieces']} ({r['exact_pieces']}) | "
            f"{r['hausdorff_cells']:.3f} | {r['hausdorff_body']:.5f} | "
            f"{100 * r['volume_error']:.3f} % | {r['extra_volume_cells']:.3f} | "
            f"{'yes' if r['watertight'] else 'NO'} | {goal} |")
    write_doc("splitting_cubes_accuracy.md", lines)


def main() -> int:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    write(run(), describe())
    return 0


if __name__ == "__main__":
    sys.exit(main())
