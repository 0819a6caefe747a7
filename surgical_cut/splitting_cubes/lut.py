"""The splitting-cubes look-up table (§6), decoded from the generated ``lut_table.py``.

Arrays (cube conventions and local vertex ids: ``cube.py``):

- ``TRIANGLES`` (4096, 8, 6, 3) uint8: for an edge configuration (bit e set: edge e is cut)
  and a corner, up to 3 quads = 6 triangles of local vertex ids, oriented away from the
  corner; unused rows are 255.
- ``TRIANGLE_COUNTS`` (4096, 8) uint8: used rows, twice the corner's cut edges.
- ``DEPENDENCE`` (4096, 56) uint8: per local vertex, the mask of corners it depends on.
- ``NONMANIFOLD_CENTRES`` (4096,) uint8: bit k set when the centre vertex 48 + k is not a
  manifold vertex (its triangles do not form one disk; the paper's Fig. 4, bottom right).
- ``FACE_COMPONENTS`` (16, 4), ``FACE_CLASSES`` (16,): the 2-D face table of Fig. 3 over a
  square's edges ``SQUARE_EDGES``; ``FACE_SQUARE_EDGES`` (6, 4): cube edge of each square edge.
"""

from __future__ import annotations

import base64
import zlib

import numpy as np

from .lut_table import ARRAYS


def _decode(name: str) -> np.ndarray:
    dtype, shape, chunks = ARRAYS[name]
    data = zlib.decompress(base64.b64decode("".join(chunks)))
    array = np.frombuffer(data, dtype=np.dtype(dtype)).reshape(shape)
    array.flags.writeable = False
    return array


TRIANGLES = _decode("triangles")
TRIANGLE_COUNTS = _decode("triangle_counts")
DEPENDENCE = _decode("dependence")
NONMANIFOLD_CENTRES = _decode("nonmanifold_centres")
FACE_COMPONENTS = _decode("face_components")
FACE_CLASSES = _decode("face_classes")
FACE_SQUARE_EDGES = _decode("face_square_edges")
