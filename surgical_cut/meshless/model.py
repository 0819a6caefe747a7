"""Model (rest state: phyxels, neighbours, MLS matrices, material) and State (x, v) of the
meshless body."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from ..scene import Material
from .mls import (SUPPORT_MAX_SPACINGS, SUPPORT_POINTS, SUPPORT_SCALE, find_neighbourhoods,
                  fit_rows, hash_grid)
from .sampling import PhyxelSamples

__all__ = ["Model", "State"]

#: Stiffness of the stabilisation term of the rows of linear fits (see ``elasticity.py``), as
#: a multiple of mu.
STABILISATION = 0.5
#: Rows of this many consecutive phyxels are interleaved on CUDA devices, so that a warp's
#: threads read neighbour slot s of their rows from one contiguous run (coalesced).
EDGE_STRIDE = 32
#: A refitted row may be as stiff as this percentile of the uncut rows (natural faces and
#: edges included, which the measured substep already allows for) or as itself uncut.
STIFFNESS_PERCENTILE = 90.0


def sliced_rows(counts: np.ndarray, stride: int) -> tuple[np.ndarray, int]:
    """Sliced layout of rows of ``counts`` entries: chunks of ``stride`` consecutive rows,
    each chunk as wide as its longest row, entry s of row i at ``base[i] + s * stride``.
    Returns ``base`` (N,) int32 and the number of slots (padding included; stride 1 is CSR)."""
    n = len(counts)
    chunks = -(-n // stride)
    padded = np.zeros(chunks * stride, np.int64)
    padded[:n] = counts
    width = padded.reshape(chunks, stride).max(axis=1) if chunks else np.zeros(0, np.int64)
    chunk_start = np.concatenate([[0], np.cumsum(width * stride)])
    row = np.arange(n)
    base = chunk_start[row // stride] + row % stride
    return base.astype(np.int32), int(chunk_start[-1])


@dataclass
class State:
    """Per-step state: positions ``x`` [m] and velocities ``v`` [m/s], (N,) vec3; plastic
    strain ``plastic`` (N,) mat33, or empty when the material is elastic; ``pressing`` (N,)
    int32, 1 where a phyxel ended the step pressed on the tool (the implicit solver holds
    such a phyxel on the tool's surface while it keeps pressing)."""

    x: wp.array
    v: wp.array
    plastic: wp.array
    pressing: wp.array

    def assign(self, other: "State") -> None:
        """Copies ``other`` into this state's arrays (no allocation)."""
        wp.copy(self.x, other.x)
        wp.copy(self.v, other.v)
        wp.copy(self.pressing, other.pressing)
        if self.plastic.shape[0]:
            wp.copy(self.plastic, other.plastic)


class Model:
    """Static description of the meshless body on one device.

    Arrays (device): ``rest`` [m] (N,) vec3, ``anchors`` [m] (N,) vec3 (where each phyxel
    stands in the fits of its unfixed neighbours: ``sampling.clamp_anchors``), ``mass``
    [kg], ``volume`` [m^3], the
    ``elastic_volume`` [m^3] its energy is integrated over (less than ``volume`` where cuts
    left a phyxel few bonds, or a fit stiffer than most of the uncut body's and than its own
    uncut one: ``stiffness`` and ``stiffness_cap``, see ``compute_mls_matrices``) and
    ``radii`` (support h_i) [m] (N,) float, ``fixed`` (N,) int32. Neighbour rows in sliced
    layout (``mls_kernels.py``): ``edge_base``, ``degree`` (N,) int32 and ``edge_stride``;
    per edge slot (S,) ``neighbours`` and ``slot_owner`` (the phyxel whose row it is) int32,
    ``pair_weights`` float (1 = fully visible), ``d`` vec3 [1/m], the scaled second-derivative
    weights ``hd``, ``ho`` vec3 [1/m] (``mls_kernels.py``) and stabilisation weights
    ``c`` [1/m^2], with ``d_sum``, ``hd_sum``, ``ho_sum`` (N,) vec3 and the rest moments
    ``c_moment`` (N,) mat33 and ``c_sum`` (N,) vec3 of ``c``. Reverse rows (the
    edge slots of the rows that list each phyxel) ``rev_base``, ``rev_degree`` (N,) and
    ``rev_edge`` in the same layout, with each slot's ``rev_owner`` (the row's phyxel) and
    copies ``rev_d``, ``rev_hd``, ``rev_ho``, ``rev_c`` of its edge's weights (the implicit
    solver's stiffness gather reads them in order); ``twin_slot`` (S,) the slot of each pair
    in the other phyxel's row (-1: not listed there). ``edge_count`` real edges,
    ``edge_slots`` S >= it.
    Material: ``lam_stvk``, ``mu``, ``kv``, ``ks`` [Pa] and the plasticity numbers.

    Counts: ``linear_fallback`` phyxels whose gradient is the linear fit of eq. 4 (too few
    neighbours for the quadratic one), ``regularised`` those whose A_i was not of full rank
    either (pseudo-inverse), ``softened`` those whose elastic volume is below their volume
    (these three read from the device when asked), ``few_neighbours`` those with 3 or fewer
    neighbours.
    """

    def __init__(self, samples: PhyxelSamples, material: Material, spacing: float,
                 device: str = "cpu", edge_stride: int | None = None):
        self.device = device
        self.spacing = float(spacing)
        self.count = len(samples.positions)
        n = self.count
        self.rest = wp.array(samples.positions, dtype=wp.vec3, device=device)
        self.anchors = wp.array(samples.anchors, dtype=wp.vec3, device=device)
        self.mass = wp.array(samples.mass, dtype=float, device=device)
        self.volume = wp.array(samples.volume, dtype=float, device=device)
        self.fixed = wp.array(samples.fixed.astype(np.int32), dtype=wp.int32, device=device)
        self.fixed_count = int(samples.fixed.sum())
        self.total_mass = float(samples.mass.sum())

        lam, mu = material.lame
        self.mu = mu
        self.kv = lam  # all of the bulk stiffness beyond 2mu/3 in the volume term
        self.lam_stvk = lam - self.kv
        self.ks = STABILISATION * mu
        self.density = material.density
        self.wave_speed = float(np.sqrt((lam + 2 * mu) / material.density))  # P wave [m/s]
        plastic = material.plasticity
        self.plasticity = plastic
        self.plastic_numbers = ((plastic.yield_strain, plastic.creep, plastic.max_strain)
                                if plastic else (0.0, 0.0, 0.0))

        r_max = SUPPORT_MAX_SPACINGS * self.spacing / SUPPORT_SCALE
        self.grid = hash_grid(len(self.rest), device)
        self.grid.build(self.rest, radius=2.0 * self.spacing)
        hood = find_neighbourhoods(self.grid, self.rest, self.rest, SUPPORT_POINTS, r_max,
                                   SUPPORT_SCALE, True, device)
        self.radii = hood.radii
        self.neighbour_counts = hood.counts
        self.few_neighbours = int((hood.counts <= 3).sum())
        self.edge_count = int(hood.counts.sum())
        if edge_stride is None:  # interleave for GPU warps; plain CSR suits a CPU's caches
            edge_stride = EDGE_STRIDE if wp.get_device(device).is_cuda else 1
        self.edge_stride = int(edge_stride)
        base, self.edge_slots = sliced_rows(hood.counts, self.edge_stride)
        slots = base[np.repeat(np.arange(n), hood.counts)] + self.edge_stride * (
            np.arange(self.edge_count) - np.repeat(hood.offsets.numpy()[:-1], hood.counts))
        targets = hood.indices.numpy()[:self.edge_count]
        self._slots = slots  # host: edge slot of each CSR edge, in row order
        size = max(self.edge_slots, 1)
        neighbours = np.zeros(size, np.int32)
        neighbours[slots] = targets
        owner = np.zeros(size, np.int32)
        owner[slots] = np.repeat(np.arange(n, dtype=np.int32), hood.counts)
        self.slot_owner = wp.array(owner, dtype=wp.int32, device=device)
        self.edge_base = wp.array(base, dtype=wp.int32, device=device)
        self.degree = wp.array(hood.counts.astype(np.int32), dtype=wp.int32, device=device)
        self.neighbours = wp.array(neighbours, dtype=wp.int32, device=device)
        self.pair_weights = wp.full(size, 1.0, dtype=float, device=device)
        self.d = wp.zeros(size, dtype=wp.vec3, device=device)
        self.d_sum = wp.zeros(n, dtype=wp.vec3, device=device)
        self.hd = wp.zeros(size, dtype=wp.vec3, device=device)
        self.hd_sum = wp.zeros(n, dtype=wp.vec3, device=device)
        self.ho = wp.zeros(size, dtype=wp.vec3, device=device)
        self.ho_sum = wp.zeros(n, dtype=wp.vec3, device=device)
        self.c = wp.zeros(size, dtype=float, device=device)
        self.c_moment = wp.zeros(n, dtype=wp.mat33, device=device)
        self.c_sum = wp.zeros(n, dtype=wp.vec3, device=device)
        self._basis = wp.zeros(n, dtype=wp.int32, device=device)
        self.elastic_volume = wp.clone(self.volume)
        self.stiffness = wp.zeros(n, dtype=float, device=device)
        self.stiffness_cap = 0.0
        self._rest_stiffness = wp.zeros(0, dtype=float, device=device)
        self._reverse(targets, slots)
        self._twins(owner[slots], targets, slots)
        self.update_mls()
        self._rest_stiffness = wp.clone(self.stiffness)
        self.stiffness_cap = (float(np.percentile(self.stiffness.numpy(), STIFFNESS_PERCENTILE))
                              if n else 0.0)

    def _reverse(self, targets: np.ndarray, slots: np.ndarray) -> None:
        """Reverse rows: for each phyxel j, the edge slots of the rows that list j, in row
        order (a stable sort, so the force gather has a fixed order on every device)."""
        n = self.count
        order = np.argsort(targets, kind="stable")
        counts = np.bincount(targets, minlength=n)
        base, total = sliced_rows(counts, self.edge_stride)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        rank = np.arange(len(order)) - np.repeat(starts, counts)
        rev_edge = np.zeros(max(total, 1), np.int32)
        rev_edge[base[targets[order]] + self.edge_stride * rank] = slots[order]
        d = self.device
        self.rev_base = wp.array(base, dtype=wp.int32, device=d)
        self.rev_degree = wp.array(counts.astype(np.int32), dtype=wp.int32, device=d)
        self.rev_edge = wp.array(rev_edge, dtype=wp.int32, device=d)
        self.rev_owner = wp.array(self.slot_owner.numpy()[rev_edge], dtype=wp.int32, device=d)
        self.rev_d = wp.zeros(len(rev_edge), dtype=wp.vec3, device=d)
        self.rev_hd = wp.zeros(len(rev_edge), dtype=wp.vec3, device=d)
        self.rev_ho = wp.zeros(len(rev_edge), dtype=wp.vec3, device=d)
        self.rev_c = wp.zeros(len(rev_edge), dtype=float, device=d)

    def _twins(self, owners: np.ndarray, targets: np.ndarray, slots: np.ndarray) -> None:
        """``twin_slot`` (S,) int32: the slot of the same pair in the other phyxel's row, -1
        where that row does not list it (the supports are adaptive, not symmetric)."""
        n = max(self.count, 1)
        keys = owners.astype(np.int64) * n + targets
        back = targets.astype(np.int64) * n + owners
        order = np.argsort(keys)
        at = order[np.minimum(np.searchsorted(keys[order], back), max(len(keys) - 1, 0))]
        found = keys[at] == back
        twin = np.full(max(self.edge_slots, 1), -1, np.int32)
        twin[slots[found]] = slots[at[found]]
        self.twin_slot = wp.array(twin, dtype=wp.int32, device=self.device)

    def rows(self, values: np.ndarray) -> list[np.ndarray]:
        """Per-phyxel rows of a per-edge-slot host array (S, ...), in neighbour order."""
        bounds = np.concatenate([[0], np.cumsum(self.neighbour_counts)])
        by_edge = np.asarray(values)[self._slots]
        return [by_edge[a:b] for a, b in zip(bounds[:-1], bounds[1:])]

    def update_mls(self, rows: wp.array | None = None) -> None:
        """Recomputes the fit's ``d``, ``hd``, ``ho``, ``c`` and ``elastic_volume`` from
        ``pair_weights`` (after
        a cut changed them), for the rows flagged in ``rows`` (N,) int32, or all
        (``mls.fit_rows``)."""
        flags = wp.zeros(0, dtype=wp.int32, device=self.device) if rows is None else rows
        fit_rows(self, flags, self._basis, self._rest_stiffness)

    # counted when asked: a refit after a cut reads nothing back from the device
    @property
    def linear_fallback(self) -> int:
        return int((self._basis.numpy() == 1).sum())

    @property
    def regularised(self) -> int:
        return int((self._basis.numpy() == 2).sum())

    @property
    def softened(self) -> int:
        return int((self.elastic_volume.numpy() < self.volume.numpy()).sum())

    def state(self) -> State:
        """A state at rest: x = rest, v = 0, no plastic strain."""
        d = self.device
        plastic_len = self.count if self.plasticity else 0
        return State(wp.clone(self.rest), wp.zeros(self.count, dtype=wp.vec3, device=d),
                     wp.zeros(plastic_len, dtype=wp.mat33, device=d),
                     wp.zeros(self.count, dtype=wp.int32, device=d))

