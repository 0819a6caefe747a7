"""The tissue's cut surface: the splitting cubes, and the node coupling that moves them with
the body, with the rows of every grid node a cut has reached."""

from __future__ import annotations

import numpy as np
import warp as wp

from ..meshless.body import ElasticBody
from ..occlusion import cut_mesh
from ..scene import MeshShape, Scene
from ..shapes import shape_surface
from ..splitting_cubes.body import CutStats, SplittingCubes
from .coupling import NodeCoupling, row_radii, row_reach

__all__ = ["CutSurface", "PRIMITIVE_REFINEMENT", "SURFACE_TOLERANCE", "OCCLUSION_NUDGE",
           "REACH_BATCH_TRIANGLES"]

#: Primitives are triangulated this much finer than the grid before they are inserted, so
#: that the input polyhedron's own error stays well below the grid's.
PRIMITIVE_REFINEMENT = 4

#: The surface counts as changed when a vertex moved more than this [m] since it was last
#: reported changed: a thousandth of a millimetre-scale grid cell; a body at rest after cuts
#: keeps a float32 tremor of about 1e-7 m per frame that is not news.
SURFACE_TOLERANCE = 2e-6

#: The reached nodes take the cuts in batches of at most this many triangles (about 300 kB
#: of them kept meanwhile), or at once when the surface needs a new node: a batch hides
#: what its cuts one at a time would, and a blade sweeping back and forth through its own
#: incision hides nothing new in the rows of the nodes near it, but casts their rays
#: anew for every batch.
REACH_BATCH_TRIANGLES = 4096

#: Cut triangles meet the occlusion disks and the node coupling moved by this many phyxel
#: spacings along the splitting cubes' perturbation (``SplittingCubes.nudge_direction``):
#: a cut through a row of phyxels (a lattice plane) leaves each of them on one definite
#: side, the side its nodes are on.
OCCLUSION_NUDGE = 1e-3


