"""Cut bodies against FEM of the cut shape: the meshless body cut by ``Simulation.cut`` and
relaxed, against scikit-fem on a TetGen mesh of the exact cut geometry (manifold3d), for
the three pair weightings across a cut and several resolutions, with their frame cost.

Cases (``reference/cut_fem.py`` builds the FEM bodies; slits ``tool.blade_thickness`` wide):

- slit cantilever: the 60 x 10 x 10 mm cantilever (``reference/cantilever.py``) with a slit
  at x = 15 mm through its whole width and its top half; the tip's deflection and the
  slit's opening (x-displacement of its far face less its near face) at the top centre.
- partial cut: the same slit over the middle half of the width only (y in +-2.5 mm), so
  it ends inside the body on three sides; tip deflection and opening at the top centre.
- incised block: the default block (60 x 40 x 20 mm, E = 10 kPa) clamped on the planes
  its clamped slabs end on (x = +-26 mm at the default spacing, the FEM's faces), with the
  default scene's incision: x = 0, 10 mm down from the top, through the width; the sag of
  each side's lip and the opening at the top centre (the incision sits where the beam's
  top is in compression, so it closes: the opening is negative).

Weightings: plain visibility (``samples_per_side: 1``), occlusion disks (16 x 16) and the
exact fraction (each touched pair's disk recast by Embree with EXACT_SAMPLES per side
against every cut triangle). Each meshless error is given absolutely and relative to the
same resolution's uncut body (``(cut / FEM) / (uncut / FEM uncut) - 1``: the meshless
material is too soft on its own, by an error that falls with the spacing; the relative
error is what the weighting across the cut adds). Frame cost: the default scene's
incision (``bench cutting_speed``'s path), median of CUT_FRAMES cutting frames per
weighting.

    .venv/bin/python -m bench cut_body_fem [--quick]
    # writes docs/results/cut_body_fem.md and cut_body_fem.png
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import warp as wp

from bench.machine import RESULTS, Progress, describe, write_doc
from bench.scenes import FRAME, cutting, default_scene_dict, push_poses, tool_path
from surgical_cut import Simulation, load_scene
from surgical_cut.cut_surface import NodeCoupling
from surgical_cut.occlusion import cut_mesh, disk_samples
from surgical_cut.reference.cantilever import Cantilever
from surgical_cut.reference.cut_fem import (SlitBody, mesh_body, slit_block, slit_cantilever,
                                            solve_body, versions)
from surgical_cut.reference.occlusion import EmbreeOccluder
from surgical_cut.scene import DEFAULT_BLADE_THICKNESS

WEIGHTINGS = ("plain visibility", "occlusion disks", "exact fraction")
#: the scene's samples_per_side of each weighting (the exact fraction recasts the disks')
SAMPLES = {"plain visibility": 1, "occlusion disks": 16, "exact fraction": 16}
#: Embree samples per disk side of the exact fraction (1,804 samples in a disk)
EXACT_SAMPLES = 48
CUT_FRAMES = 12
#: relaxation: (damping [1/s], frames, frame [s]) of backward Euler to the static sag
RELAX = {"cantilever": (175.0, 30, 0.02), "block": (300.0, 40, 0.02)}
#: the block's clamped slabs: whole cells at 4 and 2 mm, so the clamp planes are x = +-26 mm
BLOCK_CLAMP = 0.004
BLOCK_FREE = 0.052
#: FEM meshes: the largest tetrahedron edge [m] of the reference and of its check
FEM_EDGE = {"cantilever": (0.0024, 0.003), "block": (0.004, 0.005)}


@dataclass
class Case:
    """One cut body: its FEM ``body``, the meshless ``scene(spacing)`` dict, the ``points``
    [m] (P, 3) read on both, ``quantities(u)`` from their displacements [m] (P, 3), the
    phyxels ``across`` its height it runs at, and ``kind`` (the relaxation, the FEM mesh,
    which uncut body it is measured against)."""

    name: str
    body: SlitBody
    scene: Callable[[float], dict]
    points: np.ndarray
    quantities: Callable[[np.ndarray], dict]
    across: tuple[int, ...]
    kind: str

    @property
    def height(self) -> float:
        return self.body.hi[2] - self.body.lo[2]


def cantilever_case(name: str, across, y=None) -> Case:
    beam = Cantilever()
    body = slit_cantilever(beam, 0.015, DEFAULT_BLADE_THICKNESS, y=y)
    slit = body.slits[0]
    top = 0.5 * beam.height - 1e-6
    points = np.vstack([beam.tip - [1e-6, 0, 0], slit.faces(0.0, top)])

    def quantities(u):
        return {"tip deflection": -u[0, 2], "opening": u[2, 0] - u[1, 0]}

    return Case(name, body, lambda s: beam.scene(s, damping=RELAX["cantilever"][0]), points,
                quantities, across, "cantilever")


def block_scene(spacing: float) -> dict:
    """The default scene at phyxel ``spacing`` [m], clamped in slabs of ``BLOCK_CLAMP`` and
    damped to settle."""
    d = default_scene_dict()
    d["resolution"]["phyxel_spacing"] = spacing
    d["fixed_region"]["depth"] = BLOCK_CLAMP
    d["material"]["damping"] = RELAX["block"][0]
    return d


def block_case(across) -> Case:
    d = default_scene_dict()
    size = tuple(d["tissue"]["shape"]["size"])
    scene = load_scene(d)
    body = slit_block(size, BLOCK_FREE, 0.010, DEFAULT_BLADE_THICKNESS, scene.material,
                      scene.gravity)
    top = 0.5 * size[2] - 1e-6
    points = body.slits[0].faces(0.0, top)

    def quantities(u):
        return {"sag, -x side": -u[0, 2], "sag, +x side": -u[1, 2], "opening": u[1, 0] - u[0, 0]}

    return Case("incised block", body, block_scene, points, quantities, across, "block")


def cases(quick: bool) -> list[Case]:
    if quick:
        return [cantilever_case("slit cantilever", (4, 5))]
    return [cantilever_case("slit cantilever", (4, 5, 8, 10)),
            cantilever_case("partial cut", (4, 5, 8), y=(-0.0025, 0.0025)),
            block_case((5,))]


# -- the meshless side -------------------------------------------------------------------------

class CutLog:
    """Every cut ``sim``'s body has met, as its occlusion disks met them (rest space, nudged):
    the cut surface keeps no history, so the exact fraction's recast and the probes' rows,
    which need every cut so far, take them from here. It wraps the surface's ``record``."""

    def __init__(self, sim: Simulation):
        self._triangles: list[np.ndarray] = []
        record = sim.cut_surface.record

        def logged(triangles: np.ndarray):
            nudged, mesh = record(triangles)
            self._triangles.append(np.asarray(nudged, np.float64))
            return nudged, mesh

        sim.cut_surface.record = logged
        self.device = sim.body.model.device

    def mesh(self) -> wp.Mesh | None:
        """A BVH of every cut so far; None before the first."""
        tri = [t for t in self._triangles if len(t)]
        return cut_mesh(np.concatenate(tri), self.device) if tri else None


