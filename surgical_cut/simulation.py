"""One frame of the simulation: poses -> cut -> weights -> solver substeps -> surface.

The public, ROS-free Python API::

    scene = load_scene("config/default_scene.yaml")
    sim = Simulation(scene, device="cpu")
    sim.push_tool_pose(stamp_s, position_xyz, quat_xyzw)   # queued, no work done
    stats = sim.step(dt)
    verts, tris = sim.surface()

Stages with no work in a frame are skipped and do not appear in ``FrameStats.timings``; a
body at rest that no tool touches sleeps (no substeps, no surface work: an idle frame costs
nothing) until the tool moves or a cut wakes it.
The surface is the splitting-cubes surface of the scene's shape and of every cut so far;
the blade cuts along its sweep between consecutive poses, mapped from the deformed tissue
back to rest space. Occlusion disks weaken the bonds of the phyxel pairs the cut passes
between, the moment matrices of those phyxels are refitted, and pieces cut off small move
rigidly. The splitting cubes and the surface's node coupling take the cut while the
substeps run: the solver needs nothing from them, and on a GPU the two overlap. The
meshless solver (phyxels) deforms the body under gravity, the fixed region and the tool's
contact, and the surface follows it through its grid nodes (eq. 5), each node driven only
by the phyxels it sees past the cuts.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import warp as wp

from .cutting.sweep import blade_stations, quat_to_matrix, strip_triangles
from .meshless import (Control, ImplicitSolver, Model, NodeCoupling, Solver, Substepper,
                       SubstepStats, sample_phyxels)
from .meshless.pieces import PieceStats
from .meshless.rest_map import RestMap
from .occlusion import OcclusionDisks, OcclusionStats, cut_mesh
from .scene import MeshShape, Scene
from .shapes import shape_surface
from .splitting_cubes.body import CutStats, SplittingCubes
from .warm import warm_kernels

__all__ = ["Simulation", "FrameStats", "ToolPose", "CutStats", "OcclusionStats", "PieceStats",
           "resolve_device"]

#: Primitives are triangulated this much finer than the grid before they are inserted, so
#: that the input polyhedron's own error stays well below the grid's.
PRIMITIVE_REFINEMENT = 4

#: Longest travel of the blade's faster end in one quad of its sweep, in grid cells.
SWEEP_STEP_CELLS = 0.5

#: The surface counts as changed when a vertex moved more than this [m] since it was last
#: reported changed: a thousandth of a millimetre-scale grid cell; a body at rest after cuts
#: keeps a float32 tremor of about 1e-7 m per frame that is not news.
SURFACE_TOLERANCE = 2e-6

#: Cut triangles meet the occlusion disks moved by this many phyxel spacings along the
#: splitting cubes' perturbation (``SplittingCubes.nudge_direction``).
OCCLUSION_NUDGE = 1e-3

#: A blade whose motion leaves its axis by more than this (sine of the angle) is cutting.
CUTTING_SLANT = 0.1

#: The body sleeps (its frames skip the substeps and the surface) once no phyxel has moved
#: faster than SLEEP_SPEED [m/s] for SLEEP_FRAMES frames without tool contact; a moving tool
#: or a cut wakes it. 0.1 mm/s is under 2 um a frame at 60 Hz: at rest for the eye and the hand.
SLEEP_SPEED = 1e-4
SLEEP_FRAMES = 10

#: A piece cut loose that lies wholly farther than the body's own extent beyond the lowest
#: point of its rest shape (along gravity) is parked (``Pieces.park``); checked every
#: PARK_CHECK_FRAMES frames while a free piece exists.
PARK_CHECK_FRAMES = 10

#: Stage names in frame order; the ROS node appends "encode" and "publish".
STAGES = ("poses", "cut", "occlusion", "model", "substeps", "surface")


def resolve_device(device: str) -> str:
    """Maps ``"auto"`` to ``"cuda:0"`` when Warp sees a CUDA device, else ``"cpu"``.

    Raises:
        ValueError: ``device`` is not ``auto``, ``cpu`` or an available ``cuda:N``.
    """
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

    ``timings``: seconds per stage that ran this frame (see ``STAGES``; the host's time
    in each, which add up to the frame: the cut's surface part, run during the substeps,
    counts as the cut's); ``poses``: tool poses consumed; ``cut``: what the blade's sweep
    did (None when the tool did not move); ``occlusion``: the disks the sweep's triangles
    touched and the bonds they weakened, and ``pieces``: the body's pieces after the refit
    (both None when nothing was cut); ``solver``: the frame's substeps (counts of
    inverted, speed-clamped and contact phyxels, slow motion; 0 substeps while the body
    sleeps); ``surface_changed``: whether :meth:`Simulation.surface` differs from the last
    frame; ``triangles``: the surface's triangle count after the frame.
    """

    timings: dict[str, float] = field(default_factory=dict)
    poses: int = 0
    cut: CutStats | None = None
    occlusion: OcclusionStats | None = None
    pieces: PieceStats | None = None
    solver: SubstepStats | None = None
    surface_changed: bool = False
    triangles: int = 0


