"""World to rest space through the current deformation: where a point of the deformed body
was at rest (the blade cuts the deformed tissue; the splitting cubes and the occlusion
disks live in rest space)."""

from __future__ import annotations

import numpy as np
import warp as wp

from .control import Control, ToolCapsule
from .mls import hash_grid
from .model import Model, State

__all__ = ["RestMap", "REACH_SPACINGS"]

wp.set_module_options({"enable_backward": False})

#: Phyxels within this many spacings of a point (deformed) map it back (a wider mean mixes
#: the two sides of a cut: at 2.5 spacings, the blade finishing the ``circle`` beside the
#: bridge that still holds the sagging cylinder maps into the cylinder, which has swung
#: well down about the bridge, and leaves the bridge's bottom uncut)...
REACH_SPACINGS = 1.5
#: ...weighted by inverse square distance softened by this many spacings.
SOFT_SPACINGS = 0.5


@wp.func
def compute_rest_point(grid: wp.uint64, x: wp.array(dtype=wp.vec3),
                       rest: wp.array(dtype=wp.vec3), rigid: wp.array(dtype=wp.int32),
                       p: wp.vec3, reach: float, soft: float):
    """X = p - sum_j w_j u_j / sum_j w_j, w = (1 - r^2/R^2)^3 / (r^2 + soft^2) over the
    phyxels within reach R of the deformed point p [m]. A smooth mean on purpose: where the
    blade's own contact has pushed the tissue apart on both sides, the mean puts the blade
    back where the tissue was. Phyxels of rigid pieces (``rigid >= 0``: cut off, loose) do
    not count. A point with no phyxel in reach keeps its position (it is outside the
    tissue)."""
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
        return p - total / weight
    return p


@wp.kernel
def map_to_rest(grid: wp.uint64, x: wp.array(dtype=wp.vec3), rest: wp.array(dtype=wp.vec3),
                rigid: wp.array(dtype=wp.int32), points: wp.array(dtype=wp.vec3), reach: float,
                soft: float, out: wp.array(dtype=wp.vec3)):
    """Rest positions of deformed points (``compute_rest_point``)."""
    t = wp.tid()
    out[t] = compute_rest_point(grid, x, rest, rigid, points[t], reach, soft)


@wp.kernel
def release_pierced_tool(grid: wp.uint64, x: wp.array(dtype=wp.vec3),
                         rest: wp.array(dtype=wp.vec3), rigid: wp.array(dtype=wp.int32),
                         shape: wp.uint64, reach: float, soft: float,
                         tool: wp.array(dtype=ToolCapsule)):
    """A tool whose blade tip at the frame's end (``tool[0].a_end``), mapped to rest space,
    and the point a contact radius up the blade from it both lie inside the body's initial
    surface (``shape``, winding number) has pierced the tissue or stands in its own cut: its
    contact radius (``tool[0].radius``) drops to 0 (see ``Control``)."""
    radius = tool[0].radius
    if radius <= 0.0:
        return
    tip = compute_rest_point(grid, x, rest, rigid, tool[0].a_end, reach, soft)
    axis = tool[0].b_end - tool[0].a_end
    up = tip
    if wp.length(axis) > 0.0:
        up = tip + radius * wp.normalize(axis)
    a = wp.mesh_query_point_sign_winding_number(shape, tip, 1.0e10, 2.0, 0.5)
    b = wp.mesh_query_point_sign_winding_number(shape, up, 1.0e10, 2.0, 0.5)
    if a.result and a.sign < 0.0 and b.result and b.sign < 0.0:
        tool[0].radius = 0.0


class RestMap:
    """Maps deformed points back to rest space for one model. Its point buffers only grow,
    so that mapping the blade tip every frame allocates nothing.

    Args:
        model: the phyxels.
    """

    def __init__(self, model: Model):
        self.model = model
        self._grid = hash_grid(model.count, model.device)
        self._points = wp.zeros(0, dtype=wp.vec3, device=model.device)
        self._out = wp.zeros(0, dtype=wp.vec3, device=model.device)

    def __call__(self, state: State, points: np.ndarray, rigid: wp.array) -> np.ndarray:
        """Rest positions [m] (P, 3) of deformed points [m] (P, 3), ignoring the phyxels of
        rigid pieces (``Pieces.piece``); a point that no phyxel reaches (outside the
        tissue) is kept as it is."""
        m = self.model
        pts = np.asarray(points, np.float64).reshape(-1, 3)
        if len(pts) == 0 or m.count == 0:
            return pts.copy()
        n = len(pts)
        if n > len(self._points):
            self._points = wp.zeros(n, dtype=wp.vec3, device=m.device)
            self._out = wp.zeros(n, dtype=wp.vec3, device=m.device)
        self._points[:n].assign(pts.astype(np.float32))
        reach = REACH_SPACINGS * m.spacing
        self._grid.build(state.x, radius=reach)
        wp.launch(map_to_rest, dim=n,
                  inputs=[self._grid.id, state.x, m.rest, rigid, self._points, reach,
                          SOFT_SPACINGS * m.spacing],
                  outputs=[self._out], device=m.device)
        return self._out[:n].numpy().astype(np.float64)

    def release_pierced(self, state: State, rigid: wp.array, control: Control,
                        shape: wp.Mesh) -> None:
        """Drops ``control``'s contact radius on the device when its blade tip is in the
        tissue (``release_pierced_tool``): the decision costs no copy."""
        m = self.model
        if m.count == 0:
            return
        reach = REACH_SPACINGS * m.spacing
        self._grid.build(state.x, radius=reach)
        wp.launch(release_pierced_tool, dim=1,
                  inputs=[self._grid.id, state.x, m.rest, rigid, shape.id, reach,
                          SOFT_SPACINGS * m.spacing],
                  outputs=[control.tool], device=m.device)
