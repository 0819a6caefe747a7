"""Surface coupling (eq. 5): points in rest space follow the phyxels in their kernel."""

from __future__ import annotations

import numpy as np
import warp as wp

from ..occlusion.kernels import hide_node_phyxels
from .kernels import compute_node_weights, interpolate_node_displacements
from .model import SUPPORT_MAX_SPACINGS, SUPPORT_SCALE, Model, State, find_neighbourhoods
from .solver import Solver

__all__ = ["NodeCoupling", "NODE_POINTS"]

#: A node's kernel radius is SUPPORT_SCALE times the distance holding its NODE_POINTS nearest
#: phyxels: grid nodes lie up to a cell outside the body, where the phyxels are one-sided.
NODE_POINTS = 8


class NodeCoupling:
    """The kernel of each point: the phyxels it follows, with a weight per pair.

    Args:
        model: the phyxels.
        points: rest positions [m] (P, 3) (grid nodes of the surface, or probes).
        cuts: BVH of every cut triangle so far (rest space), or None: a point follows only
            the phyxels it sees past them (§7; a point that would see none keeps them all
            and is counted in ``blind``).
        keys: (P,) int64 sorted, a name per point (grid node keys), for ``update``.

    Attributes: ``weights`` (E,) float per point-phyxel pair, on the device: the kernel
    weight, 0 where a cut hides the phyxel from the point; ``offsets`` (P+1,) and
    ``phyxels`` (E,) int32 the CSR of pairs.
    """

    def __init__(self, model: Model, points: np.ndarray, cuts: wp.Mesh | None = None,
                 keys: np.ndarray | None = None):
        self.model = model
        d = model.device
        pts = np.asarray(points, np.float64).reshape(-1, 3)
        self.keys = np.arange(len(pts), dtype=np.int64) if keys is None else np.asarray(keys)
        self.points = wp.array(pts, dtype=wp.vec3, device=d)
        self.count = len(self.points)
        hood = find_neighbourhoods(model.grid, model.rest, self.points, NODE_POINTS,
                                   SUPPORT_MAX_SPACINGS * model.spacing / SUPPORT_SCALE,
                                   SUPPORT_SCALE, False, d)
        self.offsets, self.phyxels = hood.offsets, hood.indices
        self.alone = int((hood.counts == 0).sum())
        #: kernel weights before any cut hid a pair
        self.raw = wp.zeros(len(self.phyxels), dtype=float, device=d)
        if self.count:
            wp.launch(compute_node_weights, dim=self.count,
                      inputs=[self.points, model.rest, hood.radii, self.offsets, self.phyxels],
                      outputs=[self.raw], device=d)
        self.weights = wp.clone(self.raw)
        self._blind = wp.zeros(self.count, dtype=wp.int32, device=d)
        self.blind = 0
        if cuts is not None:
            self._hide(cuts)
        self._buffers()

    def _hide(self, cuts: wp.Mesh) -> None:
        """Hides the pairs that ``cuts`` come between (``hide_node_phyxels``)."""
        if self.count:
            m = self.model
            wp.launch(hide_node_phyxels, dim=self.count,
                      inputs=[cuts.id, self.points, m.rest, self.offsets, self.phyxels,
                              self.raw],
                      outputs=[self.weights, self._blind], device=m.device)
            self.blind = int(self._blind.numpy().sum())

    def _buffers(self) -> None:
        d = self.model.device
        self.u = wp.zeros(self.count, dtype=wp.vec3, device=d)
        self.grad = wp.zeros(self.count, dtype=wp.mat33, device=d)
        self._phyxel_grad = wp.zeros(self.model.count, dtype=wp.mat33, device=d)

    def update(self, keys: np.ndarray, points: np.ndarray, cuts: wp.Mesh,
               new_cuts: wp.Mesh) -> "NodeCoupling":
        """The coupling after a cut, equal to ``NodeCoupling(model, points, cuts, keys)``
        at a fraction of its cost: a point kept from this coupling (same key) keeps its row
        and has it hidden by ``new_cuts`` (this cut's triangles) only, as a cut only ever
        hides more; a new point gets a row of its own against ``cuts`` (all so far).

        Args:
            keys: (P,) int64 sorted, the points' names; ``points`` [m] (P, 3) their rest
                positions; ``cuts``, ``new_cuts``: BVHs of all cut triangles and of the new.
        """
        keys = np.asarray(keys)
        pos = np.clip(np.searchsorted(self.keys, keys), 0, max(len(self.keys) - 1, 0))
        kept = (self.keys[pos] == keys) if len(self.keys) else np.zeros(len(keys), bool)
        pts = np.asarray(points, np.float64).reshape(-1, 3)
        fresh = NodeCoupling(self.model, pts[~kept], cuts, keys[~kept])
        # one pool of rows: this coupling's, then the fresh ones; each point takes its own
        offsets = [self.offsets.numpy(), fresh.offsets.numpy() + self.offsets.numpy()[-1]]
        start = np.concatenate([offsets[0][:-1], offsets[1][:-1]])
        count = np.concatenate([np.diff(offsets[0]), np.diff(offsets[1])])
        row = np.where(kept, pos, len(self.keys) + np.cumsum(~kept) - 1)
        lengths = count[row]
        out = np.zeros(len(keys) + 1, np.int64)
        np.cumsum(lengths, out=out[1:])
        take = np.repeat(start[row] - out[:-1], lengths) + np.arange(out[-1])
        pool = {name: np.concatenate([getattr(self, name).numpy(), getattr(fresh, name).numpy()])
                for name in ("phyxels", "raw", "weights")}
        blind = np.concatenate([self._blind.numpy(), fresh._blind.numpy()])[row]

        d = self.model.device
        merged = object.__new__(NodeCoupling)
        merged.model, merged.keys, merged.count = self.model, keys, len(keys)
        merged.points = wp.array(pts, dtype=wp.vec3, device=d)
        merged.offsets = wp.array(out.astype(np.int32), dtype=wp.int32, device=d)
        merged.phyxels = wp.array(pool["phyxels"][take], dtype=wp.int32, device=d)
        merged.raw = wp.array(pool["raw"][take], dtype=float, device=d)
        merged.weights = wp.array(pool["weights"][take], dtype=float, device=d)
        merged._blind = wp.array(blind.astype(np.int32), dtype=wp.int32, device=d)
        merged.alone = int((lengths == 0).sum())
        merged._hide(new_cuts)
        merged._buffers()
        return merged

    def displacements(self, solver: Solver, state: State) -> tuple[wp.array, wp.array]:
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
