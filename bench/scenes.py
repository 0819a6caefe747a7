"""What every bench shares: the rates a frame runs at, the scenes it runs on, the scripted
tool that cuts them, and the goals they are measured against.

A bench's scene is the default scene (``config/default_scene.yaml``) as it stands
(``default_scene``), or its block at another phyxel spacing, grid cell or integrator
(``block_scene``; ``scene_with`` by phyxel count): the 100k-phyxel block of the cutting
benches and of the suite's scaling chart is ``scene_with(BLOCK_100K)``. The tool follows a
scripted trajectory at ``TOOL_SPEED`` (``tool_path``), its poses pushed at ``POSE_RATE``
into frames of ``FRAME`` seconds (``push_poses``).
"""

from __future__ import annotations

import copy
import functools

import numpy as np

#: [Hz] frames a second: the node's default ``frame_rate`` (config/node.yaml).
FRAME_RATE = 60.0
#: [s] one frame.
FRAME = 1 / FRAME_RATE
#: [Hz] the tool's poses, a haptic device's rate.
POSE_RATE = 1000.0
#: [m/s] the scripted tool's speed along its path.
TOOL_SPEED = 0.02

#: Phyxels of the big block: the size issue 5 sets a GPU frame time for.
BLOCK_100K = 100_000
#: Phyxel counts of the scaling runs (the default block's proportions), by device kind.
PHYXEL_COUNTS = {"cpu": (1_000, 3_000, 10_000),
                 "cuda": (1_000, 10_000, BLOCK_100K, 300_000, 1_000_000)}

#: Issue 5's goals: a cutting frame of the 100k block within GOAL_100K_MS [ms] on an H100,
#: of 1M phyxels within GOAL_1M_MS; a solver substep within GOAL_FLOOR times its memory-
#: bandwidth floor at 100k; the default scene at FRAME_RATE frames/s on the 2-core CPU.
GOAL_100K_MS = 4.0
GOAL_1M_MS = 33.0
GOAL_FLOOR = 3.0
GOAL_CPU_FPS = FRAME_RATE


@functools.cache
def _default_scene_dict() -> dict:
    import yaml

    from surgical_cut import default_scene_path

    return yaml.safe_load(default_scene_path().read_text())


def default_scene_dict() -> dict:
    """The default scene as a dict (a copy: the caller may edit it)."""
    return copy.deepcopy(_default_scene_dict())


def default_scene():
    """The default scene, validated (``surgical_cut.Scene``)."""
    from surgical_cut import default_scene_path, load_scene

    return load_scene(default_scene_path())


#: [m] the default block's size (x, y, z).
BLOCK_SIZE = np.array(_default_scene_dict()["tissue"]["shape"]["size"], dtype=float)


def default_resolution() -> tuple[float, float]:
    """The default scene's (phyxel spacing, grid cell) [m]."""
    r = _default_scene_dict()["resolution"]
    return float(r["phyxel_spacing"]), float(r["grid_cell"])


def spacing_for(phyxels: int) -> float:
    """The phyxel spacing [m] that gives about ``phyxels`` phyxels in the default block."""
    return float((np.prod(BLOCK_SIZE) / phyxels) ** (1 / 3))


def block_scene(spacing: float | None = None, cell: float | None = None,
                integrator: str | None = None) -> dict:
    """The default scene's dict at the phyxel ``spacing`` and grid ``cell`` [m] and with the
    ``integrator`` (each the scene's own where None). Its clamped slabs stay at least 1.01
    spacings deep, so that each holds a layer of phyxels whatever the spacing."""
    d = default_scene_dict()
    if spacing is not None:
        d["resolution"]["phyxel_spacing"] = float(spacing)
        d["fixed_region"]["depth"] = max(d["fixed_region"]["depth"], 1.01 * spacing)
    if cell is not None:
        d["resolution"]["grid_cell"] = float(cell)
    if integrator is not None:
        d["solver"] = {"integrator": integrator}
    return d


def scene_with(phyxels: int | None = None, cell: float | None = None,
               integrator: str | None = None):
    """The default scene, or its block at about ``phyxels`` phyxels (``block_scene``; the
    default grid cell unless ``cell``), validated."""
    from surgical_cut import load_scene

    return load_scene(block_scene(spacing_for(phyxels) if phyxels else None, cell,
                                  integrator))


#: The scenes of the cutting benches' ``--scenes``: name -> (label, phyxels: None for the
#: default scene's own).
SCENES = {"default": ("default scene", None), "100k": ("100k block", BLOCK_100K)}


def chosen_scenes(text: str, bench: str) -> list[str]:
    """The names of ``SCENES`` in ``text`` (comma-separated); exits naming them when one
    is not."""
    wanted = text.split(",")
    if not set(wanted) <= set(SCENES):
        raise SystemExit(f"{bench}: --scenes takes {', '.join(SCENES)}")
    return wanted


def tool_path(scene, name: str = "incision"):
    """The scripted trajectory ``name`` through ``scene`` at ``TOOL_SPEED``, for the
    scene's blade (its length sets how deep ``circle`` goes)."""
    from surgical_cut.trajectories import make_trajectory

    blade = float(np.linalg.norm(np.subtract(scene.tool.blade_end, scene.tool.blade_start)))
    return make_trajectory(name, scene.bounds, speed=TOOL_SPEED, blade_length=blade)


def push_poses(sim, path, start: float, end: float) -> None:
    """Queues the poses of ``path`` at ``POSE_RATE`` from ``start`` up to ``end`` [s]."""
    for s in np.arange(start, end, 1 / POSE_RATE):
        p, q = path.pose(s)
        sim.push_tool_pose(s, p[0], q[0])


def cutting(stats) -> bool:
    """Whether a frame's blade cut the body (its sweep touched phyxel pairs)."""
    return stats.occlusion is not None and bool(stats.occlusion.pairs)
