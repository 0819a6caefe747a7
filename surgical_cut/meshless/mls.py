"""The MLS fit of the meshless body (Müller et al. 2004 §4, extended to a quadratic fit):
each phyxel's support and neighbours, the gradient and stabilisation weights of its row
(``fit_rows``) and the displacement gradients they give (``displacement_gradients``).
Kernels in ``mls_kernels.py``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import warp as wp

from .mls_kernels import (MAX_SUPPORT_POINTS, compute_displacement_gradients,
                          compute_mls_matrices, compute_support_radii, copy_reverse_rows,
                          count_neighbours, fill_neighbours)

if TYPE_CHECKING:
    from .model import Model

__all__ = ["SUPPORT_POINTS", "SUPPORT_SCALE", "SUPPORT_MAX_SPACINGS", "RANK_TOLERANCE",
           "FULL_NEIGHBOURS", "hash_grid", "Neighbourhoods", "find_neighbourhoods", "fit_rows",
           "displacement_gradients"]

#: A phyxel's support radius is SUPPORT_SCALE times the distance holding its SUPPORT_POINTS
#: nearest phyxels: about 2.1 spacings inside a lattice and on its faces (32 neighbours
#: inside), wider at edges and corners so that they too have enough well-spread neighbours
#: for the quadratic fit (Müller 2004 §4 picks h from the local density the same way).
SUPPORT_POINTS = 10
SUPPORT_SCALE = 1.5
#: ...but never more than this many spacings (a thin sheet or a lonely phyxel stays local).
SUPPORT_MAX_SPACINGS = 4.0
#: Eigenvalues of A_i below this fraction of its largest are not inverted (regularised).
RANK_TOLERANCE = 1e-3
#: A phyxel carries its whole volume's stiffness while its pair weights sum to at least this
#: many (or its uncut neighbour count, if smaller; a lattice corner has about 10, a face
#: phyxel 16); below, its elastic volume shrinks in proportion (``compute_mls_matrices``).
FULL_NEIGHBOURS = 6.0


def hash_grid(count: int, device: str) -> wp.HashGrid:
    """A hash grid for ``count`` points: about one cell per point, a power of two a side
    (8 to 128). A build clears every cell, so a grid far larger than its points costs more
    to build than to query (128^3 cells for a few hundred points: several times a 16^3
    grid's build)."""
    side = int(np.clip(2 ** np.ceil(np.log2(max(count, 1) ** (1 / 3))), 8, 128))
    return wp.HashGrid(side, side, side, device=device)


@dataclass
class Neighbourhoods:
    """Points near each query point: ``radii`` [m] (Q,), CSR ``offsets`` (Q+1,) int32 and
    ``indices`` (E,) int32 into the searched points; device arrays."""

    radii: wp.array
    offsets: wp.array
    indices: wp.array
    counts: np.ndarray  # (Q,) host copy, for statistics


def find_neighbourhoods(grid: wp.HashGrid, points: wp.array, queries: wp.array, k_min: int,
                        r_max: float, scale: float, self_query: bool,
                        device: str) -> Neighbourhoods:
    """Adaptive neighbourhoods on the device: each query's radius is ``scale`` times the
    distance that holds its ``k_min`` nearest points (capped at ``scale * r_max``), and its
    row lists the points strictly inside that radius (itself excluded when ``self_query``)."""
    if not 1 <= k_min <= MAX_SUPPORT_POINTS:
        raise ValueError(f"k_min must be in [1, {MAX_SUPPORT_POINTS}], got {k_min}")
    n = len(queries)
    radii = wp.zeros(n, dtype=float, device=device)
    counts = wp.zeros(n, dtype=wp.int32, device=device)
    flag = int(self_query)
    if n:
        wp.launch(compute_support_radii, dim=n,
                  inputs=[grid.id, points, queries, k_min, r_max, scale, flag],
                  outputs=[radii], device=device)
        wp.launch(count_neighbours, dim=n, inputs=[grid.id, points, queries, radii, flag],
                  outputs=[counts], device=device)
    host_counts = counts.numpy()
    offsets_np = np.zeros(n + 1, np.int32)
    np.cumsum(host_counts, out=offsets_np[1:])
    offsets = wp.array(offsets_np, dtype=wp.int32, device=device)
    indices = wp.zeros(max(int(offsets_np[-1]), 1), dtype=wp.int32, device=device)
    if n:
        wp.launch(fill_neighbours, dim=n, inputs=[grid.id, points, queries, radii, flag, offsets],
                  outputs=[indices], device=device)
    return Neighbourhoods(radii, offsets, indices, host_counts)


def fit_rows(model: Model, refit: wp.array, basis: wp.array, rest_stiffness: wp.array) -> None:
    """Fits the MLS weights of ``model``'s rows from their pair weights
    (``compute_mls_matrices``): its ``d``, ``hd``, ``ho``, ``c`` and their sums, their
    reverse-row copies ``rev_d``, ``rev_hd``, ``rev_ho``, ``rev_c``, ``elastic_volume`` and
    ``stiffness``, for the rows flagged in ``refit`` (N,) int32, or all where it is empty.
    ``basis`` (N,) int32 receives each fitted row's fit (0 quadratic, 1 linear, 2
    pseudo-inverted); ``rest_stiffness`` (N,) holds the uncut rows' stiffness that a refit
    may reach, empty before there is one."""
    m = model
    if m.count == 0:
        return
    wp.launch(compute_mls_matrices, dim=m.count,
              inputs=[m.rest, m.anchors, m.fixed, m.radii, m.edge_base, m.degree,
                      m.edge_stride, m.neighbours, m.pair_weights, RANK_TOLERANCE, m.volume,
                      FULL_NEIGHBOURS, refit],
              outputs=[m.d, m.d_sum, m.hd, m.hd_sum, m.ho, m.ho_sum, m.c, m.c_moment,
                       m.c_sum, basis, m.elastic_volume, m.stiffness, m.stiffness_cap,
                       rest_stiffness], device=m.device)
    wp.launch(copy_reverse_rows, dim=len(m.rev_edge), inputs=[m.rev_edge, m.d, m.hd, m.ho, m.c],
              outputs=[m.rev_d, m.rev_hd, m.rev_ho, m.rev_c], device=m.device)


def displacement_gradients(model: Model, x: wp.array, out: wp.array) -> None:
    """Displacement gradients D_i [-] (N,) mat33 into ``out`` for positions ``x`` [m] (N,)
    vec3 of ``model``'s phyxels (eq. 4)."""
    m = model
    if m.count:
        wp.launch(compute_displacement_gradients, dim=m.count,
                  inputs=[m.rest, x, m.edge_base, m.degree, m.edge_stride, m.neighbours, m.d],
                  outputs=[out], device=m.device)
