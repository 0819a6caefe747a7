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

CG keeps its scalars on the device and stops when r.z falls to ``CG_TOLERANCE``^2 of
Jacobi's r.z at its start or to ``CG_FLOOR``^2 of the gravity step's, whichever is larger,
or after ``CG_ITERATIONS``. Captured in a graph, the loop is a conditional node: a frame is
still one graph with no copy. (Warp's ``warp.optim.linear.cg`` does the same on CUDA, but
its tiled dot products take milliseconds each on the CPU.)

The preconditioner is two-level and additive: block-Jacobi (the inverses of A's exact
3 x 3 diagonal blocks, ``compute_implicit_block_inverse``) plus a coarse correction
P A_c^-1 P^T r, P the rigid translations of aggregates, cubes of ``COARSE_SIDES`` phyxel
spacings (the fixed phyxels left out), and A_c = P^T A P, probed from A at the first step of
each step length (a product with A per colour of aggregates and axis) and kept
(``bench/convergence/cg_preconditioners.py``: an operator of the first frame does as well
as a fresh one after 85 frames of cutting). Jacobi resolves the stiff, local modes and
leaves the slow, global ones, which the coarse space takes: in the frames after the blade
crosses a row of phyxels, where CG works hardest, the coarse space about halves the
iterations of Jacobi alone. The Jacobi part inverts A's exact diagonal blocks rather than an
isotropic estimate of its diagonal (such as modulus sum |d|^2): the blocks take CG to
its tolerance in fewer iterations and leave each step nearer its system's solution.
Bodies of fewer than ``COARSE_MIN`` or more than ``COARSE_MAX`` aggregates (about 50k
phyxels on a CPU, 225k on a GPU) use Jacobi alone.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from .kernels import (CG_PAP, CG_RZ, CG_RZ_NEW, REDUCE_BLOCK, advance_implicit_phyxels,
                      apply_coarse_inverse, apply_implicit_matrix, apply_phyxel_stiffness,
                      clear_scalar, close_conjugate_gradients, compute_implicit_block_inverse,
                      compute_implicit_rhs, compute_phyxel_tangents, fill_coarse_probe,
                      limit_conjugate_gradients, predict_tool_contact,
                      prolong_coarse_correction, restrict_to_coarse,
                      start_conjugate_gradients, step_conjugate_gradients, sum_lanes,
                      turn_conjugate_gradients)
from .model import Model, State
from .pieces import device_lanes
from .solver import Control, Solver, launch_over_blocks

__all__ = ["ImplicitSolver", "IMPLICIT_STEP", "CG_TOLERANCE", "CG_FLOOR", "CG_ITERATIONS",
           "IMPLICIT_SPEED_LIMIT", "CONTACT_MARGIN_SPACINGS", "PRODUCT_LANES"]

