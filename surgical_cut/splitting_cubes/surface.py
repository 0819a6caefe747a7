"""The splitting-cubes surface of a sparse grid: the look-up table applied cell by cell.

Global vertex identity follows the table's local ids: an edge vertex is one side of one cut
edge, a face vertex one component of one face, a centre vertex one component of one cell;
cells that share an element therefore share its vertex, and the pieces and the two walls of
a cut stay apart. Every mesh edge is shared by exactly two triangles (test_lut and
test_splitting_cubes show it), so each piece is closed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import cube
from .grid import SparseGrid
from .lut import DEPENDENCE, FACE_SQUARE_EDGES, NONMANIFOLD_CENTRES, TRIANGLE_COUNTS, TRIANGLES
from .placement import DEFAULT_ALPHA, place_centre_vertices, place_face_vertices

__all__ = ["Surface", "CellPatches", "extract_surface", "extract_cells", "replace_cells",
           "assemble", "cells_around_edges"]

_MIN_WEIGHT = 1e-3  # floor of an interpolation weight, so every dependency counts a little


@dataclass
class Surface:
    """An extracted surface at rest.

    ``vertices`` [m] (V, 3) float64; ``triangles`` (T, 3) int32, oriented outwards;
    ``dependence`` (V, 8) int32 indices into ``nodes`` (-1 padding): the grid nodes each
    vertex follows; ``weights`` (V, 8) float32; ``nodes`` (D,) int64 grid keys, in the order
    they were first needed (``replace_cells`` appends; a node no vertex follows any more keeps
    its place, with no uses, so that no index into ``nodes`` changes);
    ``cut_faces`` (T,) bool: triangles of cut walls (the rest is the initial surface);
    ``cells`` active cells; ``nonmanifold_centres`` centre vertices that are not disks
    (Fig. 4, bottom right: the mesh stays closed, but such a vertex is pinched).
    What ``replace_cells`` needs to update it: ``tri_cell`` (T,) each triangle's cell key,
    sorted (the triangles of a cell are one run); ``keys`` (V,) sorted global vertex keys;
    ``pinched`` (V,) bool; ``vertex_uses`` (V,) int32 the triangle corners at each vertex,
    ``node_uses`` (D,) int32 the dependences on each node and ``node_order`` (D,) int32 the
    indices of ``nodes`` in the order of their keys (a look-up by key).
    """

    vertices: np.ndarray
    triangles: np.ndarray
    dependence: np.ndarray
    weights: np.ndarray
    nodes: np.ndarray
    cut_faces: np.ndarray
    cells: int
    nonmanifold_centres: int
    tri_cell: np.ndarray
    keys: np.ndarray
    pinched: np.ndarray
    vertex_uses: np.ndarray
    node_uses: np.ndarray
    node_order: np.ndarray


@dataclass
class CellPatches:
    """The triangles of a set of cells, with vertices named by global key.

    Triangles: ``tri_cell`` (T,) cell keys, ``tri_keys`` (T, 3) vertex keys, ``tri_cut``
    (T,) wall of a cut. Vertices, sorted by ``keys`` (U,): ``positions`` [m] (U, 3),
    ``dep_nodes`` (U, 8) grid node keys (-1 padding), ``weights`` (U, 8), ``pinched`` (U,).
    """

    tri_cell: np.ndarray
    tri_keys: np.ndarray
    tri_cut: np.ndarray
    keys: np.ndarray
    positions: np.ndarray
    dep_nodes: np.ndarray
    weights: np.ndarray
    pinched: np.ndarray

    @staticmethod
    def empty() -> "CellPatches":
        return CellPatches(np.zeros(0, np.int64), np.zeros((0, 3), np.int64), np.zeros(0, bool),
                           np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 8), np.int64),
                           np.zeros((0, 8), np.float32), np.zeros(0, bool))


def _face_frames():
    """Per face: in-plane axes (u, v) and the offset of its low corner, in cell units."""
    uv = np.array([[b for b in range(3) if b != f // 2] for f in range(6)])
    return uv, cube.CORNER_OFFSETS[cube.FACE_CORNERS[:, 0]].astype(np.float64)


_FACE_UV, _FACE_ORIGIN = _face_frames()


def cells_around_edges(grid: SparseGrid, low: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Keys of the four cells around each edge (low node key, axis), unique and sorted."""
    other = np.array([[b for b in range(3) if b != a] for a in range(3)])[np.asarray(axes)]
    return np.unique(np.concatenate([
        low - db * grid.strides[other[:, 0]] - dc * grid.strides[other[:, 1]]
        for db in (0, 1) for dc in (0, 1)]))


def extract_surface(grid: SparseGrid, alpha: float = DEFAULT_ALPHA,
                    device: str = "cpu") -> CellPatches:
    """Triangulates every cell around a cut edge."""
    low, axes, _ = grid.cut_edges()
    if low.size == 0:
        return CellPatches.empty()
    return extract_cells(grid, cells_around_edges(grid, low, axes), alpha, device)


