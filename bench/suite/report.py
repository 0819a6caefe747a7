"""docs/benchmarks.md, the entry to the results, and its four charts, from the suite's
``docs/results/benchmarks-*.json``; it links every bench's table in ``docs/results/``.

Each JSON holds one machine's run of the suite (``bench.suite.runner``); every figure and
table names the machine that measured it. Cut errors come from the CPU run (trimesh and
manifold3d are not on the GPU machine); they do not depend on the device. The report reads
what the suite measures from ``bench.suite.points``, never from the runner.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from bench.machine import RESULTS
from bench.scenes import (BLOCK_100K, FRAME_RATE, GOAL_1M_MS, GOAL_100K_MS, GOAL_CPU_FPS,
                          GOAL_FLOOR, POSE_RATE, TOOL_SPEED)
from bench.suite.points import DEFAULT, INTEGRATORS, PAPER, result_path, summary

#: The entry document; the charts and JSON it shows lie in ``docs/results/``.
ENTRY = RESULTS.parent / "benchmarks.md"
STAGES = ("poses", "cut", "occlusion", "model", "substeps", "surface", "encode", "publish")
CHARTS = {"pareto": "benchmarks_speed_accuracy.png", "scaling": "benchmarks_scaling.png",
          "stages": "benchmarks_stages.png", "paper": "benchmarks_paper_scene.png"}


def _load(results: Path) -> dict[str, dict]:
    """The runs present, keyed by file (``cpu``, ``cuda``, ``cpu-implicit``, ...)."""
    runs = {}
    for kind in ("cpu", "cuda"):
        for integrator in INTEGRATORS:
            path = results / result_path(kind, integrator).name
            if path.is_file():
                runs[path.stem.removeprefix("benchmarks-")] = json.loads(path.read_text())
    return runs


def _label(run: dict) -> str:
    name = run["machine"].split(", GPU ")[-1] if run["kind"] == "cuda" else \
        run["machine"].split(",")[0] + f" ({run['machine'].split(', ')[1]})"
    return f"{run['kind'].upper()}: {name}, {run.get('integrator', 'explicit')}"


def _of_kind(runs: dict, kind: str) -> list[dict]:
    return [r for r in runs.values() if r["kind"] == kind]


def _cut_errors(runs: dict) -> dict[float, dict]:
    return {round(r["cell"], 6): r for run in runs.values() for r in run.get("cut_error", [])}


def _steps(frame: dict) -> int:
    """How many passes over the body's edges a frame made: substeps (explicit) or CG
    iterations plus the step's own few (implicit: forces, v's stiffness, the first
    residual)."""
    if frame.get("iterations"):
        return frame["iterations"] + 3 * frame["substep_count"]
    return frame["substep_count"]


def _pareto(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats in both time and error, by time."""
    order = sorted(range(len(points)), key=lambda i: points[i])
    front, best = [], np.inf
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def _sweep_points(run: dict, cuts: dict, scene: str, metric: str):
    """(frame ms median, p95, error, label) of one run's sweep, one scene, one metric."""
    out = []
    for row in run["sweep"]:
        t = summary(row[scene]["cutting"])
        if t["median"] is None:
            continue
        if metric == "elastic":
            error = row["elastic"]["error"]
        else:
            cut = cuts.get(round(row["cell"], 6))
            if cut is None:
                continue
            error = cut["plane" if scene == "default" else "cylinder"]
        out.append((t["median"], t["p95"], error,
                    f"{row['spacing'] * 1e3:g}/{row['cell'] * 1e3:g}"))
    return out


def chart_pareto(runs: dict, results: Path) -> None:
    import matplotlib.pyplot as plt

    cuts = _cut_errors(runs)
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2))
    for ax, metric, title in ((axes[0], "cut", "(a) cut surface error vs manifold3d"),
                              (axes[1], "elastic", "(b) cantilever tip error vs scikit-fem")):
        for kind, run in runs.items():
            for scene, marker in (("default", "o"), ("cylinder", "s")):
                pts = _sweep_points(run, cuts, scene, metric)
                if not pts:
                    continue
                x = np.array([p[0] for p in pts])
                y = np.array([p[2] for p in pts])
                p95 = np.array([p[1] for p in pts])
                line = ax.errorbar(x, y, xerr=[np.zeros_like(x), p95 - x], fmt=marker,
                                   alpha=0.75, capsize=2,
                                   label=f"{_label(run)}, {scene} scene cutting")
                front = _pareto([(a, b) for a, b in zip(x, y)])
                ax.plot(x[front], y[front], "-", color=line[0].get_color(), lw=1.5)
                for i in front:
                    ax.annotate(pts[i][3], (x[i], y[i]), fontsize=7, xytext=(3, 3),
                                textcoords="offset points")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("frame time while cutting [ms] (marker: median, bar to p95)")
        ax.set_ylabel("Hausdorff / block length" if metric == "cut" else "|tip / FEM - 1|")
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("Speed against accuracy over phyxel spacing / grid cell [mm]; lines join "
                 "each curve's Pareto front (labelled)", fontsize=10)
    fig.tight_layout()
    fig.savefig(results / CHARTS["pareto"], dpi=110)
    plt.close(fig)


