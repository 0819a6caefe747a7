"""Generator of the splitting-cubes look-up table (§6): all 2^12 edge configurations x 8 corners.

The 2-D face configurations of Fig. 3 (a square's 4 edges, cut or not: classes A-F) are
composed into the cube as the paper describes: the cube is visited corner by corner; for each
cut edge at a corner a quad is built from the edge vertex on that corner's side, the face
vertices of the two faces sharing the edge (the instance of the corner's face component) and
the centre vertex (the instance of the corner's cell component: the corners reachable inside
the cell without crossing a cut edge). Each quad is split into two triangles oriented away
from the corner. Each vertex depends on the corners of its component (an edge vertex on its
own corner only, so the four cells around an edge agree on it).

Run ``python -m surgical_cut.splitting_cubes.lut_generator`` to rewrite ``lut_table.py``.
"""

from __future__ import annotations

import base64
import zlib
from pathlib import Path

import numpy as np

from .cube import (CORNER_EDGES, CORNER_OFFSETS, EDGE_AXIS, EDGES, FACE_CORNERS, N_LOCAL_VERTICES,
                   centre_vertex, edge_faces, edge_vertex, face_vertex)

#: The square of a face: local corners 0..3 (the face's corners in increasing order), local
#: edges as local corner pairs: two along the face's first axis, then two along its second.
SQUARE_EDGES = ((0, 1), (2, 3), (0, 2), (1, 3))
FACE_CLASSES = "ABCDEF"  # Fig. 3: none, one, two adjacent, two opposite, three, four cut edges


def _components(n: int, links: list[tuple[int, int]]) -> list[int]:
    """Smallest member of each element's component, for ``n`` elements joined by ``links``."""
    parent = list(range(n))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b in links:
        ra, rb = root(a), root(b)
        parent[max(ra, rb)] = min(ra, rb)
    return [min(j for j in range(n) if root(j) == root(i)) for i in range(n)]


def face_table() -> tuple[np.ndarray, np.ndarray]:
    """The 2-D table (Fig. 3) over a square's 4-bit edge configurations (bit i: SQUARE_EDGES[i]).

    Returns:
        components (16, 4): smallest local corner of each corner's component;
        classes (16,): index into FACE_CLASSES.
    """
    comps = np.zeros((16, 4), np.uint8)
    classes = np.zeros(16, np.uint8)
    for m in range(16):
        cut = [(m >> i) & 1 for i in range(4)]
        comps[m] = _components(4, [SQUARE_EDGES[i] for i in range(4) if not cut[i]])
        n = sum(cut)
        opposite = cut in ([1, 1, 0, 0], [0, 0, 1, 1])
        classes[m] = {0: 0, 1: 1, 2: 3 if opposite else 2, 3: 4, 4: 5}[n]
    return comps, classes


def _face_square_edges() -> np.ndarray:
    """Cube edge of each square edge of each face, (6, 4)."""
    out = np.zeros((6, 4), np.int32)
    for f in range(6):
        for i, (a, b) in enumerate(SQUARE_EDGES):
            pair = sorted((FACE_CORNERS[f][a], FACE_CORNERS[f][b]))
            out[f, i] = next(e for e in range(12) if list(EDGES[e]) == pair)
    return out


FACE_SQUARE_EDGES = _face_square_edges()


