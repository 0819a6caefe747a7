"""The sparse rest-space grid of the splitting cubes (§6.2).

Only nodes with a cut incident edge are stored. A node is keyed by its linear index
``i + nx (j + ny k)`` in a bounded regular grid; the store keeps the keys sorted, so a lookup
is a binary search (``lookup``). Each stored node keeps, per incident edge (slots
``2 axis`` towards -axis and ``2 axis + 1`` towards +axis), the crossing as a fraction of the
edge measured from this node (-1: not cut) and the unit normal of the cut there, and whether
the node is inside the body (``alive``: the outside of the initial surface is thrown away).
"""

from __future__ import annotations

import numpy as np

__all__ = ["SparseGrid"]


class SparseGrid:
    """Nodes of a regular grid with cut edges.

    Args:
        origin: position of node (0, 0, 0) [m], (3,).
        cell: edge length of a cell [m].
        dims: nodes per axis (3,); every cut lies strictly inside.
    """

    def __init__(self, origin: np.ndarray, cell: float, dims: np.ndarray):
        self.origin = np.asarray(origin, dtype=np.float64)
        self.cell = float(cell)
        self.dims = np.asarray(dims, dtype=np.int64)
        self.strides = np.array([1, self.dims[0], self.dims[0] * self.dims[1]], dtype=np.int64)
        self.keys = np.zeros(0, np.int64)
        self.t = np.zeros((0, 6), np.float32)
        self.normals = np.zeros((0, 6, 3), np.float32)
        self.from_cut = np.zeros((0, 6), bool)
        self.alive = np.zeros(0, bool)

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
        """Store index of each key, -1 where the node is not stored."""
        keys = np.asarray(keys, dtype=np.int64)
        if len(self.keys) == 0:
            return np.full(keys.shape, -1, np.int64)
        idx = np.minimum(np.searchsorted(self.keys, keys), len(self.keys) - 1)
        return np.where(self.keys[idx] == keys, idx, -1)

    def copy(self) -> "SparseGrid":
        """An independent copy (same geometry, copied node arrays)."""
        other = SparseGrid(self.origin, self.cell, self.dims)
        other.keys, other.t = self.keys.copy(), self.t.copy()
        other.normals, other.alive = self.normals.copy(), self.alive.copy()
        other.from_cut = self.from_cut.copy()
        return other

    @property
    def node_count(self) -> int:
        return len(self.keys)

    # -- edges -------------------------------------------------------------------------------

    def cut_edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every cut edge once: low-node keys (M,), axes (M,), crossing t from the low node
        (M,), normals (M, 3)."""
        node, slot = np.nonzero(self.t[:, 1::2] >= 0)  # the +axis slots
        return (self.keys[node], slot.astype(np.int32), self.t[node, 2 * slot + 1],
                self.normals[node, 2 * slot + 1])

    def is_cut(self, low_keys: np.ndarray, axes: np.ndarray) -> np.ndarray:
        """Whether each edge (low node key, axis) is cut."""
        idx = self.lookup(low_keys)
        out = np.zeros(len(idx), bool)
        ok = idx >= 0
        out[ok] = self.t[idx[ok], 2 * np.asarray(axes)[ok] + 1] >= 0
        return out

    def add_cut_edges(self, low_keys: np.ndarray, axes: np.ndarray, t: np.ndarray,
                      normals: np.ndarray, alive_low: np.ndarray, alive_high: np.ndarray,
                      from_cut: bool) -> None:
        """Marks edges (low node key, axis) as cut at ``t`` with ``normals``; edges already cut
        keep their crossing. New nodes take the given alive flags."""
        low_keys = np.asarray(low_keys, np.int64)
        axes = np.asarray(axes, np.int64)
        high_keys = low_keys + self.strides[axes]
        ends = np.concatenate([low_keys, high_keys])
        self._insert(ends, np.concatenate([alive_low, alive_high]))
        lo, hi = self.lookup(low_keys), self.lookup(high_keys)
        fresh = self.t[lo, 2 * axes + 1] < 0
        lo, hi, axes = lo[fresh], hi[fresh], axes[fresh]
        t = np.asarray(t, np.float32)[fresh]
        n = np.asarray(normals, np.float32)[fresh]
        self.t[lo, 2 * axes + 1], self.normals[lo, 2 * axes + 1] = t, n
        self.t[hi, 2 * axes], self.normals[hi, 2 * axes] = 1.0 - t, n
        self.from_cut[lo, 2 * axes + 1] = self.from_cut[hi, 2 * axes] = from_cut

    def _insert(self, keys: np.ndarray, alive: np.ndarray) -> None:
        keys, first = np.unique(keys, return_index=True)
        new = self.lookup(keys) < 0
        if not new.any():
            return
        merged = np.concatenate([self.keys, keys[new]])
        order = np.argsort(merged, kind="stable")
        n_new = int(new.sum())
        self.keys = merged[order]
        self.t = np.concatenate([self.t, np.full((n_new, 6), -1.0, np.float32)])[order]
        self.normals = np.concatenate([self.normals, np.zeros((n_new, 6, 3), np.float32)])[order]
        self.from_cut = np.concatenate([self.from_cut, np.zeros((n_new, 6), bool)])[order]
        self.alive = np.concatenate([self.alive, np.asarray(alive)[first][new]])[order]