def triangles_of(mesh: wp.Mesh) -> np.ndarray:
    """The triangles (K, 3, 3) [m] of a ``wp.Mesh``."""
    return mesh.points.numpy()[mesh.indices.numpy().reshape(-1, 3)].astype(np.float64)


def recast_exact(sim: Simulation, log: CutLog) -> int:
    """Gives every pair the disks touched the exact fraction of its disk the cuts leave
    visible (Embree, ``EXACT_SAMPLES`` per side, against every cut so far, seen from the
    disks' own origins), refits and relabels the body; returns the pairs recast."""
    model = sim.body.model
    slots = np.flatnonzero(sim.body.occlusion.mask_of_slot.numpy()[:model.edge_slots] >= 0)
    if len(slots) == 0:
        return 0
    owner, other = model.slot_owner.numpy()[slots], model.neighbours.numpy()[slots]
    cuts = log.mesh()
    origins = sim.body.occlusion.origins(cuts).numpy().astype(np.float64)
    a, b = np.minimum(owner, other), np.maximum(owner, other)
    hidden = EmbreeOccluder(triangles_of(cuts)).obscured(origins[a], origins[b], EXACT_SAMPLES)
    weights = model.pair_weights.numpy()
    weights[slots] = 1.0 - hidden / len(disk_samples(EXACT_SAMPLES))
    model.pair_weights.assign(weights)
    model.update_mls()
    sim.body.solver.refresh()
    sim.body.pieces.update()
    return len(slots)