#: Longest step [s]: one a frame at 60 Hz.
IMPLICIT_STEP = 1.0 / 60.0
#: CG stops when the residual's energy norm is this fraction of the right-hand side's,
CG_TOLERANCE = 1e-3
#: or this fraction of the gravity step's (M g dt, in the same norm), whichever is larger
#: (the floor is what stops every solve of the default scene, cutting or not): near rest a
#: looser floor lets errors pile up into a slow sway of the body (at 1e-3 the default block
#: at rest sways by a fifth of its sag), and 1e-4 nearly doubles the iterations of a
#: cutting frame without keeping the body any stiller...
CG_FLOOR = 3e-4
#: ...or after this many iterations: a guard that a frame should not reach. Jacobi-
#: preconditioned CG resolves the stiff, fast modes first and the slow ones last, so a
#: solve cut short holds the body's slow bending back and it sways instead of settling
#: (a cap of 100 leaves the cantilever's tip swinging about its sag by over half of it).
#: The count grows with the step times the highest frequency.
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
#: Phyxel spacings along each side of a coarse aggregate: the first of these that makes
#: no more than ``COARSE_MAX`` aggregates. Cubes of 3 do best where they are few enough;
#: cubes of 5 nearly as well with a fifth as many aggregates, both well under Jacobi's
#: iterations along an incision. Cubes of 4 are not worth twice the aggregates of 5's:
#: where the cubes' faces fall against the cut matters as much as their size.
COARSE_SIDES = (3, 5)
#: More aggregates than this, by device, and Jacobi works alone: the coarse inverse is
#: dense, (3 A)^2 floats read once an iteration (117 MB at 1800). The GPU's limit bounds
#: that memory, not time: a GPU reads it in a small part of an iteration. A CPU's one
#: thread takes milliseconds over it, and there the coarse space pays for itself only up
#: to a few hundred aggregates (the 29k block's cutting frames are faster than Jacobi's
#: with its 280 cubes of 5, slower with its 585 cubes of 4).
COARSE_MAX = {"cpu": 400, "cuda": 1800}
#: Fewer aggregates than this and Jacobi works alone: a coarse space of a few translations
#: holds no smooth mode the clamped body has (a 60-phyxel block's 2 aggregates make CG
#: stop sooner and less accurate at the default tolerance).
COARSE_MIN = 8
#: Threads a phyxel in the gather of A x (``apply_implicit_matrix``), by device: a GPU's
#: threads are few at 100k phyxels, and a phyxel's 32 reverse slots are a long chain of
#: reads for one; a CPU runs one thread anyway.
PRODUCT_LANES = {"cpu": 1, "cuda": 4}


def coarse_aggregates(rest: np.ndarray, fixed: np.ndarray, spacing: float, side: float):
    """Aggregates of the free phyxels: cubes of ``side`` spacings over rest positions [m]
    (N, 3). Returns each phyxel's aggregate (N,) int32 (-1: fixed), the members of each
    aggregate as CSR (start (A + 1,), members) and each aggregate's cube (A, 3) int64."""
    free = np.flatnonzero(~fixed)
    aggregate = np.full(len(rest), -1, np.int32)
    if len(free) == 0:
        return (aggregate, np.zeros(1, np.int32), np.zeros(0, np.int32),
                np.zeros((0, 3), np.int64))
    lo = rest[free].min(axis=0)
    cells = np.floor((rest[free] - lo) / (side * spacing) + 1e-6).astype(np.int64)
    cubes, index = np.unique(cells, axis=0, return_inverse=True)
    index = index.ravel()
    aggregate[free] = index
    order = np.argsort(index, kind="stable")
    members = free[order].astype(np.int32)
    start = np.searchsorted(index[order], np.arange(index.max() + 2)).astype(np.int32)
    return aggregate, start, members, cubes


