"""Where cut_body_fem's errors come from: the clamp, the incision on a layer, the partial
cut's sides between rows. Each check moves one thing of a ``cut_body_fem`` case (its
functions: the same FEM, the same relaxed meshless body) and reads the same quantities.

- clamp: the uncut cantilever (10 x 10 mm) at lengths from 60 to 12 mm, at 5 and 10 phyxels
  across, against scikit-fem; each error given as the offset [mm] of the clamp plane behind
  its face that would explain it (``ln(1 + error) / k * L``, k the FEM's d ln w / d ln L).
  Then the uncut incised block against FEM clamped at x = +-26 mm (the lattice's clamp
  plane, the bench's), +-27 and +-28 mm (the clamped phyxels' centres).
- incision on a layer: the incised block at 5 across with the incision at x = 0 (on the
  lattice's layer x = 0, which the cut's nudge leaves on the -x side) and at x = +2 mm
  (between the layers 0 and 4 mm).
- partial cut's sides: the partial cut with its sides at y = +-2, 2.5, 3, 3.5 mm, at 4, 5
  and 8 across (at 5 across the rows are at y = 0, +-2, +-4 mm).

Occlusion disks throughout.

    .venv/bin/python -m bench cut_body_geometry
    # writes docs/results/cut_body_geometry.md
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from bench.accuracy.cut_body_fem import (BLOCK_FREE, FEM_EDGE, RELAX, block_case,
                                         cantilever_case, fem, meshless)
from bench.machine import Progress, describe, write_doc
from surgical_cut.reference.cantilever import Cantilever, fem_tip_deflection

LENGTHS = (0.06, 0.03, 0.02, 0.012)
#: [m] the block's free lengths of the FEM clamp check
BLOCK_FREES = (BLOCK_FREE, BLOCK_FREE + 0.002, BLOCK_FREE + 0.004)
INCISIONS = (0.0, 0.002)
HALF_WIDTHS = (0.002, 0.0025, 0.003, 0.0035)
WEIGHTING = "occlusion disks"


def pct(x: float) -> str:
    return f"{100 * x:+.1f} %"


def clamp_lines(progress: Progress) -> list[str]:
    lines = ["## The clamp", "",
             "Uncut cantilevers (clamp: at least 5 mm of whole cells behind x = 0), the tip's "
             "deflection against scikit-fem (8 quadratic tetrahedra cells over the height); "
             "offset: how far behind its face the clamp plane would have to be to explain "
             "the error.", "",
             "| length mm | FEM tip mm | k = d ln w / d ln L | 5 across | offset mm | "
             "10 across | offset mm |", "|---:|---:|---:|---:|---:|---:|---:|"]
    for length in LENGTHS:
        progress.step(f"cantilever {length * 1e3:g} mm")
        beam = Cantilever(length=length)
        w = fem_tip_deflection(beam, 8)
        longer = fem_tip_deflection(replace(beam, length=length + 0.0005), 8)
        k = np.log(longer / w) / np.log((length + 0.0005) / length)
        case = replace(cantilever_case("uncut", (5, 10)),
                       scene=lambda s, b=beam: b.scene(s, damping=RELAX["cantilever"][0]),
                       points=np.array([[length - 1e-6, 0.0, 0.0]]))
        cells = []
        for across in case.across:
            err = -meshless(case, across, None)["u"][0, 2] / w - 1
            cells += [pct(err), f"{np.log1p(err) / k * length * 1e3:.2f}"]
        lines.append(f"| {length * 1e3:g} | {w * 1e3:.4f} | {k:.2f} | " + " | ".join(cells)
                     + " |")
    block = block_case((5,))
    progress.step("block uncut, meshless")
    mls = -meshless(block, 5, None)["u"][:, 2]
    lines += ["", f"The uncut incised block at 5 across (clamp plane x = +-{BLOCK_FREE * 500:g} "
              f"mm, its clamped phyxels' centres at +-28 mm): sag at the lips {mls[0] * 1e3:.4f}"
              f" mm, {mls[1] * 1e3:.4f} mm. Against FEM clamped at:", "",
              "| FEM clamp planes | FEM sag mm | meshless against it |", "|---|---:|---:|"]
    for free in BLOCK_FREES:
        progress.step(f"block uncut, FEM free {free * 1e3:g} mm")
        body = replace(block.body.uncut(), lo=(-free / 2, *block.body.lo[1:]),
                       hi=(free / 2, *block.body.hi[1:]))
        w = -fem(body, block.points, FEM_EDGE["block"][0])["u"][:, 2]
        lines.append(f"| x = +-{free * 500:g} mm | {w.mean() * 1e3:.4f} | "
                     f"{pct(mls.mean() / w.mean() - 1)} |")
    return lines + [""]


def incision_lines(progress: Progress) -> list[str]:
    block = block_case((5,))
    lines = ["## The incision on a layer", "",
             "The incised block at 5 across (4 mm: layers at x = 0, +-4 mm, ...), the incision "
             "at x:", "", "| incision x mm | quantity | FEM mm | meshless | uncut |",
             "|---:|---|---:|---:|---:|"]
    for x in INCISIONS:
        progress.step(f"block incision at {x * 1e3:g} mm")
        slit = replace(block.body.slits[0], x=x)
        case = replace(block, body=replace(block.body, slits=(slit,)),
                       points=slit.faces(0.0, block.body.hi[2] - 1e-6))
        edge = FEM_EDGE["block"][0]
        ref = case.quantities(fem(case.body, case.points, edge)["u"])
        ref_uncut = case.quantities(fem(case.body.uncut(), case.points, edge)["u"])
        cut = case.quantities(meshless(case, 5, WEIGHTING)["u"])
        uncut = case.quantities(meshless(case, 5, None)["u"])
        for k in ref:
            lines.append(f"| {x * 1e3:+g} | {k} | {ref[k] * 1e3:.4f} | {pct(cut[k] / ref[k] - 1)}"
                         f" | {'' if k == 'opening' else pct(uncut[k] / ref_uncut[k] - 1)} |")
    return lines + [""]


def sides_lines(progress: Progress) -> list[str]:
    across = (4, 5, 8)
    lines = ["## The partial cut's sides", "",
             "The partial cut with its sides at y = +-half-width; meshless / FEM - 1 "
             "(the meshless values in mm in brackets at 5 across):", "",
             "| half-width mm | FEM tip mm | FEM opening mm | " + " | ".join(
                 f"{a} across tip | {a} across opening" for a in across) + " |",
             "|---:|---:|---:|" + "---:|---:|" * len(across)]
    for half in HALF_WIDTHS:
        progress.step(f"partial cut, half-width {half * 1e3:g} mm")
        case = cantilever_case("partial cut", across, y=(-half, half))
        ref = case.quantities(fem(case.body, case.points, FEM_EDGE["cantilever"][0])["u"])
        cells = []
        for a in across:
            q = case.quantities(meshless(case, a, WEIGHTING)["u"])
            extra = [f" ({q[k] * 1e3:.4f})" if a == 5 else "" for k in ref]
            cells += [f"{pct(q[k] / ref[k] - 1)}{e}" for k, e in zip(ref, extra)]
        lines.append(f"| {half * 1e3:g} | {ref['tip deflection'] * 1e3:.4f} | "
                     f"{ref['opening'] * 1e3:.4f} | " + " | ".join(cells) + " |")
    return lines + [""]


def main() -> None:
    argparse.ArgumentParser(description=__doc__.split("\n")[0]).parse_args()
    progress = Progress(len(LENGTHS) + 1 + len(BLOCK_FREES) + len(INCISIONS)
                        + len(HALF_WIDTHS))
    lines = ["# Cut bodies against FEM: where the errors come from", "",
             f"Machine: {describe()}; Warp device `cpu`. Regenerate: `.venv/bin/python -m bench "
             "cut_body_geometry`. The cases, FEM and relaxation of `cut_body_fem`; weighting: "
             f"{WEIGHTING}.", ""]
    lines += clamp_lines(progress) + incision_lines(progress) + sides_lines(progress)
    progress.close()
    write_doc("cut_body_geometry.md", lines)


if __name__ == "__main__":
    main()
