"""The coarse level of the implicit solver's preconditioner (``CoarseSpace``): P the rigid
translations of aggregates, cubes of ``COARSE_SIDES`` phyxel spacings (the fixed phyxels
left out), and A_c = P^T A P, probed from A a colour of aggregates and an axis at a time and
inverted densely; CG adds P A_c^-1 P^T r to block-Jacobi's z (additive two-level).

Forward-only kernels (no adjoints).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable

import numpy as np
import warp as wp

from ..launch import REDUCE_BLOCK, accumulate_in_block, launch_over_blocks
from ..model import Model
from .cg import CG_PAP, CG_RZ, CG_RZ_NEW, compute_filtered

if TYPE_CHECKING:
    from .cg import ConjugateGradients

__all__ = ["CoarseSpace", "coarse_aggregates", "probe_colours", "COARSE_SIDES", "COARSE_MAX",
           "COARSE_MIN"]

wp.set_module_options({"enable_backward": False})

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


@wp.kernel
def fill_coarse_probe(aggregate: wp.array(dtype=wp.int32), colour: wp.array(dtype=wp.int32),
                      fixed: wp.array(dtype=wp.int32), c: int, axis: int,
                      x: wp.array(dtype=wp.vec3)):
    """x = the unit translation along ``axis`` of every aggregate of colour ``c`` (a sum of
    columns of P), 0 elsewhere and on fixed phyxels (those parked since the aggregates
    were made)."""
    j = wp.tid()
    v = wp.vec3(0.0)
    a = aggregate[j]
    if a >= 0 and fixed[j] == 0:
        if colour[a] == c:
            v[axis] = 1.0
    x[j] = v


@wp.kernel
def restrict_to_coarse(r: wp.array(dtype=wp.vec3), start: wp.array(dtype=wp.int32),
                       members: wp.array(dtype=wp.int32), coarse: wp.array(dtype=float)):
    """P^T r: each aggregate's sum of its members' r, (3 A,); a block an aggregate, its
    threads taking every block_dim-th member (``launch_tiled``: dim (A,))."""
    a, lane = wp.tid()
    s = wp.vec3(0.0)
    for k in range(start[a] + lane, start[a + 1], wp.block_dim()):
        s += r[members[k]]
    wp.tile_store(coarse, wp.tile_sum(wp.tile(s[0])), offset=3 * a + 0)
    wp.tile_store(coarse, wp.tile_sum(wp.tile(s[1])), offset=3 * a + 1)
    wp.tile_store(coarse, wp.tile_sum(wp.tile(s[2])), offset=3 * a + 2)


@wp.kernel
def apply_coarse_inverse(inverse: wp.array2d(dtype=wp.vec4), r: wp.array(dtype=float),
                         z: wp.array(dtype=float)):
    """z = A_c^-1 r, dense (C, C) times (C,), the rows in fours of columns (C, C4 / 4), r
    (C4,) padded with zeros: a block a row, its threads taking every block_dim-th four, so
    that they read neighbouring entries 16 bytes at a time (``launch_tiled``: dim (C,)): a
    thread a row would read one entry at a time over thousands, with a warp or so per
    multiprocessor to hide the wait."""
    k, lane = wp.tid()
    s = float(0.0)
    for q in range(lane, inverse.shape[1], wp.block_dim()):
        a = inverse[k, q]
        i = 4 * q
        s += a[0] * r[i] + a[1] * r[i + 1] + a[2] * r[i + 2] + a[3] * r[i + 3]
    wp.tile_store(z, wp.tile_sum(wp.tile(s)), offset=k)


@wp.kernel
def prolong_coarse_correction(scalars: wp.array(dtype=wp.float64),
                              going: wp.array(dtype=wp.int32), guarded: int, also_p: int,
                              coarse: wp.array(dtype=float), aggregate: wp.array(dtype=wp.int32),
                              fixed: wp.array(dtype=wp.int32),
                              normal: wp.array(dtype=wp.vec3), r: wp.array(dtype=wp.vec3),
                              count: int, dot_slot: int, z: wp.array(dtype=wp.vec3),
                              p: wp.array(dtype=wp.vec3)):
    """z += S P z_c (S the contact filter), and p = z when ``also_p`` (CG's start), and the
    new r.z into scalars[dot_slot]; when ``guarded``, nothing where
    ``step_conjugate_gradients`` did nothing. Fixed phyxels get no correction: a piece
    parked after the aggregates were made stays out of CG's search directions, where A's
    identity rows for it would make A unsymmetric. Over whole blocks
    (``launch_over_blocks``)."""
    j = wp.tid()
    part = wp.float64(0.0)
    if j < count and (guarded == 0 or (going[0] != 0 and scalars[CG_PAP] > wp.float64(0.0))):
        a = aggregate[j]
        if a >= 0 and fixed[j] == 0:
            c = wp.vec3(coarse[3 * a + 0], coarse[3 * a + 1], coarse[3 * a + 2])
            z[j] = z[j] + compute_filtered(c, normal[j])
        if also_p != 0:
            p[j] = z[j]
        part = wp.float64(wp.dot(r[j], z[j]))
    accumulate_in_block(part, scalars, dot_slot)


class CoarseSpace:
    """The coarse level of one body's preconditioner: its aggregates (the first side of
    ``COARSE_SIDES`` that makes at most ``COARSE_MAX`` of them on the device), their probe
    colours, and A_c^-1 of the step length it was last probed for (``probe``). ``size`` is
    its unknowns, 3 an aggregate; 0 (block-Jacobi alone) when ``enabled`` is off or the
    aggregates are fewer than ``COARSE_MIN`` or more than ``COARSE_MAX``.

    Device arrays: ``r`` (4 ceil(C / 4),) float, P^T r padded with zeros (what
    ``apply_coarse_inverse`` reads in fours), ``z`` (C,) float, A_c^-1 P^T r; ``inverse``
    (C, ceil(C / 4)) vec4 [1/kg], A_c^-1 with its rows in fours; ``aggregate`` (N,) int32
    (-1: fixed when the aggregates were made), ``colour`` (A,) int32. ``step`` is the step
    length [s] A_c was last probed for (None: not yet).

    Args:
        model: the body.
        enabled: False for block-Jacobi alone (comparisons).
    """

    def __init__(self, model: Model, enabled: bool):
        self.model = model
        d = model.device
        rest, fixed = model.rest.numpy().astype(np.float64), model.fixed.numpy() != 0
        most = COARSE_MAX["cuda" if wp.get_device(d).is_cuda else "cpu"]
        for self.side in COARSE_SIDES:
            aggregate, start, members, cubes = coarse_aggregates(rest, fixed, model.spacing,
                                                                 self.side)
            if len(start) - 1 <= most:
                break
        aggregates = len(start) - 1
        self.size = 3 * aggregates if enabled and COARSE_MIN <= aggregates <= most else 0
        colour, self._partner = np.zeros(1, np.int32), np.zeros((0, 0), np.int32)
        if self.size:
            # A couples phyxels two neighbour links (support radii) apart: cubes this many
            longest = float(model.radii.numpy().max())
            reach = int(np.floor(2.0 * longest / (self.side * model.spacing))) + 1
            colour, self._partner = probe_colours(cubes, reach)
        self.colour = wp.array(colour, dtype=wp.int32, device=d)
        self.aggregate = wp.array(aggregate, dtype=wp.int32, device=d)
        self._members_start = wp.array(start, dtype=wp.int32, device=d)
        self._members = wp.array(members if len(members) else np.zeros(1, np.int32),
                                 dtype=wp.int32, device=d)
        c = max(self.size, 1)
        quads = -(-c // 4)  # the inverse's rows in fours (apply_coarse_inverse)
        self.inverse = wp.zeros((c, quads), dtype=wp.vec4, device=d)
        self.r = wp.zeros(4 * quads, dtype=float, device=d)
        self.z = wp.zeros(c, dtype=float, device=d)
        self._probe = wp.zeros(max(model.count, 1) if self.size else 1, dtype=wp.vec3,
                               device=d)
        self.step: float | None = None

    def ready(self, dt: float) -> bool:
        """Whether the coarse space has an operator for steps of ``dt`` [s]."""
        return bool(self.size) and self.step == dt

    def probe(self, product: Callable[[wp.array], wp.array], dt: float) -> None:
        """A_c = P^T A P for steps of ``dt`` [s] and its inverse (dense, on the host: a few
        thousand unknowns at most), ``product`` giving A x [N s] (N,) vec3 for a velocity x
        [m/s] (N,) vec3. A product with A per colour and axis (``probe_colours``) gives the
        columns of every aggregate of that colour at once: the 100k block's cubes of 5 (A
        reaching 2 cubes: support radii up to 3 spacings) take 125 colours, 375 products,
        where one a column would take 2,475."""
        m = self.model
        size = self.size
        d = m.device
        coarse = np.zeros((size, size))
        rows = np.arange(size // 3)
        for c in np.unique(self.colour.numpy()[:size // 3]):
            partner = self._partner[:, c]
            has = partner >= 0
            for axis in range(3):
                wp.launch(fill_coarse_probe, dim=m.count,
                          inputs=[self.aggregate, self.colour, m.fixed, int(c), axis],
                          outputs=[self._probe], device=d)
                self.restrict(product(self._probe))
                column = self.r.numpy()[:size].reshape(-1, 3)
                for row in range(3):
                    coarse[3 * rows[has] + row, 3 * partner[has] + axis] = column[has, row]
        coarse = 0.5 * (coarse + coarse.T)  # symmetric up to float32 round-off
        # an aggregate parked whole before this probe (a new step length) moves nothing:
        # its rows and columns are 0, and 1 on the diagonal leaves it out of the inverse
        unused = np.diag(coarse) == 0.0
        coarse[unused, unused] = 1.0
        inverse = np.linalg.inv(coarse)
        inverse = 0.5 * (inverse + inverse.T)  # a symmetric preconditioner, for CG
        padded = np.zeros((size, 4 * self.inverse.shape[1]), np.float32)
        padded[:, :size] = inverse
        self.inverse.assign(padded.reshape(size, -1, 4))
        self.step = dt

    def restrict(self, r: wp.array) -> None:
        """P^T r into ``r`` for a residual ``r`` [N s] (N,) vec3. Its blocks are as wide as
        the other summing kernels' though an aggregate has 125 members at most (cubes of 5):
        Warp builds a module once per block width."""
        wp.launch_tiled(restrict_to_coarse, dim=[self.size // 3],
                        inputs=[r, self._members_start, self._members],
                        outputs=[self.r], block_dim=REDUCE_BLOCK, device=self.model.device)

    def solve(self, r: wp.array) -> None:
        """A_c^-1 P^T r into ``z`` for a residual ``r`` [N s] (N,) vec3."""
        self.restrict(r)
        wp.launch_tiled(apply_coarse_inverse, dim=[self.size],
                        inputs=[self.inverse, self.r], outputs=[self.z],
                        block_dim=REDUCE_BLOCK, device=self.model.device)

    def correct(self, cg: ConjugateGradients, guarded: bool, start: bool) -> None:
        """CG's z += S P A_c^-1 P^T r (and p = z at CG's start), and the new r.z (into
        CG_RZ at the start, else CG_RZ_NEW)."""
        m = self.model
        self.solve(cg.r)
        launch_over_blocks(prolong_coarse_correction, m.count,
                           [cg.scalars, cg.going, int(guarded), int(start), self.z,
                            self.aggregate, m.fixed, cg.normal, cg.r, m.count,
                            CG_RZ if start else CG_RZ_NEW],
                           [cg.z, cg.p], m.device)