def meshless(case: Case, across: int, weighting: str | None) -> dict:
    """The body of ``case`` at ``across`` phyxels over its height, cut (``weighting``; None:
    uncut) and relaxed: the displacements at ``case.points`` and the last frame's drift."""
    spacing = case.height / across
    d = case.scene(spacing)
    d["occlusion"] = {"samples_per_side": SAMPLES[weighting or "occlusion disks"]}
    sim = Simulation(load_scene(d), device="cpu")
    log = CutLog(sim)
    if weighting is not None:
        for slit in case.body.slits:
            sim.cut(slit.triangles())
        if weighting == "exact fraction":
            recast_exact(sim, log)
    _, frames, dt = RELAX[case.kind]
    probe = NodeCoupling(sim.body.model, case.points, log.mesh())
    last = None
    for _ in range(frames):
        sim.body.step(sim.control, dt)
        u = probe.displacements(sim.body.solver, sim.body.state)[0].numpy().astype(np.float64)
        drift, last = (np.abs(u - last).max() / np.abs(u).max() if last is not None else 1.0,
                       u)
    return {"u": last, "drift": drift, "phyxels": sim.phyxel_count}


def frame_times(weighting: str) -> list[float]:
    """Wall times [s] of the default scene's first ``CUT_FRAMES`` cutting frames of the
    incision with ``weighting`` (the exact fraction: the disks' frame and the recast)."""
    d = default_scene_dict()
    d["occlusion"] = {"samples_per_side": SAMPLES[weighting]}
    scene = load_scene(d)
    sim = Simulation(scene, device="cpu")
    log = CutLog(sim)
    sim.step(FRAME)
    path = tool_path(scene)
    times, t = [], 0.0
    while t < path.duration and len(times) < CUT_FRAMES:
        push_poses(sim, path, t, t + FRAME)
        t0 = time.perf_counter()
        stats = sim.step(FRAME)
        if weighting == "exact fraction" and cutting(stats):
            recast_exact(sim, log)
        if cutting(stats):
            times.append(time.perf_counter() - t0)
        t += FRAME
    return times