def probe_colours(cubes: np.ndarray, reach: int) -> tuple[np.ndarray, np.ndarray]:
    """Colours of aggregates (cubes (A, 3) int) such that A P, P the translations of all
    aggregates of one colour, tells each aggregate's coupling to each of them apart: two
    aggregates of one colour lie more than 2 ``reach`` cubes apart along some axis, and A
    couples cubes at most ``reach`` apart along each. Returns each aggregate's colour (A,)
    int32 and, per aggregate and colour, the aggregate of that colour within ``reach`` of
    it (A, colours) int32, -1 where there is none."""
    k = 2 * reach + 1
    colour = (cubes % k) @ np.array([k * k, k, 1])
    lo = cubes.min(axis=0) if len(cubes) else np.zeros(3, np.int64)
    extent = cubes.max(axis=0) - lo + 1 if len(cubes) else np.zeros(3, np.int64)
    grid = np.full(tuple(extent), -1, np.int32)
    grid[tuple((cubes - lo).T)] = np.arange(len(cubes))
    partner = np.full((len(cubes), k ** 3), -1, np.int32)
    for c, shade in enumerate(np.stack(np.unravel_index(np.arange(k ** 3), (k,) * 3), 1)):
        offset = (shade - cubes) % k
        offset[offset > reach] -= k
        at = cubes + offset - lo
        inside = ((at >= 0) & (at < extent)).all(axis=1)
        partner[inside, c] = grid[tuple(at[inside].T)]
    return colour.astype(np.int32), partner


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
        d = model.device
        n = max(model.count, 1)
        cuda = wp.get_device(d).is_cuda
        self.lanes = device_lanes(PRODUCT_LANES, d, lanes)
        self._padded = -(-n // REDUCE_BLOCK) * REDUCE_BLOCK
        self._deformation = wp.zeros(n, dtype=wp.mat33, device=d)
        self._stress = wp.zeros(n, dtype=wp.mat33, device=d)
        self._cofactor = wp.zeros(n, dtype=wp.mat33, device=d)
        self._own_dk = wp.zeros(n, dtype=wp.vec3, device=d)
        self._stress_dk = wp.zeros(n, dtype=wp.mat33, device=d)
        self._gradient_dk = wp.zeros(n, dtype=wp.mat33, device=d)
        self._rhs = wp.zeros(n, dtype=wp.vec3, device=d)
        self._dv = wp.zeros(n, dtype=wp.vec3, device=d)
        self._r = wp.zeros(n, dtype=wp.vec3, device=d)
        self._z = wp.zeros(n, dtype=wp.vec3, device=d)
        self._p = wp.zeros(n, dtype=wp.vec3, device=d)
        self._ap = wp.zeros(self.lanes * self._padded, dtype=wp.vec3, device=d)  # in lanes
        self._product = self._ap if self.lanes == 1 else wp.zeros(n, dtype=wp.vec3, device=d)
        self._normal = wp.zeros(n, dtype=wp.vec3, device=d)
        self._reaction = wp.zeros(n, dtype=wp.vec3, device=d)
        self._inverse = wp.zeros(n, dtype=wp.mat33, device=d)  # block-Jacobi, [1/kg]
        self._scalars = wp.zeros(4, dtype=wp.float64, device=d)
        self._count = wp.zeros(1, dtype=wp.int32, device=d)
        self._going = wp.zeros(1, dtype=wp.int32, device=d)
        self._dt = 0.0  # the step the CG iterations stand for
        rest, fixed = model.rest.numpy().astype(np.float64), model.fixed.numpy() != 0
        most = COARSE_MAX["cuda" if cuda else "cpu"]
        for self.coarse_side in COARSE_SIDES:
            aggregate, start, members, cubes = coarse_aggregates(
                rest, fixed, model.spacing, self.coarse_side)
            if len(start) - 1 <= most:
                break
        aggregates = len(start) - 1
        self._coarse_size = 3 * aggregates if coarse and COARSE_MIN <= aggregates <= most \
            else 0
        colour, self._partner = np.zeros(1, np.int32), np.zeros((0, 0), np.int32)
        if self._coarse_size:
            # A couples phyxels two neighbour links (support radii) apart: cubes this many
            longest = float(model.radii.numpy().max())
            reach = int(np.floor(2.0 * longest / (self.coarse_side * model.spacing))) + 1
            colour, self._partner = probe_colours(cubes, reach)
        self._colour = wp.array(colour, dtype=wp.int32, device=d)
        self._aggregate = wp.array(aggregate, dtype=wp.int32, device=d)
        self._members_start = wp.array(start, dtype=wp.int32, device=d)
        self._members = wp.array(members if len(members) else np.zeros(1, np.int32),
                                 dtype=wp.int32, device=d)
        c = max(self._coarse_size, 1)
        quads = -(-c // 4)  # the inverse's rows in fours (apply_coarse_inverse)
        self._coarse_inverse = wp.zeros((c, quads), dtype=wp.vec4, device=d)
        self._coarse_r = wp.zeros(4 * quads, dtype=float, device=d)
        self._coarse_z = wp.zeros(c, dtype=float, device=d)
        self._coarse_dt: float | None = None  # the step length A_c was probed for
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
        return self._coarse_size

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
        if self._coarse_size and self._coarse_dt != self._dt and \
                not wp.get_device(d).is_capturing:
            self._probe_coarse()
        self._stiffness(state_in.v)
        wp.launch(compute_implicit_rhs, dim=m.count,
                  inputs=[state_in.v, m.rest, m.mass, m.fixed, m.elastic_volume, m.ks,
                          self.own_force, self.pair_force, self._own_dk, self._stress_dk,
                          self._gradient_dk, m.rev_base, m.rev_degree, m.edge_stride,
                          m.rev_edge, m.rev_owner, m.rev_d, m.rev_c, self.gravity,
                          self.damping, dt],
                  outputs=[self._rhs], device=d)
        wp.launch(compute_implicit_block_inverse, dim=m.count,
                  inputs=[m.rest, m.mass, m.fixed, m.edge_base, m.degree, m.edge_stride, m.c,
                          m.d_sum, m.c_moment, m.c_sum, m.rev_base, m.rev_degree, m.rev_owner,
                          m.rev_d, m.rev_c, m.elastic_volume, m.lam_stvk, m.mu, m.kv, m.ks,
                          self._deformation, self._stress, self._cofactor,
                          1.0 + self.damping * dt, dt * dt],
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
        self._gather(p, self._ap, 0.0, 1.0, -1)
        return self._product_on_host()

    def matrix_action(self, x: wp.array) -> np.ndarray:
        """A x [N s] (N, 3) for velocities ``x`` [m/s] (N,) vec3 on the device, A the
        matrix of the last step (its tangents and length; for tests and benches, copies
        out)."""
        self._apply_matrix(x, self._ap)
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
        self._probe_coarse()

    def apply_matrix(self, x: wp.array) -> tuple[wp.array, float]:
        """A x [N s] (N,) vec3 on the device for velocities ``x`` [m/s] (N,) vec3, A the
        matrix set up last (``linearise`` or a step), and x.A x [J] (float64, summed by
        blocks as CG sums p.A p). The product is the solver's own buffer, overwritten by
        the next product. Documented test hook (it overwrites CG's work vectors)."""
        self._scalars.zero_()
        self._apply_matrix(x, self._ap, CG_PAP)
        product = self._summed(self._ap)[:self.model.count]
        return product, float(self._scalars.numpy()[CG_PAP])

    def coarse_solve(self, r: wp.array) -> tuple[np.ndarray, np.ndarray]:
        """P^T r and A_c^-1 P^T r (the coarse correction before it is prolonged) for a
        residual ``r`` [N s] (N,) vec3 on the device, on the host: (4 ceil(C / 4),) float32,
        C = ``coarse_size``, zero past C (``apply_coarse_inverse`` reads it in fours), and
        (C,) float32 [m/s]. Documented test hook."""
        self._coarse_solve(r)
        return self._coarse_r.numpy().copy(), self._coarse_z.numpy().copy()

    @property
    def aggregates(self) -> np.ndarray:
        """The coarse aggregate of each phyxel (N,) int32, -1 for phyxels fixed when the
        aggregates were made (a copy). Documented test hook."""
        return self._aggregate.numpy().copy()

    @property
    def aggregate_colours(self) -> np.ndarray:
        """The probe colour (``probe_colours``) of each aggregate (C / 3,) int32 (a copy;
        empty without a coarse space). Documented test hook."""
        return self._colour.numpy()[:self._coarse_size // 3].copy()

    @property
    def coarse_inverse(self) -> np.ndarray:
        """A_c^-1 [1/kg] as ``probe_coarse`` left it, its rows padded with zeros to a
        multiple of 4 columns (``apply_coarse_inverse`` reads them in fours), (C, 4
        ceil(C / 4)) float32 (a copy). Documented test hook."""
        inverse = self._coarse_inverse.numpy()
        return inverse.reshape(len(inverse), -1).copy()

    @property
    def coarse_step(self) -> float | None:
        """The step length [s] that A_c was last probed for (None: not yet). Documented
        test hook."""
        return self._coarse_dt

    @property
    def block_inverse(self) -> np.ndarray:
        """The block-Jacobi preconditioner of the last step, the inverses [1/kg] of A's
        3 x 3 diagonal blocks (identity for fixed phyxels), (N, 3, 3) float32 (a copy).
        Documented test hook."""
        return self._inverse.numpy()[:self.model.count].copy()

    @property
    def velocity_change(self) -> np.ndarray:
        """dv [m/s] (N, 3) float32 of the last step, CG's solution (a copy). Documented
        test hook."""
        return self._dv.numpy()[:self.model.count].copy()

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
        (``apply_phyxel_stiffness``) into ``_own_dk``, ``_stress_dk``, ``_gradient_dk``."""
        m = self.model
        wp.launch(apply_phyxel_stiffness, dim=m.count,
                  inputs=[m.rest, p, m.edge_base, m.degree, m.edge_stride, m.neighbours, m.d,
                          m.d_sum, m.c, m.c_moment, m.c_sum, m.elastic_volume, m.lam_stvk,
                          m.mu, m.kv, m.ks, self._deformation, self._stress, self._cofactor],
                  outputs=[self._own_dk, self._stress_dk, self._gradient_dk], device=m.device)

    def _probe_coarse(self) -> None:
        """A_c = P^T A P for this step length and its inverse (dense, on the host: a few
        thousand unknowns at most). A product with A per colour and axis
        (``probe_colours``) gives the columns of every aggregate of that colour at once:
        the 100k block's cubes of 5 (A reaching 2 cubes: support radii up to 3 spacings)
        take 125 colours, 375 products, where one a column would take 2,475."""
        m = self.model
        size = self._coarse_size
        d = m.device
        coarse = np.zeros((size, size))
        rows = np.arange(size // 3)
        for c in np.unique(self._colour.numpy()[:size // 3]):
            partner = self._partner[:, c]
            has = partner >= 0
            for axis in range(3):
                wp.launch(fill_coarse_probe, dim=m.count,
                          inputs=[self._aggregate, self._colour, m.fixed, int(c), axis],
                          outputs=[self._p], device=d)
                self._apply_matrix(self._p, self._ap)
                self._restrict(self._summed(self._ap))
                column = self._coarse_r.numpy()[:size].reshape(-1, 3)
                for row in range(3):
                    coarse[3 * rows[has] + row, 3 * partner[has] + axis] = column[has, row]
        coarse = 0.5 * (coarse + coarse.T)  # symmetric up to float32 round-off
        # an aggregate parked whole before this probe (a new step length) moves nothing:
        # its rows and columns are 0, and 1 on the diagonal leaves it out of the inverse
        unused = np.diag(coarse) == 0.0
        coarse[unused, unused] = 1.0
        inverse = np.linalg.inv(coarse)
        inverse = 0.5 * (inverse + inverse.T)  # a symmetric preconditioner, for CG
        padded = np.zeros((size, 4 * self._coarse_inverse.shape[1]), np.float32)
        padded[:, :size] = inverse
        self._coarse_inverse.assign(padded.reshape(size, -1, 4))
        self._coarse_dt = self._dt

    @property
    def _coarse_ready(self) -> bool:
        """Whether the coarse space has an operator for this step length (else Jacobi
        alone)."""
        return bool(self._coarse_size) and self._coarse_dt == self._dt

    def _correct(self, guarded: bool, start: bool) -> None:
        """z += S P A_c^-1 P^T r (and p = z at CG's start) and the new r.z (into CG_RZ at
        the start, else CG_RZ_NEW)."""
        m = self.model
        self._coarse_solve(self._r)
        self._reduce(prolong_coarse_correction,
                     [self._scalars, self._going, int(guarded), int(start), self._coarse_z,
                      self._aggregate, m.fixed, self._normal, self._r, m.count,
                      CG_RZ if start else CG_RZ_NEW],
                     [self._z, self._p])

    def _solve(self) -> None:
        """Two-level preconditioned, contact-filtered CG for ``_dv`` from ``_rhs``, starting
        from the prescribed contact motion in ``_dv``."""
        m = self.model
        d = m.device
        self._apply_matrix(self._dv, self._ap)
        self._scalars.zero_()
        # the tolerance is relative to Jacobi's r.z: the coarse part only adds to r.z, so
        # CG stops no earlier than it would with Jacobi alone
        self._reduce(start_conjugate_gradients,
                     [self._rhs, self._ap, self._normal, self._inverse, m.count, self.lanes,
                      self._padded],
                     [self._r, self._reaction, self._z, self._p, self._scalars])
        wp.launch(limit_conjugate_gradients, dim=1,
                  inputs=[self._scalars, self.tolerance ** 2,
                          self.floor ** 2 * self._gravity_scale * self._dt ** 2],
                  outputs=[self._count, self._going], device=d)
        if self._coarse_ready:
            wp.launch(clear_scalar, dim=1, inputs=[self._scalars, CG_RZ], device=d)
            self._correct(guarded=False, start=True)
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
        self._apply_matrix(self._p, self._ap, CG_PAP)
        coarse = self._coarse_ready
        self._reduce(step_conjugate_gradients,
                     [self._scalars, self._going, self._inverse, self._normal, self._p,
                      self._ap, m.count, self.lanes, self._padded, int(not coarse)],
                     [self._dv, self._r, self._reaction, self._z])
        if coarse:
            self._correct(guarded=True, start=False)
        wp.launch(turn_conjugate_gradients, dim=m.count,
                  inputs=[self._scalars, self._going, self._z], outputs=[self._p], device=d)
        wp.launch(close_conjugate_gradients, dim=1, inputs=[self._scalars, self.max_iterations],
                  outputs=[self._count, self._going, self.counters], device=d)

    def _restrict(self, r: wp.array) -> None:
        """P^T r into ``_coarse_r``. Its blocks are as wide as the other summing kernels'
        though an aggregate has 125 members at most (cubes of 5): Warp builds a module once
        per block width."""
        wp.launch_tiled(restrict_to_coarse, dim=[self._coarse_size // 3],
                        inputs=[r, self._members_start, self._members],
                        outputs=[self._coarse_r], block_dim=REDUCE_BLOCK,
                        device=self.model.device)

    def _coarse_solve(self, r: wp.array) -> None:
        """A_c^-1 P^T r into ``_coarse_z``."""
        self._restrict(r)
        wp.launch_tiled(apply_coarse_inverse, dim=[self._coarse_size],
                        inputs=[self._coarse_inverse, self._coarse_r],
                        outputs=[self._coarse_z], block_dim=REDUCE_BLOCK,
                        device=self.model.device)

    def _reduce(self, kernel, inputs: list, outputs: list) -> None:
        """A kernel over the phyxels that sums over its blocks (``launch_over_blocks``)."""
        launch_over_blocks(kernel, self.model.count, inputs, outputs, self.model.device)

    def _apply_matrix(self, x: wp.array, out: wp.array, dot_slot: int = -1) -> None:
        """out = A x in lanes (``apply_implicit_matrix``), A = M (1 + c dt) + dt^2 K [kg];
        x.A x into scalars[dot_slot] when that is >= 0."""
        self._stiffness(x)
        self._gather(x, out, 1.0 + self.damping * self._dt, self._dt * self._dt, dot_slot)

    def _gather(self, x: wp.array, out: wp.array, mass_scale: float, dt2: float,
                dot_slot: int) -> None:
        """out = mass_scale M x + dt2 K x from ``_stiffness(x)`` in lanes
        (``apply_implicit_matrix``)."""
        m = self.model
        launch_over_blocks(apply_implicit_matrix, self.lanes * self._padded,
                           [x, m.rest, m.mass, m.fixed, m.elastic_volume, m.ks, self._own_dk,
                            self._stress_dk, self._gradient_dk, m.rev_base, m.rev_degree,
                            m.edge_stride, m.rev_owner, m.rev_d, m.rev_c, mass_scale, dt2,
                            m.count, self._padded, self.lanes, dot_slot],
                           [out, self._scalars], m.device)

    def _summed(self, lanes: wp.array) -> wp.array:
        """A x from its lanes (``_apply_matrix``): the array itself for one lane, else
        ``_product``."""
        if self.lanes == 1:
            return lanes
        wp.launch(sum_lanes, dim=self.model.count, inputs=[lanes, self.lanes, self._padded],
                  outputs=[self._product], device=self.model.device)
        return self._product
