"""Stability in bulk: 1,000 seeded random blade paths through the default scene, each run and
then left to settle, checked for NaN, bounded energy, a closed surface and a body at rest.

Path ``index`` of ``--seed`` (``bench/robustness/blade_paths.py``: straight incisions at up
to 1 m/s, teleports, re-cuts, pieces cut free to fall, a tumbling blade, tools that come in
from far away) runs under the integrator ``integrator_of(index)`` (every six paths, one of
each kind, the other integrator). Its poses go in at 1 kHz into 60 Hz frames from a body
just reset (at rest, not yet sagged); once the last pose is in, ``SETTLE_S`` of frames run
with none (the tool stays where it ended, above the block). After every frame the checks
read the body's state and energy (``SolverBase.energy``: kinetic, elastic, and gravity's
potential relative to the rest shape; their sum the body's mechanical energy E):

- ``ran``: no frame raised;
- ``finite``: every phyxel's position and velocity, every surface vertex and E finite;
- ``bounded``: E never above the kinetic energy of the whole block at the tool's top speed
  (``V_MAX``; what the tool can put in is far less: it moves a small part of the block, for
  at most half a second); a piece falling away trades potential energy for kinetic and
  leaves E as it was;
- ``closed``: the surface at the end is watertight with consistent winding (trimesh: every
  edge shared by exactly two triangles, in opposite directions);
- ``settled``: once the tool is still, nothing puts energy in, and the motion decays as
  the scene's damping makes it: E never rises more than ``RISE_FLOOR`` and
  ``RISE_FRACTION`` of the settling's highest kinetic energy above the lowest it reached
  (the explicit integrator's E at a frame's end wanders with the phase of its modes); the
  kinetic energy left at the end is at most the whole block's at ``REST_SPEED`` plus twice
  what the scene's damping c [1/s] leaves after ``SETTLE_S`` = T of the energy D it took
  out meanwhile (energy above rest decaying as exp(-c t) leaves D exp(-c T) / (1 -
  exp(-c T))); and every piece cut free is parked (fallen away and fixed, not falling);
- ``intact``: no bond left at the end (a phyxel pair of weight > 0) is longer than
  ``STRETCH_LIMIT`` rest lengths: a bond tears past the material's ``tear_stretch`` (2 in
  the default scene, ``surgical_cut.meshless.tearing``), so a piece a cut left on a bridge
  of a few bonds tears free and falls instead of hanging on a thread that stretches as far
  as the piece falls.

Time per path is the CPU time of its frames and checks in its worker process (one Warp CPU
thread a worker; the wall-clock time too, which other work on the machine stretches). The
doc is written for the full 1,000 only.

    .venv/bin/python -m bench stress_paths                    # writes docs/results/stress_paths.md
    .venv/bin/python -m bench stress_paths --paths 60 --workers 1   # a quick look
    .venv/bin/python -m bench stress_paths --indices 2 21 93       # those paths only
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context

import numpy as np
import trimesh

from bench.machine import Progress, commit, describe, write_doc
from bench.robustness.blade_paths import KINDS, MAX_DURATION, V_MAX, blade_path
from bench.scenes import FRAME, POSE_RATE, default_scene
from surgical_cut import Simulation

PATHS = 1000
INTEGRATORS = ("implicit", "explicit")
#: [s] frames with no pose after a path's last, for the body to settle.
SETTLE_S = 1.0
CHECKS = ("ran", "finite", "bounded", "closed", "settled", "intact")
#: [J] and [-] of the settling's highest kinetic energy: how far E may rise while settling
#: (the explicit integrator's E at a frame's end wanders with the phase of a ringing block's
#: modes, by up to a few hundredths of its kinetic energy; energy put in grows past it).
RISE_FLOOR = 1e-7
RISE_FRACTION = 0.2
#: [m/s] kinetic energy below the whole block's at this speed is rest to the eye.
REST_SPEED = 1e-3
#: [-] the longest a bond may be left, in rest lengths.
STRETCH_LIMIT = 3.0


def block_mass(scene) -> float:
    """[kg] the scene's block (its rest bounds full of its material)."""
    return scene.material.density * float(np.prod(scene.bounds[1] - scene.bounds[0]))


