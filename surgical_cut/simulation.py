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
from collections import deque
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .cut_surface import CutSurface
from .cutting.primitives import tear_patches
from .cutting.sweep import blade_stations, strip_triangles
from .devices import resolve_device
from .haptics.cutting import cutting_limits
from .haptics.local_model import LocalModel
from .meshless import Control, ElasticBody, SubstepStats
from .meshless.pieces import PieceStats
from .occlusion import OcclusionStats
from .quaternions import quat_to_matrix
from .scene import Scene
from .splitting_cubes.body import CutStats
from .timing import StageTimer
from .warm import warm_kernels

__all__ = ["Simulation", "SimulationStatus", "FrameStats", "ToolPose", "CutStats",
           "OcclusionStats", "PieceStats"]

#: Longest travel of the blade's faster end in one quad of its sweep, in grid cells.
SWEEP_STEP_CELLS = 0.5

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

#: [m] how far from the tissue's centre a tool pose may be (``Simulation.reaches``).
WORKSPACE_RADIUS_M = 2.0

#: Stage names in frame order (``haptics``: the frame's local model for the haptic loop,
#: ``LocalModel``); the ROS node appends its own.
STAGES = ("poses", "cut", "occlusion", "model", "substeps", "surface", "haptics")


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
    touched and the bonds they weakened (None when nothing was cut), and ``pieces``: the
    body's pieces after a refit (None when no cut or tear changed a bond, nor a piece was
    parked); ``solver``: the frame's substeps (counts of
    inverted, speed-clamped and contact phyxels, slow motion; 0 substeps while the body
    sleeps); ``surface_changed``: whether :meth:`Simulation.surface` differs from the last
    frame; ``triangles``: the surface's triangle count after the frame;
    ``cut_triangles``: the frame's cut in rest space as the body's occlusion and the
    surface's coupling met it (nudged by the splitting cubes' tie rule), with the patches
    of the bonds it tore, (K, 3, 3) [m] (K = 0 when nothing was cut): what a caller that needs every cut so far keeps (the simulation
    keeps none).
    """

    timings: dict[str, float] = field(default_factory=dict)
    poses: int = 0
    cut: CutStats | None = None
    occlusion: OcclusionStats | None = None
    pieces: PieceStats | None = None
    solver: SubstepStats | None = None
    surface_changed: bool = False
    triangles: int = 0
    cut_triangles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))


@dataclass(frozen=True)
class SimulationStatus:
    """What :meth:`Simulation.status` reports (the counts the node's /diagnostics shows).

    ``device`` and ``integrator`` as made; ``phyxels``; ``triangles`` of the surface;
    ``nonmanifold_centres`` (pinched cell centres of the surface); ``bonds_severed``
    (phyxel pairs a cut hid wholly) and ``bonds_torn`` (stretched past the tearing stretch,
    ``meshless.tearing``), both counted as edge slots, two a pair; ``pieces``,
    ``rigid_pieces`` (cut off small enough to move rigidly) and ``parked_pieces`` (fallen
    away and fixed where they lie);
    ``softened_phyxels``; ``substep_s`` the solver's current step [s]; ``kernels_s`` what
    compiling or loading the kernels took [s]; ``queued_poses`` pushed and not yet
    stepped; ``frame`` and ``time_s`` [s] since the start or the last reset.
    """

    device: str
    integrator: str
    phyxels: int
    triangles: int
    nonmanifold_centres: int
    bonds_severed: int
    bonds_torn: int
    pieces: int
    rigid_pieces: int
    parked_pieces: int
    softened_phyxels: int
    substep_s: float
    kernels_s: float
    queued_poses: int
    frame: int
    time_s: float


class Simulation:
    """Cutting simulation of one scene on one Warp device: the frame's pipeline between its
    two owners, the elastic ``body`` (phyxels, solver, occlusion disks, pieces) and the
    ``cut_surface`` (splitting cubes, node coupling, the rows of the nodes cuts reached). The
    simulation itself
    holds only what runs between them: the pose queue, the last tool pose, where the
    blade's sweep ended in rest space, the tool's contact control and the sleep count.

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
        self.body = ElasticBody(scene, self.device)
        self.cut_surface = CutSurface(scene, self.body)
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
            ValueError: wrong shapes, non-finite values, a quaternion that is not unit
                (within 1e-3) or a position out of reach (``reaches``); callers that must
                not raise validate first (msg_adapters).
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
        if not self.reaches(p):
            raise ValueError(f"tool position {p.tolist()} m is farther than "
                             f"{WORKSPACE_RADIUS_M:g} m from the tissue")
        self._queue.append(ToolPose(float(stamp_s), p, q / np.linalg.norm(q)))

    def reaches(self, position_xyz: Sequence[float]) -> bool:
        """Whether a tool position [m] (3,), tissue frame, is within ``WORKSPACE_RADIUS_M``
        of the tissue's centre: farther, it is no surgical tool's, and the blade's sweep to
        it would take more stations than memory holds."""
        offset = np.asarray(position_xyz, np.float64) - self.workspace_center
        return bool(np.isfinite(offset).all() and np.abs(offset).max() <= WORKSPACE_RADIUS_M
                    and np.linalg.norm(offset) <= WORKSPACE_RADIUS_M)  # no overflow first

    @property
    def workspace_center(self) -> np.ndarray:
        """The centre [m] (3,) of the tool's reach (``reaches``): the tissue's."""
        return self.scene.bounds.mean(axis=0)

    # -- the frame ---------------------------------------------------------------------------

    def step(self, dt: float) -> FrameStats:
        """Advances the simulation by one frame of ``dt`` seconds and returns its stats."""
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        stats = FrameStats()
        timer = StageTimer(stats.timings)
        with timer("poses"):
            path = self._take_poses(stats)
        with timer("cut"):
            rest = self._sweep(path)
        if not stats.poses:
            del stats.timings["poses"]
        if not len(rest):
            del stats.timings["cut"]
        else:
            self._body_takes_cut(rest, stats, timer)
        if self._asleep(path, stats):
            stats.solver = SubstepStats(force=np.zeros(3), torque=np.zeros(3))
        else:
            with timer("substeps"):
                self._set_tool(path)
                surface_cut = (lambda: self._surface_takes_cut(rest, stats, timer)) \
                    if len(rest) else None  # while the body steps: it reads nothing of it
                stats.solver = self.body.step(self._control, dt, surface_cut)
                self._after_step(stats)
            with timer("surface"):
                self.cut_surface.follow()
        self._wrench = (stats.solver.force, stats.solver.torque)
        if self.tool_pose is not None:
            with timer("haptics"):
                self._local = self._local_model(stats)
        stats.surface_changed = self.cut_surface.take_changed()
        self.time += dt
        self.frame += 1
        stats.triangles = len(self.surface()[1])
        return stats

    def _take_poses(self, stats: FrameStats) -> list[ToolPose]:
        """The frame's path: the last frame's final pose (if any), then every queued pose."""
        path = [] if self.tool_pose is None else [self.tool_pose]
        while self._queue:
            self.tool_pose = self._queue.popleft()
            path.append(self.tool_pose)
            stats.poses += 1
        return path

    def _sweep(self, path: list[ToolPose]) -> np.ndarray:
        """The blade's sweep along ``path`` as rest-space cut triangles (K, 3, 3) [m]; none
        for fewer than two poses."""
        if len(path) < 2:
            return np.zeros((0, 3, 3))
        tool = self.scene.tool
        stations = blade_stations(np.array([p.position for p in path]),
                                  np.array([p.quat_xyzw for p in path]), tool.blade_start,
                                  tool.blade_end,
                                  SWEEP_STEP_CELLS * self.scene.resolution.grid_cell)
        return self._sweep_to_rest(stations)

    def _asleep(self, path: list[ToolPose], stats: FrameStats) -> bool:
        """Whether the body sleeps this frame: at rest for ``SLEEP_FRAMES`` frames, and no
        tool motion, cut or surface change since (each wakes it)."""
        moved = any(not (np.array_equal(p.position, path[0].position)
                         and np.array_equal(p.quat_xyzw, path[0].quat_xyzw)) for p in path[1:])
        if moved or stats.occlusion is not None or self.cut_surface.changed:
            self._still_frames = 0
        return self._still_frames >= SLEEP_FRAMES

    def _after_step(self, stats: FrameStats) -> None:
        """Breaks the bonds the step stretched past the tearing stretch (``ElasticBody.tear``),
        parks fallen pieces every ``PARK_CHECK_FRAMES`` frames and counts frames at rest (a
        tear is no rest)."""
        torn = self.body.tear()
        if torn is not None:
            bonds, stats.pieces = torn
            self._surface_takes_tear(bonds, stats)
        if self.frame % PARK_CHECK_FRAMES == 0 and (parked := self.body.park_fallen()):
            stats.pieces = parked
        still = (torn is None and stats.solver.contacts == 0
                 and stats.solver.max_speed < SLEEP_SPEED)
        self._still_frames = self._still_frames + 1 if still else 0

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
        radius = tool.shaft_radius + 0.5 * self.body.spacing
        self._control.set_tool(start, end, 0.0 if sideways else radius)
        if not sideways:  # a sideways blade pushes nothing anyway: no mapping needed
            self.body.release_pierced(self._control, self.cut_surface.cubes.shape_mesh)

    def _sweep_to_rest(self, stations: np.ndarray) -> np.ndarray:
        """The frame's blade sweep (stations (S, B + 1, 3), world [m]) as rest-space cut
        triangles. The first station is where the last frame's sweep ended in rest space:
        the deformation has moved since, and mapping it again would leave a seam between
        the two frames' cuts that the disks' rays could see through."""
        rest = self.body.to_rest(stations.reshape(-1, 3)).reshape(stations.shape)
        if self._blade_rest is not None and self._blade_rest.shape == rest[0].shape:
            rest[0] = self._blade_rest
        self._blade_rest = rest[-1].copy()
        return self.cut_surface.inside_grid(strip_triangles(rest))

    def _to_rest(self, triangles: np.ndarray) -> np.ndarray:
        """World-space triangles (K, 3, 3) [m] mapped to rest space through the current
        deformation, those that fall wholly outside the grid dropped."""
        tri = np.asarray(triangles, np.float64).reshape(-1, 3, 3)
        if len(tri) == 0:
            return tri
        return self.cut_surface.inside_grid(
            self.body.to_rest(tri.reshape(-1, 3)).reshape(-1, 3, 3))

    def _body_takes_cut(self, rest: np.ndarray, stats: FrameStats, timer: StageTimer) -> None:
        """Rest-space cut triangles (K, 3, 3) [m] into the node coupling (``record``, nudged),
        the body's disks (the occlusion stage) and, when bonds changed, its refit and pieces
        (the model's)."""
        with timer("occlusion"):
            nudged, mesh = self.cut_surface.record(rest)
            stats.cut_triangles = nudged
            stats.occlusion = self.body.occlude(nudged, mesh)
        if stats.occlusion.rows:
            with timer("model"):
                stats.pieces = self.body.refit(stats.occlusion)

    def _surface_takes_cut(self, rest: np.ndarray, stats: FrameStats,
                           timer: StageTimer) -> None:
        """Rest-space cut triangles (K, 3, 3) [m] into the cut surface (the cut's stage)."""
        with timer("cut"):
            stats.cut = self.cut_surface.cut(rest)

    def _surface_takes_tear(self, bonds: np.ndarray, stats: FrameStats) -> None:
        """The cut patches across torn bonds (rest positions [m] (P, 2, 3), ``tear_patches``)
        into the node coupling and the splitting cubes, as a blade's cut, and the frame's
        ``cut_triangles``: the surface parts where the bonds did. The bonds are gone
        already; the disks do not see the patches."""
        patches = self.cut_surface.inside_grid(tear_patches(bonds[:, 0], bonds[:, 1]))
        if len(patches):
            nudged, _ = self.cut_surface.record(patches)
            stats.cut_triangles = np.concatenate([stats.cut_triangles, nudged])
            self.cut_surface.cut(patches)

    def _local_model(self, stats: FrameStats) -> LocalModel:
        """The frame's contact and cut for the haptic loop (``LocalModel``): the frame's
        force at its last tool pose, the direction the tissue pushes the tool and its
        stiffness along it, and how deep the blade's rest-space image stands in the tissue.
        A frame whose last step held no phyxel on the tool, or whose force does not push
        the tool out of the tissue (phyxels held a little past their contact, as the tool
        draws back, pull), has no contact in the model. An integrator that cannot probe
        (explicit) gives the frame's force along itself, with no stiffness: held."""
        force, torque = self._wrench
        normal, stiffness = np.zeros(3), 0.0
        size = float(np.linalg.norm(force))
        if stats.solver.contacts and size > 0.0:
            response = self.body.contact_response()
            if response is None:
                normal = force / size
            elif response[1] > 0.0 and float(force @ response[0]) > 0.0:
                normal, stiffness = response
        tool = self.scene.tool
        rotation = quat_to_matrix(self.tool_pose.quat_xyzw)
        axis = rotation @ (np.asarray(tool.blade_end) - np.asarray(tool.blade_start))
        length = float(np.linalg.norm(axis))
        depth = 0.0
        if self._blade_rest is not None:
            depth = length * float(self.cut_surface.cubes.inside(self._blade_rest).mean())
        cut_limit, slide_limit = cutting_limits(self.scene, depth)
        return LocalModel(self.tool_pose.stamp, self.tool_pose.position.copy(), force.copy(),
                          torque.copy(), normal, stiffness, axis / length,
                          rotation @ np.asarray(tool.blade_start, np.float64), depth,
                          cut_limit, slide_limit)

    # -- output ------------------------------------------------------------------------------

    def local_model(self) -> LocalModel:
        """The last frame's contact and cut, for a haptic loop between frames
        (``surgical_cut.haptics``): tissue frame."""
        return self._local

    def surface(self) -> tuple[np.ndarray, np.ndarray]:
        """The current tissue surface, tissue frame.

        Returns:
            vertices [m], (V, 3) float32; triangles (T, 3) int32, counter-clockwise seen
            from outside. A piece shares its vertices; the two walls of a cut have their own.
        """
        return self.cut_surface.surface()

    def contact_wrench(self) -> tuple[np.ndarray, np.ndarray]:
        """What the tissue exerts on the tool, averaged over the last frame, tissue (world)
        frame: force [N] (3,) and torque [N m] (3,) about the tool frame's origin. Zero when
        the tool touches nothing and while the blade cuts (the force of cutting is the
        haptic loop's: ``local_model``). A haptic loop renders between frames from
        ``local_model()`` (``surgical_cut.haptics``), not from this."""
        return self._wrench[0].copy(), self._wrench[1].copy()

    def cut_walls(self) -> np.ndarray:
        """Which triangles of ``surface()`` are walls of a cut, (T,) bool (the rest is the
        tissue's initial surface)."""
        return self.cut_surface.cut_walls()

    @property
    def control(self) -> Control:
        """The tool's contact capsule of the last frame, as the body's kernels read it."""
        return self._control

    def status(self) -> SimulationStatus:
        """The simulation's counts now (see :class:`SimulationStatus`)."""
        pieces = self.body.pieces.stats
        return SimulationStatus(
            device=self.device, integrator=self.scene.integrator, phyxels=self.body.model.count,
            triangles=len(self.surface()[1]),
            nonmanifold_centres=self.cut_surface.cubes.rest_surface.nonmanifold_centres,
            bonds_severed=self.body.occlusion.severed, bonds_torn=self.body.tearing.torn,
            pieces=pieces.pieces,
            rigid_pieces=pieces.rigid_pieces, parked_pieces=pieces.parked_pieces,
            softened_phyxels=self.body.model.softened, substep_s=self.body.solver.stable_dt,
            kernels_s=self.kernels_s, queued_poses=len(self._queue), frame=self.frame,
            time_s=self.time)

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
        timer = StageTimer(stats.timings)
        with timer("cut"):
            rest = self._to_rest(tri)
        if len(rest):
            self._body_takes_cut(rest, stats, timer)
        self._surface_takes_cut(rest, stats, timer)
        return stats

    def reset(self) -> None:
        """Back to the uncut rest shape at time 0, with no queued poses."""
        self.cut_surface.reset()
        self.body.reset()
        self._restart()

    def _restart(self) -> None:
        self._queue.clear()
        self.time = 0.0
        self.frame = 0
        self.tool_pose: ToolPose | None = None
        self._blade_rest: np.ndarray | None = None  # the last sweep's end, rest space
        self._wrench = (np.zeros(3), np.zeros(3))
        self._local = LocalModel()
        self._still_frames = 0  # frames in a row at rest, no contact

    @property
    def queued_poses(self) -> int:
        """Tool poses pushed and not yet taken by a :meth:`step`."""
        return len(self._queue)

    @property
    def phyxel_count(self) -> int:
        """Number of meshless samples (phyxels)."""
        return self.body.model.count