def pair_weights(case: Case, across: int) -> list[str]:
    """The disks' weights against plain visibility and the exact fraction, pair by pair,
    for the pairs the cut of ``case`` touches at ``across``: by where a pair's segment
    meets the slit's plane, relative to the slit's front (the lowest z of its first slit).
    Table lines."""
    spacing = case.height / across
    slit = case.body.slits[0]
    weights = {}
    for weighting in ("plain visibility", "occlusion disks"):
        d = case.scene(spacing)
        d["occlusion"] = {"samples_per_side": SAMPLES[weighting]}
        sim = Simulation(load_scene(d), device="cpu")
        log = CutLog(sim)
        sim.cut(slit.triangles())
        weights[weighting] = sim.body.model.pair_weights.numpy()
    model = sim.body.model  # the same lattice and rows either way
    slots = np.flatnonzero(sim.body.occlusion.mask_of_slot.numpy()[:model.edge_slots] >= 0)
    owner, other = model.slot_owner.numpy()[slots], model.neighbours.numpy()[slots]
    once = owner < other
    slots, a, b = slots[once], owner[once], other[once]
    rest = model.rest.numpy().astype(np.float64)
    cuts = log.mesh()
    origins = sim.body.occlusion.origins(cuts).numpy().astype(np.float64)
    occluder = EmbreeOccluder(triangles_of(cuts))
    plain, disks = weights["plain visibility"][slots], weights["occlusion disks"][slots]
    exact = 1.0 - occluder.obscured(origins[a], origins[b], EXACT_SAMPLES) / len(
        disk_samples(EXACT_SAMPLES))
    pa, pb = rest[a], rest[b]
    dx = pb[:, 0] - pa[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (slit.x - pa[:, 0]) / dx
        crosses = (np.abs(dx) > 0) & (t > 1e-9) & (t < 1 - 1e-9)
        height = np.where(crosses, pa[:, 2] + t * (pb[:, 2] - pa[:, 2]), np.nan) - slit.z[0]
    # a phyxel on the plane (float32 a hair below it) is on its low-x side (the nudge): its
    # pairs to the high-x side count as crossing, at its own height
    on_plane = ~crosses & (np.isclose(pa[:, 0], slit.x) | np.isclose(pb[:, 0], slit.x))
    lines = [f"{case.name}, {across} across ({spacing * 1e3:g} mm): {len(slots)} pairs the "
             f"cut touches; the disks differ from the exact fraction by "
             f"{np.abs(disks - exact).max():.3f} at most "
             f"(mean {np.abs(disks - exact).mean():.4f}).",
             "", "| pairs | count | plain visibility | occlusion disks | exact fraction |",
             "|---|---:|---:|---:|---:|"]
    bands = [("crossing the plane more than a spacing below the front", -np.inf, -spacing),
             ("crossing it up to a spacing below the front", -spacing, -1e-9),
             ("crossing it on the front", -1e-9, 1e-9),
             ("crossing it up to a spacing above the front (through the slit)", 1e-9, spacing),
             ("crossing it higher up (through the slit)", spacing, np.inf)]
    groups = [(label, crosses & (height >= lo) & (height < hi)) for label, lo, hi in bands]
    groups += [("from a phyxel on the slit's plane to its own side or along the plane",
                on_plane),
               ("not crossing the plane (beside the slit)", ~crosses & ~on_plane)]
    for label, chosen in groups:
        if chosen.any():
            lines.append(f"| {label} | {chosen.sum()} | {plain[chosen].mean():.2f} | "
                         f"{disks[chosen].mean():.2f} | {exact[chosen].mean():.2f} |")
    return lines + [""]


# -- the FEM side ------------------------------------------------------------------------------

def fem(body: SlitBody, points: np.ndarray, edge: float) -> dict:
    t0 = time.perf_counter()
    mesh = mesh_body(body, edge)
    solution = solve_body(body, mesh)
    return {"u": solution.displacement(points), "points": len(mesh.points),
            "tets": len(mesh.tets), "dofs": solution.dofs, "smallest": mesh.smallest_edge,
            "edge": edge, "s": time.perf_counter() - t0}


# -- the report --------------------------------------------------------------------------------

def pct(x: float) -> str:
    return f"{100 * x:+.1f} %"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="the slit cantilever alone, at 4 and 5 across")
    args = parser.parse_args()
    chosen = cases(args.quick)
    runs = sum(len(c.across) * (len(WEIGHTINGS) + 1) for c in chosen)
    progress = Progress(runs + 3 * len(chosen) + len(WEIGHTINGS))
    lines = ["# Cut bodies against FEM of the cut shape", "",
             f"Machine: {describe()}; Warp device `cpu`. Regenerate: `.venv/bin/python -m bench "
             f"cut_body_fem{' --quick' if args.quick else ''}`.", "",
             "References (nobody here wrote them): the cut geometry made exactly by manifold3d "
             f"(box minus a slab {DEFAULT_BLADE_THICKNESS * 1e3:g} mm wide, the blade's "
             "thickness), tetrahedralised by TetGen (quality: radius-edge ratio 1.5, "
             "dihedral angles over 10 degrees, graded down to the slit's width), solved "
             "by scikit-fem: linear elasticity on quadratic tetrahedra, gravity, the clamped "
             "faces fixed. Versions: " + ", ".join(f"{k} {v}" for k, v in versions().items())
             + ".", "",
             "| case | mesh | largest edge mm | smallest edge mm | nodes | tetrahedra | "
             "unknowns | solve s | " + " | ".join(["quantity: value (against the reference)"])
             + " |", "|---|---|---:|---:|---:|---:|---:|---:|---|"]
    reference, uncut_fem = {}, {}
    for case in chosen:
        fine, coarse = FEM_EDGE[case.kind]
        rows = [("reference", case.body, fine), ("coarser", case.body, coarse)]
        if case.name == "slit cantilever":
            rows.append(("slit 0.2 mm wide", case.body.thinner(0.5 * DEFAULT_BLADE_THICKNESS),
                         fine))
        for label, body, edge in rows:
            progress.step(f"FEM {case.name}, {label}")
            r = fem(body, case.points, edge)
            q = case.quantities(r["u"])
            if label == "reference":
                reference[case.name] = q
            text = "; ".join(
                f"{k} {v * 1e3:.4f} mm" + ("" if label == "reference"
                                           else f" ({pct(v / reference[case.name][k] - 1)})")
                for k, v in q.items())
            lines.append(f"| {case.name} | {label} | {edge * 1e3:g} | {r['smallest'] * 1e3:.2f} "
                         f"| {r['points']:,} | {r['tets']:,} | {r['dofs']:,} | {r['s']:.0f} | "
                         f"{text} |")
        progress.step(f"FEM {case.name}, uncut")
        uncut_fem[case.name] = case.quantities(fem(case.body.uncut(), case.points, fine)["u"])
    lines += ["", "Uncut bodies (the meshless error of the material alone is measured on "
              "them): " + "; ".join(
                  f"{name}: " + ", ".join(f"{k} {v * 1e3:.4f} mm" for k, v in q.items()
                                          if k != "opening")
                  for name, q in uncut_fem.items()) + ".", ""]

    results = []
    for case in chosen:
        for across in case.across:
            progress.step(f"{case.name}, {across} across, uncut")
            uncut = case.quantities(meshless(case, across, None)["u"])
            softness = {k: uncut[k] / uncut_fem[case.name][k] for k in uncut if k != "opening"}
            base = float(np.mean(list(softness.values())))
            for weighting in WEIGHTINGS:
                progress.step(f"{case.name}, {across} across, {weighting}")
                r = meshless(case, across, weighting)
                q = case.quantities(r["u"])
                for k, v in q.items():
                    ratio = v / reference[case.name][k]
                    results.append({"case": case.name, "across": across, "weighting": weighting,
                                    "quantity": k, "value": v, "error": ratio - 1,
                                    "relative": ratio / softness.get(k, base) - 1,
                                    "uncut": softness.get(k, base) - 1, "drift": r["drift"],
                                    "phyxels": r["phyxels"]})
                progress.say(f"{case.name} {across} across {weighting}: " + ", ".join(
                    f"{res['quantity']} {pct(res['error'])}" for res in results[-len(q):]))

    costs = {}
    for weighting in WEIGHTINGS:
        progress.step(f"frame time, {weighting}")
        costs[weighting] = statistics.median(frame_times(weighting))
    progress.close()

    lines += ["## Errors against FEM", "",
              "Error: meshless / FEM - 1. Relative: the same divided by the uncut body's "
              "(meshless / FEM at the same resolution), i.e. what the cut adds to the "
              "material's own error; the uncut body's error is in its own column (the "
              "cantilever's tip, the block's sag at the lips; the opening is measured "
              "against the body's mean).", "",
              "| case | across | phyxels | quantity | FEM mm | uncut error | " + " | ".join(
                  f"{w} | relative" for w in WEIGHTINGS) + " | drift |",
              "|---|---:|---:|---|---:|---:|" + "---:|---:|" * len(WEIGHTINGS) + "---:|"]
    keys = sorted({(r["case"], r["across"], r["quantity"]) for r in results},
                  key=lambda k: ([c.name for c in chosen].index(k[0]), k[1]))
    for case_name, across, quantity in keys:
        row = {r["weighting"]: r for r in results
               if (r["case"], r["across"], r["quantity"]) == (case_name, across, quantity)}
        any_ = row[WEIGHTINGS[0]]
        lines.append(f"| {case_name} | {across} | {any_['phyxels']:,} | {quantity} | "
                     f"{reference[case_name][quantity] * 1e3:.4f} | {pct(any_['uncut'])} | "
                     + " | ".join(f"{pct(row[w]['error'])} | {pct(row[w]['relative'])}"
                                  for w in WEIGHTINGS)
                     + f" | {max(r['drift'] for r in row.values()):.0e} |")
    lines += ["", "## Frame cost", "",
              f"The default scene's incision, median of its first {CUT_FRAMES} cutting frames "
              "(the exact fraction: the disks' frame and the Embree recast with its refit):", "",
              "| weighting | cutting frame ms |", "|---|---:|"]
    lines += [f"| {w} | {costs[w] * 1e3:.1f} |" for w in WEIGHTINGS]
    lines += ["", "## Pair weights near the slit's front", "",
              "Mean weight of the pairs the slit cantilever's cut touches, by where a pair's "
              "segment meets the slit's plane (plain visibility and the disks as the "
              "simulation set them; the exact fraction by Embree):", ""]
    for across in (4, 5, 8):
        lines += pair_weights(chosen[0], across)
    chart(results, costs, [c.name for c in chosen])
    lines += ["", "![error against frame time](cut_body_fem.png)", ""]
    write_doc("cut_body_fem.md", lines)