class CutSurface:
    """The splitting-cubes surface of ``scene`` and of every cut so far, and what moves it
    with ``body`` (its only reader of the body).

    It owns the ``cubes`` (sparse grid, edge events, rest surface), the node ``coupling``
    (each grid node follows the phyxels it sees past the cuts, eq. 5) and the rows of the
    reached nodes: every grid node, surface node or not, whose kernel radius
    (``row_radii``) reaches a cut, hidden by every cut so far. A node the surface comes to
    need takes its row from them, so a cut is kept only until they have taken it (a batch
    of at most ``REACH_BATCH_TRIANGLES``): the memory grows with the tissue cut, not with
    the cuts (a blade sweeping through its own incision again reaches no new node).

    Args:
        scene: a validated scene; its shape and grid cell make the cubes.
        body: the elastic body the surface follows.
    """

    def __init__(self, scene: Scene, body: ElasticBody):
        cell = scene.resolution.grid_cell
        edge = None if isinstance(scene.shape, MeshShape) else cell / PRIMITIVE_REFINEMENT
        self.body = body
        self.device = body.model.device
        self.cubes = SplittingCubes(*shape_surface(scene, edge_length=edge), cell,
                                    device=self.device)
        lo = self.cubes.grid.origin
        #: the grid's corners [m] (2, 3): a cut triangle wholly outside cuts nothing
        self.grid_bounds = np.stack([lo, lo + cell * (self.cubes.grid.dims - 1)])
        # each grid node's kernel radius [m] (``row_radii``), NaN until a cut comes near
        self._radii = np.full(int(np.prod(self.cubes.grid.dims)), np.nan, np.float32)
        self.reset()

    def reset(self) -> None:
        """Back to the uncut surface, no node reached by a cut."""
        self.cubes.reset()
        self.coupling: NodeCoupling | None = None  # made when the surface first follows
        # every grid node whose kernel radius reaches a cut, hidden by every cut so far
        self._reached = NodeCoupling(self.body.model, np.zeros((0, 3)), None,
                                     np.zeros(0, np.int64))
        self._fresh: list[tuple[np.ndarray, wp.Mesh]] = []  # cuts the coupling has not seen
        self._pending: list[np.ndarray] = []  # cut triangles the reached nodes have not seen
        self._cut_count = 0
        self._reported: np.ndarray | None = None  # vertices last reported as changed
        self.changed = True  # the surface differs from what was last taken (``take_changed``)

    # -- a cut -------------------------------------------------------------------------------

    def inside_grid(self, triangles: np.ndarray) -> np.ndarray:
        """Rest-space triangles (K, 3, 3) [m] less those wholly outside the grid."""
        lo, hi = self.grid_bounds
        inside = ((triangles.max(axis=1) >= lo).all(axis=1)
                  & (triangles.min(axis=1) <= hi).all(axis=1))
        return triangles[inside]

    def record(self, triangles: np.ndarray) -> tuple[np.ndarray, wp.Mesh]:
        """Takes rest-space cut triangles (K, 3, 3) [m] for the node coupling, nudged along
        the cubes' perturbation (``OCCLUSION_NUDGE`` phyxel spacings), and returns the
        nudged triangles with their BVH: what the body's occlusion disks meet."""
        nudged = triangles + OCCLUSION_NUDGE * self.body.spacing * self.cubes.nudge_direction
        mesh = cut_mesh(nudged, self.device)
        self._fresh.append((nudged, mesh))
        self._cut_count += 1
        return nudged, mesh

    def cut(self, triangles: np.ndarray) -> CutStats:
        """Rest-space cut triangles (K, 3, 3) [m] into the splitting cubes, and the node
        coupling past the cuts it has not seen. It reads nothing the body's step writes, so
        it runs while the body steps."""
        stats = self.cubes.cut(triangles)
        if stats.new_edges:
            self.changed = True
        self._follow_cuts()
        return stats

    @property
    def cut_count(self) -> int:
        """Cuts taken since the reset (a frame's sweep, or a ``Simulation.cut``, is one)."""
        return self._cut_count

    @property
    def reached_nodes(self) -> int:
        """Grid nodes whose kernel radius reaches a cut, whose rows the surface keeps."""
        return self._reached.count

    @property
    def kept_triangles(self) -> int:
        """Cut triangles kept until the reached nodes take them (at most
        ``REACH_BATCH_TRIANGLES`` and a frame's)."""
        return sum(len(tri) for tri in self._pending)

    def _follow_cuts(self) -> None:
        """The node coupling, made or brought past the cuts it has not seen; the reached
        nodes take them when it needs new nodes' rows, or a batch is full."""
        keys = self.cubes.node_keys()
        if self.coupling is not None and not self._fresh:
            return
        mesh = None
        if self._fresh:
            self._pending.extend(tri for tri, _ in self._fresh)
            mesh = self._fresh[0][1] if len(self._fresh) == 1 else \
                cut_mesh(np.concatenate([tri for tri, _ in self._fresh]), self.device)
        if self.coupling is None:  # every cut since the reset is fresh
            self.coupling = NodeCoupling(self.body.model, self.cubes.node_positions(), mesh,
                                         keys)
        else:
            new = keys[self.coupling.count:]
            if len(new):
                self._reach(new, mesh if len(self._pending) == 1 else None)
            self.coupling = self.coupling.update(keys, self.cubes.node_positions(),
                                                 self._reached, mesh)
        if self.kept_triangles > REACH_BATCH_TRIANGLES:
            self._reach(keys[:0], None)
        self._fresh = []

    def _reach(self, needed: np.ndarray, mesh: wp.Mesh | None) -> None:
        """The reached nodes take the kept cut triangles (``mesh`` their BVH, or None): the
        grid nodes whose kernel radius (and a cell, for round-off) reaches the triangles'
        bounds, and the nodes the coupling is about to append (``needed``), join them, and
        all are hidden by the triangles. A node that joins now was out of reach of every
        earlier cut, or it would have joined then: its row as ``NodeCoupling`` makes it is
        its row hidden by all of them."""
        triangles = np.concatenate(self._pending)
        mesh = cut_mesh(triangles, self.device) if mesh is None else mesh
        g = self.cubes.grid
        low, high = triangles.min(axis=(0, 1)), triangles.max(axis=(0, 1))
        reach = row_reach(self.body.model) + g.cell  # no kernel radius is larger
        lo = np.clip(np.floor((low - reach - g.origin) / g.cell).astype(np.int64), 0,
                     g.dims - 1)
        hi = np.clip(np.ceil((high + reach - g.origin) / g.cell).astype(np.int64), 0,
                     g.dims - 1)
        ranges = [np.arange(lo[a], hi[a] + 1) for a in range(3)]
        near = g.key(np.stack(np.meshgrid(*ranges, indexing="ij"), -1).reshape(-1, 3))
        near = near[~np.isin(near, self._reached.keys)]
        unknown = near[np.isnan(self._radii[near])]
        self._radii[unknown] = row_radii(self.body.model, g.position(unknown))
        at = g.position(near)
        gap = np.linalg.norm(np.maximum(np.maximum(low - at, at - high), 0.0), axis=1)
        joining = np.union1d(near[gap < self._radii[near] + g.cell],
                             needed[~np.isin(needed, self._reached.keys)])
        keys = np.concatenate([self._reached.keys, joining])
        self._reached = self._reached.update(keys, g.position(keys), None, mesh)
        self._pending = []

    # -- the motion --------------------------------------------------------------------------

    def follow(self) -> None:
        """Moves the surface with the body: grid nodes by eq. 5, vertices from the nodes."""
        self._follow_cuts()
        node_u, node_grad = self.coupling.displacements(self.body.solver, self.body.state)
        vertices = self.cubes.deform(node_u, node_grad)
        if (self._reported is None or len(self._reported) != len(vertices)
                or (len(vertices) and np.abs(vertices - self._reported).max()
                    > SURFACE_TOLERANCE)):
            self._reported = vertices.copy()
            self.changed = True

    def take_changed(self) -> bool:
        """Whether the surface changed since this was last asked (and now it has not)."""
        changed, self.changed = self.changed, False
        return changed

    # -- output ------------------------------------------------------------------------------

    def surface(self) -> tuple[np.ndarray, np.ndarray]:
        """Vertices [m] (V, 3) float32 and outward triangles (T, 3) int32, tissue frame."""
        return self.cubes.surface()

    def cut_walls(self) -> np.ndarray:
        """Which triangles of ``surface()`` are walls of a cut, (T,) bool."""
        return self.cubes.rest_surface.cut_faces