@dataclass
class PathRecord:
    """What one path did. ``speed`` [m/s] and ``duration`` [s] of its poses; ``frames`` run
    (settling included); ``error`` what a frame raised ('' if none); ``finite``, ``closed``
    the checks. Energies [J]: ``energy_max`` the highest E over the run, ``kinetic_max`` the
    highest kinetic energy; ``energy_bound`` what E must stay below. Settling:
    ``settle_rise`` the most E rose above its lowest, ``kinetic_settling`` the highest
    kinetic energy, ``dissipated`` E at its start less E at its end, ``kinetic_end`` at
    the last frame, ``kinetic_left`` what it may be. ``max_speed`` [m/s] of the fastest
    phyxel at a frame's end, ``max_displacement`` [m] of the one farthest from its rest
    position (pieces that fell away included), ``max_stretch`` [-] of the longest bond left
    at the end over its rest length; ``clamped`` and ``inverted`` phyxel-steps,
    ``slow_frames`` frames that hit the substep cap, summed; ``bonds_severed`` (by cuts),
    ``bonds_torn`` (edge slots, as ``SimulationStatus`` counts them), ``pieces``,
    ``free_pieces``, ``parked_pieces`` and ``triangles`` at the end, ``asleep`` whether the
    last frame slept; ``cpu_s`` and ``wall_s`` [s] the path's time."""

    index: int
    kind: str
    integrator: str
    speed: float
    duration: float
    frames: int = 0
    error: str = ""
    finite: bool = True
    closed: bool = False
    energy_max: float = -math.inf
    kinetic_max: float = 0.0
    energy_bound: float = 0.0
    settle_rise: float = 0.0
    kinetic_settling: float = 0.0
    dissipated: float = 0.0
    kinetic_end: float = math.inf
    kinetic_left: float = 0.0
    max_speed: float = 0.0
    max_displacement: float = 0.0
    max_stretch: float = math.inf
    clamped: int = 0
    inverted: int = 0
    slow_frames: int = 0
    bonds_severed: int = 0
    bonds_torn: int = 0
    pieces: int = 1
    free_pieces: int = 0
    parked_pieces: int = 0
    triangles: int = 0
    asleep: bool = False
    cpu_s: float = 0.0
    wall_s: float = 0.0

    def passed(self, check: str) -> bool:
        """Whether the path passed ``check`` (one of ``CHECKS``)."""
        ran = not self.error
        return {"ran": ran,
                "finite": ran and self.finite,
                "bounded": self.energy_max <= self.energy_bound,
                "closed": self.closed,
                "settled": ran and self.settle_rise <= self.rise_allowed
                           and self.kinetic_end <= self.kinetic_left
                           and self.free_pieces == self.parked_pieces,
                "intact": self.max_stretch <= STRETCH_LIMIT}[check]

    @property
    def kinetic_ratio(self) -> float:
        """[-] the kinetic energy at the end over what the check allows it."""
        return self.kinetic_end / self.kinetic_left if self.kinetic_left > 0 else math.inf

    @property
    def rise_allowed(self) -> float:
        """[J] how far E may rise while settling."""
        return RISE_FLOOR + RISE_FRACTION * self.kinetic_settling

    @property
    def failures(self) -> list[str]:
        """The checks it failed."""
        return [c for c in CHECKS if not self.passed(c)]


def simulations() -> dict[str, Simulation]:
    """The default scene under each of ``INTEGRATORS``, on the CPU."""
    scene = default_scene()
    return {name: Simulation(dataclasses.replace(scene, integrator=name), device="cpu")
            for name in INTEGRATORS}