def _frame_floor_ms(run: dict, row: dict) -> float | None:
    """The solver's memory-bandwidth floor of a cutting frame [ms]: its passes over the
    edges (``_steps``), each at least a substep's traffic."""
    from bench.speed.meshless_speed import BYTES_PER_EDGE, BYTES_PER_PHYXEL

    substeps = [_steps(f) for f in row["cutting"]]
    if not substeps:
        return None
    moved = row["phyxels"] * BYTES_PER_PHYXEL + row["edges"] * BYTES_PER_EDGE
    return 1e3 * float(np.median(substeps)) * moved / run["bandwidth"]


def chart_scaling(runs: dict, results: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5.5))
    for kind, run in runs.items():
        rows = [r for r in run["scaling"] if "error" not in r]
        n = np.array([r["phyxels"] for r in rows])
        cutting = [summary(r["cutting"])["median"] for r in rows]
        idle = [summary(r["idle"])["median"] for r in rows]
        floor = [_frame_floor_ms(run, r) for r in rows]
        line, = ax.plot(n, cutting, "o-", label=f"{_label(run)}: cutting")
        ax.plot(n, idle, "s--", color=line.get_color(), alpha=0.7,
                label=f"{_label(run)}: idle (no poses, settling)")
        ax.plot(n, floor, ":", color=line.get_color(), lw=2,
                label=f"{_label(run)}: bandwidth floor of the solver passes")
    ax.axhline(1e3 / FRAME_RATE, color="grey", lw=0.8)
    ax.text(1e3, 1e3 / FRAME_RATE * 1.1, f"{FRAME_RATE:g} frames/s", fontsize=8, color="grey")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("phyxels (default block, cell = spacing / 2)")
    ax.set_ylabel("frame time, median [ms]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("Frame time against phyxel count")
    fig.tight_layout()
    fig.savefig(results / CHARTS["scaling"], dpi=110)
    plt.close(fig)


def _default_row(run: dict) -> dict:
    """The sweep's default-scene configuration (the nearest one in a partial run)."""
    return min(run["sweep"], key=lambda r: abs(r["spacing"] - DEFAULT[0])
               + abs(r["cell"] - DEFAULT[1]))


def _stage_medians(frames: list[dict]) -> dict[str, float]:
    return {s: summary(frames, s)["median"] or 0.0 for s in STAGES}


def _stage_cases(runs: dict) -> list[tuple[str, dict[str, float]]]:
    """(label, stage medians [ms]) for the default scene on the CPU and 100k on the GPU."""
    cases = []
    for cpu in _of_kind(runs, "cpu"):
        row = _default_row(cpu)
        stages = _stage_medians(row["default"]["cutting"])
        stages["encode"] = row["default"]["encode_ms"]
        publish = next((r.get("publish") for r in _of_kind(runs, "cpu") if r.get("publish")),
                       [])
        default = next((p for p in publish if p["triangles"] < 100_000), None)
        stages["publish"] = default["publish_ms"] if default else 0.0
        cases.append((f"default scene\n{_label(cpu)}", stages))
    for gpu in _of_kind(runs, "cuda"):
        rows = [r for r in gpu.get("scaling", []) if "error" not in r]
        if not rows:
            continue
        row = min(rows, key=lambda r: abs(np.log(r["phyxels"] / BLOCK_100K)))
        stages = _stage_medians(row["cutting"])
        stages["encode"] = row["encode_ms"]
        cases.append((f"{row['phyxels'] / 1e3:.0f}k block\n{_label(gpu)}\n(publish not "
                       "measured: no ROS there)", stages))
    return cases


def chart_stages(runs: dict, results: Path) -> None:
    import matplotlib.pyplot as plt

    cases = _stage_cases(runs)
    fig, ax = plt.subplots(figsize=(8, 5.5))
    colors = plt.cm.tab10(np.arange(len(STAGES)))
    for i, (label, stages) in enumerate(cases):
        bottom = 0.0
        for j, stage in enumerate(STAGES):
            ax.bar(i, stages[stage], bottom=bottom, color=colors[j],
                   label=stage if i == 0 else None)
            bottom += stages[stage]
        ax.text(i, bottom * 1.01, f"{bottom:.1f} ms", ha="center", fontsize=8)
    ax.set_ylim(0, 1.1 * max(sum(c[1].values()) for c in cases))
    ax.set_xticks(range(len(cases)), [c[0] for c in cases], fontsize=8)
    ax.set_ylabel("median per stage while cutting [ms]")
    ax.set_title("Where a cutting frame's time goes")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(results / CHARTS["stages"], dpi=110)
    plt.close(fig)


def chart_paper(runs: dict, results: Path) -> None:
    import matplotlib.pyplot as plt

    labels = ["paper (Pietroni et al.)"] + [_label(r) for r in runs.values()]
    idle = [PAPER["idle_fps"]] + [1e3 / summary(r["paper"]["idle"])["median"]
                                  for r in runs.values()]
    cutting = [PAPER["cutting_fps"]] + [1e3 / summary(r["paper"]["cutting"])["median"]
                                        for r in runs.values()]
    fig, ax = plt.subplots(figsize=(8, 5))
    x = np.arange(len(labels))
    ax.bar(x - 0.2, idle, 0.4, label="idle")
    ax.bar(x + 0.2, cutting, 0.4, label="cutting")
    for xi, a, b in zip(x, idle, cutting):
        ax.text(xi - 0.2, a, f"{a:.0f}", ha="center", va="bottom", fontsize=8)
        ax.text(xi + 0.2, b, f"{b:.0f}", ha="center", va="bottom", fontsize=8)
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_ylabel("frames per second")
    ax.set_title(f"The paper's scene size: ~{PAPER['phyxels']} phyxels, ~{PAPER['cubes']} "
                 "splitting cubes, 16 x 16 disks")
    ax.legend()
    fig.tight_layout()
    fig.savefig(results / CHARTS["paper"], dpi=110)
    plt.close(fig)


def _goal(value: float | None, goal: float, lower_is_better: bool = True) -> str:
    if value is None:
        return "not measured"
    ok = value <= goal if lower_is_better else value >= goal
    ratio = value / goal if lower_is_better else goal / value
    return "met" if ok else f"**missed by {ratio:.1f}x**"


def _tables(runs: dict) -> list[str]:
    cuts = _cut_errors(runs)
    lines = []
    for kind, run in runs.items():
        lines += [f"### Speed against accuracy — {_label(run)}", "",
                  "| spacing / cell mm | phyxels | default: cutting ms median / p95 | idle ms "
                  "| cylinder: cutting ms median / p95 | plane cut error | cylinder cut error "
                  "| cantilever across | cantilever error |",
                  "|---|---:|---|---:|---|---:|---:|---:|---:|"]
        for row in run["sweep"]:
            d, c = summary(row["default"]["cutting"]), summary(row["cylinder"]["cutting"])
            idle = summary(row["default"]["idle"])["median"]
            cut = cuts.get(round(row["cell"], 6), {})
            lines.append(
                f"| {row['spacing'] * 1e3:g} / {row['cell'] * 1e3:g} | "
                f"{row['default']['phyxels']:,} | {_ms(d['median'])} / {_ms(d['p95'])} | "
                f"{_ms(idle)} | {_ms(c['median'])} / {_ms(c['p95'])} | "
                f"{_frac(cut.get('plane'))} | {_frac(cut.get('cylinder'))} | "
                f"{row['elastic']['across']} | {100 * row['elastic']['error']:.1f} % |")
        lines += ["", f"### Scaling — {_label(run)}", "",
                  "| phyxels | triangles | substeps / frame | cutting ms median / p95 | idle ms "
                  "| substeps' floor ms | cutting / floor |", "|---:|---:|---:|---|---:|---:|---:|"]
        for row in run["scaling"]:
            if "error" in row:
                lines.append(f"| {row['count']:,} | did not fit: {row['error'][:80]} ||||||")
                continue
            t = summary(row["cutting"])
            floor = _frame_floor_ms(run, row)
            sub = np.median([f["substep_count"] for f in row["cutting"]]) if row["cutting"] \
                else float("nan")
            lines.append(f"| {row['phyxels']:,} | {row['triangles']:,} | {sub:.0f} | "
                         f"{_ms(t['median'])} / {_ms(t['p95'])} | "
                         f"{_ms(summary(row['idle'])['median'])} | {_ms(floor)} | "
                         f"{_ms(t['median'] / floor if floor else None)} |")
        lines.append("")
    return lines


def _ms(value: float | None) -> str:
    return "–" if value is None else f"{value:.1f}" if value >= 1 else f"{value:.3f}"


def _frac(value: float | None) -> str:
    return "–" if value is None else f"{value:.4f}"


def _goals(runs: dict) -> list[str]:
    lines = ["## Goals", "", "| goal | measured | verdict |", "|---|---|---|"]
    for gpu in _of_kind(runs, "cuda"):
        rows = {r["count"]: r for r in gpu.get("scaling", []) if "error" not in r}
        for count, goal in ((BLOCK_100K, GOAL_100K_MS), (1_000_000, GOAL_1M_MS)):
            t = summary(rows[count]["cutting"])["median"] if count in rows else None
            lines.append(f"| {count:,} phyxels cutting ≤ {goal:g} ms a frame "
                         f"({_label(gpu)}) | {_ms(t)} ms | {_goal(t, goal)} |")
        if BLOCK_100K in rows:
            r = rows[BLOCK_100K]
            passes = np.median([_steps(f) for f in r["cutting"]])
            per = summary(r["cutting"], "substeps")["median"] / passes
            floor = _frame_floor_ms(gpu, r) / passes
            lines.append(f"| solver pass within {GOAL_FLOOR:g}x of its bandwidth floor (100k, "
                         f"{_label(gpu)}; {passes:.0f} passes a frame) | {per / floor:.1f}x | "
                         f"{_goal(per / floor, GOAL_FLOOR)} |")
    for cpu in _of_kind(runs, "cpu"):
        row = _default_row(cpu)
        t = summary(row["default"]["cutting"])["median"]
        lines.append(f"| default scene ≥ {GOAL_CPU_FPS:g} frames/s cutting ({_label(cpu)}) | "
                     f"{1e3 / t:.1f} frames/s | {_goal(1e3 / t, GOAL_CPU_FPS, False)} |")
        for p in cpu.get("publish", []):
            lines.append(f"| publishing a {p['triangles']:,}-triangle surface within a "
                         f"{FRAME_RATE:g} Hz "
                         f"frame ({_label(cpu)}) | encode {p['encode_ms']:.1f} + publish "
                         f"{p['publish_ms']:.1f} ms (Marker {p['marker_mb']:.1f} MB + Mesh "
                         f"{p['mesh_mb']:.1f} MB; arrives {_ms(p['delivery_ms'])} ms after) | "
                         f"{_goal(p['encode_ms'] + p['publish_ms'], 1e3 / FRAME_RATE)} |")
    return lines + [""]


def _commits(run: dict) -> str:
    """The code a run measured: one commit, or each part's where they differ."""
    at = {part: c for part, c in run.get("part_commits", {}).items() if part in run}
    if len(set(at.values())) > 1:
        return "code at commits " + ", ".join(f"{c} ({part})" for part, c in at.items())
    return f"code at commit {run.get('commit', 'unknown')}"


def _link(path: Path, entry: Path) -> str:
    """``path`` relative to the entry document's folder, for a Markdown link."""
    return path.relative_to(entry.parent).as_posix()


def _bench_results(results: Path, entry: Path) -> list[str]:
    """A line per bench's table in ``results``: its title, linked."""
    lines = []
    for path in sorted(results.glob("*.md")):
        title = path.read_text().partition("\n")[0].lstrip("# ").strip() or path.stem
        lines.append(f"- [{title}]({_link(path, entry)}) (`{path.name}`)")
    return lines


def write_report(results: Path = RESULTS, entry: Path = ENTRY) -> None:
    """Writes the entry document (docs/benchmarks.md) and the charts (into ``results``)
    from the JSON results present there."""
    runs = _load(results)
    if not runs:
        raise SystemExit(f"bench suite: no {_link(results, entry)}/benchmarks-*.json yet; "
                         "measure first")
    for chart in (chart_pareto, chart_scaling, chart_stages, chart_paper):
        chart(runs, results)
    lines = [
        "# Benchmarks: speed against accuracy",
        "",
        "Written by `scripts/bench` (`python -m bench suite`) from "
        + ", ".join(f"[`benchmarks-{k}.json`]({_link(results, entry)}/benchmarks-{k}.json) "
                    f"({r['machine']}; {_commits(r)})" for k, r in runs.items())
        + ". Frame times are medians (and p95) of frames with the blade in the tissue at "
        f"{TOOL_SPEED * 1e3:g} mm/s with {POSE_RATE / 1e3:g} kHz poses (`cutting`), and of "
        "the frames right after with no poses "
        "(`idle`: the body awake and settling; asleep, a frame costs about 10 us). "
        "Comparisons between devices are between their own runs; ratios within a table are "
        "from one run. Cut errors (every table's, from the CPU explicit run's sweep): "
        "two-sided Hausdorff distance to manifold3d's exact "
        "boolean / block length (the plane cut for the default scene, the cylinder for the "
        "paper's cut). Elastic error: the cantilever's tip against scikit-fem at the same "
        "number of phyxels across its height as the block has.",
        "",
        f"![speed against accuracy]({_link(results / CHARTS['pareto'], entry)})",
        f"![scaling]({_link(results / CHARTS['scaling'], entry)})",
        f"![stages]({_link(results / CHARTS['stages'], entry)})",
        f"![paper scene]({_link(results / CHARTS['paper'], entry)})",
        "",
    ]
    lines += _goals(runs)
    lines += ["## What bounds the speed", ""]
    for label, stages in _stage_cases(runs):
        total = sum(stages.values())
        top = sorted(stages, key=stages.get, reverse=True)[:2]
        lines.append(f"- {' '.join(label.splitlines()[:2])}: {top[0]} "
                     f"{100 * stages[top[0]] / total:.0f} % of a cutting frame, then {top[1]} "
                     f"{100 * stages[top[1]] / total:.0f} %.")
    lines += ["", "Solver: the explicit integrator's stability limit (0.7 x 2 / omega_max of "
              "the body) shrinks the substep with the phyxel spacing and with the P-wave speed "
              "of a nearly incompressible material (nu = 0.45): about 60 substeps a frame for "
              "the default scene, 360 for the 100k block, 780 at 1M. The implicit integrator "
              "(the default, `solver.integrator: implicit`) takes one backward-Euler step a "
              "frame and solves it by conjugate gradients; an iteration costs about a "
              "substep, and it needs fewer of them (a few at rest, tens while the blade "
              "cuts: the `iterations` in the JSON), so its solver stage is several times "
              "shorter; its static states are the same (the cantilever errors agree), its "
              "dynamics more damped. The "
              "floors in the scaling chart count a frame's passes over the body's edges "
              "(substeps, or CG iterations and the step's own three). On the CPU a pass is "
              "single-threaded Warp.",
              "",
              "Cut and encode, at GPU scale: the splitting cubes' table look-up, the update of "
              "the assembled surface (copies of all of it and a gather of its indices at "
              "each cut) and the CDR "
              "encoding of the Marker (three points and colours per triangle) run in numpy "
              "on the host, so they grow with the surface (460k triangles for the 100k block "
              "at cell = spacing / 2) and bound the implicit runs' cutting frames. The goals' "
              "frame time is `Simulation.step` (the node adds encode and publish; both are "
              "in the stages chart; `encode` there is the Marker without vertex colours and "
              "the Mesh, the publishing rows above the node's coloured Marker).", ""]
    lines += _tables(runs)
    stages = _stage_cases(runs)
    if stages:
        lines += ["### Stages (ms, medians while cutting)", "",
                  "| case | " + " | ".join(STAGES) + " |",
                  "|---|" + "---:|" * len(STAGES)]
        for label, s in stages:
            lines.append(f"| {label.splitlines()[0]} ({label.splitlines()[1]}) | "
                         + " | ".join(_ms(s[k]) for k in STAGES) + " |")
        lines.append("")
    lines += ["### The paper's scene", "",
              "| run | phyxels | splitting cubes | idle frames/s | cutting frames/s |",
              "|---|---:|---:|---:|---:|",
              f"| paper (reported) | {PAPER['phyxels']} | {PAPER['cubes']} | "
              f"{PAPER['idle_fps']:g} | {PAPER['cutting_fps']:g} |"]
    for run in runs.values():
        p = run["paper"]
        lines.append(f"| {_label(run)} | {p['phyxels']} | {p['cubes']} (cell "
                     f"{p['cell'] * 1e3:.2f} mm) | {1e3 / summary(p['idle'])['median']:.1f} | "
                     f"{1e3 / summary(p['cutting'])['median']:.1f} |")
    lines += ["", "The surface message is the whole mesh: a Marker or a Mesh has no partial "
              "update, and a deforming body moves every vertex each frame it is awake, so "
              "the node republishes it only when it changed by more than 2 um (and not at "
              "all while the body sleeps).", ""]
    lines += ["## Every bench's results", "",
              f"Each written by its bench (`python -m bench <name>`; `python -m bench` lists "
              f"them) into `{_link(results, entry)}/`:", ""]
    lines += _bench_results(results, entry) + [""]
    entry.write_text("\n".join(lines) + "\n")
    print(f"wrote {entry} and, in {results}, {', '.join(CHARTS.values())}")
