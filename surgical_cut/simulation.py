"""One frame of the simulation: poses -> cut -> weights -> solver substeps -> surface.

The public, ROS-free Python API::

    scene = load_scene("config/default_scene.yaml")
    sim = Simulation(scene, device="cpu")
    sim.push_tool_pose(stamp_s, position_xyz, quat_xyzw)   # queued, no work done
    stats = sim.step(dt)
    verts, tris = sim.surface()

Stages with no work in a frame are skipped and do not appear in ``FrameStats.timings``.
The surface is the splitting-cubes surface of the scene's shape and of every cut so far;
the blade cuts along its sweep between consecutive poses. The meshless solver (phyxels)
deforms the body under gravity, the fixed region and the tool's contact, and the surface
follows it through its grid nodes (eq. 5). Cuts are still placed in rest space as if the
body were undeformed; the occlusion and model stages come with the cutting physics.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .cutting.sweep import blade_sweep, quat_to_matrix
from .meshless import (Control, Model, NodeCoupling, Solver, Substepper, SubstepStats,
                       sample_phyxels)
from .scene import MeshShape, Scene
from .shapes import shape_surface
from .splitting_cubes.body import CutStats, SplittingCubes

__all__ = ["Simulation", "FrameStats", "ToolPose", "CutStats", "resolve_device"]

#: Primitives are triangulated this much finer than the grid before they are inserted, so
#: that the input polyhedron's own error stays well below the grid's.
PRIMITIVE_REFINEMENT = 4

#: Longest travel of the blade's faster end in one quad of its sweep, in grid cells.
SWEEP_STEP_CELLS = 0.5

#: The surface counts as changed when a vertex moved more than this [m] since it was last
#: reported changed.
SURFACE_TOLERANCE = 1e-7

#: Stage names in frame order; the ROS node appends "encode" and "publish".
STAGES = ("poses", "cut", "occlusion", "model", "substeps", "surface")


def resolve_device(device: str) -> str:
    """Maps ``"auto"`` to ``"cuda:0"`` when Warp sees a CUDA device, else ``"cpu"``.

    Raises:
        ValueError: ``device`` is not ``auto``, ``cpu`` or an available ``cuda:N``.
    """
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # no greeting on every node start
    wp.init()
    if device == "auto":
        return "cuda:0" if wp.is_cuda_available() else "cpu"
    available = [d.alias for d in wp.get_devices()]
    if device not in available:
        raise ValueError(f"device {device!r} is not available; this machine has "
                         f"{', '.join(['auto'] + available)}")
    return device


@dataclass(frozen=True)
class ToolPose:
    """A tool pose: ``stamp`` [s], ``position`` [m] (3,), ``quat_xyzw`` unit (4,), tissue frame."""

    stamp: float
    position: np.ndarray
    quat_xyzw: np.ndarray


@dataclass
class FrameStats:
    """What one :meth:`Simulation.step` did.

    ``timings``: seconds per stage that ran this frame (see ``STAGES``); ``poses``: tool poses
    consumed; ``cut``: what the blade's sweep did (None when the tool did not move);
    ``solver``: the frame's substeps (counts of inverted, speed-clamped and contact phyxels,
    slow motion); ``surface_changed``: whether :meth:`Simulation.surface` differs from the
    last frame; ``triangles``: the surface's triangle count after the frame.
    """

    timings: dict[str, float] = field(default_factory=dict)
    poses: int = 0
    cut: CutStats | None = None
    solver: SubstepStats | None = None
    surface_changed: bool = False
    triangles: int = 0


class Simulation:
    """Cutting simulation of one scene on one Warp device.

    Args:
        scene: a validated scene (:func:`surgical_cut.load_scene`).
        device: ``"cpu"``, ``"cuda:N"`` or ``"auto"`` (CUDA when present, else CPU).
    """

    def __init__(self, scene: Scene, device: str = "auto"):
        self.scene = scene
        self.device = resolve_device(device)
        cell = scene.resolution.grid_cell
        edge = None if isinstance(scene.shape, MeshShape) else cell / PRIMITIVE_REFINEMENT
        self.body = SplittingCubes(*shape_surface(scene, edge_length=edge), cell,
                                   device=self.device)
        self.model = Model(sample_phyxels(scene, device=self.device), scene.material,
                           scene.resolution.phyxel_spacing, self.device)
        self.solver = Solver(self.model, scene.gravity, scene.material.damping)
        self.substepper = Substepper(self.solver)
        self._control = Control(self.device)
        self._queue: deque[ToolPose] = deque()
        self._restart()

    # -- input -------------------------------------------------------------------------------

    def push_tool_pose(self, stamp_s: float, position_xyz: Sequence[float],
                       quat_xyzw: Sequence[float]) -> None:
        """Queues a tool pose for the next :meth:`step`; no simulation work is done here.

        Args:
            stamp_s: time of the pose [s].
            position_xyz: tool-frame origin in the tissue frame [m], (3,).
            quat_xyzw: tool orientation, unit quaternion (x, y, z, w).

        Raises:
            ValueError: wrong shapes, non-finite values or a quaternion that is not unit
                (within 1e-3); callers that must not raise validate first (msg_adapters).
        """
        p = np.asarray(position_xyz, dtype=np.float64)
        q = np.asarray(quat_xyzw, dtype=np.float64)
        if p.shape != (3,) or q.shape != (4,):
            raise ValueError(f"position must have shape (3,) and quaternion (4,), got "
                             f"{p.shape} and {q.shape}")
        if not (math.isfinite(stamp_s) and np.isfinite(p).all() and np.isfinite(q).all()):
            raise ValueError("tool pose has non-finite values")
        if abs(np.linalg.norm(q) - 1.0) > 1e-3:
            raise ValueError(f"quaternion norm is {np.linalg.norm(q):.6f}, expected 1")
        self._queue.append(ToolPose(float(stamp_s), p, q / np.linalg.norm(q)))

    # -- the frame ---------------------------------------------------------------------------

    def step(self, dt: float) -> FrameStats:
        """Advances the simulation by one frame of ``dt`` seconds and returns its stats."""
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        stats = FrameStats()

        t0 = time.perf_counter()
        path = [] if self.tool_pose is None else [self.tool_pose]
        while self._queue:
            self.tool_pose = self._queue.popleft()
            path.append(self.tool_pose)
            stats.poses += 1
        if stats.poses:
            stats.timings["poses"] = time.perf_counter() - t0

        if len(path) >= 2:
            t0 = time.perf_counter()
            tool = self.scene.tool
            sweep = blade_sweep(np.array([p.position for p in path]),
                                np.array([p.quat_xyzw for p in path]), tool.blade_start,
                                tool.blade_end, SWEEP_STEP_CELLS * self.scene.resolution.grid_cell)
            stats.cut = self.cut(sweep)
            stats.timings["cut"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        self._set_tool(path)
        stats.solver = self.substepper.frame(self._control, dt)
        self._wrench = (stats.solver.force, stats.solver.torque)
        stats.timings["substeps"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        self._deform_surface()
        stats.timings["surface"] = time.perf_counter() - t0

        if self._surface_dirty:
            self._surface_dirty = False
            stats.surface_changed = True

        self.time += dt
        self.frame += 1
        stats.triangles = len(self.body.surface()[1])
        return stats

    def _set_tool(self, path: list[ToolPose]) -> None:
        """The tool's contact capsule for this frame: its blade segment, swept from the
        frame's first to its last pose; none before a first pose. Its radius is the shaft's
        plus half a phyxel spacing, as a phyxel stands for the tissue around it."""
        if not path:
            self._control.radius = 0.0
            return
        tool = self.scene.tool
        ends = np.array([tool.blade_start, tool.blade_end])

        def capsule(pose: ToolPose) -> np.ndarray:
            seg = pose.position + ends @ quat_to_matrix(pose.quat_xyzw).T
            return np.vstack([seg, pose.position])

        self._control.set_tool(capsule(path[0]), capsule(path[-1]),
                               tool.shaft_radius + 0.5 * self.model.spacing)

    def _deform_surface(self) -> None:
        """Moves the surface with the phyxels: grid nodes by eq. 5, vertices from nodes."""
        nodes = self.body.node_positions()
        if self._coupling is None or self._coupling.count != len(nodes):
            self._coupling = NodeCoupling(self.model, nodes)
        node_u, node_grad = self._coupling.displacements(self.solver, self.substepper.state)
        vertices = self.body.deform(node_u.numpy(), node_grad.numpy())
        if (self._reported is None or len(self._reported) != len(vertices)
                or (len(vertices) and np.abs(vertices - self._reported).max()
                    > SURFACE_TOLERANCE)):
            self._reported = vertices.copy()
            self._surface_dirty = True

    # -- output ------------------------------------------------------------------------------

    def surface(self) -> tuple[np.ndarray, np.ndarray]:
        """The current tissue surface, tissue frame.

        Returns:
            vertices [m], (V, 3) float32; triangles (T, 3) int32, counter-clockwise seen
            from outside. A piece shares its vertices; the two walls of a cut have their own.
        """
        return self.body.surface()

    def contact_wrench(self) -> tuple[np.ndarray, np.ndarray]:
        """What the tissue exerts on the tool, averaged over the last frame, tissue (world)
        frame: force [N] (3,) and torque [N m] (3,) about the tool frame's origin. Zero when
        the tool touches nothing. A haptic device renders this force as is."""
        return self._wrench[0].copy(), self._wrench[1].copy()

    def cut_walls(self) -> np.ndarray:
        """Which triangles of ``surface()`` are walls of a cut, (T,) bool (the rest is the
        tissue's initial surface)."""
        return self.body.rest_surface.cut_faces

    def cut(self, triangles: np.ndarray) -> CutStats:
        """Cuts the tissue with world-space triangles [m], (K, 3, 3), at once.

        This is the path the blade's sweep takes. Grid edges crossed inside the tissue
        become cut; ``surface()`` shows the result, and the next ``step`` reports the surface
        as changed. Triangles outside the tissue or of zero area change nothing.

        Raises:
            ValueError: not (K, 3, 3) or non-finite.
        """
        tri = np.asarray(triangles, dtype=np.float64)
        if tri.ndim != 3 or tri.shape[1:] != (3, 3):
            raise ValueError(f"cut triangles must have shape (K, 3, 3), got {tri.shape}")
        stats = self.body.cut(tri)  # placed in rest space (see the module docstring)
        if stats.new_edges:
            self._surface_dirty = True
            self._coupling = None  # the surface's node set changed
        return stats

    def reset(self) -> None:
        """Back to the uncut rest shape at time 0, with no queued poses."""
        self.body.reset()
        self.substepper.reset()
        self._restart()

    def _restart(self) -> None:
        self._queue.clear()
        self.time = 0.0
        self.frame = 0
        self.tool_pose: ToolPose | None = None
        self._surface_dirty = True
        self._coupling: NodeCoupling | None = None
        self._reported: np.ndarray | None = None
        self._wrench = (np.zeros(3), np.zeros(3))

    @property
    def phyxel_count(self) -> int:
        """Number of meshless samples (phyxels)."""
        return self.model.count
