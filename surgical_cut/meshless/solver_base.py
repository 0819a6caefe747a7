"""What the meshless integrators share (``SolverBase``): the body and its loads, the elastic
forces, what a step counts and the tool's impulse, the rigid pieces; each integrator's
``step`` is its own (``explicit.solver.Solver``, ``implicit.solver.ImplicitSolver``)."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
import warp as wp

from .control import Control
from .elasticity import compute_phyxel_forces, compute_strain_energy
from .mls import displacement_gradients
from .model import Model, State
from .pieces import Pieces

__all__ = ["SolverBase"]


class SolverBase(ABC):
    """A meshless integrator: ``step(state_in, state_out, control, dt)`` advances the body
    by ``dt`` under the tool's ``control``, with gravity, mass-proportional damping [1/s], the
    fixed phyxels, tool contact and the rigid motion of small cut-off ``pieces``
    (``Pieces.update`` after a cut changes the bonds).

    Device arrays that the steps fill: ``own_force`` (N,) and ``pair_force`` (S,) vec3 [N],
    each phyxel's elastic force on itself and on each neighbour of its row
    (``compute_phyxel_forces``); ``counters`` (4,) int32, [inverted phyxels, clamped speeds,
    contacts, CG iterations (implicit)] summed since ``reset_counters``; ``wrench`` (2,) vec3,
    the tissue-on-tool impulse since ``reset_counters``: (force [N s], torque [N m s]).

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
        self.counters = wp.zeros(4, dtype=wp.int32, device=d)
        self.wrench = wp.zeros(2, dtype=wp.vec3, device=d)
        self.pieces = Pieces(model)

    @property
    @abstractmethod
    def stable_dt(self) -> float:
        """Longest step [s] the integrator takes (the ``Substepper`` splits a frame into
        steps of at most this)."""

    @abstractmethod
    def refresh(self) -> float:
        """After the model's rows changed (a cut): whatever the integrator derives from them
        is brought up to date. Returns the new ``stable_dt`` [s]."""

    @abstractmethod
    def step(self, state_in: State, state_out: State, control: Control, dt: float) -> None:
        """One step of ``dt`` [s] from ``state_in`` to ``state_out``; the tool's capsule is
        blended at ``control.fraction`` between its frame start and end."""

    def contact_response(self) -> tuple[np.ndarray, float] | None:
        """The direction the tissue pushes the tool after the last step (unit, 0: none) and
        its stiffness [N/m] along it; None for an integrator without a system to probe (the
        explicit one: a haptic loop then holds the frame's force between frames). The
        implicit solver probes its system (``ImplicitSolver.contact_response``)."""
        return None

    def reset_counters(self) -> None:
        """Zeroes ``counters`` and ``wrench``."""
        self.counters.zero_()
        self.wrench.zero_()

    def gradients(self, state: State, out: wp.array | None = None) -> wp.array:
        """Displacement gradients D_i [-] (N,) mat33 of ``state`` (into ``out`` when given)."""
        m = self.model
        out = wp.zeros(m.count, dtype=wp.mat33, device=m.device) if out is None else out
        displacement_gradients(m, state.x, out)
        return out

    def energy(self, state: State) -> dict[str, float]:
        """Kinetic, elastic (strain) and gravitational potential energy [J] of ``state``
        (potential relative to the rest positions)."""
        m = self.model
        e = wp.zeros(m.count, dtype=float, device=m.device)
        if m.count:
            wp.launch(compute_strain_energy, dim=m.count,
                      inputs=[m.rest, state.x, m.edge_base, m.degree, m.edge_stride,
                              m.neighbours, m.d, m.hd, m.ho, m.c, m.elastic_volume,
                              m.lam_stvk, m.mu, m.kv, m.ks],
                      outputs=[e], device=m.device)
        mass = m.mass.numpy().astype(np.float64)
        v = state.v.numpy().astype(np.float64)
        u = state.x.numpy().astype(np.float64) - m.rest.numpy()
        g = np.array(self.gravity, np.float64)
        return {"kinetic": float(0.5 * (mass * (v * v).sum(axis=1)).sum()),
                "elastic": float(e.numpy().astype(np.float64).sum()),
                "potential": float(-(mass * (u @ g)).sum())}

    def _elastic_forces(self, state_in: State, state_out: State, dt: float) -> None:
        """The elastic forces of ``state_in`` into ``own_force``/``pair_force`` (and its
        plastic flow over ``dt`` [s] into ``state_out``)."""
        m = self.model
        yld, creep, cap = m.plastic_numbers
        wp.launch(compute_phyxel_forces, dim=m.count,
                  inputs=[m.rest, state_in.x, m.edge_base, m.degree, m.edge_stride, m.neighbours,
                          m.d, m.d_sum, m.hd, m.hd_sum, m.ho, m.ho_sum, m.c, m.c_moment,
                          m.c_sum, m.elastic_volume,
                          m.lam_stvk, m.mu, m.kv, m.ks, yld, creep, cap, dt, state_in.plastic],
                  outputs=[state_out.plastic, self.own_force, self.pair_force, self.counters],
                  device=m.device)
