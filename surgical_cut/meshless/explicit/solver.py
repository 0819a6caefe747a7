"""Explicit meshless solver: ``Solver.step(state_in, state_out, control, dt)`` is one
symplectic-Euler substep (kernels in ``kernels.py``).

Stability rule: symplectic Euler is stable for ``dt < 2 / omega_max``, omega_max the highest
angular frequency of the linearised body; the solver measures it (power iteration at rest)
and takes ``dt <= SAFETY * 2 / omega_max``. On a lattice omega_max is about a few
``c / spacing``, ``c = sqrt((lam + 2 mu) / rho)`` the P-wave speed, so substeps scale with the
wave speed and the spacing (``test_meshless_solver.py`` pins the rule at nu = 0.45, 0.49 and
for a stiff material).
A frame of ``frame_dt`` takes ``ceil(frame_dt / stable_dt)`` substeps; where that exceeds
``max_substeps`` the frame advances only ``max_substeps * stable_dt`` of simulated time
(slow motion, reported as ``time_scale < 1``) instead of taking an unstable step
(``substepper.Substepper``).
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from ..control import Control
from ..model import Model, State
from ..solver_base import SolverBase
from .kernels import compute_row_spread, compute_stiffness_bound, integrate_phyxels

__all__ = ["Solver", "SAFETY", "SPEED_LIMIT_SPACINGS"]

#: Fraction of the explicit limit 2 / omega_max that a substep may take (margin for the
#: stiffening of large deformations and the rounding of the power iteration).
SAFETY = 0.7
#: A phyxel may move at most this many spacings in a substep (beyond: clamped, counted).
SPEED_LIMIT_SPACINGS = 0.5


class Solver(SolverBase):
    """Symplectic Euler with Müller 2004 MLS forces, gravity, mass-proportional damping
    [1/s], the fixed phyxels, tool contact and the rigid motion of small cut-off ``pieces``
    (``Pieces.update`` after a cut changes the bonds); its substep is at the stability
    limit (the module docstring).

    Args:
        model: the body.
        gravity: [m/s^2] (3,).
        damping: [1/s].
    """

    def __init__(self, model: Model, gravity, damping: float):
        super().__init__(model, gravity, damping)
        self._stable_dt: float | None = None

    @property
    def stable_dt(self) -> float:
        """Largest substep [s] the stability rule allows: SAFETY * 2 / omega_max, omega_max
        measured at rest and raised with the stiffness bound after cuts (``refresh``)."""
        if self._stable_dt is None:
            omega = self.max_frequency()
            self._rest_dt = SAFETY * 2.0 / omega if omega > 0 else math.inf
            self._rest_rows = self.row_bounds()
            self._stable_dt = self._rest_dt
        return self._stable_dt

    def refresh(self) -> float:
        """After the model's rows changed (a cut): the substep shrinks by the square root of
        the largest growth of a row's Gershgorin stiffness bound over its own at rest, never
        grows past the rest one. Row by row, not the body's largest bound: a cut stiffens
        the one-sided fits beside it, and the body's highest frequency rises with them
        while the largest bound, which may sit where the cut never came (a clamped corner),
        barely moves (docs/design.md). Returns the new ``stable_dt`` [s]."""
        _ = self.stable_dt  # measures the rest values first, if not yet done
        rows, rest = self.row_bounds(), self._rest_rows
        held = rest > 0.0  # fixed rows (the clamps, pieces parked since) bound nothing
        growth = float((rows[held] / rest[held]).max(initial=1.0))
        self._stable_dt = self._rest_dt / math.sqrt(max(growth, 1.0))
        return self._stable_dt

    def stiffness_bound(self) -> float:
        """Largest Gershgorin bound of the rows of M^-1 K per unit modulus (a ratio only)."""
        return float(self.row_bounds().max(initial=0.0))

    def row_bounds(self) -> np.ndarray:
        """Gershgorin bound of each phyxel's row of M^-1 K per unit modulus (N,) (0 for
        fixed phyxels), on the host."""
        m = self.model
        if m.count == 0:
            return np.zeros(0)
        spread = wp.zeros(m.count, dtype=float, device=m.device)
        bound = wp.zeros(m.count, dtype=float, device=m.device)
        wp.launch(compute_row_spread, dim=m.count,
                  inputs=[m.edge_base, m.degree, m.edge_stride, m.d, m.d_sum, m.hd, m.hd_sum,
                          m.ho, m.ho_sum, m.elastic_volume],
                  outputs=[spread], device=m.device)
        wp.launch(compute_stiffness_bound, dim=m.count,
                  inputs=[m.d, m.d_sum, m.hd, m.hd_sum, m.ho, m.ho_sum, m.mass, m.fixed,
                          m.rev_base, m.rev_degree,
                          m.edge_stride, m.rev_edge, m.slot_owner, spread, m.elastic_volume],
                  outputs=[bound], device=m.device)
        return bound.numpy()[:m.count].astype(np.float64)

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

    def step(self, state_in: State, state_out: State, control: Control, dt: float) -> None:
        """One substep of ``dt`` [s] from ``state_in`` to ``state_out``; the tool capsule is
        blended at ``control.fraction`` between its frame start and end."""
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
                          control.tool, control.fraction],
                  outputs=[state_out.x, state_out.v, self.wrench, self.counters], device=d)
        self.pieces.project(state_out, dt)
