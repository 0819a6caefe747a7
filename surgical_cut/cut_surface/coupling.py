"""Surface coupling (eq. 5): points in rest space follow the phyxels in their kernel."""

from __future__ import annotations

import numpy as np
import warp as wp

from ..meshless.solver_base import SolverBase
from ..meshless.mls import SUPPORT_MAX_SPACINGS, SUPPORT_SCALE, find_neighbourhoods
from ..meshless.mls_kernels import compute_support_radii
from ..meshless.model import Model, State
from .coupling_kernels import (compute_node_weights, copy_node_rows, hide_node_phyxels,
                               interpolate_node_displacements)

__all__ = ["NodeCoupling", "NODE_POINTS", "row_reach", "row_radii"]

#: A node's kernel radius is SUPPORT_SCALE times the distance holding its NODE_POINTS nearest
#: phyxels: grid nodes lie up to a cell outside the body, where the phyxels are one-sided.
NODE_POINTS = 8


def row_reach(model: Model) -> float:
    """The farthest [m] a point's phyxels lie from it: its kernel radius is at most
    ``SUPPORT_MAX_SPACINGS`` spacings (``find_neighbourhoods``' cap), so a cut triangle
    farther than this from a point lies between it and none of its phyxels."""
    return SUPPORT_MAX_SPACINGS * model.spacing


def _nearest_cap(model: Model) -> float:
    """[m] the farthest a point's ``NODE_POINTS`` nearest phyxels are looked for."""
    return SUPPORT_MAX_SPACINGS * model.spacing / SUPPORT_SCALE


def row_radii(model: Model, points: np.ndarray) -> np.ndarray:
    """The kernel radius [m] (P,) float32 of the row ``NodeCoupling`` gives each point of
    ``points`` [m] (P, 3), the same kernel with the same arguments: its phyxels lie strictly
    within it, so a cut triangle no nearer the point lies between it and none of them."""
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    radii = wp.zeros(len(pts), dtype=float, device=model.device)
    if len(pts):
        wp.launch(compute_support_radii, dim=len(pts),
                  inputs=[model.grid.id, model.rest,
                          wp.array(pts, dtype=wp.vec3, device=model.device), NODE_POINTS,
                          _nearest_cap(model), SUPPORT_SCALE, 0],
                  outputs=[radii], device=model.device)
    return radii.numpy()


