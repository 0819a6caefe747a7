"""Cube conventions shared by the table generator, the grid and the surface extraction.

Corners ``c = x + 2 y + 4 z`` (bits of the corner's offset); edges are corner pairs ordered
by axis, then by their low corner; faces are ``2 axis + side`` (the corners whose bit
``axis`` equals ``side``). Local vertex ids of one cell, 56 in all:

- ``2 e + s``        (0..23)  edge vertex on edge ``e``, on the side of its corner ``s``
                             (0: the edge's low corner, 1: its high corner);
- ``24 + 4 f + i``   (24..47) face vertex of face ``f`` for the face component whose
                             smallest corner is the face's ``i``-th corner;
- ``48 + k``         (48..55) centre vertex of the cell component whose smallest corner is k.
"""

from __future__ import annotations

import numpy as np

N_CORNERS, N_EDGES, N_FACES, N_LOCAL_VERTICES = 8, 12, 6, 56
EDGE_BASE, FACE_BASE, CENTRE_BASE = 0, 24, 48

#: Corner offsets (8, 3) int.
CORNER_OFFSETS = np.array([[(c >> a) & 1 for a in range(3)] for c in range(8)], dtype=np.int32)

#: Edges as (low corner, high corner), (12, 2); edge axis, (12,).
EDGES = np.array([(c, c | (1 << a)) for a in range(3) for c in range(8) if not (c >> a) & 1],
                 dtype=np.int32)
EDGE_AXIS = np.repeat(np.arange(3, dtype=np.int32), 4)

#: Face corners in increasing order, (6, 4); face edges, (6, 4) (edges lying in the face).
FACE_CORNERS = np.array([[c for c in range(8) if (c >> (f // 2)) & 1 == f % 2] for f in range(6)],
                        dtype=np.int32)
FACE_EDGES = np.array([[e for e in range(12) if all((c >> (f // 2)) & 1 == f % 2
                                                      for c in EDGES[e])] for f in range(6)],
                      dtype=np.int32)

#: Corner -> its three edges, one per axis, (8, 3).
CORNER_EDGES = np.array([[next(e for e in range(12) if EDGE_AXIS[e] == a and c in EDGES[e])
                          for a in range(3)] for c in range(8)], dtype=np.int32)


def edge_faces(e: int) -> tuple[int, int]:
    """The two faces that contain edge ``e``, in axis order of their normals."""
    a = int(EDGE_AXIS[e])
    c = int(EDGES[e, 0])
    return tuple(2 * b + ((c >> b) & 1) for b in range(3) if b != a)  # type: ignore[return-value]


def edge_vertex(e: int, corner: int) -> int:
    """Local id of the edge vertex of ``e`` on ``corner``'s side."""
    return EDGE_BASE + 2 * e + int(EDGES[e, 1] == corner)


def face_vertex(f: int, component_min_corner: int) -> int:
    """Local id of the face vertex of face ``f`` whose component's smallest corner is given."""
    return FACE_BASE + 4 * f + int(np.flatnonzero(FACE_CORNERS[f] == component_min_corner)[0])


def centre_vertex(component_min_corner: int) -> int:
    return CENTRE_BASE + component_min_corner
