"""Tearing: a bond stretched past the material's tearing stretch breaks.

A bond is a phyxel pair of weight > 0 in ``Model.pair_weights``. Soft tissue fails in
tension (liver parenchyma and capsule tear at strains of a few tenths, ``Material``'s
``tear_stretch``), so a bond longer than ``tear_stretch`` times its rest length is severed:
its weight goes to 0, as a cut's occlusion disk hidden wholly sets it, and the rows of both
its phyxels are refitted and the pieces relabelled as after a cut (the body does both,
``ElasticBody.tear``). Without it a piece a cut left on a bridge of a few bonds hangs on a
thread that stretches as far as the piece falls, and its few stretched rows can make the
explicit integrator blow up.

A bond's length depends only on its two phyxels' positions, the same from either of its
rows, so both of its edge slots break in the same check and the result is the same whatever
order the threads run in.

The surface tears with it: ``cutting.primitives.tear_patches`` are square cut patches
across each torn bond's midpoint, perpendicular to it in rest space, which the cut surface
takes as it takes a blade's cut (``Simulation``: its walls open there, and its grid nodes
stop following the phyxels across), so the surface parts where the bonds did instead of
stretching between the two sides.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .model import Model, State

__all__ = ["Tearing", "tear_stretched_bonds"]

wp.set_module_options({"enable_backward": False})


@wp.kernel
def tear_stretched_bonds(slot_owner: wp.array(dtype=wp.int32),
                         neighbours: wp.array(dtype=wp.int32), rest: wp.array(dtype=wp.vec3),
                         x: wp.array(dtype=wp.vec3), limit: float,
                         pair_weights: wp.array(dtype=float), changed: wp.array(dtype=wp.int32),
                         counts: wp.array(dtype=wp.int32), torn: wp.array(dtype=wp.int32)):
    """Edge slot k: its bond (weight > 0) longer than ``limit`` times its rest length is set
    to weight 0, the rows of both its phyxels are flagged in ``changed`` and k is listed in
    ``torn`` (``counts[0]`` slots torn, in no set order). Padding slots (owner = neighbour)
    list no bond."""
    k = wp.tid()
    i = slot_owner[k]
    j = neighbours[k]
    if i == j or pair_weights[k] <= 0.0:
        return
    rest_length = wp.length(rest[j] - rest[i])
    if wp.length(x[j] - x[i]) > limit * rest_length:
        pair_weights[k] = 0.0
        changed[i] = 1
        changed[j] = 1
        torn[wp.atomic_add(counts, 0, 1)] = k


class Tearing:
    """The tearing check of one model.

    Args:
        model: the phyxels (its ``pair_weights`` are written by ``tear``; the elastic body
            that owns the model calls it).
        stretch: the tearing stretch [-], the ratio of a bond's length to its rest length
            past which it breaks (> 1).

    ``changed`` (N,) int32 flags the rows whose bonds the last ``tear`` broke; ``torn`` the
    edge slots broken since the last ``reset`` (both slots of a pair count, as
    ``OcclusionDisks.severed`` counts them).
    """

    def __init__(self, model: Model, stretch: float):
        if not stretch > 1.0:
            raise ValueError(f"the tearing stretch must be above 1, got {stretch!r}")
        self.model = model
        self.stretch = float(stretch)
        d = model.device
        self.changed = wp.zeros(max(model.count, 1), dtype=wp.int32, device=d)
        self._count = wp.zeros(1, dtype=wp.int32, device=d)
        self._slots = wp.zeros(max(model.edge_slots, 1), dtype=wp.int32, device=d)
        self._owner = model.slot_owner.numpy()  # host copies of the rows: fixed
        self._neighbour = model.neighbours.numpy()
        self.torn = 0

    def reset(self) -> None:
        """Nothing torn."""
        self.torn = 0

    def tear(self, state: State) -> np.ndarray:
        """Breaks the bonds of ``state``'s positions stretched past ``stretch``
        (``changed`` flags their rows; cleared first). Returns the phyxel pairs it broke,
        (P, 2) int, the lower index first, one row a pair, sorted; reads one count back
        from the device, and the torn slots only when there are some."""
        m = self.model
        if m.count == 0 or m.edge_slots == 0:
            return np.zeros((0, 2), np.int64)
        self.changed.zero_()
        self._count.zero_()
        wp.launch(tear_stretched_bonds, dim=m.edge_slots,
                  inputs=[m.slot_owner, m.neighbours, m.rest, state.x, self.stretch],
                  outputs=[m.pair_weights, self.changed, self._count, self._slots],
                  device=m.device)
        count = int(self._count.numpy()[0])
        if count == 0:
            return np.zeros((0, 2), np.int64)
        self.torn += count
        slots = self._slots.numpy()[:count]
        i, j = self._owner[slots], self._neighbour[slots]
        return np.unique(np.stack([np.minimum(i, j), np.maximum(i, j)], axis=1), axis=0)