class NodeCoupling:
    """The kernel of each point: the phyxels it follows, with a weight per pair.

    Args:
        model: the phyxels.
        points: rest positions [m] (P, 3) (grid nodes of the surface, or probes).
        cuts: BVH of every cut triangle so far (rest space), or None: a point follows only
            the phyxels it sees past them (§7; a point that would see none keeps them all
            and is counted in ``blind``).
        keys: (P,) int64, a name per point (grid node keys), for ``update``.

    Attributes: ``weights`` (E,) float per point-phyxel pair, on the device: the kernel
    weight, 0 where a cut hides the phyxel from the point; ``offsets`` (P+1,) and
    ``phyxels`` (E,) int32 the CSR of pairs.
    """

    def __init__(self, model: Model, points: np.ndarray, cuts: wp.Mesh | None = None,
                 keys: np.ndarray | None = None):
        d = model.device
        pts = np.asarray(points, np.float64).reshape(-1, 3)
        at = wp.array(pts, dtype=wp.vec3, device=d)
        hood = find_neighbourhoods(model.grid, model.rest, at, NODE_POINTS,
                                   _nearest_cap(model), SUPPORT_SCALE, False, d)
        raw = wp.zeros(len(hood.indices), dtype=float, device=d)
        if len(pts):
            wp.launch(compute_node_weights, dim=len(pts),
                      inputs=[at, model.rest, hood.radii, hood.offsets, hood.indices],
                      outputs=[raw], device=d)
        host_offsets = np.zeros(len(pts) + 1, np.int32)
        np.cumsum(hood.counts, out=host_offsets[1:])
        self._set_rows(model, np.arange(len(pts), dtype=np.int64) if keys is None
                       else np.asarray(keys), at, hood.offsets, host_offsets, hood.indices,
                       raw, wp.clone(raw), wp.zeros(len(pts), dtype=wp.int32, device=d))
        if cuts is not None:
            self._hide(cuts)

    def _set_rows(self, model: Model, keys: np.ndarray, points: wp.array, offsets: wp.array,
                  host_offsets: np.ndarray, phyxels: wp.array, raw: wp.array,
                  weights: wp.array, blind: wp.array) -> None:
        """This coupling from its rows (device arrays, and ``offsets`` on the host too):
        ``raw`` the kernel weights before any cut hid a pair, ``blind`` (P,) 1 for a point
        that sees no phyxel past the cuts and keeps them all."""
        self.model, self.keys, self.points, self.count = model, keys, points, len(points)
        self.offsets, self.phyxels, self.raw, self.weights = offsets, phyxels, raw, weights
        self._host_offsets, self._blind = host_offsets, blind
        d = model.device
        self.u = wp.zeros(self.count, dtype=wp.vec3, device=d)
        self.grad = wp.zeros(self.count, dtype=wp.mat33, device=d)
        self._phyxel_grad = wp.zeros(model.count, dtype=wp.mat33, device=d)

    def _hide(self, cuts: wp.Mesh) -> None:
        """Hides the pairs that ``cuts`` come between (``hide_node_phyxels``)."""
        if self.count:
            m = self.model
            wp.launch(hide_node_phyxels, dim=self.count,
                      inputs=[cuts.id, self.points, m.rest, self.offsets, self.phyxels,
                              self.raw],
                      outputs=[self.weights, self._blind], device=m.device)

    # counted when asked: updating the coupling reads nothing back from the device
    @property
    def alone(self) -> int:
        """Points with no phyxel in their kernel."""
        return int((np.diff(self._host_offsets) == 0).sum())

    @property
    def blind(self) -> int:
        """Points that see no phyxel past the cuts (they keep them all, unhidden)."""
        return int(self._blind.numpy().sum())

    def update(self, keys: np.ndarray, points: np.ndarray, rows_from: "NodeCoupling | None",
               new_cuts: wp.Mesh) -> "NodeCoupling":
        """The coupling after a cut, equal to ``NodeCoupling(model, points, cuts, keys)``
        with ``cuts`` every cut so far: the points begin with this coupling's (a cut appends
        the nodes it needs, ``SplittingCubes.node_keys``), which keep their rows, hidden by
        ``new_cuts`` (this cut's triangles) only, as a cut only ever hides more. Each new
        point takes its row from ``rows_from``, a coupling whose rows every cut so far has
        hidden (``rows``), or, where that is None, a row of its own that no earlier cut
        reaches. The rows are joined on the device. With no new point (most cutting frames)
        this coupling is hidden in place and returned: nothing is allocated or copied.

        Args:
            keys: (P,) int64, the points' names, this coupling's first; ``points`` [m]
                (P, 3) their rest positions; ``new_cuts``: BVH of this cut's triangles.

        Raises:
            ValueError: ``keys`` does not begin with this coupling's keys, or ``rows_from``
                lacks a new point.
        """
        keys = np.asarray(keys)
        n = self.count
        if len(keys) < n or not np.array_equal(keys[:n], self.keys):
            raise ValueError("the points of an update must begin with the coupling's own")
        if len(keys) == n:
            self._hide(new_cuts)
            return self
        if rows_from is None:
            pts = np.asarray(points, np.float64).reshape(-1, 3)
            fresh = NodeCoupling(self.model, pts[n:], None, keys[n:])
        else:
            fresh = rows_from.rows(keys[n:])
        d = self.model.device
        pairs, fresh_pairs = int(self._host_offsets[-1]), int(fresh._host_offsets[-1])
        offsets = np.concatenate([self._host_offsets, fresh._host_offsets[1:] + pairs])

        def joined(a: wp.array, b: wp.array, count_a: int, count_b: int,
                   least: int = 0) -> wp.array:
            out = wp.zeros(max(count_a + count_b, least), dtype=a.dtype, device=d)
            if count_a:
                wp.copy(out, a, count=count_a)
            if count_b:
                wp.copy(out, b, dest_offset=count_a, count=count_b)
            return out

        merged = NodeCoupling.__new__(NodeCoupling)
        merged._set_rows(self.model, keys,
                         joined(self.points, fresh.points, n, fresh.count),
                         wp.array(offsets, dtype=wp.int32, device=d), offsets,
                         # pair arrays hold one entry of padding when empty
                         *(joined(getattr(self, name), getattr(fresh, name), pairs, fresh_pairs,
                                  1) for name in ("phyxels", "raw", "weights")),
                         joined(self._blind, fresh._blind, n, fresh.count))
        merged._hide(new_cuts)
        return merged

    def rows(self, keys: np.ndarray) -> "NodeCoupling":
        """The rows of the points named ``keys`` (K,) int64, each one of this coupling's, as
        a coupling of their own in that order: points, pairs, kernel weights, and the
        weights and blind flags as the cuts so far left them (copied on the device).

        Raises:
            ValueError: a key that is not one of this coupling's.
        """
        keys = np.asarray(keys, np.int64)
        order = np.argsort(self.keys, kind="stable")
        at = order[np.minimum(np.searchsorted(self.keys, keys, sorter=order),
                              max(len(order) - 1, 0))] if len(order) else order
        if len(at) != len(keys) or not np.array_equal(self.keys[at], keys):
            raise ValueError("rows asked for a point the coupling does not have")
        host_offsets = np.zeros(len(keys) + 1, np.int32)
        np.cumsum(np.diff(self._host_offsets)[at], out=host_offsets[1:])
        d = self.model.device
        size = max(int(host_offsets[-1]), 1)  # pair arrays hold one entry of padding
        taken = [wp.zeros(len(keys), dtype=wp.vec3, device=d),
                 wp.zeros(size, dtype=wp.int32, device=d), wp.zeros(size, dtype=float, device=d),
                 wp.zeros(size, dtype=float, device=d),
                 wp.zeros(len(keys), dtype=wp.int32, device=d)]
        offsets = wp.array(host_offsets, dtype=wp.int32, device=d)
        if len(keys):
            wp.launch(copy_node_rows, dim=len(keys),
                      inputs=[wp.array(at.astype(np.int32), dtype=wp.int32, device=d),
                              self.points, self.offsets, self.phyxels, self.raw, self.weights,
                              self._blind, offsets],
                      outputs=taken, device=d)
        points, phyxels, raw, weights, blind = taken
        out = NodeCoupling.__new__(NodeCoupling)
        out._set_rows(self.model, keys, points, offsets, host_offsets, phyxels, raw, weights,
                      blind)
        return out

    def displacements(self, solver: SolverBase, state: State) -> tuple[wp.array, wp.array]:
        """Displacements [m] (P,) vec3 and gradients [-] (P,) mat33 of the points (eq. 5),
        device arrays owned by this object (overwritten by the next call)."""
        m = self.model
        grads = solver.gradients(state, self._phyxel_grad)
        if self.count:
            wp.launch(interpolate_node_displacements, dim=self.count,
                      inputs=[self.points, m.rest, state.x, grads, self.offsets, self.phyxels,
                              self.weights],
                      outputs=[self.u, self.grad], device=m.device)
        return self.u, self.grad
