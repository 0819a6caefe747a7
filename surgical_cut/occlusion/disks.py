"""Occlusion disks of the phyxel pairs (§7.1-7.2): ``OcclusionDisks.update(triangles)``
scales ``Model.pair_weights`` by the fraction of each disk the new cut triangles leave
visible, and says which phyxel rows changed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from .kernels import (DISK_RADIUS, STANDOFF, cast_disk_rays, compute_occlusion_origins,
                      find_touched_pairs, weigh_touched_pairs)

__all__ = ["OcclusionDisks", "OcclusionStats", "disk_samples", "cut_mesh", "obscured_samples",
           "DISK_RADIUS"]

#: Largest samples per side: a mask row is one 32-bit word.
MAX_SAMPLES = 32


def disk_samples(samples: int) -> np.ndarray:
    """The (u, v) in [-1, 1]^2 of a disk's samples (the cells of an s x s square whose
    centres fall inside the unit disk), (n, 2), in row-major (r, c) order."""
    centres = 2.0 * (np.arange(samples) + 0.5) / samples - 1.0
    v, u = np.meshgrid(centres, centres, indexing="ij")
    inside = u * u + v * v <= 1.0
    return np.stack([u[inside], v[inside]], axis=1)


def cut_mesh(triangles: np.ndarray, device: str) -> wp.Mesh:
    """A BVH of triangles [m] (K, 3, 3), K >= 1, for the ray casts."""
    tri = np.asarray(triangles, np.float64).reshape(-1, 3)
    return wp.Mesh(points=wp.array(tri, dtype=wp.vec3, device=device),
                   indices=wp.array(np.arange(len(tri), dtype=np.int32), dtype=wp.int32,
                                    device=device))


def obscured_samples(mesh: wp.Mesh, pa: np.ndarray, pb: np.ndarray, samples: int,
                     device: str) -> np.ndarray:
    """Obscured samples (P,) int of the disks of arbitrary pairs (pa, pb) [m] (P, 3), pa
    standing for the lower phyxel index, by the same kernel ``OcclusionDisks`` casts with,
    from the points themselves (for probes and charts: no model, no cells, no masks kept;
    ``OcclusionDisks.origins`` gives a model's phyxels' origins)."""
    p = len(pa)
    if p == 0:
        return np.zeros(0, np.int64)
    points = wp.array(np.concatenate([pa, pb]).astype(np.float64), dtype=wp.vec3, device=device)
    index = wp.array(np.arange(p, dtype=np.int32), dtype=wp.int32, device=device)
    partner = wp.array(np.arange(p, 2 * p, dtype=np.int32), dtype=wp.int32, device=device)
    masks = wp.zeros((p, samples), dtype=wp.int32, device=device)
    wp.launch(cast_disk_rays, dim=(p, samples),
              inputs=[mesh.id, points, partner, index, index, index, samples],
              outputs=[masks], device=device)
    bits = masks.numpy().view(np.uint32)
    return np.unpackbits(bits.view(np.uint8), axis=1).sum(axis=1)


@dataclass
class OcclusionStats:
    """One ``update``: ``pairs`` pairs whose disks were tested (a pair both phyxels list
    once: its two edge slots share a mask), ``new_masks`` masks made for pairs touched the
    first time, ``masks`` in use after it, ``rows`` phyxel rows whose
    weights changed, ``severed`` edge slots at weight 0 after it (all cuts so far),
    ``newly_severed`` of them brought to 0 by this update."""

    pairs: int = 0
    new_masks: int = 0
    masks: int = 0
    rows: int = 0
    severed: int = 0
    newly_severed: int = 0


class OcclusionDisks:
    """Per-pair occlusion masks of one model, made only for pairs a cut has touched.

    Args:
        model: the phyxels (a ``meshless.Model``: the disks read its rest positions and
            neighbour rows, and ``update`` scales its ``pair_weights``; the elastic body that
            owns both makes them). Not imported here, so that occlusion depends on no body.
        samples: s, samples per side of a disk (``n`` of them fall inside it), 1 to 32.
            ``samples = 1`` is plain visibility: one sample at the midpoint, its two rays the
            pair's segment (a pair is dropped once a cut crosses it).
    """

    def __init__(self, model, samples: int = 16):
        if not 1 <= int(samples) <= MAX_SAMPLES:
            raise ValueError(f"occlusion samples per side must be in [1, {MAX_SAMPLES}], "
                             f"got {samples!r}")
        self.model = model
        self.samples = int(samples)
        self.disk_samples = len(disk_samples(self.samples))
        d = model.device
        #: each phyxel's cell edge [m] (N,): a cut within STANDOFF of it moves its origin
        self._cell = wp.array(np.cbrt(model.volume.numpy()), dtype=float, device=d)
        self._origins = wp.clone(model.rest)
        self.mask_of_slot = wp.full(max(model.edge_slots, 1), -1, dtype=wp.int32, device=d)
        self.masks = wp.zeros((0, self.samples), dtype=wp.int32, device=d)
        self.changed = wp.zeros(max(model.count, 1), dtype=wp.int32, device=d)
        # masks in use, touched slots, rows changed, pairs severed
        self._counts = wp.zeros(4, dtype=wp.int32, device=d)
        self._touched_slot = wp.zeros(0, dtype=wp.int32, device=d)
        self._touched_owner = wp.zeros(0, dtype=wp.int32, device=d)
        self.mask_count = 0
        self.severed = 0

    def reset(self) -> None:
        """No masks: every pair fully visible again (the model's weights are the caller's)."""
        self.mask_of_slot.fill_(-1)
        self.masks.zero_()
        self.mask_count = 0
        self.severed = 0

    def origins(self, mesh: wp.Mesh, out: wp.array | None = None) -> wp.array:
        """The points [m] (N,) vec3 the disks see each phyxel's pairs from against the cut
        triangles of ``mesh``: its rest position, or, where a cut passes closer than
        ``STANDOFF`` times its cell's edge, that far off the cut on its own side
        (``kernels.compute_occlusion_origins``). Into ``out`` when given."""
        m = self.model
        out = wp.empty(m.count, dtype=wp.vec3, device=m.device) if out is None else out
        if m.count:
            wp.launch(compute_occlusion_origins, dim=m.count,
                      inputs=[mesh.id, m.rest, self._cell, STANDOFF], outputs=[out],
                      device=m.device)
        return out

    def update(self, triangles: np.ndarray, mesh: wp.Mesh | None = None) -> OcclusionStats:
        """Casts the disks of the pairs near new cut triangles (rest space [m], (K, 3, 3))
        and updates ``model.pair_weights``; ``changed`` (N,) flags the
        phyxel rows whose weights moved (cleared first). Only newly obscured samples count:
        a pair's mask remembers what earlier cuts hid. ``mesh``: the triangles' BVH
        (``cut_mesh``) where the caller has built it already."""
        m = self.model
        d = m.device
        stats = OcclusionStats(masks=self.mask_count, severed=self.severed)
        self.changed.zero_()
        if len(triangles) == 0 or m.count == 0:
            return stats
        mesh = cut_mesh(triangles, d) if mesh is None else mesh
        while True:
            self._counts.assign(np.array([self.mask_count, 0, 0, 0], np.int32))
            wp.launch(find_touched_pairs, dim=m.count,
                      inputs=[mesh.id, m.rest, m.radii, m.edge_base, m.degree, m.edge_stride,
                              m.neighbours, m.twin_slot, self._touched_slot.shape[0]],
                      outputs=[self.mask_of_slot, self._counts, self._touched_slot,
                               self._touched_owner], device=d)
            masks, touched = (int(v) for v in self._counts.numpy()[:2])
            if touched <= self._touched_slot.shape[0]:
                break
            size = max(touched, 2 * self._touched_slot.shape[0])  # the list was too short
            self._touched_slot = wp.zeros(size, dtype=wp.int32, device=d)
            self._touched_owner = wp.zeros(size, dtype=wp.int32, device=d)
            self.mask_of_slot.assign(self._masks_before())
        stats.new_masks = masks - self.mask_count
        self.mask_count = masks
        self._grow_masks(masks)
        stats.masks = masks
        stats.pairs = touched
        if touched:
            origins = self.origins(mesh, self._origins)
            wp.launch(cast_disk_rays, dim=(touched, self.samples),
                      inputs=[mesh.id, origins, m.neighbours, self._touched_slot,
                              self._touched_owner, self.mask_of_slot, self.samples],
                      outputs=[self.masks], device=d)
            wp.launch(weigh_touched_pairs, dim=touched,
                      inputs=[self._touched_slot, self._touched_owner, m.neighbours,
                              m.twin_slot, self.mask_of_slot, self.masks, self.samples,
                              self.disk_samples],
                      outputs=[m.pair_weights, self.changed, self._counts], device=d)
            rows, severed = (int(v) for v in self._counts.numpy()[2:])
            self.severed += severed
            stats.rows, stats.severed, stats.newly_severed = rows, self.severed, severed
        return stats

    def _masks_before(self) -> np.ndarray:
        """The slot -> mask map without the masks handed out past ``mask_count`` (a rerun of
        the search hands them out again)."""
        slots = self.mask_of_slot.numpy()
        slots[slots >= self.mask_count] = -1
        return slots

    def _grow_masks(self, needed: int) -> None:
        have = self.masks.shape[0]
        if needed <= have:
            return
        grown = wp.zeros((max(needed, 2 * have, 64), self.samples), dtype=wp.int32,
                         device=self.model.device)
        if have:
            grown[:have].assign(self.masks)
        self.masks = grown