def extract_cells(grid: SparseGrid, cells: np.ndarray, alpha: float = DEFAULT_ALPHA,
                  device: str = "cpu") -> CellPatches:
    """Triangulates the given cells (keys of their low corners); only corners inside the body
    emit. Cells outside the table's reach (no cut edge) give nothing. Vertex placement runs
    on the Warp ``device``."""
    if len(cells) == 0:
        return CellPatches.empty()
    corner_keys = cells[:, None] + cube.CORNER_OFFSETS @ grid.strides  # (C, 8)
    edges = grid.gather_cells(cells)
    t_edge, n_edge = edges.t, edges.normals  # (C, 12), (C, 12, 3)
    config = ((t_edge >= 0) << np.arange(12)).sum(axis=1)
    alive = edges.alive

    # emitted triangles, as (cell, local vertex) pairs
    counts = np.where(alive, TRIANGLE_COUNTS[config], 0)  # (C, 8)
    cell_of, corner_of = np.nonzero(counts)
    if cell_of.size == 0:
        return CellPatches.empty()
    local = TRIANGLES[config[cell_of], corner_of]  # (P, 6, 3)
    rows = np.arange(6)[None, :] < counts[cell_of, corner_of][:, None]
    tri_cell = np.repeat(cell_of, 6)[rows.ravel()]
    tri_local = local.reshape(-1, 3)[rows.ravel()].astype(np.int64)  # (T, 3)
    # a triangle belongs to the wall of its one edge vertex's crossing (the smallest local id)
    tri_cut = edges.from_cut[tri_cell, tri_local.min(axis=1) // 2]

    keys = _vertex_keys(cells, grid)[tri_cell[:, None], tri_local]  # (T, 3)
    unique, first = np.unique(keys.ravel(), return_index=True)
    rep_cell = np.repeat(tri_cell, 3)[first]
    rep_local = tri_local.ravel()[first]

    pos = np.zeros((len(unique), 3))  # in the representative cell's units
    kind = np.where(rep_local < 24, 0, np.where(rep_local < 48, 1, 2))

    sel = np.flatnonzero(kind == 0)  # edge vertices: at the crossing
    e = rep_local[sel] // 2
    pos[sel] = cube.CORNER_OFFSETS[cube.EDGES[e, 0]]
    pos[sel, cube.EDGE_AXIS[e]] += t_edge[rep_cell[sel], e]

    sel = np.flatnonzero(kind == 1)  # face vertices
    f = (rep_local[sel] - 24) // 4
    square = FACE_SQUARE_EDGES[f].astype(np.int64)  # (M, 4) cube edges
    uv = place_face_vertices(t_edge[rep_cell[sel, None], square],
                             n_edge[rep_cell[sel, None], square], _FACE_UV[f], alpha, device)
    pos[sel] = _FACE_ORIGIN[f]
    pos[sel, _FACE_UV[f, 0]] = uv[:, 0]
    pos[sel, _FACE_UV[f, 1]] = uv[:, 1]

    sel = np.flatnonzero(kind == 2)  # centre vertices
    comp = DEPENDENCE[config[rep_cell[sel]], rep_local[sel]].astype(np.int64)  # corner masks
    in_comp = ((comp[:, None] >> cube.EDGES[:, 0]) | (comp[:, None] >> cube.EDGES[:, 1])) & 1
    valid = (in_comp == 1) & (t_edge[rep_cell[sel]] >= 0)  # (M, 12)
    edge_pts = np.repeat(cube.CORNER_OFFSETS[cube.EDGES[:, 0]][None].astype(float), len(sel), 0)
    edge_pts[:, np.arange(12), cube.EDGE_AXIS] += np.clip(t_edge[rep_cell[sel]], 0, 1)
    pos[sel] = place_centre_vertices(edge_pts, n_edge[rep_cell[sel]], valid, alpha, device)

    # dependences: the corners of each vertex's component, weighted trilinearly at rest
    masks = DEPENDENCE[config[rep_cell], rep_local].astype(np.int64)
    member = ((masks[:, None] >> np.arange(8)) & 1) == 1  # (U, 8)
    off = cube.CORNER_OFFSETS[None].astype(float)
    tri_w = np.prod(np.where(off == 1, pos[:, None], 1.0 - pos[:, None]), axis=2)
    pinched = np.zeros(len(unique), bool)
    pinched[sel] = (NONMANIFOLD_CENTRES[config[rep_cell[sel]]].astype(np.int64)
                    >> (rep_local[sel] - 48)) & 1 == 1
    return CellPatches(
        tri_cell=cells[tri_cell], tri_keys=keys, tri_cut=tri_cut, keys=unique,
        positions=grid.position(cells[rep_cell]) + grid.cell * pos,
        dep_nodes=np.where(member, corner_keys[rep_cell], -1),
        weights=np.where(member, np.maximum(tri_w, _MIN_WEIGHT), 0.0).astype(np.float32),
        pinched=pinched)


def _merge_sorted(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the elements of two disjoint sorted key arrays go in their sorted union:
    (union, positions of ``a``, positions of ``b``). O(len(a) + len(b) log len(a))."""
    at_b = np.searchsorted(a, b) + np.arange(len(b))
    is_b = np.zeros(len(a) + len(b), bool)
    is_b[at_b] = True
    at_a = np.flatnonzero(~is_b)
    union = np.empty(len(a) + len(b), a.dtype)
    union[at_a], union[at_b] = a, b
    return union, at_a, at_b


def _find(sorted_keys: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of each of ``keys`` in ``sorted_keys`` and whether it is there."""
    at = np.searchsorted(sorted_keys, keys)
    found = at < len(sorted_keys)
    found[found] = sorted_keys[at[found]] == keys[found]
    return at, found


def _uses(indices: np.ndarray, count: int) -> np.ndarray:
    """How often each of ``count`` entries is listed in ``indices`` (-1: padding), int32."""
    flat = indices.ravel()
    return np.bincount(flat[flat >= 0], minlength=count).astype(np.int32)


def _spliced(old: np.ndarray, lo: np.ndarray, hi: np.ndarray, new: np.ndarray,
             new_lo: np.ndarray, new_hi: np.ndarray) -> np.ndarray:
    """``old`` with its rows [lo[k], hi[k]) replaced by ``new``'s rows [new_lo[k],
    new_hi[k]), the runs sorted and disjoint: slices copied, no pass that gathers."""
    parts, start = [], 0
    for a, b, c, d in zip(lo.tolist(), hi.tolist(), new_lo.tolist(), new_hi.tolist()):
        parts += [old[start:a], new[c:d]]
        start = b
    parts.append(old[start:])
    return np.concatenate(parts)


def _runs(source: np.ndarray, target: np.ndarray) -> list[tuple[int, int, int]]:
    """(source start, target start, length) of the runs in which increasing ``source`` and
    ``target`` indices both step by one."""
    if len(source) == 0:
        return []
    starts = np.flatnonzero((np.diff(source) != 1) | (np.diff(target) != 1)) + 1
    lengths = np.diff(np.concatenate([[0], starts, [len(source)]]))
    starts = np.concatenate([[0], starts])
    return list(zip(source[starts].tolist(), target[starts].tolist(), lengths.tolist()))


class _Interleaved:
    """Rows ``kept`` of an old array at ``at_old`` and a new array's rows at ``at_new``
    (all increasing), copied as slices: a cut changes a few hundred runs of vertices, so a
    row array costs a copy, not a gather."""

    def __init__(self, kept: np.ndarray, at_old: np.ndarray, at_new: np.ndarray):
        self.size = len(at_old) + len(at_new)
        self._old = _runs(kept, at_old)
        self._new = _runs(np.arange(len(at_new)), at_new)

    def rows(self, old: np.ndarray, new: np.ndarray) -> np.ndarray:
        out = np.empty((self.size,) + old.shape[1:], old.dtype)
        for runs, source in ((self._old, old), (self._new, new)):
            for a, b, n in runs:
                out[b:b + n] = source[a:a + n]
        return out


def replace_cells(old: Surface, new: CellPatches, cells: np.ndarray) -> Surface:
    """``old`` with the triangles of ``cells`` replaced by ``new`` (those cells
    re-extracted). Vertices that ``new`` recomputed take its values; vertices and nodes no
    triangle uses any more are dropped; nodes keep their places (new ones are appended,
    unused ones kept). The result is what ``assemble`` gives for the same cells, triangles
    in the same order (the nodes in use the same), at the cost of copies and a gather of the
    triangles' indices into renumbered vertices: a cell's triangles are one run (``tri_cell``
    sorted), vertex rows are copied in runs, and the uses of vertices and nodes are counted,
    not searched for (renumbering the nodes and gathering every row costs twice as much on a
    large surface, boolean passes over all rows five times as much)."""
    cells = np.unique(cells)
    lo = np.searchsorted(old.tri_cell, cells, "left")
    hi = np.searchsorted(old.tri_cell, cells, "right")
    new_lo = np.searchsorted(new.tri_cell, cells, "left")
    new_hi = np.searchsorted(new.tri_cell, cells, "right")
    dropped = np.concatenate([np.arange(a, b) for a, b in zip(lo, hi)] + [np.zeros(0, int)])

    # vertices: the old ones still used by kept triangles and not recomputed, and new's
    vertex_uses = old.vertex_uses.copy()
    corners = old.triangles[dropped].ravel()
    np.subtract.at(vertex_uses, corners, 1)
    redo, redone = _find(old.keys, new.keys)
    unused = np.unique(corners[vertex_uses[corners] == 0])
    removed = np.union1d(unused, redo[redone])
    kept = np.delete(np.arange(len(old.keys)), removed)
    keys, at_old, at_new = _merge_sorted(np.take(old.keys, kept), new.keys)
    old_to_merged = np.full(len(old.keys), -1, np.int32)
    old_to_merged[kept] = at_old
    old_to_merged[redo[redone]] = at_new[redone]
    new_triangles = np.searchsorted(keys, new.tri_keys).astype(np.int32)
    triangles = _spliced(np.take(old_to_merged, old.triangles), lo, hi, new_triangles, new_lo,
                         new_hi)
    merged = _Interleaved(kept, at_old, at_new)
    merged_uses = merged.rows(vertex_uses, _uses(new_triangles, len(keys))[at_new])
    merged_uses[at_new[redone]] += vertex_uses[redo[redone]]

    # grid nodes: they keep their indices, so that no dependence is renumbered; the new
    # ones are appended
    node_uses = old.node_uses.copy()
    gone = old.dependence[removed].ravel()
    np.subtract.at(node_uses, gone[gone >= 0], 1)
    wanted = np.unique(new.dep_nodes[new.dep_nodes >= 0])
    by_key = old.nodes[old.node_order]
    _, known = _find(by_key, wanted)
    added = wanted[~known]
    nodes = np.concatenate([old.nodes, added])
    by_key, at_known, at_added = _merge_sorted(by_key, added)
    node_order = np.empty(len(nodes), np.int32)
    node_order[at_known] = old.node_order
    node_order[at_added] = np.arange(len(old.nodes), len(nodes), dtype=np.int32)
    new_dependence = np.where(new.dep_nodes >= 0,
                              node_order[np.searchsorted(by_key, new.dep_nodes)],
                              -1).astype(np.int32)
    dependence = merged.rows(old.dependence, new_dependence)
    node_uses = np.concatenate([node_uses, np.zeros(len(added), np.int32)])
    node_uses += _uses(new_dependence, len(nodes))

    # active cells: those of ``cells`` had all their triangles replaced
    active = old.cells - int((hi > lo).sum()) + int((new_hi > new_lo).sum())
    pinched = merged.rows(old.pinched, new.pinched)
    return Surface(merged.rows(old.vertices, new.positions), triangles,
                   dependence, merged.rows(old.weights, new.weights),
                   nodes, _spliced(old.cut_faces, lo, hi, new.tri_cut, new_lo, new_hi), active,
                   int(np.count_nonzero(pinched)),
                   _spliced(old.tri_cell, lo, hi, new.tri_cell, new_lo, new_hi), keys, pinched,
                   merged_uses, node_uses, node_order)


def assemble(patches: CellPatches) -> Surface:
    """The indexed surface of a set of cell patches."""
    p = patches
    triangles = np.searchsorted(p.keys, p.tri_keys).astype(np.int32).reshape(-1, 3)
    member = p.dep_nodes >= 0
    nodes, inverse = np.unique(p.dep_nodes[member], return_inverse=True)
    dependence = np.full(p.dep_nodes.shape, -1, np.int32)
    dependence[member] = inverse
    return Surface(p.positions, triangles, dependence, p.weights, nodes, p.tri_cut,
                   len(np.unique(p.tri_cell)), int(p.pinched.sum()), p.tri_cell, p.keys,
                   p.pinched, _uses(triangles, len(p.keys)), _uses(dependence, len(nodes)),
                   np.arange(len(nodes), dtype=np.int32))


def _vertex_keys(cells: np.ndarray, grid: SparseGrid) -> np.ndarray:
    """Global key of each of the 56 local vertices of each cell, (C, 56) int64."""
    offs = cube.CORNER_OFFSETS @ grid.strides  # corner key offsets (8,)
    keys = np.empty((len(cells), cube.N_LOCAL_VERTICES), np.int64)
    for v in range(24):  # edge vertex: (node, slot towards the other end)
        e, side = divmod(v, 2)
        node = cells + offs[cube.EDGES[e, side]]
        slot = 2 * cube.EDGE_AXIS[e] + (1 - side)
        keys[:, v] = (node * 6 + slot) * 3
    for f in range(6):  # face vertex: (face low corner, face axis, component)
        face_low = cells + offs[cube.FACE_CORNERS[f, 0]]
        for i in range(4):
            keys[:, 24 + 4 * f + i] = ((face_low * 3 + f // 2) * 4 + i) * 3 + 1
    for k in range(8):  # centre vertex: (cell, component)
        keys[:, 48 + k] = (cells * 8 + k) * 3 + 2
    return keys