class Simulation:
    """Cutting simulation of one scene on one Warp device.

    Every kernel a frame can launch is compiled (or loaded from Warp's kernel cache) before
    anything is built (:func:`surgical_cut.warm.warm_kernels`): no frame ever compiles.
    ``kernels_s`` is how long that took [s].

    Args:
        scene: a validated scene (:func:`surgical_cut.load_scene`).
        device: ``"cpu"``, ``"cuda:N"`` or ``"auto"`` (CUDA when present, else CPU).
    """

    def __init__(self, scene: Scene, device: str = "auto"):
        self.scene = scene
        self.device = resolve_device(device)
        self.kernels_s = warm_kernels(self.device)
        cell = scene.resolution.grid_cell
        edge = None if isinstance(scene.shape, MeshShape) else cell / PRIMITIVE_REFINEMENT
        self.body = SplittingCubes(*shape_surface(scene, edge_length=edge), cell,
                                   device=self.device)
        self.model = Model(sample_phyxels(scene, device=self.device), scene.material,
                           scene.resolution.phyxel_spacing, self.device)
        integrator = ImplicitSolver if scene.integrator == "implicit" else Solver
        self.solver = integrator(self.model, scene.gravity, scene.material.damping)
        self.substepper = Substepper(self.solver)
        self.occlusion = OcclusionDisks(self.model, scene.occlusion_samples_per_side)
        self._rest_map = RestMap(self.model)
        g = np.asarray(scene.gravity, np.float64)
        self._down = g / np.linalg.norm(g) if np.linalg.norm(g) > 0 else None
        if self._down is not None:
            corners = np.array(np.meshgrid(*scene.bounds.T)).reshape(3, -1).T @ self._down
            self._park_floor = 2 * corners.max() - corners.min()
        lo, hi = self.body.grid.origin, self.body.grid.origin + cell * (self.body.grid.dims - 1)
        self._grid_bounds = np.stack([lo, hi])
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

        rest = np.zeros((0, 3, 3))
        if len(path) >= 2:
            t0 = time.perf_counter()
            tool = self.scene.tool
            stations = blade_stations(np.array([p.position for p in path]),
                                      np.array([p.quat_xyzw for p in path]), tool.blade_start,
                                      tool.blade_end,
                                      SWEEP_STEP_CELLS * self.scene.resolution.grid_cell)
            rest = self._sweep_to_rest(stations)
            if len(rest):
                stats.timings["cut"] = time.perf_counter() - t0
                self._weaken_bonds(rest, stats)

        moved = any(not (np.array_equal(p.position, path[0].position)
                         and np.array_equal(p.quat_xyzw, path[0].quat_xyzw)) for p in path[1:])
        if moved or stats.occlusion is not None or self._surface_dirty:
            self._still_frames = 0  # awake: a cut always is (it sets stats.occlusion)
        if self._still_frames >= SLEEP_FRAMES:
            stats.solver = SubstepStats(force=np.zeros(3), torque=np.zeros(3))
            self._wrench = (stats.solver.force, stats.solver.torque)
        else:
            t0 = time.perf_counter()
            self._set_tool(path)
            # the surface's part of the cut needs nothing the substeps make: it runs while
            # they do (on a GPU), and its host time counts as the cut's, not the substeps'
            cut_before = stats.timings.get("cut", 0.0)
            meanwhile = (lambda: self._cut_surface(rest, stats)) if len(rest) else None
            stats.solver = self.substepper.frame(self._control, dt, meanwhile)
            self._wrench = (stats.solver.force, stats.solver.torque)
            if self._down is not None and self.frame % PARK_CHECK_FRAMES == 0 and \
                    self.solver.pieces.park(self.substepper.state, self._down,
                                            self._park_floor):
                stats.pieces = self.solver.pieces.stats
            still = stats.solver.contacts == 0 and stats.solver.max_speed < SLEEP_SPEED
            self._still_frames = self._still_frames + 1 if still else 0
            stats.timings["substeps"] = (time.perf_counter() - t0
                                         - (stats.timings.get("cut", 0.0) - cut_before))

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
        plus half a phyxel spacing, as a phyxel stands for the tissue around it.

        A blade that moves sideways (more than ``CUTTING_SLANT`` of its motion across its
        axis) cuts what it meets and pushes nothing: pushing the tissue aside would move the
        rest-space image of the blade from frame to frame, and the cut would wander around
        the phyxels in its way and cut them out. Nor does a blade whose tip is in the
        tissue (its rest-space image, and a contact radius up the blade, inside the body):
        it has pierced it or stands in its own cut; that is decided on the device, so a
        frame copies only the pose in. Otherwise it pushes (and dents).
        """
        if not path:
            self._control.release()
            return
        tool = self.scene.tool
        ends = np.array([tool.blade_start, tool.blade_end])

        def capsule(pose: ToolPose) -> np.ndarray:
            seg = pose.position + ends @ quat_to_matrix(pose.quat_xyzw).T
            return np.vstack([seg, pose.position])

        start, end = capsule(path[0]), capsule(path[-1])
        blade = end[1] - end[0]
        move = 0.5 * (end[0] + end[1] - start[0] - start[1])
        across = np.linalg.norm(np.cross(blade, move))
        sideways = across > CUTTING_SLANT * np.linalg.norm(blade) * np.linalg.norm(move)
        radius = tool.shaft_radius + 0.5 * self.model.spacing
        self._control.set_tool(start, end, 0.0 if sideways else radius)
        if not sideways:  # a sideways blade pushes nothing anyway: no mapping needed
            self._rest_map.release_pierced(self.substepper.state, self.solver.pieces.piece,
                                           self._control, self.body.shape_mesh)

    def _sweep_to_rest(self, stations: np.ndarray) -> np.ndarray:
        """The frame's blade sweep (stations (S, B + 1, 3), world [m]) as rest-space cut
        triangles. The first station is where the last frame's sweep ended in rest space:
        the deformation has moved since, and mapping it again would leave a seam between
        the two frames' cuts that the disks' rays could see through."""
        rest = self._rest_map(self.substepper.state, stations.reshape(-1, 3),
                              self.solver.pieces.piece).reshape(stations.shape)
        if self._blade_rest is not None and self._blade_rest.shape == rest[0].shape:
            rest[0] = self._blade_rest
        self._blade_rest = rest[-1].copy()
        return self._inside_grid(strip_triangles(rest))

    def _inside_grid(self, rest: np.ndarray) -> np.ndarray:
        """Rest-space triangles (K, 3, 3) [m] less those wholly outside the grid."""
        lo, hi = self._grid_bounds
        inside = (rest.max(axis=1) >= lo).all(axis=1) & (rest.min(axis=1) <= hi).all(axis=1)
        return rest[inside]

    def _to_rest(self, triangles: np.ndarray) -> np.ndarray:
        """World-space triangles (K, 3, 3) [m] mapped to rest space through the current
        deformation, those that fall wholly outside the grid dropped."""
        tri = np.asarray(triangles, np.float64).reshape(-1, 3, 3)
        if len(tri) == 0:
            return tri
        return self._inside_grid(
            self._rest_map(self.substepper.state, tri.reshape(-1, 3),
                           self.solver.pieces.piece).reshape(-1, 3, 3))

    def _weaken_bonds(self, rest: np.ndarray, stats: FrameStats) -> None:
        """The occlusion and model stages of rest-space cut triangles (K, 3, 3) [m]: disks,
        refitted rows, pieces; the surface's node kernels are updated past the cuts."""
        t0 = time.perf_counter()
        # the splitting cubes' perturbation, larger: a cut through a row of phyxels (a
        # lattice plane) leaves each of them on one definite side, the side its nodes are on
        rest = rest + OCCLUSION_NUDGE * self.model.spacing * self.body.nudge_direction
        self._cuts.append(rest)
        self._cut_mesh = None  # built when the surface coupling needs it (_all_cuts)
        mesh = cut_mesh(rest, self.device)  # the disks' rays and the nodes' both test it
        self._fresh_cuts.append((rest, mesh))  # nodes see fewer phyxels now (may be new)
        stats.occlusion = self.occlusion.update(rest, mesh)
        stats.timings["occlusion"] = time.perf_counter() - t0
        if stats.occlusion.rows:
            t0 = time.perf_counter()
            self.model.update_mls(self.occlusion.changed)
            self.solver.refresh()
            # a bond weakened splits nothing: only one brought to 0 can cut a piece off
            stats.pieces = self.solver.pieces.update() if stats.occlusion.newly_severed \
                else self.solver.pieces.stats
            stats.timings["model"] = time.perf_counter() - t0

    def _cut_surface(self, rest: np.ndarray, stats: FrameStats) -> None:
        """The part of a cut that only the surface needs: rest-space cut triangles (K, 3, 3)
        [m] into the splitting cubes, and the surface's nodes past them (``_follow_cuts``).
        Its host time is added to the cut's."""
        t0 = time.perf_counter()
        stats.cut = self.body.cut(rest)
        if stats.cut.new_edges:
            self._surface_dirty = True
        self._follow_cuts()
        stats.timings["cut"] += time.perf_counter() - t0

    def _follow_cuts(self) -> None:
        """The surface's node coupling, made or brought past the cuts it has not seen."""
        keys = self.body.node_keys()
        if self._coupling is None:
            self._coupling = NodeCoupling(self.model, self.body.node_positions(),
                                          self._all_cuts(), keys)
        elif self._fresh_cuts:
            grows = len(keys) > self._coupling.count  # new nodes see past every cut
            self._coupling = self._coupling.update(
                keys, self.body.node_positions(), self._all_cuts() if grows else None,
                self._fresh_cuts[0][1] if len(self._fresh_cuts) == 1 else
                cut_mesh(np.concatenate([tri for tri, _ in self._fresh_cuts]), self.device))
        self._fresh_cuts = []

    def _deform_surface(self) -> None:
        """Moves the surface with the phyxels: grid nodes by eq. 5, vertices from nodes."""
        self._follow_cuts()
        node_u, node_grad = self._coupling.displacements(self.solver, self.substepper.state)
        vertices = self.body.deform(node_u, node_grad)
        if (self._reported is None or len(self._reported) != len(vertices)
                or (len(vertices) and np.abs(vertices - self._reported).max()
                    > SURFACE_TOLERANCE)):
            self._reported = vertices.copy()
            self._surface_dirty = True

    def _all_cuts(self):
        """BVH (``wp.Mesh``) of every cut triangle so far, rest space, or None before any:
        built when first asked after a cut (most cutting frames add no grid node and need
        only their own triangles)."""
        if self._cut_mesh is None and self._cuts:
            self._cut_mesh = cut_mesh(np.concatenate(self._cuts), self.device)
        return self._cut_mesh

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

    def cut(self, triangles: np.ndarray) -> FrameStats:
        """Cuts the tissue with world-space triangles [m], (K, 3, 3), at once, as the
        blade's sweep does: mapped to rest space through the current deformation, they cut
        grid edges, weaken the bonds of the phyxel pairs they pass between and refit the
        model. ``surface()`` shows the result, and the next ``step`` reports the surface as
        changed. Triangles outside the tissue or of zero area change nothing.

        Returns:
            the ``cut``, ``occlusion``, ``pieces`` and their ``timings`` of a frame.

        Raises:
            ValueError: not (K, 3, 3) or non-finite.
        """
        tri = np.asarray(triangles, dtype=np.float64)
        if tri.ndim != 3 or tri.shape[1:] != (3, 3):
            raise ValueError(f"cut triangles must have shape (K, 3, 3), got {tri.shape}")
        if not np.isfinite(tri).all():
            raise ValueError("cut triangles contain non-finite coordinates")
        stats = FrameStats()
        t0 = time.perf_counter()
        rest = self._to_rest(tri)
        stats.timings["cut"] = time.perf_counter() - t0
        if len(rest):
            self._weaken_bonds(rest, stats)
        self._cut_surface(rest, stats)
        return stats

    def reset(self) -> None:
        """Back to the uncut rest shape at time 0, with no queued poses."""
        self.body.reset()
        self.substepper.reset()
        self.occlusion.reset()
        self.model.pair_weights.fill_(1.0)
        self.model.update_mls()
        self.solver.refresh()
        self.solver.pieces.reset()
        self._restart()

    def _restart(self) -> None:
        self._queue.clear()
        self.time = 0.0
        self.frame = 0
        self.tool_pose: ToolPose | None = None
        self._surface_dirty = True
        self._coupling: NodeCoupling | None = None
        self._cuts: list[np.ndarray] = []  # rest-space cut triangles, per cut
        # those the surface coupling has not seen, with their BVHs
        self._fresh_cuts: list[tuple[np.ndarray, wp.Mesh]] = []
        self._blade_rest: np.ndarray | None = None  # the last sweep's end, rest space
        self._cut_mesh = None
        self._reported: np.ndarray | None = None
        self._wrench = (np.zeros(3), np.zeros(3))
        self._still_frames = 0  # frames in a row at rest, no contact

    @property
    def queued_poses(self) -> int:
        """Tool poses pushed and not yet taken by a :meth:`step`."""
        return len(self._queue)

    @property
    def phyxel_count(self) -> int:
        """Number of meshless samples (phyxels)."""
        return self.model.count
