"""World to rest space through the current deformation: where a point of the deformed body
was at rest (the blade cuts the deformed tissue; the splitting cubes and the occlusion
disks live in rest space)."""

from __future__ import annotations

import numpy as np
import warp as wp

from .model import Model, State

__all__ = ["RestMap", "REACH_SPACINGS"]

wp.set_module_options({"enable_backward": False})

#: Phyxels within this many spacings of a point (deformed) map it back...
REACH_SPACINGS = 2.5
#: ...weighted by inverse square distance softened by this many spacings.
SOFT_SPACINGS = 0.5


@wp.kernel
def map_to_rest(grid: wp.uint64, x: wp.array(dtype=wp.vec3), rest: wp.array(dtype=wp.vec3),
                rigid: wp.array(dtype=wp.int32), points: wp.array(dtype=wp.vec3), reach: float,
                soft: float, out: wp.array(dtype=wp.vec3), missed: wp.array(dtype=wp.int32)):
    """X = p - sum_j w_j u_j / sum_j w_j, w = (1 - r^2/R^2)^3 over the phyxels within reach
    R of the deformed point p. A smooth mean on purpose: where the blade's own contact has
    pushed the tissue apart on both sides, the mean puts the blade back where the tissue
    was. Phyxels of rigid pieces (``rigid >= 0``: cut off, loose) do not count. A point
    with no phyxel in reach keeps its position (``missed[0]``)."""
    t = wp.tid()
    p = points[t]
    total = wp.vec3(0.0)
    weight = float(0.0)
    query = wp.hash_grid_query(grid, p, reach)
    j = int(0)
    while wp.hash_grid_query_next(query, j):
        gap = p - x[j]
        r2 = wp.dot(gap, gap)
        if r2 < reach * reach and rigid[j] < 0:
            q = 1.0 - r2 / (reach * reach)
            w = q * q * q / (r2 + soft * soft)
            total += w * (x[j] - rest[j])
            weight += w
    if weight > 0.0:
        out[t] = p - total / weight
    else:
        out[t] = p
        wp.atomic_add(missed, 0, 1)


class RestMap:
    """Maps deformed points back to rest space for one model.

    Args:
        model: the phyxels.
    """

    def __init__(self, model: Model):
        self.model = model
        self._grid = wp.HashGrid(128, 128, 128, device=model.device)
        self._missed = wp.zeros(1, dtype=wp.int32, device=model.device)
        self.missed = 0

    def __call__(self, state: State, points: np.ndarray, rigid: wp.array) -> np.ndarray:
        """Rest positions [m] (P, 3) of deformed points [m] (P, 3), ignoring the phyxels of
        rigid pieces (``Pieces.piece``); ``missed`` counts the points that no phyxel reaches
        (kept as they are: outside the tissue)."""
        m = self.model
        pts = np.asarray(points, np.float64).reshape(-1, 3)
        if len(pts) == 0 or m.count == 0:
            self.missed = len(pts)
            return pts.copy()
        reach = REACH_SPACINGS * m.spacing
        self._grid.build(state.x, radius=reach)
        out = wp.zeros(len(pts), dtype=wp.vec3, device=m.device)
        self._missed.zero_()
        wp.launch(map_to_rest, dim=len(pts),
                  inputs=[self._grid.id, state.x, m.rest, rigid,
                          wp.array(pts, dtype=wp.vec3, device=m.device), reach,
                          SOFT_SPACINGS * m.spacing],
                  outputs=[out, self._missed], device=m.device)
        self.missed = int(self._missed.numpy()[0])
        return out.numpy().astype(np.float64)
