"""Where the face and centre vertices of a splitting cube go (§6.1): Warp kernels, one
thread a vertex (kernels.py; numpy oracles in reference/splitting_cubes.py).

Coordinates are in cell units (the cell is [0, 1]^2 for a face, [0, 1]^3 for a cell).

Face vertices, by the face's class (Fig. 3, Fig. 5):
- B (one cut edge): half-way from the edge vertex to where the cut's tangent line leaves
  the face;
- C, D (two cut edges): the intersection of the two tangent lines; when it falls outside
  the face it is clamped in and moved to the barycentre of the triangle it makes with the two
  edge vertices; parallel tangents give the midpoint. Unless the normals make an angle above
  ``alpha`` (a sharp crease), the vertex is the middle of the quadratic Bezier curve from one
  edge vertex through that point to the other (0.25 P1 + 0.5 X + 0.25 P2);
- E (three): the two opposite edge vertices as in D, then the tangent line of the third edge
  vertex, where it meets the polyline built so far;
- F (four): the intersection of the segments joining opposite edge vertices.

Centre vertices extend the same rule to 3-D: the least-squares intersection of the tangent
planes of the component's edge vertices (rank-truncated, so it stays near their mean
where the planes do not fix it), clamped into the cell, and averaged with that mean unless
the normals make a sharp angle (the Bezier midpoint again).

Every vertex is finally kept ``INSET`` inside its face or cell so that no triangle
collapses onto an edge vertex.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from . import kernels

__all__ = ["place_face_vertices", "place_centre_vertices", "DEFAULT_ALPHA", "INSET"]

DEFAULT_ALPHA = np.deg2rad(60.0)  # [rad] normals further apart than this make a sharp crease
INSET = float(kernels.INSET)  # [cell] distance kept from the faces and edges of the cell


def place_face_vertices(t: np.ndarray, normals: np.ndarray, axes_uv: np.ndarray,
                        alpha: float = DEFAULT_ALPHA, device: str = "cpu") -> np.ndarray:
    """Face vertices of M faces.

    Args:
        t: crossing of each square edge from its low corner, (M, 4); -1 where not cut.
        normals: 3-D unit normals at the crossings, (M, 4, 3).
        axes_uv: the face's two in-plane axes (M, 2) (u < v).
        alpha: sharp-angle threshold [rad].

    Returns:
        (M, 2) positions in the face's (u, v) cell coordinates.
    """
    return _place(kernels.place_face_vertices, wp.vec2d, device, alpha,
                  (t, np.float64, wp.float64), (normals, np.float64, wp.vec3d),
                  (axes_uv, np.int32, wp.int32))


def place_centre_vertices(points: np.ndarray, normals: np.ndarray, valid: np.ndarray,
                          alpha: float = DEFAULT_ALPHA, device: str = "cpu") -> np.ndarray:
    """Centre vertices of M cell components.

    Args:
        points: edge-vertex positions of the cell's 12 edges in cell units, (M, 12, 3).
        normals: unit normals there, (M, 12, 3).
        valid: which rows belong to the component's cut edges, (M, 12); at least one.

    Returns:
        (M, 3) positions in cell coordinates.
    """
    return _place(kernels.place_centre_vertices, wp.vec3d, device, alpha,
                  (points, np.float64, wp.vec3d), (normals, np.float64, wp.vec3d),
                  (valid, np.int32, wp.int32))


def _place(kernel, out_dtype, device: str, alpha: float, *arrays) -> np.ndarray:
    """One thread a vertex: ``arrays`` are (host array, numpy dtype, Warp dtype) inputs."""
    n = len(arrays[0][0])
    out = wp.zeros(n, dtype=out_dtype, device=device)
    if n:
        inputs = [wp.array(np.asarray(a, np_type), dtype=wp_type, device=device)
                  for a, np_type, wp_type in arrays]
        wp.launch(kernel, dim=n, inputs=inputs + [float(alpha)], outputs=[out], device=device)
    return out.numpy()
