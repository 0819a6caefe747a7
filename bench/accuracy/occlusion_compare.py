"""Occlusion disks against plain visibility and an Embree reference (§7, Fig. 7).

(a) Agreement: obscured samples of >= 1000 random disks of a jittered block's pairs, Warp
    (``OcclusionDisks``) against Embree (embreex) casting the same rays on the CPU.
(b) The weight around a phyxel near a cut, as in the paper's Fig. 7: on a slice through a
    phyxel, the kernel weight times the visible fraction of the pair's disk, for a cut that
    reaches into the kernel, one that crosses it, and two cuts with a hole between them
    (7c); disks beside plain visibility. Picture: docs/results/occlusion_fig7.png.
(c) Cost and smoothness on the 7c case: two cuts with a hole between them advance through
    the default scene's phyxels over FRAMES frames; each frame every weighting updates its
    pair weights and the touched rows, and the forces of a fixed bending field are
    evaluated. Cost = median time of the weight and row update per frame; smoothness = the
    largest frame-to-frame change of a phyxel's force, relative to the largest force.
    Weightings: plain visibility (one ray per pair), occlusion disks (16 x 16, masks, new
    triangles only) and the Embree reference (every touched pair's disk recast against every
    cut triangle so far). Chart: docs/results/occlusion_cost.png.

    .venv/bin/python -m bench occlusion_compare [--device cuda:0]
    # writes docs/results/occlusion-<device>.md and the two PNGs
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import warp as wp

from bench.machine import RESULTS, describe, device_bench, write_doc
from bench.scenes import default_scene
from surgical_cut.meshless import Control, Model, Solver, sample_phyxels
from surgical_cut.meshless.mls import SUPPORT_SCALE
from surgical_cut.occlusion import OcclusionDisks, cut_mesh, disk_samples, obscured_samples
from surgical_cut.reference.occlusion import EmbreeOccluder

SAMPLES = 16
FRAMES = 24
HOLE = 0.5  # [spacings] half-width of the hole between the two cuts of Fig. 7c


def strip(x: float, y0: float, y1: float, z0: float, z1: float) -> np.ndarray:
    """The rectangle x = const, y in [y0, y1], z in [z0, z1] [m], two triangles."""
    a, b, c, d = [x, y0, z0], [x, y1, z0], [x, y1, z1], [x, y0, z1]
    return np.array([[a, b, c], [a, c, d]], np.float64)


def disks_against(oracle, device: str, triangles: int, limit: int | None = None):
    """Occlusion disks of a jittered default block cut by random triangles, and an
    ``oracle(tri, pa, pb, samples)`` of their obscured counts: (Warp counts, oracle counts)
    per touched pair (the first ``limit`` of them), the disks and their update's stats."""
    scene = default_scene()
    model = Model(sample_phyxels(scene, jitter=0.4, seed=1, device=device), scene.material,
                  scene.resolution.phyxel_spacing, device)
    rng = np.random.default_rng(0)
    tri = rng.uniform(-0.02, 0.02, size=(triangles, 1, 3)) * [1.0, 0.8, 0.4] \
        + rng.normal(size=(triangles, 3, 3)) * 0.005
    disks = OcclusionDisks(model, SAMPLES)
    stats = disks.update(tri)
    rows = model.rows(np.arange(model.edge_slots))
    owner = np.concatenate([np.full(len(r), i) for i, r in enumerate(rows)])
    slots = np.concatenate(rows)
    other = model.neighbours.numpy()[slots]
    touched = np.flatnonzero(disks.mask_of_slot.numpy()[slots] >= 0)[:limit]
    rest = model.rest.numpy().astype(np.float64)
    a, b = np.minimum(owner, other)[touched], np.maximum(owner, other)[touched]
    want = oracle(tri, rest[a], rest[b], SAMPLES)
    got = np.rint((1 - model.pair_weights.numpy()[slots][touched]) * disks.disk_samples)
    return got, want, disks, stats


