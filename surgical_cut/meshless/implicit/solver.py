"""Implicit meshless solver: backward Euler, linearised at each step's start (one Newton
step) and solved matrix-free by conjugate gradients on the device (``cg.py``).

The explicit solver's substep shrinks with the spacing and the P-wave speed (65 a frame for
the default scene, 364 for a 100k-phyxel block); this one takes a frame-sized step,

    (M (1 + c dt) + dt^2 K) dv = dt (f(x) + M g - c M v) - dt^2 K v,
    v' = v + dv,  x' = x + dt v',

``K`` the Gauss-Newton tangent stiffness at x (``compute_phyxel_tangents``: positive
semi-definite, so that CG applies), applied as a kernel and never assembled (``kernels.py``).
It is stable at any step for the linearised body and damps what the step does not resolve:
frequencies above 1 / dt lose their energy in a few steps (implicit Euler's numerical
damping), which the explicit solver keeps. The static state is the same (its right-hand side
is the exact force).

The preconditioner is two-level and additive: block-Jacobi (the inverses of A's exact
3 x 3 diagonal blocks, ``compute_implicit_block_inverse``) plus a coarse correction
P A_c^-1 P^T r (``coarse.py``), P the rigid translations of aggregates, cubes of
``COARSE_SIDES`` phyxel spacings (the fixed phyxels left out), and A_c = P^T A P, probed
from A at the first step of each step length (a product with A per colour of aggregates and
axis) and kept (``bench/convergence/cg_preconditioners.py``: an operator of the first frame
does as well as a fresh one after 85 frames of cutting). Jacobi resolves the stiff, local
modes and leaves the slow, global ones, which the coarse space takes: in the frames after
the blade crosses a row of phyxels, where CG works hardest, the coarse space about halves
the iterations of Jacobi alone. The Jacobi part inverts A's exact diagonal blocks rather
than an isotropic estimate of its diagonal (such as modulus sum |d|^2): the blocks take CG
to its tolerance in fewer iterations and leave each step nearer its system's solution.
Bodies of fewer than ``COARSE_MIN`` or more than ``COARSE_MAX`` aggregates (about 50k
phyxels on a CPU, 225k on a GPU) use Jacobi alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import warp as wp

from ..control import Control
from ..launch import REDUCE_BLOCK, device_lanes, launch_over_blocks
from ..model import Model, State
from ..solver_base import SolverBase
from .cg import CG_FLOOR, CG_ITERATIONS, CG_PAP, CG_TOLERANCE, ConjugateGradients
from .coarse import CoarseSpace
from .kernels import (advance_implicit_phyxels, apply_implicit_matrix, apply_phyxel_stiffness,
                      compute_implicit_block_inverse, compute_implicit_rhs,
                      compute_phyxel_tangents, predict_tool_contact, prescribe_contact_probe,
                      sum_lanes, sum_vectors)

__all__ = ["ImplicitSolver", "SolveRecord", "IMPLICIT_STEP", "IMPLICIT_SPEED_LIMIT",
           "CONTACT_MARGIN_SPACINGS", "PRODUCT_LANES", "PROBE_DISPLACEMENT",
           "PROBE_ITERATIONS"]

#: Longest step [s]: one a frame at 60 Hz.
IMPLICIT_STEP = 1.0 / 60.0
#: No phyxel moves faster than this [m/s] (beyond: clamped, counted): a guard against a
#: runaway, not a stability limit (backward Euler has none). Tissue under a surgeon's tool
#: moves at cm/s; a piece cut loose reaches 5 m/s only after falling 1.3 m, long after it
#: is parked.
IMPLICIT_SPEED_LIMIT = 5.0
#: A phyxel that pressed on the tool stays held on its surface while it would end the step
#: within this many spacings of it (and keeps pressing): the tool may draw back a little
#: without the tissue letting go in a jitter.
CONTACT_MARGIN_SPACINGS = 0.25
#: The tool's displacement [m] that ``contact_response`` probes with (the probe is linear:
#: a size near a frame's motion keeps CG's numbers in the range of a step's).
PROBE_DISPLACEMENT = 1e-4
#: CG iterations of ``contact_response``'s probe.
PROBE_ITERATIONS = 3
#: Threads a phyxel in the gather of A x (``apply_implicit_matrix``), by device: a GPU's
#: threads are few at 100k phyxels, and a phyxel's 32 reverse slots are a long chain of
#: reads for one; a CPU runs one thread anyway.
PRODUCT_LANES = {"cpu": 1, "cuda": 4}


@dataclass(frozen=True)
class SolveRecord:
    """One step's linear system A dv = b and what CG made of it, on the host (copies, for
    benches: ``ImplicitSolver.on_solve``). (N, 3) float32: ``rhs`` b [N s], ``start`` the dv
    [m/s] CG started from (the prescribed contact motion, 0 elsewhere), ``dv`` its solution
    [m/s], ``normal`` the contact normals (unit, or 0: free); ``block_inverse`` (N, 3, 3)
    float32 [1/kg], the block-Jacobi preconditioner; ``iterations`` CG took; ``dt`` [s] the
    step (A is the solver's until its next step: ``ImplicitSolver.matrix_action``)."""

    rhs: np.ndarray
    start: np.ndarray
    dv: np.ndarray
    normal: np.ndarray
    block_inverse: np.ndarray
    iterations: int
    dt: float


class ImplicitSolver(SolverBase):
    """Backward Euler with the forces, contact, fixed phyxels and rigid pieces of
    :class:`SolverBase`; ``step(state_in, state_out, control, dt)`` is one step of up to
    ``max_step`` [s].

    ``on_solve``: None, or a callable that each step launched one by one (not captured in a
    graph: ``Substepper.use_graphs`` off) calls with the ``SolveRecord`` of its solve, right
    after CG (a documented bench hook; it copies the system to the host).

    Args:
        model: the body.
        gravity: [m/s^2] (3,).
        damping: [1/s].
        max_step: the longest step [s]; the ``Substepper`` splits a frame into steps of at
            most this.
        tolerance, floor, max_iterations: where CG stops (``CG_TOLERANCE``, ``CG_FLOOR``,
            ``CG_ITERATIONS``).
        coarse: the coarse space of the preconditioner (False: Jacobi alone, for
            comparisons).
        lanes: threads a phyxel in the gather of A x (None: ``PRODUCT_LANES`` of the
            device).
    """

    def __init__(self, model: Model, gravity, damping: float,
                 max_step: float = IMPLICIT_STEP, tolerance: float = CG_TOLERANCE,
                 floor: float = CG_FLOOR, max_iterations: int = CG_ITERATIONS,
                 coarse: bool = True, lanes: int | None = None):
        super().__init__(model, gravity, damping)
        if not (math.isfinite(max_step) and max_step > 0):
            raise ValueError(f"max_step must be a positive number of seconds, got {max_step!r}")
        if not (0 < tolerance < 1 and 0 < floor < 1 and max_iterations >= 1):
            raise ValueError(f"CG needs 0 < tolerance, floor < 1 and max_iterations >= 1, got "
                             f"{tolerance!r}, {floor!r}, {max_iterations!r}")
        self.max_step = float(max_step)
        self.tolerance, self.floor = float(tolerance), float(floor)
        self.max_iterations = int(max_iterations)
        self.on_solve: Callable[[SolveRecord], None] | None = None
        d = model.device
        n = max(model.count, 1)
        self.lanes = device_lanes(PRODUCT_LANES, d, lanes)
        self._padded = -(-n // REDUCE_BLOCK) * REDUCE_BLOCK
        self._deformation = wp.zeros(n, dtype=wp.mat33, device=d)
        self._stress = wp.zeros(n, dtype=wp.mat33, device=d)
        self._cofactor = wp.zeros(n, dtype=wp.mat33, device=d)
        self._own_dk = wp.zeros(n, dtype=wp.vec3, device=d)
        self._stress_dk = wp.zeros(n, dtype=wp.mat33, device=d)
        self._gradient_dk = wp.zeros(n, dtype=wp.mat33, device=d)
        self._cell_d_dk = wp.zeros(n, dtype=wp.mat33, device=d)
        self._cell_o_dk = wp.zeros(n, dtype=wp.mat33, device=d)
        self._ap = wp.zeros(self.lanes * self._padded, dtype=wp.vec3, device=d)  # in lanes
        self._product = self._ap if self.lanes == 1 else wp.zeros(n, dtype=wp.vec3, device=d)
        self._cg = ConjugateGradients(model.count, d, self.lanes, self._padded)
        self._coarse = CoarseSpace(model, coarse)
        self._dt = 0.0  # the step the matrix stands for
        self._probe_total = wp.zeros(1, dtype=wp.vec3, device=d)  # contact_response's sums
        self._probe_counters = wp.zeros(4, dtype=wp.int32, device=d)  # counted nowhere
        #: sum m |g|^2 [kg m^2/s^4]: the gravity step's r.z is this times dt^2
        g = np.array(self.gravity, np.float64)
        self._gravity_scale = float(model.mass.numpy().astype(np.float64).sum() * (g @ g))

    @property
    def stable_dt(self) -> float:
        """The longest step [s] (``max_step``): backward Euler has no stability limit."""
        return self.max_step

    @property
    def coarse_size(self) -> int:
        """Unknowns of the preconditioner's coarse space (0: Jacobi alone)."""
        return self._coarse.size

    @property
    def coarse_side(self) -> int:
        """Phyxel spacings along a side of the coarse space's aggregates (``COARSE_SIDES``)."""
        return self._coarse.side

    @property
    def stop_floor(self) -> float:
        """The r.z [J] at which CG stops whatever r.z it started from: ``floor``^2 of the
        gravity step's (M g dt) r.z, for the step set up last (a step or ``linearise``)."""
        return self.floor ** 2 * self._gravity_scale * self._dt ** 2

    def refresh(self) -> float:
        """Nothing to remeasure after a cut: returns ``stable_dt`` [s]."""
        return self.max_step

    def step(self, state_in: State, state_out: State, control: Control, dt: float) -> None:
        """One backward-Euler step of ``dt`` [s] from ``state_in`` to ``state_out``; the
        tool capsule is blended at ``control.fraction`` between its frame start and end."""
        m = self.model
        if m.count == 0:
            return
        d = m.device
        cg = self._cg
        self._dt = float(dt)
        self._elastic_forces(state_in, state_out, dt)
        self._tangents(state_in.x, state_out.plastic)
        capturing = wp.get_device(d).is_capturing
        if self._coarse.size and self._coarse.step != self._dt and not capturing:
            self._coarse.probe(self._summed_product, self._dt)
        self._stiffness(state_in.v)
        wp.launch(compute_implicit_rhs, dim=m.count,
                  inputs=[state_in.v, m.rest, m.mass, m.fixed, m.elastic_volume, m.ks,
                          self.own_force, self.pair_force, self._own_dk, self._stress_dk,
                          self._gradient_dk, self._cell_d_dk, self._cell_o_dk, m.rev_base,
                          m.rev_degree, m.edge_stride, m.rev_edge, m.rev_owner, m.rev_d,
                          m.rev_hd, m.rev_ho, m.rev_c, self.gravity, self.damping, dt],
                  outputs=[cg.rhs], device=d)
        wp.launch(compute_implicit_block_inverse, dim=m.count,
                  inputs=[m.rest, m.mass, m.fixed, m.edge_base, m.degree, m.edge_stride, m.c,
                          m.d_sum, m.hd_sum, m.ho_sum, m.c_moment, m.c_sum, m.rev_base,
                          m.rev_degree, m.rev_owner, m.rev_d, m.rev_hd, m.rev_ho, m.rev_c,
                          m.elastic_volume, m.lam_stvk, m.mu, m.kv, m.ks,
                          self._deformation, self._stress, self._cofactor,
                          1.0 + self.damping * dt, dt * dt],
                  outputs=[cg.inverse], device=d)
        wp.launch(predict_tool_contact, dim=m.count,
                  inputs=[state_in.x, state_in.v, state_in.pressing, m.fixed, dt, control.tool,
                          control.fraction, CONTACT_MARGIN_SPACINGS * m.spacing],
                  outputs=[cg.normal, cg.dv], device=d)
        hooked = self.on_solve is not None and not capturing
        start = cg.dv.numpy()[:m.count].copy() if hooked else None
        self._solve()
        if hooked:
            self.on_solve(SolveRecord(
                cg.rhs.numpy()[:m.count].copy(), start, cg.dv.numpy()[:m.count].copy(),
                cg.normal.numpy()[:m.count].copy(), cg.inverse.numpy()[:m.count].copy(),
                cg.iterations, self._dt))
        wp.launch(advance_implicit_phyxels, dim=m.count,
                  inputs=[state_in.x, state_in.v, cg.dv, cg.normal, cg.reaction,
                          m.mass, m.fixed, dt, IMPLICIT_SPEED_LIMIT, control.tool,
                          control.fraction],
                  outputs=[state_out.x, state_out.v, state_out.pressing, self.wrench,
                           self.counters], device=d)
        self.pieces.project(state_out, dt)

    def contact_response(self) -> tuple[np.ndarray, float]:
        """How the tissue holds the tool after the last step: the direction it pushes the
        tool (3,) (unit: away from the phyxels CG held on the tool, against the mean of
        their contact normals; 0 when it held none) and the tissue's stiffness k [N/m] along
        it (moving the tool by s along it changes the tissue's force on the tool by about
        -k s along it).

        k is the step's own system probed: the phyxels held on the tool are moved along
        their normals as the tool moving along that direction would move them, nothing else
        is loaded, and CG solves A dv = 0 for the rest of the body; the reaction on the
        tool, over the step, is k. That is the Schur complement of A on the contact (the
        tangent stiffness of the body with everything off the contact free to follow, plus
        the inertia M (1 + c dt) / dt^2 of one step). ``PROBE_ITERATIONS`` of CG:
        block-Jacobi CG resolves the stiff, local modes first, and those are what the tool
        feels (k is then above the converged value, by a third on the default scene:
        docs/haptics.md; a stiffer contact is the safe side for a haptic loop, and the
        renderer caps it). It overwrites
        CG's work vectors, so it is called after the step, never in a graph, and its
        iterations count nowhere; two read-backs.
        """
        m = self.model
        if m.count == 0 or self._dt <= 0.0:
            return np.zeros(3), 0.0
        cg = self._cg
        dt = self._dt
        self._probe_total.zero_()
        wp.launch(sum_vectors, dim=m.count, inputs=[cg.normal], outputs=[self._probe_total],
                  device=m.device)
        held = self._probe_total.numpy()[0].astype(np.float64)
        size = float(np.linalg.norm(held))
        if size == 0.0:
            return np.zeros(3), 0.0
        push = -held / size
        wp.launch(prescribe_contact_probe, dim=m.count,
                  inputs=[cg.normal, wp.vec3(*push), PROBE_DISPLACEMENT / dt],
                  outputs=[cg.rhs, cg.dv], device=m.device)
        coarse = self._coarse if self._coarse.ready(dt) else None
        cg.solve(self._apply_matrix, self.tolerance ** 2, 0.0, PROBE_ITERATIONS, coarse,
                 self._probe_counters)
        self._probe_total.zero_()
        wp.launch(sum_vectors, dim=m.count, inputs=[cg.reaction],
                  outputs=[self._probe_total], device=m.device)
        reaction = self._probe_total.numpy()[0].astype(np.float64)
        # the probe moved the tool by s along push (out of the tissue): its push fell by k s
        return push, max(0.0, -float(reaction @ push) / (dt * PROBE_DISPLACEMENT))

    def stiffness_action(self, p: np.ndarray, state: State) -> np.ndarray:
        """K p [N] (N, 3) for displacements ``p`` [m] (N, 3) about ``state``: the tangent
        stiffness the step uses (rows of fixed phyxels: p itself; for tests and benches,
        copies both ways)."""
        m = self.model
        self._tangents(state.x, state.plastic)
        p = wp.array(np.asarray(p, np.float32), dtype=wp.vec3, device=m.device)
        self._stiffness(p)
        self._gather(p, self._ap, 0.0, 1.0, -1)
        return self._product_on_host()

    def matrix_action(self, x: wp.array) -> np.ndarray:
        """A x [N s] (N, 3) for velocities ``x`` [m/s] (N,) vec3 on the device, A the
        matrix of the last step (its tangents and length; for tests and benches, copies
        out)."""
        self._apply_matrix(x, -1)
        return self._product_on_host()

    # -- documented test hooks: the pieces of a step, for tests and benches ------------------

    def linearise(self, state: State, dt: float) -> None:
        """Sets up A = M (1 + c dt) + dt^2 K for a step of ``dt`` [s], K the tangent at
        ``state``'s positions and plastic strain, as ``step`` does before CG; the coarse
        operator is left as it is (``probe_coarse``). Documented test hook."""
        self._dt = float(dt)
        self._tangents(state.x, state.plastic)

    def probe_coarse(self) -> None:
        """Probes A_c = P^T A P of the matrix set up last (``linearise`` or a step) and
        inverts it, as ``step`` does at a new step length. Documented test hook: it needs
        a coarse space (``coarse_size`` > 0)."""
        self._coarse.probe(self._summed_product, self._dt)

    def apply_matrix(self, x: wp.array) -> tuple[wp.array, float]:
        """A x [N s] (N,) vec3 on the device for velocities ``x`` [m/s] (N,) vec3, A the
        matrix set up last (``linearise`` or a step), and x.A x [J] (float64, summed by
        blocks as CG sums p.A p). The product is the solver's own buffer, overwritten by
        the next product. Documented test hook (it overwrites CG's work vectors)."""
        scalars = self._cg.scalars
        scalars.zero_()
        self._apply_matrix(x, CG_PAP)
        product = self._summed(self._ap)[:self.model.count]
        return product, float(scalars.numpy()[CG_PAP])

    def coarse_solve(self, r: wp.array) -> tuple[np.ndarray, np.ndarray]:
        """P^T r and A_c^-1 P^T r (the coarse correction before it is prolonged) for a
        residual ``r`` [N s] (N,) vec3 on the device, on the host: (4 ceil(C / 4),) float32,
        C = ``coarse_size``, zero past C (``apply_coarse_inverse`` reads it in fours), and
        (C,) float32 [m/s]. Documented test hook."""
        self._coarse.solve(r)
        return self._coarse.r.numpy().copy(), self._coarse.z.numpy().copy()

    @property
    def aggregates(self) -> np.ndarray:
        """The coarse aggregate of each phyxel (N,) int32, -1 for phyxels fixed when the
        aggregates were made (a copy). Documented test hook."""
        return self._coarse.aggregate.numpy().copy()

    @property
    def aggregate_colours(self) -> np.ndarray:
        """The probe colour (``probe_colours``) of each aggregate (C / 3,) int32 (a copy;
        empty without a coarse space). Documented test hook."""
        return self._coarse.colour.numpy()[:self._coarse.size // 3].copy()

    @property
    def coarse_inverse(self) -> np.ndarray:
        """A_c^-1 [1/kg] as ``probe_coarse`` left it, its rows padded with zeros to a
        multiple of 4 columns (``apply_coarse_inverse`` reads them in fours), (C, 4
        ceil(C / 4)) float32 (a copy). Documented test hook."""
        inverse = self._coarse.inverse.numpy()
        return inverse.reshape(len(inverse), -1).copy()

    @property
    def coarse_step(self) -> float | None:
        """The step length [s] that A_c was last probed for (None: not yet). Documented
        test hook."""
        return self._coarse.step

    @property
    def block_inverse(self) -> np.ndarray:
        """The block-Jacobi preconditioner of the last step, the inverses [1/kg] of A's
        3 x 3 diagonal blocks (identity for fixed phyxels), (N, 3, 3) float32 (a copy).
        Documented test hook."""
        return self._cg.inverse.numpy()[:self.model.count].copy()

    @property
    def right_hand_side(self) -> np.ndarray:
        """b [N s] (N, 3) float32 of the last step's system A dv = b (a copy). Documented
        bench hook."""
        return self._cg.rhs.numpy()[:self.model.count].copy()

    @property
    def velocity_change(self) -> np.ndarray:
        """dv [m/s] (N, 3) float32 of the last step, CG's solution (a copy). Documented
        test hook."""
        return self._cg.dv.numpy()[:self.model.count].copy()

    def _product_on_host(self) -> np.ndarray:
        """The product in ``_ap``'s lanes, summed, on the host (N, 3) float64."""
        return self._summed(self._ap).numpy()[:self.model.count].astype(np.float64)

    def _tangents(self, x: wp.array, plastic: wp.array) -> None:
        """The frozen F, S+ and cof F of positions ``x`` (``compute_phyxel_tangents``)."""
        m = self.model
        wp.launch(compute_phyxel_tangents, dim=m.count,
                  inputs=[m.rest, x, m.edge_base, m.degree, m.edge_stride, m.neighbours, m.d,
                          plastic, m.lam_stvk, m.mu],
                  outputs=[self._deformation, self._stress, self._cofactor], device=m.device)

    def _stiffness(self, p: wp.array) -> None:
        """-K p as each phyxel's own term and the matrices of its pair terms
        (``apply_phyxel_stiffness``) into ``_own_dk``, ``_stress_dk``, ``_gradient_dk``,
        ``_cell_d_dk``, ``_cell_o_dk``."""
        m = self.model
        wp.launch(apply_phyxel_stiffness, dim=m.count,
                  inputs=[m.rest, p, m.edge_base, m.degree, m.edge_stride, m.neighbours, m.d,
                          m.d_sum, m.hd, m.hd_sum, m.ho, m.ho_sum, m.c, m.c_moment, m.c_sum,
                          m.elastic_volume, m.lam_stvk, m.mu, m.kv, m.ks, self._deformation,
                          self._stress, self._cofactor],
                  outputs=[self._own_dk, self._stress_dk, self._gradient_dk, self._cell_d_dk,
                           self._cell_o_dk], device=m.device)

    def _solve(self) -> None:
        """CG for the system the step set up (``ConjugateGradients.solve``), with the coarse
        correction when the coarse space has an operator for this step length."""
        coarse = self._coarse if self._coarse.ready(self._dt) else None
        self._cg.solve(self._apply_matrix, self.tolerance ** 2, self.stop_floor,
                       self.max_iterations, coarse, self.counters)

    def _apply_matrix(self, x: wp.array, dot_slot: int) -> wp.array:
        """A x into ``_ap``, in lanes (``apply_implicit_matrix``), A = M (1 + c dt) + dt^2 K
        [kg]; x.A x into CG's scalars[dot_slot] when that is >= 0. Returns ``_ap``."""
        self._stiffness(x)
        self._gather(x, self._ap, 1.0 + self.damping * self._dt, self._dt * self._dt, dot_slot)
        return self._ap

    def _summed_product(self, x: wp.array) -> wp.array:
        """A x [N s] (N,) vec3, its lanes summed (the coarse space's probe)."""
        return self._summed(self._apply_matrix(x, -1))

    def _gather(self, x: wp.array, out: wp.array, mass_scale: float, dt2: float,
                dot_slot: int) -> None:
        """out = mass_scale M x + dt2 K x from ``_stiffness(x)`` in lanes
        (``apply_implicit_matrix``)."""
        m = self.model
        launch_over_blocks(apply_implicit_matrix, self.lanes * self._padded,
                           [x, m.rest, m.mass, m.fixed, m.elastic_volume, m.ks, self._own_dk,
                            self._stress_dk, self._gradient_dk, self._cell_d_dk,
                            self._cell_o_dk, m.rev_base, m.rev_degree, m.edge_stride,
                            m.rev_owner, m.rev_d, m.rev_hd, m.rev_ho, m.rev_c, mass_scale, dt2,
                            m.count, self._padded, self.lanes, dot_slot],
                           [out, self._cg.scalars], m.device)

    def _summed(self, lanes: wp.array) -> wp.array:
        """A x from its lanes (``_apply_matrix``): the array itself for one lane, else
        ``_product``."""
        if self.lanes == 1:
            return lanes
        wp.launch(sum_lanes, dim=self.model.count, inputs=[lanes, self.lanes, self._padded],
                  outputs=[self._product], device=self.model.device)
        return self._product
