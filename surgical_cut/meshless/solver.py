"""Explicit meshless solver: ``Solver.step(state_in, state_out, control, dt)`` is one substep;
``Substepper`` runs a frame of substeps (captured as a CUDA graph on GPUs).

Stability rule: symplectic Euler is stable for ``dt < 2 / omega_max``, omega_max the highest
angular frequency of the linearised body; the solver measures it (power iteration at rest)
and takes ``dt <= SAFETY * 2 / omega_max``. On a lattice omega_max is about a few
``c / spacing``, ``c = sqrt((lam + 2 mu) / rho)`` the P-wave speed, so substeps scale with the
wave speed and the spacing (``test_meshless_solver.py`` pins the rule at nu = 0.45, 0.49 and
for a stiff material).
A frame of ``frame_dt`` takes ``ceil(frame_dt / stable_dt)`` substeps; where that exceeds
``max_substeps`` the frame advances only ``max_substeps * stable_dt`` of simulated time
(slow motion, reported as ``time_scale < 1``) instead of taking an unstable step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import warp as wp

from .kernels import (REDUCE_BLOCK, compute_displacement_gradients, compute_max_speed,
                      compute_phyxel_forces, compute_row_spread, compute_stiffness_bound,
                      compute_strain_energy, integrate_phyxels, pack_frame_record)
from .model import Model, State
from .pieces import Pieces
from .streams import detached_stream

__all__ = ["Control", "Solver", "Substepper", "SubstepStats", "SAFETY", "MAX_SUBSTEPS"]

#: Fraction of the explicit limit 2 / omega_max that a substep may take (margin for the
#: stiffening of large deformations and the rounding of the power iteration).
SAFETY = 0.7
#: Most substeps in one frame before the frame goes into slow motion.
MAX_SUBSTEPS = 1000
#: A phyxel may move at most this many spacings in a substep (beyond: clamped, counted).
SPEED_LIMIT_SPACINGS = 0.5


def launch_over_blocks(kernel, count: int, inputs: list, outputs: list, device) -> None:
    """A kernel over ``count`` phyxels that reduces by blocks (``accumulate_in_block``,
    ``compute_max_speed``): launched over whole blocks of ``REDUCE_BLOCK``, the threads past
    the last phyxel taking part with nothing."""
    blocks = -(-count // REDUCE_BLOCK)
    wp.launch(kernel, dim=blocks * REDUCE_BLOCK, inputs=inputs, outputs=outputs,
              block_dim=REDUCE_BLOCK, device=device)


class Control:
    """What drives a frame from outside: the tool's contact capsule.

    ``tool`` (7,) vec3 on the device: the capsule segment's ends at the frame's start and
    end, the tool origin at both (a0, b0, a1, b1, o0, o1) [m], and (radius [m], 0, 0), the
    contact radius the kernels use (0: no contact). ``radius`` is the host's copy of the
    radius ``set_tool`` asked for; the device may lower its own to 0 (a tool whose tip is
    in the tissue pushes nothing: ``RestMap.release_pierced``), so frames are told apart by
    the host's.
    """

    def __init__(self, device: str):
        self.tool = wp.zeros(7, dtype=wp.vec3, device=device)
        self.radius = 0.0
        self._seg = np.zeros((7, 3), np.float32)

    def set_tool(self, start: np.ndarray, end: np.ndarray, radius: float) -> None:
        """Sets the capsule: ``start``/``end`` are (a, b, origin) (3, 3) [m] at the frame's start
        and end; ``radius`` [m] (one copy in)."""
        self._seg[:6] = np.concatenate([np.asarray(start)[:2], np.asarray(end)[:2],
                                        [np.asarray(start)[2], np.asarray(end)[2]]])
        self._seg[6] = (radius, 0.0, 0.0)
        self.tool.assign(self._seg)
        self.radius = float(radius)

    def release(self) -> None:
        """No contact from now on (the capsule stays where it was)."""
        self.set_tool(self._seg[[0, 1, 4]], self._seg[[2, 3, 5]], 0.0)


class Solver:
    """Symplectic Euler with Müller 2004 MLS forces, gravity, mass-proportional damping
    [1/s], the fixed phyxels, tool contact and the rigid motion of small cut-off ``pieces``
    (``Pieces.update`` after a cut changes the bonds).

    Args:
        model: the body.
        gravity: [m/s^2] (3,).
        damping: [1/s].
    """

    def __init__(self, model: Model, gravity, damping: float):
        self.model = model
        self.gravity = wp.vec3(*np.asarray(gravity, float))
        self.damping = float(damping)
        d = model.device
        self.own_force = wp.zeros(max(model.count, 1), dtype=wp.vec3, device=d)
        self.pair_force = wp.zeros(max(model.edge_slots, 1), dtype=wp.vec3, device=d)
        #: [inverted phyxels, clamped speeds, contacts, CG iterations (implicit solvers)]
        #: summed since ``reset_counters``
        self.counters = wp.zeros(4, dtype=wp.int32, device=d)
        #: tissue-on-tool impulse since ``reset_counters``: (force [N s], torque [N m s])
        self.wrench = wp.zeros(2, dtype=wp.vec3, device=d)
        self.pieces = Pieces(model)
        self._stable_dt: float | None = None

    @property
    def stable_dt(self) -> float:
        """Largest substep [s] the stability rule allows: SAFETY * 2 / omega_max, omega_max
        measured at rest and raised with the stiffness bound after cuts (``refresh``)."""
        if self._stable_dt is None:
            omega = self.max_frequency()
            self._rest_dt = SAFETY * 2.0 / omega if omega > 0 else math.inf
            self._rest_bound = self.stiffness_bound()
            self._stable_dt = self._rest_dt
        return self._stable_dt

    def refresh(self) -> float:
        """After the model's rows changed (a cut): the substep shrinks by the square root of
        the growth of the Gershgorin stiffness bound over its value at rest (cuts can make
        one-sided fits stiffer than any row of the uncut body), never grows past the rest
        one. Returns the new ``stable_dt`` [s]."""
        _ = self.stable_dt  # measures the rest values first, if not yet done
        bound = self.stiffness_bound()
        scale = math.sqrt(self._rest_bound / bound) if bound > self._rest_bound else 1.0
        self._stable_dt = self._rest_dt * scale
        return self._stable_dt

    def stiffness_bound(self) -> float:
        """Largest Gershgorin bound of the rows of M^-1 K per unit modulus (a ratio only)."""
        m = self.model
        if m.count == 0:
            return 0.0
        spread = wp.zeros(m.count, dtype=float, device=m.device)
        bound = wp.zeros(m.count, dtype=float, device=m.device)
        wp.launch(compute_row_spread, dim=m.count,
                  inputs=[m.edge_base, m.degree, m.edge_stride, m.d, m.d_sum, m.elastic_volume],
                  outputs=[spread], device=m.device)
        wp.launch(compute_stiffness_bound, dim=m.count,
                  inputs=[m.d, m.d_sum, m.mass, m.fixed, m.rev_base, m.rev_degree,
                          m.edge_stride, m.rev_edge, m.slot_owner, spread, m.elastic_volume],
                  outputs=[bound], device=m.device)
        return float(bound.numpy().max())

    def max_frequency(self, iterations: int = 50, seed: int = 0) -> float:
        """Highest angular frequency omega_max [rad/s] of the body linearised at rest, by
        power iteration on M^-1 K (K applied as the force of a tiny displacement)."""
        m = self.model
        if m.count == 0:
            return 0.0
        free = m.fixed.numpy() == 0
        rest = m.rest.numpy().astype(np.float64)
        vec = np.random.default_rng(seed).normal(size=(m.count, 3)) * free[:, None]
        probe_in, probe_out = m.state(), m.state()
        still = Control(m.device)
        keep = self.gravity, self.damping
        self.gravity, self.damping = wp.vec3(0.0), 0.0
        lam = 0.0
        try:
            for _ in range(iterations):
                vec /= max(np.linalg.norm(vec), 1e-300)
                # float32 positions: a displacement of 1e-3 spacing is resolved and still linear
                eps = 1e-3 * m.spacing / max(np.abs(vec).max(), 1e-300)
                probe_in.x.assign((rest + eps * vec).astype(np.float32))
                probe_in.v.zero_()
                self.step(probe_in, probe_out, still, 1e-6)  # v_out = 1e-6 s * force / mass
                acc = probe_out.v.numpy().astype(np.float64) * (1e6 * free[:, None])
                lam = float(-(acc * vec).sum() / eps)
                vec = -acc
        finally:
            self.gravity, self.damping = keep
            self.reset_counters()
        return math.sqrt(max(lam, 0.0))

    def reset_counters(self) -> None:
        self.counters.zero_()
        self.wrench.zero_()

    def step(self, state_in: State, state_out: State, control: Control, dt: float,
             alpha: float = 1.0) -> None:
        """One substep of ``dt`` [s] from ``state_in`` to ``state_out``; the tool capsule is
        blended at ``alpha`` between its frame start and end."""
        m = self.model
        if m.count == 0:
            return
        d = m.device
        self._elastic_forces(state_in, state_out, dt)
        wp.launch(integrate_phyxels, dim=m.count,
                  inputs=[state_in.x, state_in.v, m.mass, m.fixed, self.own_force,
                          self.pair_force, m.rev_base, m.rev_degree, m.edge_stride,
                          m.rev_edge, self.gravity,
                          self.damping, dt, SPEED_LIMIT_SPACINGS * m.spacing / dt,
                          control.tool, alpha],
                  outputs=[state_out.x, state_out.v, self.wrench, self.counters], device=d)
        self.pieces.project(state_out, dt)

    def _elastic_forces(self, state_in: State, state_out: State, dt: float) -> None:
        """The elastic forces of ``state_in`` into ``own_force``/``pair_force`` (and its
        plastic flow over ``dt`` [s] into ``state_out``)."""
        m = self.model
        yld, creep, cap = m.plastic_numbers
        wp.launch(compute_phyxel_forces, dim=m.count,
                  inputs=[m.rest, state_in.x, m.edge_base, m.degree, m.edge_stride, m.neighbours,
                          m.d, m.d_sum, m.c, m.c_moment, m.c_sum, m.elastic_volume,
                          m.lam_stvk, m.mu, m.kv, m.ks, yld, creep, cap, dt, state_in.plastic],
                  outputs=[state_out.plastic, self.own_force, self.pair_force, self.counters],
                  device=m.device)

    def gradients(self, state: State, out: wp.array | None = None) -> wp.array:
        """Displacement gradients D_i [-] (N,) mat33 of ``state``."""
        m = self.model
        out = wp.zeros(m.count, dtype=wp.mat33, device=m.device) if out is None else out
        if m.count:
            wp.launch(compute_displacement_gradients, dim=m.count,
                      inputs=[m.rest, state.x, m.edge_base, m.degree, m.edge_stride,
                              m.neighbours, m.d], outputs=[out],
                      device=m.device)
        return out

    def energy(self, state: State) -> dict[str, float]:
        """Kinetic, elastic (strain) and gravitational potential energy [J] of ``state``
        (potential relative to the rest positions)."""
        m = self.model
        e = wp.zeros(m.count, dtype=float, device=m.device)
        if m.count:
            wp.launch(compute_strain_energy, dim=m.count,
                      inputs=[m.rest, state.x, m.edge_base, m.degree, m.edge_stride,
                              m.neighbours, m.d, m.c, m.elastic_volume,
                              m.lam_stvk, m.mu, m.kv, m.ks],
                      outputs=[e], device=m.device)
        mass = m.mass.numpy().astype(np.float64)
        v = state.v.numpy().astype(np.float64)
        u = state.x.numpy().astype(np.float64) - m.rest.numpy()
        g = np.array(self.gravity, np.float64)
        return {"kinetic": float(0.5 * (mass * (v * v).sum(axis=1)).sum()),
                "elastic": float(e.numpy().astype(np.float64).sum()),
                "potential": float(-(mass * (u @ g)).sum())}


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
    record: a frame copies the pose in and 88 bytes out.
    """

    def __init__(self, solver: Solver, max_substeps: int = MAX_SUBSTEPS,
                 use_graphs: bool = True):
        self.solver = solver
        self.max_substeps = int(max_substeps)
        self.use_graphs = use_graphs
        self.state = solver.model.state()
        self._spare = solver.model.state()
        self._fastest = wp.zeros(1, dtype=float, device=solver.model.device)
        self._record = wp.zeros(11, dtype=wp.float64, device=solver.model.device)
        self._graphs: dict[tuple[int, float, float, int], object] = {}
        #: where a CUDA device replays a frame's graph (``streams``; None: where Warp launches)
        self._detached = detached_stream(solver.model.device)
        self._seen: set[tuple[int, float, float, int]] = set()

    def reset(self) -> None:
        """Back to rest, zero velocity and plastic strain."""
        self.state.assign(self.solver.model.state())

    def frame(self, control: Control, frame_dt: float,
              meanwhile: Callable[[], None] | None = None) -> SubstepStats:
        """Advances one frame of ``frame_dt`` [s] and returns what happened.

        ``meanwhile``, when given, runs on the host once the frame's work is queued and
        before its record is read back. On CUDA a captured frame replays on a stream of its
        own (``detached_stream``), so that the kernels and read-backs of ``meanwhile`` do
        not wait for it: they overlap the device's frame. It must not touch what the frame
        reads or writes."""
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
        detached = self._detached if graph is not None else None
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
        record = self._record.numpy()
        sim_time = n * dt
        return SubstepStats(n, dt, sim_time / frame_dt, int(record[0]), int(record[1]),
                            int(record[2]), record[4:7] / sim_time, record[7:10] / sim_time,
                            float(record[10]), int(record[3]))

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
            solver.step(a, b, control, dt, (k + 1) / n)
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
