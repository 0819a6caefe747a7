"""The sparse rest-space grid of the splitting cubes (§6.2), stored on the Warp device.

Only nodes with a cut incident edge are stored, in a hash table keyed by the node's linear
index ``i + nx (j + ny k)`` in a bounded regular grid (open addressing, linear probing).
Each stored node keeps, per incident edge (slots ``2 axis`` towards -axis and
``2 axis + 1`` towards +axis), the crossing as a fraction of the edge measured from this node
(-1: not cut), the unit normal of the cut there and whether a cut made it (``from_cut``;
else the initial surface), and whether the node is inside the body (``alive``: the outside
of the initial surface is thrown away). The numpy oracle is
``reference.splitting_cubes.SparseGridOracle``.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from . import cube
from .kernels import gather_cell_edges, insert_grid_nodes, lookup_grid_nodes, write_cut_edges

__all__ = ["SparseGrid", "CellEdges"]

_LOAD = 0.5  # largest fill of the hash table before it doubles


class CellEdges:
    """What ``SparseGrid.gather_cells`` reads for C cells: ``corner_index`` (C, 8) node
    indices (-1: not stored), ``alive`` (C, 8) bool, and per cube edge ``t`` (C, 12) crossing
    from the edge's low corner (-1: not cut), ``normals`` (C, 12, 3), ``from_cut`` (C, 12)."""

    def __init__(self, corner_index, alive, t, normals, from_cut):
        self.corner_index, self.alive, self.t = corner_index, alive, t
        self.normals, self.from_cut = normals, from_cut


