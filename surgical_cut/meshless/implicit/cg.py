"""Preconditioned, contact-filtered conjugate gradients on the device (Baraff and Witkin):
its kernels and its driver, ``ConjugateGradients``.

CG keeps its scalars on the device and stops when r.z falls to ``CG_TOLERANCE``^2 of
Jacobi's r.z at its start or to a floor (``ImplicitSolver.stop_floor``: ``CG_FLOOR``^2 of
the gravity step's r.z), whichever is larger, or after ``CG_ITERATIONS``. Captured in a
graph, the loop is a conditional node: a frame is still one graph with no copy. (Warp's
``warp.optim.linear.cg`` does the same on CUDA, but its tiled dot products take
milliseconds each on the CPU.) The preconditioner is block-Jacobi, plus the coarse
correction of ``coarse.CoarseSpace`` when it has one for the step.

Forward-only kernels (no adjoints).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable

import warp as wp

from ..launch import accumulate_in_block, launch_over_blocks
from .kernels import compute_lane_sum

if TYPE_CHECKING:
    from .coarse import CoarseSpace

__all__ = ["ConjugateGradients", "CG_TOLERANCE", "CG_FLOOR", "CG_ITERATIONS", "CG_RZ",
           "CG_PAP", "CG_RZ_NEW", "CG_LIMIT", "compute_filtered"]

wp.set_module_options({"enable_backward": False})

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
#: Uncaptured, the host reads whether CG is done every this many iterations.
CHECK_EVERY = 4

#: slots of the CG scalars array (float64): r.z, p.A p, the next r.z, where CG stops
CG_RZ, CG_PAP, CG_RZ_NEW, CG_LIMIT = 0, 1, 2, 3


@wp.kernel
def clear_scalar(scalars: wp.array(dtype=wp.float64), slot: int):
    """scalars[slot] = 0, before a sum is taken again."""
    scalars[slot] = wp.float64(0.0)


@wp.kernel
def limit_conjugate_gradients(scalars: wp.array(dtype=wp.float64), relative2: float,
                              floor: float, count: wp.array(dtype=wp.int32),
                              going: wp.array(dtype=wp.int32)):
    """CG stops when r.z [J] falls to ``relative2`` times its start or to ``floor`` [J],
    whichever is larger (a body at rest must not chase round-off), but not before one
    iteration: a step that skipped a small force would let the body coast on undamped.
    ``count`` = 0 iterations, ``going`` = 1."""
    scalars[CG_LIMIT] = wp.max(wp.float64(relative2) * scalars[CG_RZ], wp.float64(floor))
    count[0] = 0
    going[0] = 1


@wp.func
def compute_filtered(r: wp.vec3, n: wp.vec3):
    """r less its component along the contact normal ``n`` (unit, or zero: no contact)."""
    return r - wp.dot(n, r) * n


@wp.kernel
def start_conjugate_gradients(rhs: wp.array(dtype=wp.vec3), a_dv: wp.array(dtype=wp.vec3),
                              normal: wp.array(dtype=wp.vec3),
                              inverse: wp.array(dtype=wp.mat33),
                              count: int, lanes: int, padded: int, r: wp.array(dtype=wp.vec3),
                              reaction: wp.array(dtype=wp.vec3), z: wp.array(dtype=wp.vec3),
                              p: wp.array(dtype=wp.vec3), scalars: wp.array(dtype=wp.float64)):
    """From the start ``dv`` (its A dv in ``a_dv``'s ``lanes``: ``compute_lane_sum``): the
    residual b - A dv, filtered (its part along a contact normal is the tool's reaction
    [N s], kept apart), z = p = S B^-1 r (B^-1 the block-Jacobi ``inverse`` of
    ``compute_implicit_block_inverse``, S the contact filter): Baraff and Witkin's filtered
    PCG; r.z into scalars[CG_RZ]. Over whole blocks (``launch_over_blocks``)."""
    j = wp.tid()
    part = wp.float64(0.0)
    if j < count:
        u = rhs[j] - compute_lane_sum(a_dv, j, lanes, padded)
        r[j] = compute_filtered(u, normal[j])
        reaction[j] = u - r[j]
        z[j] = compute_filtered(inverse[j] * r[j], normal[j])
        p[j] = z[j]
        part = wp.float64(wp.dot(r[j], z[j]))
    accumulate_in_block(part, scalars, CG_RZ)


@wp.kernel
def step_conjugate_gradients(scalars: wp.array(dtype=wp.float64), going: wp.array(dtype=wp.int32),
                             inverse: wp.array(dtype=wp.mat33),
                             normal: wp.array(dtype=wp.vec3),
                             p: wp.array(dtype=wp.vec3), ap: wp.array(dtype=wp.vec3),
                             count: int, lanes: int, padded: int, dot: int,
                             x: wp.array(dtype=wp.vec3), r: wp.array(dtype=wp.vec3),
                             reaction: wp.array(dtype=wp.vec3), z: wp.array(dtype=wp.vec3)):
    """x += a p, r -= a S A p (S the contact filter; the filtered part goes to the
    reaction; A p in ``ap``'s ``lanes``), z = S B^-1 r with a = (r.z) / (p.A p); nothing
    once CG is done or where p.A p is not positive. With ``dot`` (Jacobi alone: z is final
    here), the new r.z into scalars[CG_RZ_NEW]. Over whole blocks
    (``launch_over_blocks``)."""
    j = wp.tid()
    part = wp.float64(0.0)
    pap = scalars[CG_PAP]
    if j < count and going[0] != 0 and pap > wp.float64(0.0):
        a = float(scalars[CG_RZ] / pap)
        step = a * compute_lane_sum(ap, j, lanes, padded)
        kept = compute_filtered(step, normal[j])
        x[j] = x[j] + a * p[j]
        r[j] = r[j] - kept
        reaction[j] = reaction[j] - (step - kept)
        z[j] = compute_filtered(inverse[j] * r[j], normal[j])
        part = wp.float64(wp.dot(r[j], z[j]))
    if dot != 0:
        accumulate_in_block(part, scalars, CG_RZ_NEW)


@wp.kernel
def turn_conjugate_gradients(scalars: wp.array(dtype=wp.float64), going: wp.array(dtype=wp.int32),
                             z: wp.array(dtype=wp.vec3), p: wp.array(dtype=wp.vec3)):
    """p = z + (r.z new / r.z) p."""
    j = wp.tid()
    if going[0] == 0 or scalars[CG_PAP] <= wp.float64(0.0):
        return
    p[j] = z[j] + float(scalars[CG_RZ_NEW] / scalars[CG_RZ]) * p[j]


@wp.kernel
def close_conjugate_gradients(scalars: wp.array(dtype=wp.float64), max_iterations: int,
                              count: wp.array(dtype=wp.int32), going: wp.array(dtype=wp.int32),
                              counters: wp.array(dtype=wp.int32)):
    """After an iteration: r.z takes its new value, the sums restart; ``count[0]`` and
    ``counters[3]`` count the iterations that moved x, ``going[0]`` turns 0 when CG is done
    (converged, p.A p not positive, or ``max_iterations``)."""
    if going[0] == 1 and scalars[CG_PAP] > wp.float64(0.0):
        count[0] = count[0] + 1
        counters[3] = counters[3] + 1
        scalars[CG_RZ] = scalars[CG_RZ_NEW]
    else:
        going[0] = 0
    if scalars[CG_RZ] <= scalars[CG_LIMIT] or count[0] >= max_iterations:
        going[0] = 0
    scalars[CG_PAP] = wp.float64(0.0)
    scalars[CG_RZ_NEW] = wp.float64(0.0)


#: A x [N s] in lanes (``apply_implicit_matrix``) for velocities x [m/s] (N,) vec3, and
#: x.A x summed into ``ConjugateGradients.scalars``[slot] when slot >= 0
Product = Callable[[wp.array, int], wp.array]


class ConjugateGradients:
    """Filtered, preconditioned CG for one body's A dv = b, all on the device.

    The system's arrays, (N,) on the device, which the step fills before ``solve``:
    ``rhs`` b [N s] vec3; ``dv`` [m/s] vec3, CG's start (the prescribed contact motion) and
    then its solution; ``normal`` vec3, each phyxel's contact normal (unit, or 0: free),
    along which CG does not move it; ``inverse`` mat33 [1/kg], the block-Jacobi
    preconditioner; and out, ``reaction`` [N s] vec3, the filtered part of the residual:
    the tool's reaction on a held phyxel. ``scalars`` (4,) float64 holds r.z, p.A p, the
    next r.z and the limit (the ``CG_*`` slots); ``going`` (1,) int32 is 1 while CG
    iterates; ``r``, ``z``, ``p`` (N,) vec3 are its residual, preconditioned residual and
    search direction.

    Args:
        count: phyxels N.
        device: where it runs.
        lanes, padded: the layout of the products with A that ``solve`` is given (threads a
            phyxel, and each lane's length: a whole number of blocks).
    """

    def __init__(self, count: int, device, lanes: int, padded: int):
        self.count = count
        self.device = device
        self.lanes, self.padded = lanes, padded
        n = max(count, 1)
        self.rhs = wp.zeros(n, dtype=wp.vec3, device=device)
        self.dv = wp.zeros(n, dtype=wp.vec3, device=device)
        self.normal = wp.zeros(n, dtype=wp.vec3, device=device)
        self.reaction = wp.zeros(n, dtype=wp.vec3, device=device)
        self.inverse = wp.zeros(n, dtype=wp.mat33, device=device)
        self.r = wp.zeros(n, dtype=wp.vec3, device=device)
        self.z = wp.zeros(n, dtype=wp.vec3, device=device)
        self.p = wp.zeros(n, dtype=wp.vec3, device=device)
        self.scalars = wp.zeros(4, dtype=wp.float64, device=device)
        self.going = wp.zeros(1, dtype=wp.int32, device=device)
        self._count = wp.zeros(1, dtype=wp.int32, device=device)

    @property
    def iterations(self) -> int:
        """Iterations of the last solve that moved dv (a read-back)."""
        return int(self._count.numpy()[0])

    def solve(self, product: Product, relative2: float, floor: float, max_iterations: int,
              coarse: CoarseSpace | None, counters: wp.array) -> None:
        """CG for ``dv`` from ``rhs``, starting from the ``dv`` set: until r.z falls to
        ``relative2`` times Jacobi's r.z at the start or to ``floor`` [J], or after
        ``max_iterations``, the iterations counted into ``counters[3]`` too. ``product``
        makes A x; ``coarse`` adds its coarse correction to the preconditioner (None:
        block-Jacobi alone)."""
        ap = product(self.dv, -1)
        self.scalars.zero_()
        # the tolerance is relative to Jacobi's r.z: the coarse part only adds to r.z, so
        # CG stops no earlier than it would with Jacobi alone
        launch_over_blocks(start_conjugate_gradients, self.count,
                           [self.rhs, ap, self.normal, self.inverse, self.count, self.lanes,
                            self.padded],
                           [self.r, self.reaction, self.z, self.p, self.scalars], self.device)
        wp.launch(limit_conjugate_gradients, dim=1, inputs=[self.scalars, relative2, floor],
                  outputs=[self._count, self.going], device=self.device)
        if coarse is not None:
            wp.launch(clear_scalar, dim=1, inputs=[self.scalars, CG_RZ], device=self.device)
            coarse.correct(self, guarded=False, start=True)

        def iterate() -> None:
            self._iterate(product, max_iterations, coarse, counters)

        if wp.get_device(self.device).is_capturing:
            wp.capture_while(self.going, iterate)
            return
        for k in range(max_iterations):
            iterate()
            if k % CHECK_EVERY == CHECK_EVERY - 1 and not self.going.numpy()[0]:
                break

    def _iterate(self, product: Product, max_iterations: int, coarse: CoarseSpace | None,
                 counters: wp.array) -> None:
        """One CG iteration (nothing changes once CG is done)."""
        ap = product(self.p, CG_PAP)
        launch_over_blocks(step_conjugate_gradients, self.count,
                           [self.scalars, self.going, self.inverse, self.normal, self.p, ap,
                            self.count, self.lanes, self.padded, int(coarse is None)],
                           [self.dv, self.r, self.reaction, self.z], self.device)
        if coarse is not None:
            coarse.correct(self, guarded=True, start=False)
        wp.launch(turn_conjugate_gradients, dim=self.count,
                  inputs=[self.scalars, self.going, self.z], outputs=[self.p],
                  device=self.device)
        wp.launch(close_conjugate_gradients, dim=1, inputs=[self.scalars, max_iterations],
                  outputs=[self._count, self.going, counters], device=self.device)
