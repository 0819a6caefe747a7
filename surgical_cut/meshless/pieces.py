"""Pieces of the body after cuts, and the rigid motion of those too small to be elastic.

The paper (§9) warns that phyxels a cut isolates make a meshless body unstable: with one,
two or three neighbours left, a phyxel's moment matrix cannot carry a deformation
gradient. ``Pieces.update`` labels the connected pieces of the bond graph (pairs with
weight > 0) on the device; a piece of at most ``RIGID_PHYXELS`` phyxels that nothing holds
moves as one rigid body: after each substep its phyxels are put where the best rotation
and translation of their rest shape takes them (shape matching, Müller et al. 2005), with
velocities to match. Larger pieces stay elastic.

A piece that nothing holds and that has fallen away from the body has nothing left to
meet (the scene has no floor): ``Pieces.park`` fixes it where it is, so that it costs no
motion and the rest of the body can come to rest and sleep.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from .launch import device_lanes
from .model import Model, State

__all__ = ["Pieces", "PieceStats", "RIGID_PHYXELS", "LABEL_LANES"]

wp.set_module_options({"enable_backward": False})

#: Pieces of at most this many phyxels move rigidly (an elastic piece needs neighbours
#: enough for a gradient: four not in a plane, more for the quadratic fit).
RIGID_PHYXELS = 8
#: Room for this many rigid pieces at first (doubled when a cut makes more).
RIGID_CAPACITY = 16


@dataclass
class PieceStats:
    """After an ``update``: ``pieces`` connected pieces, ``rigid_pieces`` of them moved
    rigidly, holding ``rigid_phyxels``; ``free_pieces`` held by no fixed phyxel (the body's
    own pieces cut loose), ``parked_pieces`` of them fixed where they fell."""

    pieces: int = 1
    rigid_pieces: int = 0
    rigid_phyxels: int = 0
    free_pieces: int = 0
    parked_pieces: int = 0


#: Threads a phyxel in ``spread_piece_labels``, by device: as in the gather of A x
#: (``implicit.solver.PRODUCT_LANES``), a GPU's threads are few at 100k phyxels and a row's
#: 30 bonds a long chain of reads for one, over the several rounds of a labelling; a CPU
#: runs one thread anyway.
LABEL_LANES = {"cpu": 1, "cuda": 4}


@wp.kernel
def spread_piece_labels(base: wp.array(dtype=wp.int32), degree: wp.array(dtype=wp.int32),
                        stride: int, neighbours: wp.array(dtype=wp.int32),
                        pair_weights: wp.array(dtype=float), count: int, lanes: int,
                        labels: wp.array(dtype=wp.int32), changed: wp.array(dtype=wp.int32)):
    """One round of min-label spreading over bonds, both ways, plus a pointer jump; at the
    fixed point each phyxel holds the smallest index of its piece. A label is pushed only
    to a neighbour that holds a larger one: after the first rounds most hold the same, and
    an atomic a bond cost more than the reads. Launched over ``lanes`` * ``count``
    threads: thread lane * count + i takes every lanes-th bond of phyxel i from the
    lane-th (the minimum is the same whichever thread finds it)."""
    lane = wp.tid() // count
    i = wp.tid() - lane * count
    own = labels[i]
    best = wp.min(own, labels[own])
    for s in range(lane, degree[i], lanes):
        k = base[i] + s * stride
        if pair_weights[k] > 0.0:
            j = neighbours[k]
            theirs = labels[j]
            best = wp.min(best, theirs)
            if theirs > best:
                if wp.atomic_min(labels, j, best) > best:
                    changed[0] = 1
    if own > best:
        if wp.atomic_min(labels, i, best) > best:
            changed[0] = 1


@wp.kernel
def count_piece_roots(labels: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32)):
    """Phyxels that label their own piece: one a piece, once the labels are spread."""
    i = wp.tid()
    if labels[i] == i:
        wp.atomic_add(count, 0, 1)


@wp.kernel
def sum_piece_momenta(piece: wp.array(dtype=wp.int32), mass: wp.array(dtype=float),
                      x: wp.array(dtype=wp.vec3), weighted: wp.array(dtype=wp.vec3)):
    j = wp.tid()
    p = piece[j]
    if p >= 0:
        wp.atomic_add(weighted, p, mass[j] * x[j])


@wp.kernel
def sum_piece_moments(piece: wp.array(dtype=wp.int32), mass: wp.array(dtype=float),
                      x: wp.array(dtype=wp.vec3), rest: wp.array(dtype=wp.vec3),
                      weighted: wp.array(dtype=wp.vec3), piece_mass: wp.array(dtype=float),
                      rest_centre: wp.array(dtype=wp.vec3), moment: wp.array(dtype=wp.mat33)):
    """A_pq = sum m (x - c)(x0 - c0)^T per piece [kg m^2]."""
    j = wp.tid()
    p = piece[j]
    if p >= 0:
        c = weighted[p] / piece_mass[p]
        wp.atomic_add(moment, p, mass[j] * wp.outer(x[j] - c, rest[j] - rest_centre[p]))


@wp.kernel
def fit_piece_rotations(moment: wp.array(dtype=wp.mat33), rotation: wp.array(dtype=wp.mat33)):
    """The rotation of each piece: the orthogonal factor of A_pq (det +1). A flat or
    straight piece leaves A_pq rank-deficient, its rotation about the missing axes free:
    a touch of the last rotation fills them in, so it keeps the one it had."""
    p = wp.tid()
    u = wp.mat33()
    sigma = wp.vec3()
    v = wp.mat33()
    a = moment[p]
    size = wp.trace(a)
    if size <= 0.0:  # one phyxel: nothing to turn
        return
    # scaled to order one: svd3's tolerances are absolute, and A_pq is ~1e-7 kg m^2
    wp.svd3(a / size + 1.0e-3 * rotation[p], u, sigma, v)
    r = u * wp.transpose(v)
    if wp.determinant(r) < 0.0:  # flip the axis of the smallest singular value
        flip = wp.identity(n=3, dtype=float)
        flip[2, 2] = -1.0
        r = u * flip * wp.transpose(v)
    rotation[p] = r


@wp.kernel
def place_rigid_phyxels(piece: wp.array(dtype=wp.int32), rest: wp.array(dtype=wp.vec3),
                        weighted: wp.array(dtype=wp.vec3), piece_mass: wp.array(dtype=float),
                        rest_centre: wp.array(dtype=wp.vec3),
                        rotation: wp.array(dtype=wp.mat33), dt: float,
                        x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3)):
    j = wp.tid()
    p = piece[j]
    if p >= 0:
        goal = weighted[p] / piece_mass[p] + rotation[p] * (rest[j] - rest_centre[p])
        v[j] = v[j] + (goal - x[j]) / dt
        x[j] = goal


class Pieces:
    """The pieces of one model and the rigid ones' motion.

    ``piece`` (N,) int32 on the device: the rigid piece of each phyxel, -1 for elastic ones.
    The rigid pieces' arrays have room for ``capacity`` pieces, which only grows (doubling)
    and is what a captured frame depends on: ``version`` changes when it grows. A new set of
    rigid pieces within it is assigned in place, so that the frames after a cut that cuts
    a phyxel loose still replay their graph (on the 100k block, a new graph a few frames
    apart: each first frame of a kind runs uncaptured, its CG launch by launch).

    Args:
        model: the body.
        lanes: threads a phyxel in the labelling (None: ``LABEL_LANES`` of the device).
    """

    def __init__(self, model: Model, lanes: int | None = None):
        self.model = model
        d = model.device
        self.lanes = device_lanes(LABEL_LANES, d, lanes)
        n = max(model.count, 1)
        self.labels = wp.zeros(n, dtype=wp.int32, device=d)
        self.piece = wp.full(n, -1, dtype=wp.int32, device=d)
        self._changed = wp.zeros(1, dtype=wp.int32, device=d)
        self._roots = wp.zeros(1, dtype=wp.int32, device=d)
        self._labelled = False  # whether ``stats`` come from a labelling of the bonds
        self._piece_mass = wp.zeros(0, dtype=float, device=d)
        self._rest_centre = wp.zeros(0, dtype=wp.vec3, device=d)
        self._weighted = wp.zeros(0, dtype=wp.vec3, device=d)
        self._moment = wp.zeros(0, dtype=wp.mat33, device=d)
        self._rotation = wp.zeros(0, dtype=wp.mat33, device=d)
        self.rigid_count = 0
        self.capacity = 0
        self.version = 0
        self.stats = PieceStats(pieces=1 if model.count else 0)
        self._fixed = model.fixed.numpy().copy()  # the scene's clamps, before any parking
        self._free: list[np.ndarray] = []  # phyxels of each free piece not parked yet
        self.parked = 0
        #: how many times the pieces have been classified from a read-back of every label
        #: (``update`` at its first labelling or a new piece count, ``park``); 0 after
        #: ``reset``
        self.classifications = 0

    def reset(self) -> None:
        """One piece again, nothing rigid or parked."""
        self.piece.fill_(-1)
        self.rigid_count = 0
        if self.parked:
            self.model.fixed.assign(self._fixed)
        self._free, self.parked = [], 0
        self.stats = PieceStats(pieces=1 if self.model.count else 0)
        self._labelled = False
        self.classifications = 0

    def update(self) -> PieceStats:
        """Labels the pieces of the current bonds and picks the rigid ones. Between two
        labellings bonds only go (cuts and tears sever them), so pieces only split: as many
        pieces as the last labelling found are the same pieces, and then only their count
        is read back (not the labels of every phyxel)."""
        if self.model.count == 0:
            return self.stats
        self._spread_labels()
        if self._labelled:
            self._roots.zero_()
            wp.launch(count_piece_roots, dim=self.model.count, inputs=[self.labels],
                      outputs=[self._roots], device=self.model.device)
            if int(self._roots.numpy()[0]) == self.stats.pieces:
                return self.stats
        return self._classify()

    def _spread_labels(self) -> None:
        """Each phyxel's label: the smallest index in its piece of the current bonds."""
        m = self.model
        self.labels.assign(np.arange(m.count, dtype=np.int32))
        changed = 1
        while changed:  # a few rounds per check: the jumps halve the distances
            self._changed.zero_()
            for _ in range(4):
                wp.launch(spread_piece_labels, dim=self.lanes * m.count,
                          inputs=[m.edge_base, m.degree, m.edge_stride, m.neighbours,
                                  m.pair_weights, m.count, self.lanes],
                          outputs=[self.labels, self._changed], device=m.device)
            changed = int(self._changed.numpy()[0])

    def _classify(self) -> PieceStats:
        """The pieces of the spread labels: sizes, which are held, which move rigidly."""
        self.classifications += 1
        m = self.model
        labels = self.labels.numpy()
        roots, inverse, sizes = np.unique(labels, return_inverse=True, return_counts=True)
        held = np.zeros(len(roots), bool)
        held[inverse[m.fixed.numpy() != 0]] = True  # parked pieces too: they do not move
        rigid = (sizes <= RIGID_PHYXELS) & ~held
        rigid_index = np.full(len(roots), -1, np.int32)
        rigid_index[rigid] = np.arange(int(rigid.sum()), dtype=np.int32)
        piece = rigid_index[inverse]
        count = int(rigid.sum())
        self._set_rigid(piece, count)
        order = np.argsort(inverse, kind="stable")
        members = np.split(order, np.cumsum(sizes)[:-1])
        self._free = [members[k] for k in np.flatnonzero(~held)]
        self.stats = PieceStats(len(roots), count, int(sizes[rigid].sum()),
                                len(self._free) + self.parked, self.parked)
        self._labelled = True
        return self.stats

    def park(self, state: State, down: np.ndarray, floor: float) -> int:
        """Fixes, where they are, the free pieces lying wholly beyond ``floor`` [m] along the
        unit vector ``down`` (gravity's direction). Returns how many it parked; reads the
        positions back only while a free piece exists."""
        if not self._free:
            return 0
        depth = state.x.numpy()[:self.model.count].astype(np.float64) @ down
        fallen = [p for p in self._free if depth[p].min() > floor]
        if not fallen:
            return 0
        fixed = self.model.fixed.numpy().copy()
        v = state.v.numpy().copy()
        for p in fallen:
            fixed[p] = 1
            v[p] = 0.0  # at rest from now on, as the next substep would leave them
        self.model.fixed.assign(fixed)
        state.v.assign(v)
        self.parked += len(fallen)
        self._classify()  # parked pieces are held now: neither free nor rigid
        return len(fallen)

    def _set_rigid(self, piece: np.ndarray, count: int) -> None:
        m = self.model
        d = m.device
        old = self.piece.numpy()[:m.count]
        if count == self.rigid_count and np.array_equal(old, piece):
            return
        self.piece.assign(piece)
        self.rigid_count = count
        if count > self.capacity:
            self.capacity = max(RIGID_CAPACITY, 1 << (count - 1).bit_length())
            self.version += 1
            self._piece_mass = wp.zeros(self.capacity, dtype=float, device=d)
            self._rest_centre = wp.zeros(self.capacity, dtype=wp.vec3, device=d)
            self._weighted = wp.zeros(self.capacity, dtype=wp.vec3, device=d)
            self._moment = wp.zeros(self.capacity, dtype=wp.mat33, device=d)
            self._rotation = wp.zeros(self.capacity, dtype=wp.mat33, device=d)
        if self.capacity == 0:
            return
        mass = m.mass.numpy().astype(np.float64)
        rest = m.rest.numpy().astype(np.float64)
        member = piece >= 0
        # the slots past ``count`` weigh 1 kg at the origin: no phyxel refers to them
        piece_mass = np.ones(self.capacity)
        centre = np.zeros((self.capacity, 3))
        piece_mass[:count] = np.bincount(piece[member], mass[member], minlength=count)
        for a in range(3):
            centre[:count, a] = np.bincount(piece[member], mass[member] * rest[member, a],
                                            minlength=count) / piece_mass[:count]
        self._piece_mass.assign(piece_mass)
        self._rest_centre.assign(centre)
        self._rotation.assign(np.tile(np.eye(3), (self.capacity, 1, 1)))

    def project(self, state: State, dt: float) -> None:
        """Moves the rigid pieces' phyxels of ``state`` onto their best rigid motion; the
        velocity change is what that move takes over a substep of ``dt`` [s]. Nothing
        before the first rigid piece; from then on, whether or not one is left (so that
        the frame's graph stands)."""
        if self.capacity == 0:
            return
        m = self.model
        d = m.device
        self._weighted.zero_()
        self._moment.zero_()
        wp.launch(sum_piece_momenta, dim=m.count, inputs=[self.piece, m.mass, state.x],
                  outputs=[self._weighted], device=d)
        wp.launch(sum_piece_moments, dim=m.count,
                  inputs=[self.piece, m.mass, state.x, m.rest, self._weighted,
                          self._piece_mass, self._rest_centre],
                  outputs=[self._moment], device=d)
        wp.launch(fit_piece_rotations, dim=self.capacity, inputs=[self._moment],
                  outputs=[self._rotation], device=d)
        wp.launch(place_rigid_phyxels, dim=m.count,
                  inputs=[self.piece, m.rest, self._weighted, self._piece_mass,
                          self._rest_centre, self._rotation, dt],
                  outputs=[state.x, state.v], device=d)
