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

__all__ = ["Surface", "extract_surface"]

_MIN_WEIGHT = 1e-3  # floor of an interpolation weight, so every dependency counts a little


@dataclass
class Surface:
    """An extracted surface at rest.

    ``vertices`` [m] (V, 3) float64; ``triangles`` (T, 3) int32, oriented outwards;
    ``dependence`` (V, 8) int32 indices into ``nodes`` (-1 padding): the grid nodes each
    vertex follows; ``weights`` (V, 8) float32; ``nodes`` (D,) int64 grid keys;
    ``cells`` active cells; ``nonmanifold_centres`` centre vertices that are not disks
    (Fig. 4, bottom right: the mesh stays closed, but such a vertex is pinched).
    """

    vertices: np.ndarray
    triangles: np.ndarray
    dependence: np.ndarray
    weights: np.ndarray
    nodes: np.ndarray
    cells: int
    nonmanifold_centres: int


def _empty() -> Surface:
    return Surface(np.zeros((0, 3)), np.zeros((0, 3), np.int32), np.zeros((0, 8), np.int32),
                   np.zeros((0, 8), np.float32), np.zeros(0, np.int64), 0, 0)


def _face_frames():
    """Per face: in-plane axes (u, v) and the offset of its low corner, in cell units."""
    uv = np.array([[b for b in range(3) if b != f // 2] for f in range(6)])
    return uv, cube.CORNER_OFFSETS[cube.FACE_CORNERS[:, 0]].astype(np.float64)


_FACE_UV, _FACE_ORIGIN = _face_frames()


def extract_surface(grid: SparseGrid, alpha: float = DEFAULT_ALPHA) -> Surface:
    """Triangulates every cell around a cut edge; only corners inside the body emit."""
    low, axes, _, _ = grid.cut_edges()
    if low.size == 0:
        return _empty()
    # the four cells around each cut edge
    other = np.array([[b for b in range(3) if b != a] for a in range(3)])[axes]
    cells = np.unique(np.concatenate([
        low - db * grid.strides[other[:, 0]] - dc * grid.strides[other[:, 1]]
        for db in (0, 1) for dc in (0, 1)]))
    corner_keys = cells[:, None] + cube.CORNER_OFFSETS @ grid.strides  # (C, 8)
    idx = grid.lookup(corner_keys)
    stored = idx >= 0
    safe = np.where(stored, idx, 0)

    # per cell: which of its 12 edges are cut, the crossing from the low corner, the normal
    c0, ax = cube.EDGES[:, 0], cube.EDGE_AXIS
    t_edge = np.where(stored[:, c0], grid.t[safe[:, c0], 2 * ax + 1], -1.0)  # (C, 12)
    n_edge = grid.normals[safe[:, c0], 2 * ax + 1]  # (C, 12, 3)
    config = ((t_edge >= 0) << np.arange(12)).sum(axis=1)
    alive = stored & grid.alive[safe]

    # emitted triangles, as (cell, local vertex) pairs
    counts = np.where(alive, TRIANGLE_COUNTS[config], 0)  # (C, 8)
    cell_of, corner_of = np.nonzero(counts)
    local = TRIANGLES[config[cell_of], corner_of]  # (P, 6, 3)
    rows = np.arange(6)[None, :] < counts[cell_of, corner_of][:, None]
    tri_cell = np.repeat(cell_of, 6)[rows.ravel()]
    tri_local = local.reshape(-1, 3)[rows.ravel()].astype(np.int64)  # (T, 3)

    keys = _vertex_keys(cells, grid)[tri_cell[:, None], tri_local]  # (T, 3)
    unique, first, inverse = np.unique(keys.ravel(), return_index=True, return_inverse=True)
    triangles = inverse.reshape(-1, 3).astype(np.int32)
    rep_cell = np.repeat(tri_cell, 3)[first]
    rep_local = tri_local.ravel()[first]

    pos = np.zeros((len(unique), 3))  # in the representative cell's units
    kind = np.where(rep_local < 24, 0, np.where(rep_local < 48, 1, 2))

    sel = np.flatnonzero(kind == 0)  # edge vertices: at the crossing
    e = rep_local[sel] // 2
    t = t_edge[rep_cell[sel], e]
    pos[sel] = cube.CORNER_OFFSETS[cube.EDGES[e, 0]]
    pos[sel, cube.EDGE_AXIS[e]] += t

    sel = np.flatnonzero(kind == 1)  # face vertices
    f = (rep_local[sel] - 24) // 4
    square = FACE_SQUARE_EDGES[f].astype(np.int64)  # (M, 4) cube edges
    uv = place_face_vertices(t_edge[rep_cell[sel, None], square],
                             n_edge[rep_cell[sel, None], square], _FACE_UV[f], alpha)
    pos[sel] = _FACE_ORIGIN[f]
    pos[sel, _FACE_UV[f, 0]] = uv[:, 0]
    pos[sel, _FACE_UV[f, 1]] = uv[:, 1]

    sel = np.flatnonzero(kind == 2)  # centre vertices
    comp = DEPENDENCE[config[rep_cell[sel]], rep_local[sel]].astype(np.int64)  # corner masks
    in_comp = ((comp[:, None] >> cube.EDGES[:, 0]) | (comp[:, None] >> cube.EDGES[:, 1])) & 1
    valid = (in_comp == 1) & (t_edge[rep_cell[sel]] >= 0)  # (M, 12)
    edge_pts = np.repeat(cube.CORNER_OFFSETS[cube.EDGES[:, 0]][None].astype(float), len(sel), 0)
    edge_pts[:, np.arange(12), cube.EDGE_AXIS] += np.clip(t_edge[rep_cell[sel]], 0, 1)
    pos[sel] = place_centre_vertices(edge_pts, n_edge[rep_cell[sel]], valid, alpha)

    vertices = grid.position(cells[rep_cell]) + grid.cell * pos

    # dependences: the corners of each vertex's component, weighted trilinearly at rest
    masks = DEPENDENCE[config[rep_cell], rep_local].astype(np.int64)
    member = (masks[:, None] >> np.arange(8)) & 1  # (V, 8)
    off = cube.CORNER_OFFSETS[None].astype(float)
    tri_w = np.prod(np.where(off == 1, pos[:, None], 1.0 - pos[:, None]), axis=2)
    dep_keys = np.where(member == 1, corner_keys[rep_cell], -1)
    nodes, dep_inverse = np.unique(dep_keys[member == 1], return_inverse=True)
    dependence = np.full(member.shape, -1, np.int32)
    dependence[member == 1] = dep_inverse
    weights = np.where(member == 1, np.maximum(tri_w, _MIN_WEIGHT), 0.0).astype(np.float32)

    centre_masks = NONMANIFOLD_CENTRES[config[rep_cell[kind == 2]]].astype(np.int64)
    pinched = int(((centre_masks >> (rep_local[kind == 2] - 48)) & 1).sum())
    return Surface(vertices, triangles, dependence, weights, nodes, len(cells), pinched)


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