def _canonical_position(v: int) -> np.ndarray:
    """Rest position of a local vertex at its element's centre, in cell units."""
    if v < 24:
        return CORNER_OFFSETS[EDGES[v // 2]].mean(axis=0)
    if v < 48:
        return CORNER_OFFSETS[FACE_CORNERS[(v - 24) // 4]].mean(axis=0)
    return np.full(3, 0.5)


def _is_single_cycle(link: list[tuple[int, int]]) -> bool:
    degree: dict[int, int] = {}
    for a, b in link:
        degree[a] = degree.get(a, 0) + 1
        degree[b] = degree.get(b, 0) + 1
    if any(d != 2 for d in degree.values()):
        return False
    nodes = sorted(degree)
    index = {v: i for i, v in enumerate(nodes)}
    return len(set(_components(len(nodes), [(index[a], index[b]) for a, b in link]))) == 1


def generate() -> dict[str, np.ndarray]:
    """Builds the table; see lut.py for the meaning of each array."""
    face_comps, face_classes = face_table()
    triangles = np.full((4096, 8, 6, 3), 255, np.uint8)
    counts = np.zeros((4096, 8), np.uint8)
    dependence = np.zeros((4096, N_LOCAL_VERTICES), np.uint8)
    nonmanifold = np.zeros(4096, np.uint8)
    for config in range(4096):
        cut = [(config >> e) & 1 for e in range(12)]
        cell = _components(8, [tuple(EDGES[e]) for e in range(12) if not cut[e]])
        for k in range(8):
            dependence[config, centre_vertex(cell[k])] |= 1 << k
        face_min = np.zeros((6, 8), np.int32)  # face, cube corner -> smallest corner of its comp
        for f in range(6):
            m = sum(cut[FACE_SQUARE_EDGES[f, i]] << i for i in range(4))
            for i, c in enumerate(FACE_CORNERS[f]):
                face_min[f, c] = FACE_CORNERS[f][face_comps[m, i]]
                dependence[config, face_vertex(f, face_min[f, c])] |= 1 << c
        for e in range(12):
            for c in EDGES[e]:
                dependence[config, edge_vertex(e, c)] = 1 << c
        links: dict[int, list[tuple[int, int]]] = {}
        for n in range(8):
            tris = []
            for e in CORNER_EDGES[n]:
                if not cut[e]:
                    continue
                fa, fb = edge_faces(e)
                ev = edge_vertex(e, n)
                va, vb = face_vertex(fa, face_min[fa, n]), face_vertex(fb, face_min[fb, n])
                cv = centre_vertex(cell[n])
                quad = [(ev, va, cv), (ev, cv, vb)]
                p = [_canonical_position(v) for v in quad[0]]
                away = np.zeros(3)
                away[EDGE_AXIS[e]] = 1.0 if EDGES[e, 0] == n else -1.0
                if np.cross(p[1] - p[0], p[2] - p[0]) @ away < 0:
                    quad = [t[::-1] for t in quad]
                tris += quad
                links.setdefault(cv, []).extend(
                    tuple(sorted(v for v in t if v != cv)) for t in quad)
            counts[config, n] = len(tris)
            if tris:
                triangles[config, n, :len(tris)] = tris
        for cv, link in links.items():
            if not _is_single_cycle(link):
                nonmanifold[config] |= 1 << (cv - 48)
    return {"triangles": triangles, "triangle_counts": counts, "dependence": dependence,
            "nonmanifold_centres": nonmanifold, "face_components": face_comps,
            "face_classes": face_classes, "face_square_edges": FACE_SQUARE_EDGES.astype(np.uint8)}


def render_module(tables: dict[str, np.ndarray]) -> str:
    """Source of lut_table.py: the arrays, zlib-compressed and base64-encoded."""
    lines = ["# Generated by surgical_cut/splitting_cubes/lut_generator.py; do not edit.",
             '"""The splitting-cubes look-up table as compressed arrays (see lut.py)."""', "",
             "ARRAYS = {"]
    for name, a in tables.items():
        blob = base64.b64encode(zlib.compress(a.tobytes(), 9)).decode("ascii")
        chunks = [blob[i:i + 88] for i in range(0, len(blob), 88)]
        lines.append(f"    {name!r}: ({a.dtype.str!r}, {tuple(a.shape)!r}, (")
        lines += [f'        "{c}"' for c in chunks]
        lines.append("    )),")
    lines.append("}")
    return "\n".join(lines) + "\n"


TABLE_PATH = Path(__file__).with_name("lut_table.py")

if __name__ == "__main__":
    TABLE_PATH.write_text(render_module(generate()))
    print(f"wrote {TABLE_PATH}")
