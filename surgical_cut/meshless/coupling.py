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

    Attributes: ``weights`` (E,) float per point-phyxel pair, on the device: the kernel
    weight, 0 where a cut hides the phyxel from the point; ``offsets`` (P+1,) and
    ``phyxels`` (E,) int32 the CSR of pairs.
    """

    def __init__(self, model: Model, points: np.ndarray, cuts: wp.Mesh | None = None):
        self.model = model
        d = model.device
        self.points = wp.array(np.asarray(points, np.float64).reshape(-1, 3), dtype=wp.vec3,
                               device=d)
        self.count = len(self.points)
        hood = find_neighbourhoods(model.grid, model.rest, self.points, NODE_POINTS,
                                   SUPPORT_MAX_SPACINGS * model.spacing / SUPPORT_SCALE,
                                   SUPPORT_SCALE, False, d)
        self.offsets, self.phyxels = hood.offsets, hood.indices
        self.alone = int((hood.counts == 0).sum())
        self.weights = wp.zeros(len(self.phyxels), dtype=float, device=d)
        if self.count:
            wp.launch(compute_node_weights, dim=self.count,
                      inputs=[self.points, model.rest, hood.radii, self.offsets, self.phyxels],
                      outputs=[self.weights], device=d)
        self.blind = 0
        if cuts is not None and self.count:
            blind = wp.zeros(1, dtype=wp.int32, device=d)
            wp.launch(hide_node_phyxels, dim=self.count,
                      inputs=[cuts.id, self.points, model.rest, self.offsets, self.phyxels],
                      outputs=[self.weights, blind], device=d)
            self.blind = int(blind.numpy()[0])
        self.u = wp.zeros(self.count, dtype=wp.vec3, device=d)
        self.grad = wp.zeros(self.count, dtype=wp.mat33, device=d)
        self._phyxel_grad = wp.zeros(model.count, dtype=wp.mat33, device=d)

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