class SparseGrid:
    """Nodes of a regular grid with cut edges, on a Warp device.

    Args:
        origin: position of node (0, 0, 0) [m], (3,).
        cell: edge length of a cell [m].
        dims: nodes per axis (3,); every cut lies strictly inside.
        device: Warp device of the table and the node data.
    """

    def __init__(self, origin: np.ndarray, cell: float, dims: np.ndarray, device: str = "cpu",
                 capacity: int = 1024):
        self.origin = np.asarray(origin, dtype=np.float64)
        self.cell = float(cell)
        self.dims = np.asarray(dims, dtype=np.int64)
        self.strides = np.array([1, self.dims[0], self.dims[0] * self.dims[1]], dtype=np.int64)
        self.device = device
        self.node_count = 0
        self._allocate(capacity)
        self._corner_offsets = wp.array(cube.CORNER_OFFSETS @ self.strides, dtype=wp.int64,
                                        device=device)
        self._edge_corner = wp.array(cube.EDGES[:, 0], dtype=wp.int32, device=device)
        self._edge_axis = wp.array(cube.EDGE_AXIS, dtype=wp.int32, device=device)

    def _allocate(self, capacity: int) -> None:
        d = self.device
        self._keys = wp.zeros(capacity, dtype=wp.int64, device=d)
        self._t = wp.full((capacity, 6), -1.0, dtype=float, device=d)
        self._normals = wp.zeros((capacity, 6), dtype=wp.vec3, device=d)
        self._from_cut = wp.zeros((capacity, 6), dtype=wp.int32, device=d)
        self._alive = wp.zeros(capacity, dtype=wp.int32, device=d)
        table = 1 << int(np.ceil(np.log2(max(capacity / _LOAD, 16))))
        self._table_keys = wp.full(table, -1, dtype=wp.int64, device=d)
        self._table_index = wp.full(table, -1, dtype=wp.int32, device=d)

    def _grow(self, needed: int) -> None:
        """Makes room for ``needed`` nodes: larger node arrays, a rebuilt table."""
        if needed <= self._keys.shape[0]:
            return
        old = (self._keys, self._t, self._normals, self._from_cut, self._alive)
        self._allocate(max(needed, 2 * self._keys.shape[0]))
        n = self.node_count
        for src, dst in zip(old, (self._keys, self._t, self._normals, self._from_cut,
                                  self._alive)):
            dst[:n].assign(src[:n])
        self._insert_table(self._keys[:n], wp.array(np.arange(n, dtype=np.int32),
                                                     dtype=wp.int32, device=self.device))

    def _insert_table(self, keys: wp.array, index: wp.array) -> None:
        if keys.shape[0]:
            wp.launch(insert_grid_nodes, dim=keys.shape[0], inputs=[keys, index],
                      outputs=[self._table_keys, self._table_index], device=self.device)

    # -- indexing ----------------------------------------------------------------------------

    def key(self, ijk: np.ndarray) -> np.ndarray:
        """Linear keys of integer node coordinates (..., 3)."""
        return np.asarray(ijk, dtype=np.int64) @ self.strides

    def ijk(self, keys: np.ndarray) -> np.ndarray:
        """Integer node coordinates (..., 3) of keys."""
        keys = np.asarray(keys, dtype=np.int64)
        return np.stack([keys % self.dims[0], (keys // self.dims[0]) % self.dims[1],
                         keys // (self.dims[0] * self.dims[1])], axis=-1)

    def position(self, keys: np.ndarray) -> np.ndarray:
        """Rest positions [m] (..., 3) of node keys."""
        return self.origin + self.cell * self.ijk(keys)

    def lookup(self, keys: np.ndarray) -> np.ndarray:
        """Node index of each key, -1 where the node is not stored."""
        keys = np.asarray(keys, dtype=np.int64)
        flat = keys.ravel()
        if flat.size == 0:
            return np.zeros(keys.shape, np.int64)
        out = wp.zeros(flat.size, dtype=wp.int32, device=self.device)
        wp.launch(lookup_grid_nodes, dim=flat.size,
                  inputs=[wp.array(flat, dtype=wp.int64, device=self.device), self._table_keys,
                          self._table_index], outputs=[out], device=self.device)
        return out.numpy().astype(np.int64).reshape(keys.shape)

    def copy(self) -> "SparseGrid":
        """An independent copy (same geometry, copied node data)."""
        other = SparseGrid(self.origin, self.cell, self.dims, self.device, self._keys.shape[0])
        for name in ("_keys", "_t", "_normals", "_from_cut", "_alive", "_table_keys",
                     "_table_index"):
            setattr(other, name, wp.clone(getattr(self, name)))
        other.node_count = self.node_count
        return other

    # -- nodes and edges ---------------------------------------------------------------------

    def nodes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Stored node keys (N,), their crossings (N, 6) and alive flags (N,), by index."""
        n = self.node_count
        return (self._keys.numpy()[:n], self._t.numpy()[:n], self._alive.numpy()[:n] != 0)

    def cut_edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every cut edge once: low-node keys (M,), axes (M,), crossings t from the low node."""
        keys, t, _ = self.nodes()
        node, axis = np.nonzero(t[:, 1::2] >= 0)  # the +axis slots
        return keys[node], axis.astype(np.int32), t[node, 2 * axis + 1]

    def edge_state(self, low_keys: np.ndarray, axes: np.ndarray):
        """For edges (low node key, axis): whether each is cut, and each end's alive flag
        where the node is stored (``known``), (M,), (M, 2), (M, 2)."""
        low_keys = np.asarray(low_keys, np.int64)
        idx = self.lookup(np.stack([low_keys, low_keys + self.strides[axes]], axis=1))
        n = self.node_count
        t, alive = self._t.numpy()[:n], self._alive.numpy()[:n] != 0
        known = idx >= 0
        safe = np.where(known, idx, 0)
        cut = known[:, 0] & (t[safe[:, 0], 2 * np.asarray(axes) + 1] >= 0) if len(t) else \
            np.zeros(len(low_keys), bool)
        return cut, known, known & (alive[safe] if len(alive) else False)

    def add_cut_edges(self, low_keys: np.ndarray, axes: np.ndarray, t: np.ndarray,
                      normals: np.ndarray, alive_low: np.ndarray, alive_high: np.ndarray,
                      from_cut: bool) -> int:
        """Marks distinct edges (low node key, axis) as cut at ``t`` with ``normals``; edges
        already cut keep their crossing. New nodes take the given alive flags. Returns how
        many edges were newly cut."""
        low_keys = np.asarray(low_keys, np.int64)
        axes = np.asarray(axes, np.int32)
        if low_keys.size == 0:
            return 0
        both = np.stack([low_keys, low_keys + self.strides[axes]], axis=1)
        ends, first, where = np.unique(both.T.ravel(), return_index=True, return_inverse=True)
        alive = np.concatenate([alive_low, alive_high])[first]
        index = self.lookup(ends)
        new = index < 0
        n_new = int(new.sum())
        if n_new:
            self._grow(self.node_count + n_new)
            d, base = self.device, self.node_count
            sl = slice(base, base + n_new)
            self._keys[sl].assign(wp.array(ends[new], dtype=wp.int64, device=d))
            self._alive[sl].assign(wp.array(alive[new].astype(np.int32), dtype=wp.int32,
                                            device=d))
            self._insert_table(self._keys[sl], wp.array(np.arange(base, base + n_new,
                                                                  dtype=np.int32),
                                                        dtype=wp.int32, device=d))
            self.node_count += n_new
            index[new] = np.arange(base, base + n_new)
        idx = index[where.reshape(2, -1).T]  # (M, 2): low and high node of each edge
        fresh = wp.zeros(len(low_keys), dtype=wp.int32, device=self.device)
        d = self.device
        wp.launch(write_cut_edges, dim=len(low_keys),
                  inputs=[wp.array(idx[:, 0].astype(np.int32), dtype=wp.int32, device=d),
                          wp.array(idx[:, 1].astype(np.int32), dtype=wp.int32, device=d),
                          wp.array(axes, dtype=wp.int32, device=d),
                          wp.array(np.asarray(t, np.float32), dtype=float, device=d),
                          wp.array(np.asarray(normals, np.float32), dtype=wp.vec3, device=d),
                          int(from_cut)],
                  outputs=[self._t, self._normals, self._from_cut, fresh], device=d)
        return int(fresh.numpy().sum())

    def gather_cells(self, cells: np.ndarray) -> CellEdges:
        """The corners and edges of cells given by the keys of their low corners."""
        c = len(cells)
        d = self.device
        out = [wp.zeros((c, 8), dtype=wp.int32, device=d), wp.zeros((c, 8), dtype=wp.int32, device=d),
               wp.zeros((c, 12), dtype=float, device=d), wp.zeros((c, 12), dtype=wp.vec3, device=d),
               wp.zeros((c, 12), dtype=wp.int32, device=d)]
        if c:
            wp.launch(gather_cell_edges, dim=c,
                      inputs=[wp.array(np.asarray(cells, np.int64), dtype=wp.int64, device=d),
                              self._corner_offsets, self._edge_corner, self._edge_axis,
                              self._table_keys, self._table_index, self._t, self._normals,
                              self._from_cut, self._alive],
                      outputs=out, device=d)
        index, alive, t, normals, from_cut = (a.numpy() for a in out)
        return CellEdges(index.astype(np.int64), alive != 0, t, normals, from_cut != 0)