def integrator_of(index: int) -> str:
    """The integrator path ``index`` runs under: each six paths (one of each kind) the other."""
    return INTEGRATORS[(index // len(KINDS)) % len(INTEGRATORS)]


def run_path(sims: dict[str, Simulation], seed: int, index: int) -> PathRecord:
    """Path ``index`` of ``seed`` through its integrator's simulation of ``sims`` (reset
    first), then ``SETTLE_S`` of frames with no pose; its record, checked."""
    start, cpu = time.perf_counter(), time.process_time()
    sim = sims[integrator_of(index)]
    sim.reset()
    path = blade_path(sim.scene.bounds, seed, index)
    record = PathRecord(index, path.kind, integrator_of(index), path.speed, path.duration,
                        energy_bound=0.5 * block_mass(sim.scene) * V_MAX ** 2)
    try:
        _run(sim, path, record)
    except Exception as exc:  # noqa: BLE001 - a path that raises is what the bench looks for
        record.error = f"{type(exc).__name__}: {exc}"
    record.cpu_s = time.process_time() - cpu
    record.wall_s = time.perf_counter() - start
    return record


def _run(sim: Simulation, path, record: PathRecord) -> None:
    stamps, positions, quats = path.poses(1 / POSE_RATE)
    tool_frames = math.floor(path.duration / FRAME) + 1  # the last pose in the last of them
    settle_frames = round(SETTLE_S / FRAME)
    body = sim.body
    rest = body.model.rest.numpy()
    pushed = 0
    for frame in range(tool_frames + settle_frames):
        end = (frame + 1) * FRAME
        while pushed < len(stamps) and stamps[pushed] < end:
            sim.push_tool_pose(stamps[pushed], positions[pushed], quats[pushed])
            pushed += 1
        stats = sim.step(FRAME)
        record.frames += 1
        solver = stats.solver
        record.clamped += solver.clamped
        record.inverted += solver.inverted
        record.slow_frames += solver.time_scale < 1.0
        x, v = body.state.x.numpy(), body.state.v.numpy()
        energy = body.solver.energy(body.state)
        e = sum(energy.values())
        record.finite &= bool(np.isfinite(x).all() and np.isfinite(v).all()
                              and np.isfinite(sim.surface()[0]).all() and math.isfinite(e))
        if not record.finite:
            return
        record.energy_max = max(record.energy_max, e)
        record.kinetic_max = max(record.kinetic_max, energy["kinetic"])
        record.max_speed = max(record.max_speed, solver.max_speed)
        record.max_displacement = max(record.max_displacement,
                                      float(np.linalg.norm(x - rest, axis=1).max()))
        if frame + 1 == tool_frames:  # the tool still from here on: settling
            leave = lowest = e
        elif frame >= tool_frames:
            lowest = min(lowest, e)
            record.settle_rise = max(record.settle_rise, e - lowest)
            record.kinetic_settling = max(record.kinetic_settling, energy["kinetic"])
        record.kinetic_end = energy["kinetic"]
        record.asleep = solver.substeps == 0
    record.dissipated = leave - e
    record.kinetic_left = kinetic_left(sim.scene, record.dissipated)
    record.max_stretch = bond_stretch(body.model, x)
    vertices, triangles = sim.surface()
    mesh = trimesh.Trimesh(vertices, triangles, process=False)
    record.closed = bool(mesh.is_watertight and mesh.is_winding_consistent)
    status = sim.status()
    pieces = body.pieces.stats
    record.bonds_severed, record.triangles = status.bonds_severed, status.triangles
    record.bonds_torn = status.bonds_torn
    record.pieces, record.free_pieces = pieces.pieces, pieces.free_pieces
    record.parked_pieces = pieces.parked_pieces


def kinetic_left(scene, dissipated: float) -> float:
    """[J] the most kinetic energy a settled body may hold after ``SETTLE_S``: rest
    (the block at ``REST_SPEED``) plus twice the energy above rest that damping at the
    scene's rate c [1/s] leaves when it took ``dissipated`` [J] out over ``SETTLE_S``."""
    decay = math.exp(-scene.material.damping * SETTLE_S)
    return (0.5 * block_mass(scene) * REST_SPEED ** 2
            + 2.0 * max(dissipated, 0.0) * decay / (1.0 - decay))


def bond_stretch(model, x: np.ndarray) -> float:
    """[-] the longest bond (an edge slot of weight > 0) between positions ``x`` [m]
    (N, 3), over its rest length."""
    rest = model.rest.numpy()
    i, j = model.slot_owner.numpy(), model.neighbours.numpy()
    live = (model.pair_weights.numpy() > 0.0) & (i != j)  # padding slots list no pair
    i, j = i[live], j[live]
    length = np.linalg.norm(x[j] - x[i], axis=1)
    return float((length / np.linalg.norm(rest[j] - rest[i], axis=1)).max(initial=0.0))


_SIMS: dict[str, Simulation] = {}


def _start_worker() -> None:
    _SIMS.update(simulations())


def _worker_path(seed: int, index: int) -> PathRecord:
    return run_path(_SIMS, seed, index)


def run(indices: list[int], seed: int, workers: int) -> list[PathRecord]:
    """Paths ``indices`` of ``seed`` over ``workers`` processes (each with its own two
    simulations), in the order given."""
    n = len(indices)
    progress = Progress(n, unit="path")
    records = []
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn"),
                             initializer=_start_worker) as pool:
        for record in pool.map(_worker_path, [seed] * n, indices, chunksize=4):
            progress.step(f"path {record.index} {record.kind}")
            if record.failures:
                progress.say(f"path {record.index} ({record.kind}, {record.integrator}) "
                             f"failed {', '.join(record.failures)} {record.error}")
            records.append(record)
    progress.close()
    return records


# -- the doc ---------------------------------------------------------------------------------

_ASKS = {"ran": "no frame raised",
         "finite": "positions, velocities, surface vertices and E finite",
         "bounded": "E at most the block's kinetic energy at {v_max:g} m/s, {bound:.4f} J",
         "closed": "watertight, winding consistent",
         "settled": "E rises at most {floor:g} J + {fraction:g} of the settling's highest "
                    "kinetic energy; kinetic energy left as damping leaves it; every piece "
                    "cut free parked",
         "intact": "no bond left longer than {stretch:g} rest lengths"}


def _quantiles(values) -> str:
    v = np.sort(np.asarray(list(values), float))
    return " | ".join(f"{v[round(p * (len(v) - 1))]:.3g}" for p in (0.5, 0.9, 0.99, 1.0))


def _worst(records: list[PathRecord], check: str) -> str:
    """The worst path of ``check`` by its measure, or the first that failed it."""
    measure = {"bounded": ("E", lambda r: r.energy_max),
               "settled": ("kinetic end / allowed", lambda r: r.kinetic_ratio),
               "intact": ("stretch", lambda r: r.max_stretch)}
    if check in measure:
        name, key = measure[check]
        r = max(records, key=key)
        return f"{name} {key(r):.3g} (path {r.index})"
    failed = [r.index for r in records if not r.passed(check)]
    return f"path {failed[0]}" if failed else ""


def write(records: list[PathRecord], seed: int, workers: int, machine: str, code: str,
          elapsed_s: float) -> None:
    """``docs/results/stress_paths.md`` from the run's ``records``; ``code`` the commit
    measured (``commit()`` as the run started: a commit made meanwhile is not in it)."""
    n = len(records)
    cpu = [r.cpu_s for r in records]
    lines = [
        "# Stability in bulk: random blade paths through the default scene",
        "",
        f"Written by `.venv/bin/python -m bench stress_paths` (`--paths {n} --seed {seed} "
        f"--workers {workers}`): paths from `bench/robustness/blade_paths.py` (up to "
        f"{MAX_DURATION:g} s of poses at up to {V_MAX:g} m/s), each through the default "
        f"scene just reset, poses at {POSE_RATE:g} Hz into {1 / FRAME:g} Hz frames, then "
        f"{SETTLE_S:g} s of frames with none; the checks are the docstring's of "
        f"`bench/robustness/stress_paths.py`. Code at commit {code}.",
        f"Machine: {machine}. The whole run took {elapsed_s:.0f} s over {workers} worker "
        f"processes, on a machine others shared; a path took {statistics.mean(cpu):.2f} s "
        f"of CPU on average (median {statistics.median(cpu):.2f} s, longest "
        f"{max(cpu):.2f} s), its frames and checks in one worker.",
        "",
        f"**Paths that failed a check: {sum(bool(r.failures) for r in records)} of {n}.**",
        "",
        "| check | passed | what it asks | worst |",
        "|---|---:|---|---|",
    ]
    asks = {c: text.format(v_max=V_MAX, bound=records[0].energy_bound, floor=RISE_FLOOR,
                           fraction=RISE_FRACTION, stretch=STRETCH_LIMIT)
            for c, text in _ASKS.items()}
    for check in CHECKS:
        lines.append(f"| {check} | {sum(r.passed(check) for r in records)} / {n} | "
                     f"{asks[check]} | {_worst(records, check)} |")
    lines += ["", "By kind and integrator: paths, those that passed every check, the tool's "
              "speeds, paths that cut a piece free (all parked, fallen away, by the end), "
              "paths with a speed-clamped step or a frame in slow motion, the highest E, "
              "the fastest phyxel, the farthest from its rest, CPU time per path.", "",
              "| kind | integrator | paths | passed | speed [m/s] | cut a piece free | "
              "clamped | slow | E max [J] | speed max [m/s] | displacement max [mm] | "
              "CPU s / path |",
              "|---|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    for kind in KINDS:
        for integrator in INTEGRATORS:
            group = [r for r in records if r.kind == kind and r.integrator == integrator]
            if not group:
                continue
            lines.append(
                f"| {kind} | {integrator} | {len(group)} | "
                f"{sum(not r.failures for r in group)} | "
                f"{min(r.speed for r in group):.2f} to {max(r.speed for r in group):.2f} | "
                f"{sum(r.free_pieces > 0 for r in group)} | "
                f"{sum(r.clamped > 0 for r in group)} | "
                f"{sum(r.slow_frames > 0 for r in group)} | "
                f"{max(r.energy_max for r in group):.3g} | "
                f"{max(r.max_speed for r in group):.3g} | "
                f"{1e3 * max(r.max_displacement for r in group):.0f} | "
                f"{statistics.mean(r.cpu_s for r in group):.2f} |")
    lines += ["", "Distributions over all paths:", "",
              "| value | median | p90 | p99 | max |", "|---|---:|---:|---:|---:|"]
    for name, values in (
            ("E max [J]", [r.energy_max for r in records]),
            ("kinetic energy max [J]", [r.kinetic_max for r in records]),
            ("E rise settling [J]", [r.settle_rise for r in records]),
            ("kinetic energy at the end [J]", [r.kinetic_end for r in records]),
            ("  over what it may be [-]", [r.kinetic_ratio for r in records]),
            ("fastest phyxel [m/s]", [r.max_speed for r in records]),
            ("farthest from rest [mm]", [1e3 * r.max_displacement for r in records]),
            ("longest bond left [rest lengths]", [r.max_stretch for r in records]),
            ("poses [s]", [r.duration for r in records]),
            ("tool speed [m/s]", [r.speed for r in records]),
            ("frames", [r.frames for r in records]),
            ("CPU time per path [s]", cpu),
            ("wall-clock time per path [s]", [r.wall_s for r in records])):
        lines.append(f"| {name} | {_quantiles(values)} |")
    lines += ["", f"{sum(r.asleep for r in records)} of {n} bodies were asleep at the end "
              f"(the last frame skipped the solver). Farthest from rest includes the pieces "
              f"that fell away: a free piece is parked once it lies wholly farther below the "
              f"block than the block is tall (checked every tenth frame)."]
    failed = [r for r in records if r.failures]
    if failed:
        lines += ["", "Paths that failed:", "",
                  "| path | kind | integrator | speed [m/s] | failed | E max [J] | "
                  "E rise [J] | kinetic end / allowed | longest bond | pieces (free, parked) "
                  "| error |", "|---:|---|---|---:|---|---:|---:|---:|---:|---|---|"]
        for r in failed:
            lines.append(f"| {r.index} | {r.kind} | {r.integrator} | {r.speed:.2f} | "
                         f"{', '.join(r.failures)} | {r.energy_max:.3g} | "
                         f"{r.settle_rise:.3g} | {r.kinetic_ratio:.3g} | "
                         f"{r.max_stretch:.3g} | {r.pieces} ({r.free_pieces}, "
                         f"{r.parked_pieces}) | {r.error} |")
    write_doc("stress_paths.md", lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paths", type=int, default=PATHS, help=f"(default {PATHS:,})")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2,
                        help="processes, each with its own simulations (default 2)")
    parser.add_argument("--indices", type=int, nargs="+", metavar="INDEX",
                        help="run only these paths (of --seed), instead of the first --paths")
    args = parser.parse_args()
    indices = args.indices if args.indices else list(range(args.paths))
    code, start = commit(), time.perf_counter()
    records = run(indices, args.seed, args.workers)
    elapsed = time.perf_counter() - start
    for check in CHECKS:
        print(f"{check:8s} {sum(r.passed(check) for r in records)} / {len(records)}")
    for r in records:
        if args.indices:
            print(f"path {r.index} ({r.kind}, {r.integrator}): "
                  f"{', '.join(r.failures) or 'passed'}; E max {r.energy_max:.3g} J, "
                  f"longest bond {r.max_stretch:.3g}, torn {r.bonds_torn}, pieces "
                  f"{r.pieces} ({r.free_pieces} free, {r.parked_pieces} parked) {r.error}")
    print(f"{len(records)} paths in {elapsed:.0f} s")
    if not args.indices and args.paths == PATHS:
        write(records, args.seed, args.workers, describe(), code, elapsed)
    return 1 if any(r.failures for r in records) else 0


if __name__ == "__main__":
    sys.exit(main())
