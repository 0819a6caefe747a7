"""Implicit meshless solver: backward Euler, linearised at each step's start (one Newton
step) and solved matrix-free by conjugate gradients on the device.

The explicit solver's substep shrinks with the spacing and the P-wave speed (65 a frame for
the default scene, 364 for a 100k-phyxel block); this one takes a frame-sized step,

    (M (1 + c dt) + dt^2 K) dv = dt (f(x) + M g - c M v) - dt^2 K v,
    v' = v + dv,  x' = x + dt v',

``K`` the Gauss-Newton tangent stiffness at x (``compute_phyxel_tangents``: positive
semi-definite, so that CG applies), applied as a kernel and never assembled. It is stable
at any step for the linearised body and damps what the step does not resolve: frequencies
above 1 / dt lose their energy in a few steps (implicit Euler's numerical damping), which
the explicit solver keeps. The static state is the same (its right-hand side is the exact
force).

CG (Jacobi-preconditioned) keeps its scalars on the device and stops when r.z falls to
``CG_TOLERANCE``^2 of its start or ``CG_FLOOR``^2 of the gravity step's, whichever is
larger, or after ``CG_ITERATIONS``. Captured in a graph, the loop is a conditional node: a
frame is still one graph with no copy. (Warp's ``warp.optim.linear.cg`` does the same on
CUDA, but its tiled dot products take milliseconds each on the CPU.)
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from .kernels import (CG_PAP, CG_RZ, CG_RZ_NEW, accumulate_dot, advance_implicit_phyxels,
                      apply_implicit_matrix, apply_phyxel_stiffness, close_conjugate_gradients,
                      compute_implicit_diagonal, compute_implicit_rhs, compute_phyxel_tangents,
                      limit_conjugate_gradients, predict_tool_contact,
                      start_conjugate_gradients, step_conjugate_gradients,
                      turn_conjugate_gradients)
from .model import Model, State
from .solver import Control, Solver

__all__ = ["ImplicitSolver", "IMPLICIT_STEP", "CG_TOLERANCE", "CG_FLOOR", "CG_ITERATIONS",
           "IMPLICIT_SPEED_LIMIT", "CONTACT_MARGIN_SPACINGS"]

#: Longest step [s]: one a frame at 60 Hz.
IMPLICIT_STEP = 1.0 / 60.0
#: CG stops when the residual's energy norm is this fraction of the right-hand side's,
CG_TOLERANCE = 1e-3
#: or this fraction of the gravity step's (M g dt, in the same norm), whichever is larger
#: (the floor is what stops every solve of the default scene, cutting or not): near rest a
#: looser floor lets errors pile up into a slow sway of the body. Over 300 frames of the
#: default block at rest its lowest point swayed 36 um at 1e-3, 3.5 um at 3e-4, 7 um at
#: 1e-4 and 0.5 um at 1e-5 (of a 180 um sag); while the blade cuts, 3e-4 takes a median of
#: 16-18 iterations a frame where 1e-4 takes 30...
CG_FLOOR = 3e-4
#: ...or after this many iterations: a guard that a frame should not reach. Jacobi-
#: preconditioned CG resolves the stiff, fast modes first and the slow ones last, so a
#: solve cut short holds the body's slow bending back and it sways instead of settling
#: (seen with a cap of 100: the cantilever's tip swung between 1.8 and 3.5 mm about its
#: 2.3 mm sag). The count grows with the step times the highest frequency.
CG_ITERATIONS = 1000
#: No phyxel moves faster than this [m/s] (beyond: clamped, counted): a guard against a
#: runaway, not a stability limit (backward Euler has none). Tissue under a surgeon's tool
#: moves at cm/s; a piece cut loose reaches 5 m/s only after falling 1.3 m, long after it
#: is parked.
IMPLICIT_SPEED_LIMIT = 5.0
#: A phyxel that pressed on the tool stays held on its surface while it would end the step
#: within this many spacings of it (and keeps pressing): the tool may draw back a little
#: without the tissue letting go in a jitter.
CONTACT_MARGIN_SPACINGS = 0.25
#: Uncaptured, the host reads whether CG is done every this many iterations.
CHECK_EVERY = 4
#: Entries each thread sums in a dot product.
DOT_CHUNK = 64


class ImplicitSolver(Solver):
    """Backward Euler with the forces, contact, fixed phyxels and rigid pieces of
    :class:`Solver`; ``step(state_in, state_out, control, dt)`` is one step of up to
    ``max_step`` [s].

    Args:
        model: the body.
        gravity: [m/s^2] (3,).
        damping: [1/s].
        max_step: the longest step [s]; the ``Substepper`` splits a frame into steps of at
            most this.
        tolerance, floor, max_iterations: where CG stops (``CG_TOLERANCE``, ``CG_FLOOR``,
            ``CG_ITERATIONS``).
    """

    def __init__(self, model: Model, gravity, damping: float,
                 max_step: float = IMPLICIT_STEP, tolerance: float = CG_TOLERANCE,
                 floor: float = CG_FLOOR, max_iterations: int = CG_ITERATIONS):
        super().__init__(model, gravity, damping)
        if not (math.isfinite(max_step) and max_step > 0):
            raise ValueError(f"max_step must be a positive number of seconds, got {max_step!r}")
        if not (0 < tolerance < 1 and 0 < floor < 1 and max_iterations >= 1):
            raise ValueError(f"CG needs 0 < tolerance, floor < 1 and max_iterations >= 1, got "
                             f"{tolerance!r}, {floor!r}, {max_iterations!r}")
        self.max_step = float(max_step)
        self.tolerance, self.floor = float(tolerance), float(floor)
        self.max_iterations = int(max_iterations)
        d = model.device
        n = max(model.count, 1)
        self._deformation = wp.zeros(n, dtype=wp.mat33, device=d)
        self._stress = wp.zeros(n, dtype=wp.mat33, device=d)
        self._cofactor = wp.zeros(n, dtype=wp.mat33, device=d)
        self._own_dk = wp.zeros(n, dtype=wp.vec3, device=d)
        self._pair_dk = wp.zeros(max(model.edge_slots, 1), dtype=wp.vec3, device=d)
        self._rhs = wp.zeros(n, dtype=wp.vec3, device=d)
        self._dv = wp.zeros(n, dtype=wp.vec3, device=d)
        self._r = wp.zeros(n, dtype=wp.vec3, device=d)
        self._z = wp.zeros(n, dtype=wp.vec3, device=d)
        self._p = wp.zeros(n, dtype=wp.vec3, device=d)
        self._ap = wp.zeros(n, dtype=wp.vec3, device=d)
        self._normal = wp.zeros(n, dtype=wp.vec3, device=d)
        self._reaction = wp.zeros(n, dtype=wp.vec3, device=d)
        self._inverse = wp.ones(n, dtype=float, device=d)
        self._scalars = wp.zeros(4, dtype=wp.float64, device=d)
        self._count = wp.zeros(1, dtype=wp.int32, device=d)
        self._going = wp.zeros(1, dtype=wp.int32, device=d)
        self._dt = 0.0  # the step the CG iterations stand for
        #: P-wave modulus [Pa], for the preconditioner's estimate of K's diagonal
        self._modulus = model.lam_stvk + model.kv + 2.0 * model.mu
        #: sum m |g|^2 [kg m^2/s^4]: the gravity step's r.z is this times dt^2
        g = np.array(self.gravity, np.float64)
        self._gravity_scale = float(model.mass.numpy().astype(np.float64).sum() * (g @ g))

    @property
    def stable_dt(self) -> float:
        """The longest step [s] (``max_step``): backward Euler has no stability limit."""
        return self.max_step

    def refresh(self) -> float:
        """Nothing to remeasure after a cut: returns ``stable_dt`` [s]."""
        return self.max_step

    def step(self, state_in: State, state_out: State, control: Control, dt: float,
             alpha: float = 1.0) -> None:
        """One backward-Euler step of ``dt`` [s] from ``state_in`` to ``state_out``; the
        tool capsule is blended at ``alpha`` between its frame start and end."""
        m = self.model
        if m.count == 0:
            return
        d = m.device
        self._dt = float(dt)
        self._elastic_forces(state_in, state_out, dt)
        self._tangents(state_in.x, state_out.plastic)
        self._stiffness(state_in.v)
        wp.launch(compute_implicit_rhs, dim=m.count,
                  inputs=[state_in.v, m.mass, m.fixed, self.own_force, self.pair_force,
                          self._own_dk, self._pair_dk, m.rev_base, m.rev_degree, m.edge_stride,
                          m.rev_edge, self.gravity, self.damping, dt],
                  outputs=[self._rhs], device=d)
        wp.launch(compute_implicit_diagonal, dim=m.count,
                  inputs=[m.d, m.d_sum, m.mass, m.fixed, m.rev_base, m.rev_degree,
                          m.edge_stride, m.rev_edge, m.slot_owner, m.elastic_volume,
                          self._modulus, 1.0 + self.damping * dt, dt * dt],
                  outputs=[self._inverse], device=d)
        wp.launch(predict_tool_contact, dim=m.count,
                  inputs=[state_in.x, state_in.v, state_in.pressing, m.fixed, dt, control.tool,
                          alpha, CONTACT_MARGIN_SPACINGS * m.spacing],
                  outputs=[self._normal, self._dv], device=d)
        self._solve()
        wp.launch(advance_implicit_phyxels, dim=m.count,
                  inputs=[state_in.x, state_in.v, self._dv, self._normal, self._reaction,
                          m.mass, m.fixed, dt,
                          IMPLICIT_SPEED_LIMIT, control.tool, alpha],
                  outputs=[state_out.x, state_out.v, state_out.pressing, self.wrench,
                           self.counters], device=d)
        self.pieces.project(state_out, dt)

    def stiffness_action(self, p: np.ndarray, state: State) -> np.ndarray:
        """K p [N] (N, 3) for displacements ``p`` [m] (N, 3) about ``state``: the tangent
        stiffness the step uses (rows of fixed phyxels: p itself; for tests and benches,
        copies both ways)."""
        m = self.model
        self._tangents(state.x, state.plastic)
        p = wp.array(np.asarray(p, np.float32), dtype=wp.vec3, device=m.device)
        self._stiffness(p)
        out = wp.zeros(m.count, dtype=wp.vec3, device=m.device)
        wp.launch(apply_implicit_matrix, dim=m.count,
                  inputs=[p, m.mass, m.fixed, self._own_dk, self._pair_dk, m.rev_base,
                          m.rev_degree, m.edge_stride, m.rev_edge, 0.0, 1.0],
                  outputs=[out], device=m.device)
        return out.numpy().astype(np.float64)

    def _tangents(self, x: wp.array, plastic: wp.array) -> None:
        """The frozen F, S+ and cof F of positions ``x`` (``compute_phyxel_tangents``)."""
        m = self.model
        wp.launch(compute_phyxel_tangents, dim=m.count,
                  inputs=[m.rest, x, m.edge_base, m.degree, m.edge_stride, m.neighbours, m.d,
                          plastic, m.lam_stvk, m.mu],
                  outputs=[self._deformation, self._stress, self._cofactor], device=m.device)

    def _stiffness(self, p: wp.array) -> None:
        """-K p in the force layout (own, pair) into ``_own_dk``/``_pair_dk``."""
        m = self.model
        wp.launch(apply_phyxel_stiffness, dim=m.count,
                  inputs=[m.rest, p, m.edge_base, m.degree, m.edge_stride, m.neighbours, m.d,
                          m.d_sum, m.c, m.c_moment, m.c_sum, m.elastic_volume, m.lam_stvk,
                          m.mu, m.kv, m.ks, self._deformation, self._stress, self._cofactor],
                  outputs=[self._own_dk, self._pair_dk], device=m.device)

    def _solve(self) -> None:
        """Jacobi-preconditioned, contact-filtered CG for ``_dv`` from ``_rhs``, starting
        from the prescribed contact motion in ``_dv``."""
        m = self.model
        d = m.device
        self._apply_matrix(self._dv, self._ap)
        wp.launch(start_conjugate_gradients, dim=m.count,
                  inputs=[self._rhs, self._ap, self._normal, self._inverse],
                  outputs=[self._r, self._reaction, self._z, self._p], device=d)
        self._scalars.zero_()
        self._dot(self._r, self._z, CG_RZ)
        wp.launch(limit_conjugate_gradients, dim=1,
                  inputs=[self._scalars, self.tolerance ** 2,
                          self.floor ** 2 * self._gravity_scale * self._dt ** 2],
                  outputs=[self._count, self._going], device=d)
        device = wp.get_device(d)
        if device.is_capturing:
            wp.capture_while(self._going, self._iterate)
            return
        for k in range(self.max_iterations):
            self._iterate()
            if k % CHECK_EVERY == CHECK_EVERY - 1 and not self._going.numpy()[0]:
                break

    def _iterate(self) -> None:
        """One CG iteration (nothing changes once CG is done)."""
        m = self.model
        d = m.device
        self._apply_matrix(self._p, self._ap)
        self._dot(self._p, self._ap, CG_PAP)
        wp.launch(step_conjugate_gradients, dim=m.count,
                  inputs=[self._scalars, self._going, self._inverse, self._normal, self._p,
                          self._ap],
                  outputs=[self._dv, self._r, self._reaction, self._z], device=d)
        self._dot(self._r, self._z, CG_RZ_NEW)
        wp.launch(turn_conjugate_gradients, dim=m.count,
                  inputs=[self._scalars, self._going, self._z], outputs=[self._p], device=d)
        wp.launch(close_conjugate_gradients, dim=1, inputs=[self._scalars, self.max_iterations],
                  outputs=[self._count, self._going, self.counters], device=d)

    def _dot(self, a: wp.array, b: wp.array, slot: int) -> None:
        n = self.model.count
        threads = max(1, -(-n // DOT_CHUNK))
        wp.launch(accumulate_dot, dim=threads, inputs=[a, b, n, threads],
                  outputs=[self._scalars, slot], device=self.model.device)

    def _apply_matrix(self, x: wp.array, out: wp.array) -> None:
        """out = A x, A = M (1 + c dt) + dt^2 K [kg]."""
        m = self.model
        self._stiffness(x)
        wp.launch(apply_implicit_matrix, dim=m.count,
                  inputs=[x, m.mass, m.fixed, self._own_dk, self._pair_dk, m.rev_base,
                          m.rev_degree, m.edge_stride, m.rev_edge,
                          1.0 + self.damping * self._dt, self._dt * self._dt],
                  outputs=[out], device=m.device)