def chart(results: list[dict], costs: dict, names: list[str]) -> None:
    """|error| at 5 phyxels across (the default resolution) against the weighting's frame
    time, a marker per case and quantity."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    markers = dict(zip(names, "osD^v"))
    colours = dict(zip(WEIGHTINGS, ("tab:blue", "tab:orange", "tab:green")))
    quantities = sorted({(r["case"], r["quantity"]) for r in results})
    for case_name, quantity in quantities:
        xs, ys = [], []
        for w in WEIGHTINGS:
            r = next((r for r in results if (r["case"], r["quantity"], r["weighting"],
                                             r["across"]) == (case_name, quantity, w, 5)), None)
            if r is not None:
                xs.append(costs[w] * 1e3)
                ys.append(100 * abs(r["error"]))
                ax.scatter(xs[-1], ys[-1], marker=markers[case_name], color=colours[w], s=40)
        ax.plot(xs, ys, color="0.7", lw=0.8, zorder=0)
        if xs:
            ax.annotate(f"{case_name}: {quantity}", (xs[-1], ys[-1]), fontsize=7,
                        textcoords="offset points", xytext=(5, 0))
    for w in WEIGHTINGS:
        ax.scatter([], [], color=colours[w], label=w)
    ax.set_xscale("log")
    ax.set_xlabel("default scene's cutting frame [ms] (log)")
    ax.set_ylabel("|error| against FEM at 5 phyxels across [%]")
    ax.legend(fontsize=8)
    RESULTS.mkdir(parents=True, exist_ok=True)
    fig.savefig(RESULTS / "cut_body_fem.png", dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    main()