def agreement(device: str) -> list[str]:
    got, want, disks, _ = disks_against(
        lambda tri, pa, pb, s: EmbreeOccluder(tri).obscured(pa, pb, s), device, 60)
    diff = np.abs(got - want)
    return ["## (a) Warp against Embree", "",
            f"{len(got)} disks of {disks.disk_samples} samples ({SAMPLES} x {SAMPLES} "
            f"square), 60 random triangles through a jittered default block; "
            f"{(want > 0).sum()} disks partly or wholly obscured.", "",
            "| largest difference [samples] | disks equal | disks within 1 |",
            "|---|---|---|",
            f"| {int(diff.max())} | {100 * (diff == 0).mean():.2f} % | "
            f"{100 * (diff <= 1).mean():.2f} % |", ""]


def fig7(device: str, spacing: float) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = SUPPORT_SCALE * 1.4 * spacing  # about a lattice phyxel's support radius
    n = 161
    axis = np.linspace(-h, h, n)
    gx, gy = np.meshgrid(axis, axis)
    q = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], 1)
    p = np.zeros((len(q), 3))
    x0, big = 0.35 * h, 4 * h
    cases = {"(a) a cut reaching into the kernel": [strip(x0, 0.0, big, -big, big)],
             "(b) a cut across it": [strip(x0, -big, big, -big, big)],
             "(c) two cuts, a hole between": [strip(x0, HOLE * spacing, big, -big, big),
                                              strip(x0, -big, -HOLE * spacing, -big, big)]}
    r = np.linalg.norm(q, axis=1)
    kernel = np.clip(1 - (r / h) ** 2, 0, None) ** 3
    fig, axes = plt.subplots(2, 3, figsize=(12, 8), constrained_layout=True)
    lines = ["## (b) The weight around a phyxel near a cut (Fig. 7)", "",
             "![weights](occlusion_fig7.png)", "",
             f"Slice through a phyxel (centre) of support {h * 1e3:.1f} mm; white: the cuts; "
             f"the circle is the spacing ({spacing * 1e3:.0f} mm), where its neighbours sit. "
             "Kernel weight left in the band straight across the cut (x beyond it, |y| < one "
             "spacing: behind the hole in (c)), as a fraction of the uncut kernel's there:", "",
             "| case | disks 16 x 16 | plain visibility |", "|---|---|---|"]
    for col, (title, parts) in enumerate(cases.items()):
        mesh = cut_mesh(np.concatenate(parts), device)
        row_text = [title]
        for row, samples in enumerate((SAMPLES, 1)):
            seen = 1 - obscured_samples(mesh, p, q, samples, device) / len(disk_samples(samples))
            w = (kernel * seen).reshape(n, n)
            ax = axes[row, col]
            ax.imshow(w, origin="lower", extent=[-h * 1e3, h * 1e3] * 2, vmin=0, vmax=1,
                      cmap="viridis")
            ax.contour(axis * 1e3, axis * 1e3, w, levels=[0.1, 0.3, 0.5], colors="w",
                       linewidths=0.5, alpha=0.6)
            ax.add_patch(plt.Circle((0, 0), spacing * 1e3, fill=False, color="r", lw=1))
            for tri in parts:
                ys = np.clip(tri[:, :, 1], -h, h)
                ax.plot([x0 * 1e3] * 2, [ys.min() * 1e3, ys.max() * 1e3], "w-", lw=2)
            ax.set_title(f"{title}\n{'occlusion disks 16 x 16' if row == 0 else 'plain visibility'}",
                         fontsize=9)
            ax.set_xlabel("x [mm]")
            ax.set_ylabel("y [mm]")
            behind = (q[:, 0] > x0) & (np.abs(q[:, 1]) < spacing)
            row_text.append(f"{(w.ravel()[behind]).sum() / kernel[behind].sum():.3f}")
        lines.append("| " + " | ".join(row_text) + " |")
    RESULTS.mkdir(parents=True, exist_ok=True)
    fig.savefig(RESULTS / "occlusion_fig7.png", dpi=90)
    plt.close(fig)
    return lines + [""]


