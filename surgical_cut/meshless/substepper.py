"""Frames of steps: ``Substepper.frame`` splits a frame into steps of a solver (captured as
a graph and replayed), and reads back what the frame did in one record (``FrameRecord``),
``SubstepStats`` on the host."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import warp as wp

from .control import Control
from .launch import launch_over_blocks
from .solver_base import SolverBase
from .streams import detached_stream

__all__ = ["Substepper", "SubstepStats", "FrameRecord", "RECORD_DTYPE", "MAX_SUBSTEPS"]

wp.set_module_options({"enable_backward": False})

#: Most substeps in one frame before the frame goes into slow motion.
MAX_SUBSTEPS = 1000


@wp.struct
class FrameRecord:
    """What a frame of steps tells the host, on the device so that it costs one copy (88
    bytes): the solver's counts over the frame's steps, phyxel-steps ``inverted`` (det F <=
    0), ``clamped`` (speed limited), ``contacts`` (pushed by the tool) and CG
    ``iterations``; the tissue's impulse on the tool, ``force`` [N s] and ``torque`` about
    the tool's origin [N m s]; the fastest phyxel's speed ``max_speed`` [m/s] at the frame's
    end. float64: the counts pass 2^24 at 1M phyxels."""

    inverted: wp.float64
    clamped: wp.float64
    contacts: wp.float64
    iterations: wp.float64
    force: wp.vec3d
    torque: wp.vec3d
    max_speed: wp.float64


#: ``FrameRecord`` as the host reads it: named fields over the record's 88 bytes
RECORD_DTYPE = np.dtype(FrameRecord.numpy_dtype())


@wp.kernel
def compute_max_speed(v: wp.array(dtype=wp.vec3), count: int, fastest: wp.array(dtype=float)):
    """The largest phyxel speed [m/s] into ``fastest[0]`` (zeroed by the caller): one atomic
    a block, of its largest (an atomic a phyxel, all on one address, would serialise every
    phyxel). Launched over whole blocks (``launch_over_blocks``)."""
    j = wp.tid()
    speed = float(0.0)
    if j < count:
        speed = wp.length(v[j])
    fastest_in_block = wp.tile_extract(wp.tile_max(wp.tile(speed)), 0)
    if j % wp.block_dim() == 0:
        wp.atomic_max(fastest, 0, fastest_in_block)


@wp.kernel
def pack_frame_record(counters: wp.array(dtype=wp.int32), wrench: wp.array(dtype=wp.vec3),
                      fastest: wp.array(dtype=float), record: wp.array(dtype=FrameRecord)):
    """``record[0]`` from the solver's four ``counters`` (inverted, clamped, contacts, CG
    iterations), its ``wrench`` (force impulse [N s], torque impulse [N m s]) and the
    largest speed [m/s] in ``fastest[0]``."""
    record[0].inverted = wp.float64(counters[0])
    record[0].clamped = wp.float64(counters[1])
    record[0].contacts = wp.float64(counters[2])
    record[0].iterations = wp.float64(counters[3])
    record[0].force = wp.vec3d(wrench[0])
    record[0].torque = wp.vec3d(wrench[1])
    record[0].max_speed = wp.float64(fastest[0])


@dataclass
class SubstepStats:
    """One frame of substeps: how many, of ``dt`` [s] each; ``time_scale`` simulated time /
    frame time (< 1 when the frame hit ``max_substeps``); ``inverted`` phyxel-substeps with
    det F <= 0; ``clamped`` phyxel-substeps whose speed was limited; ``contacts`` phyxel-
    substeps pushed by the tool; ``force`` [N] and ``torque`` [N m] the tissue exerts on the
    tool, averaged over the frame (world frame, torque about the tool origin)."""

    substeps: int = 0
    dt: float = 0.0
    time_scale: float = 1.0
    inverted: int = 0
    clamped: int = 0
    contacts: int = 0
    force: np.ndarray = None
    torque: np.ndarray = None
    max_speed: float = 0.0
    iterations: int = 0


class Substepper:
    """Runs frames of substeps on one pair of states; ``state`` is the current one.

    A frame's launches are captured as a graph (CUDA, or Warp's CPU capture) the second time
    a frame of its kind (substep count and length, contact radius, set of rigid pieces)
    runs, and replayed from then on (unless ``use_graphs`` is off): a capture costs about
    two frames launched one by one, and a cut makes kinds that may not come back. Either way
    the tool capsule is read from ``control.tool`` on the device, and what the host needs
    back (counters, wrench, fastest speed, CG iterations) is packed on the device into one
    ``FrameRecord``: a frame copies the pose in and 88 bytes out.

    ``overlap``: on CUDA a captured frame replays on a stream of its own
    (``detached_stream``), so that the host work of ``frame``'s ``meanwhile`` overlaps it;
    set it to False to replay on Warp's stream instead (the same frames, run after what is
    queued; a check that overlapping changes nothing). No effect on a CPU.
    """

    def __init__(self, solver: SolverBase, max_substeps: int = MAX_SUBSTEPS,
                 use_graphs: bool = True):
        self.solver = solver
        self.max_substeps = int(max_substeps)
        self.use_graphs = use_graphs
        self.overlap = True
        self.state = solver.model.state()
        self._spare = solver.model.state()
        self._fastest = wp.zeros(1, dtype=float, device=solver.model.device)
        self._record = wp.zeros(1, dtype=FrameRecord, device=solver.model.device)
        # the record's bytes as float64 words, read back as a plain copy and viewed as
        # RECORD_DTYPE (a struct array's numpy() builds its dtype anew, several times the copy)
        self._record_words = wp.array(ptr=self._record.ptr, dtype=wp.float64,
                                      shape=RECORD_DTYPE.itemsize // 8,
                                      device=solver.model.device)
        self._graphs: dict[tuple[int, float, float, int], object] = {}
        #: where a CUDA device replays a frame's graph (``streams``; None: where Warp launches)
        self._detached = detached_stream(solver.model.device)
        self._seen: set[tuple[int, float, float, int]] = set()

    def reset(self) -> None:
        """Back to rest, zero velocity and plastic strain."""
        self.state.assign(self.solver.model.state())

    def frame(self, control: Control, frame_dt: float,
              meanwhile: Callable[[], None] | None = None) -> SubstepStats:
        """Advances one frame of ``frame_dt`` [s] and returns what happened; each step sets
        ``control.fraction`` to where in the frame it ends (1 after the frame).

        ``meanwhile``, when given, runs on the host once the frame's work is queued and
        before its record is read back. On CUDA a captured frame replays on a stream of its
        own (``detached_stream``, while ``overlap``), so that the kernels and read-backs of
        ``meanwhile`` do not wait for it: they overlap the device's frame. It must not touch
        what the frame reads or writes."""
        solver = self.solver
        stable = solver.stable_dt
        n = max(1, math.ceil(frame_dt / stable - 1e-9))
        dt = frame_dt / n
        if n > self.max_substeps:
            n, dt = self.max_substeps, stable
        key = (n, dt, control.radius, solver.pieces.version)
        graph = self._graphs.get(key)
        if graph is None and self.use_graphs and key in self._seen:
            with wp.ScopedCapture(device=solver.model.device) as capture:
                self._launch(control, n, dt)
            graph = self._graphs[key] = capture.graph
        detached = self._detached if graph is not None and self.overlap else None
        if detached is not None:  # after what is queued, before the host's read-backs
            detached.wait_stream(wp.get_stream(solver.model.device))
            wp.capture_launch(graph, stream=detached)
        elif graph is not None:
            wp.capture_launch(graph)
        else:  # a frame of a new kind runs launch by launch (and loads the kernels)
            self._launch(control, n, dt)
            self._seen.add(key)
        try:
            if meanwhile is not None:
                meanwhile()
        finally:  # even when it raised: the frame is done before anything touches it again
            if detached is not None:
                wp.synchronize_stream(detached)
        record = self._record_words.numpy().view(RECORD_DTYPE)[0]
        sim_time = n * dt
        return SubstepStats(n, dt, sim_time / frame_dt, int(record["inverted"]),
                            int(record["clamped"]), int(record["contacts"]),
                            record["force"] / sim_time, record["torque"] / sim_time,
                            float(record["max_speed"]), int(record["iterations"]))

    def settle(self, control: Control, frame_dt: float, speed_tolerance: float,
               max_time: float) -> float:
        """Runs frames until no phyxel moves faster than ``speed_tolerance`` [m/s] (dynamic
        relaxation to the static state; use a damping near critical) or ``max_time`` [s] of
        simulated time passed. Returns the simulated time [s]."""
        elapsed = 0.0
        while elapsed < max_time:
            stats = self.frame(control, frame_dt)
            elapsed += stats.substeps * stats.dt
            if np.abs(self.state.v.numpy()).max() < speed_tolerance:
                break
        return elapsed

    def _launch(self, control: Control, n: int, dt: float) -> None:
        solver = self.solver
        solver.reset_counters()
        a, b = self.state, self._spare
        for k in range(n):
            control.fraction = (k + 1) / n
            solver.step(a, b, control, dt)
            a, b = b, a
        if a is not self.state:  # an odd count ends in the spare: copy back, same arrays
            self.state.assign(a)
        m = solver.model
        self._fastest.zero_()
        if m.count:
            launch_over_blocks(compute_max_speed, m.count, [self.state.v, m.count],
                               [self._fastest], m.device)
        wp.launch(pack_frame_record, dim=1, inputs=[solver.counters, solver.wrench,
                                                     self._fastest],
                  outputs=[self._record], device=m.device)
