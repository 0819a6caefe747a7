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
"""

from __future__ import annotations

import warp as wp

from .model import Model, State

__all__ = ["Tearing", "tear_stretched_bonds"]

wp.set_module_options({"enable_backward": False})


@wp.kernel
def tear_stretched_bonds(slot_owner: wp.array(dtype=wp.int32),
                         neighbours: wp.array(dtype=wp.int32), rest: wp.array(dtype=wp.vec3),
                         x: wp.array(dtype=wp.vec3), limit: float,
                         pair_weights: wp.array(dtype=float), changed: wp.array(dtype=wp.int32),
                         counts: wp.array(dtype=wp.int32)):
    """Edge slot k: its bond (weight > 0) longer than ``limit`` times its rest length is set
    to weight 0, and the rows of both its phyxels are flagged in ``changed``; ``counts[0]``
    counts the slots torn. Padding slots (owner = neighbour) list no bond."""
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
        wp.atomic_add(counts, 0, 1)


class Tearing:
    """The tearing check of one model.

    Args:
        model: the phyxels (its ``pair_weights`` are written by ``tear``; the elastic body
            that owns the model calls it).
        stretch: the tearing stretch [-], the ratio of a bond's length to its rest length
            past which it breaks (> 1).

    ``changed`` (N,) int32 flags the rows whose bonds the last ``tear`` broke; ``torn`` the
    edge slots broken since the last ``reset`` (both slots of a pair count).
    """

    def __init__(self, model: Model, stretch: float):
        if not stretch > 1.0:
            raise ValueError(f"the tearing stretch must be above 1, got {stretch!r}")
        self.model = model
        self.stretch = float(stretch)
        d = model.device
        self.changed = wp.zeros(max(model.count, 1), dtype=wp.int32, device=d)
        self._count = wp.zeros(1, dtype=wp.int32, device=d)
        self.torn = 0

    def reset(self) -> None:
        """Nothing torn."""
        self.torn = 0

    def tear(self, state: State) -> int:
        """Breaks the bonds of ``state``'s positions stretched past ``stretch``; returns how
        many edge slots it broke (``changed`` flags their rows; cleared first)."""
        m = self.model
        if m.count == 0 or m.edge_slots == 0:
            return 0
        self.changed.zero_()
        self._count.zero_()
        wp.launch(tear_stretched_bonds, dim=m.edge_slots,
                  inputs=[m.slot_owner, m.neighbours, m.rest, state.x, self.stretch],
                  outputs=[m.pair_weights, self.changed, self._count], device=m.device)
        torn = int(self._count.numpy()[0])
        self.torn += torn
        return torn