def smoothness(device: str) -> tuple[list[str], dict]:
    scene = default_scene()
    spacing = scene.resolution.phyxel_spacing
    samples = sample_phyxels(scene, device=device)
    lo, hi = scene.bounds
    depth = np.linspace(hi[2], lo[2] + 0.3 * (hi[2] - lo[2]), FRAMES + 1)  # the cut front
    x0 = 0.0011
    results = {}
    for name in ("plain visibility", "occlusion disks", "Embree reference"):
        model = Model(samples, scene.material, spacing, device)
        solver = Solver(model, [0.0, 0.0, 0.0], 0.0)
        disks = OcclusionDisks(model, 1 if name == "plain visibility" else SAMPLES)
        rest = model.rest.numpy().astype(np.float64)
        state, out = model.state(), model.state()
        bend = rest.copy()
        bend[:, 2] += 0.05 * (rest[:, 0] ** 2 + 0.5 * rest[:, 1] ** 2) / (hi[0] - lo[0])
        state.x.assign(bend.astype(np.float32))
        so_far, costs, forces = [], [], []
        for k in range(FRAMES):
            new = np.concatenate([strip(x0, HOLE * spacing, 1.0, depth[k + 1], depth[k]),
                                  strip(x0, -1.0, -HOLE * spacing, depth[k + 1], depth[k])])
            so_far.append(new)
            wp.synchronize_device(device)
            t0 = time.perf_counter()
            if name == "Embree reference":
                everything = np.concatenate(so_far)
                disks.update(new)  # only to learn which pairs the cuts touched
                touched = np.flatnonzero(disks.mask_of_slot.numpy()[:model.edge_slots] >= 0)
                slot_owner = model.slot_owner.numpy()[touched]
                other = model.neighbours.numpy()[touched]
                a, b = np.minimum(slot_owner, other), np.maximum(slot_owner, other)
                hidden = EmbreeOccluder(everything).obscured(rest[a], rest[b], SAMPLES)
                weights = model.pair_weights.numpy()
                weights[touched] = 1 - hidden / disks.disk_samples
                model.pair_weights.assign(weights)
                model.update_mls()
            else:
                disks.update(new)
                model.update_mls(disks.changed)
            wp.synchronize_device(device)
            costs.append(time.perf_counter() - t0)
            solver.step(state, out, Control(device), 1e-6)
            forces.append(out.v.numpy().astype(np.float64) * model.mass.numpy()[:, None] / 1e-6)
        f = np.array(forces)
        jump = np.linalg.norm(np.diff(f, axis=0), axis=2).max() / np.linalg.norm(f, axis=2).max()
        results[name] = (statistics.median(costs), jump)
    lines = ["## (c) Cost and smoothness on the Fig. 7c case", "",
             f"Two cuts at x = {x0 * 1e3:.1f} mm with a hole of {2 * HOLE * spacing * 1e3:.0f} mm "
             f"between them go down through the default scene ({samples.positions.shape[0]} "
             f"phyxels) in {FRAMES} frames; a fixed bending field. Cost: weights and rows "
             "updated per frame (median); jump: the largest change of a phyxel's force between "
             "two frames / the largest force.", "",
             "| weighting | cost per frame [ms] | largest force jump | cost / disks' |",
             "|---|---|---|---|"]
    base = results["occlusion disks"][0]
    for name, (cost, jump) in results.items():
        lines.append(f"| {name} | {cost * 1e3:.2f} | {jump:.3f} | {cost / base:.1f}x |")
    return lines + ["", "![cost and smoothness](occlusion_cost.png)", ""], results


def chart(results: dict, machine: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    for name, (cost, jump) in results.items():
        ax.scatter(cost * 1e3, jump, s=60)
        ax.annotate(name, (cost * 1e3, jump), textcoords="offset points", xytext=(6, 4))
    ax.set_xscale("log")
    ax.set_xlabel("weight + row update per frame [ms] (log)")
    ax.set_ylabel("largest frame-to-frame force jump (relative)")
    ax.set_title(f"Fig. 7c case, {machine}", fontsize=8)
    RESULTS.mkdir(parents=True, exist_ok=True)
    fig.savefig(RESULTS / "occlusion_cost.png", dpi=90)
    plt.close(fig)


def main() -> None:
    args, kind = device_bench(argparse.ArgumentParser(description=__doc__.split("\n")[0]))
    machine = describe()
    spacing = default_scene().resolution.phyxel_spacing
    lines = ["# Occlusion disks against plain visibility and Embree", "",
             f"Machine: {machine}; Warp device `{args.device}`. Regenerate: "
             f"`.venv/bin/python -m bench occlusion_compare --device {args.device}`.", ""]
    lines += agreement(args.device)
    lines += fig7(args.device, spacing)
    table, results = smoothness(args.device)
    lines += table
    chart(results, machine)
    write_doc(f"occlusion-{kind}.md", lines)


if __name__ == "__main__":
    main()
