"""What a frame tells the haptic loop (``LocalModel``): the tissue's contact with the tool
linearised at the frame's last tool pose, and how deep the blade stands in the tissue.

Between frames every pose x gets the contact force

    f(x) = f0 (1 - k s / (f0 . n)),   s = n . (x - x0),

f0 [N] the frame's force at its tool position x0, n the direction the tissue pushes the
tool (away from the phyxels held on it), k [N/m] the tissue's stiffness seen along n
(``ImplicitSolver.contact_response``: the frame's own system probed). The push along n
changes by -k s, and the force keeps the frame's direction, so that all of it ends
together where the tool leaves the tissue (s = (f0 . n) / k): beyond, the force is zero,
and the tissue never pulls the tool in. The torque about the tool's origin is that of f
acting on the frame's line of action (through ``lever``). A frame whose force pulls the
tool, or whose last step held no phyxel on it, has no contact here; with an integrator
that has no system to probe, k is 0 and the frame's force is held until the next frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["LocalModel"]


def _zeros() -> np.ndarray:
    return np.zeros(3)


@dataclass(frozen=True)
class LocalModel:
    """One frame's contact and cut, tissue frame (SI units).

    ``stamp_s`` [s] the stamp of the frame's last tool pose, ``position`` x0 [m] (3,) the
    tool origin there; ``force`` f0 [N] (3,) and ``torque`` [N m] (3,) about the tool origin,
    what the tissue exerted on the tool over the frame; ``normal`` (3,) unit, the direction
    of the contact's push (0: no contact; f0 . n > 0 in contact); ``stiffness`` k [N/m]
    along it (0: not probed, the force held); ``blade_axis`` (3,) unit, from the blade's
    tip to its end; ``blade_tip`` [m] (3,), the blade's tip less the tool origin;
    ``depth`` [m] of blade in the tissue (0: out of it); ``cut_limit`` [N],
    the force that moves the blade across its axis through the tissue (fracture and
    friction), ``slide_limit`` [N] along it (friction)."""

    stamp_s: float = 0.0
    position: np.ndarray = field(default_factory=_zeros)
    force: np.ndarray = field(default_factory=_zeros)
    torque: np.ndarray = field(default_factory=_zeros)
    normal: np.ndarray = field(default_factory=_zeros)
    stiffness: float = 0.0
    blade_axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    blade_tip: np.ndarray = field(default_factory=_zeros)
    depth: float = 0.0
    cut_limit: float = 0.0
    slide_limit: float = 0.0

    @property
    def in_contact(self) -> bool:
        """Whether the tissue pushed on the tool over the frame."""
        return bool(np.any(self.normal))

    @property
    def lever(self) -> np.ndarray:
        """The point [m] (3,) nearest the tool origin on the frame force's line of action
        (relative to the origin): f0 acting there gives the frame's torque's part across f0."""
        f2 = float(self.force @ self.force)
        if f2 == 0.0:
            return np.zeros(3)
        return np.cross(self.force, self.torque) / f2

    def contact_force(self, position: np.ndarray, stiffness_cap: float = np.inf) -> np.ndarray:
        """f(x) [N] (3,) at tool position ``position`` [m] (3,); 0 off contact or where the
        tool has left the tissue. A stiffness above ``stiffness_cap`` [N/m] is rendered as
        the cap, with the frame's force scaled by the same ratio: the contact ends where
        the frame's does, only softer, so that the cap never moves the tissue's surface and
        never stores more energy than the frame's."""
        if not self.in_contact:
            return np.zeros(3)
        n, f0, k = self.normal, self.force, self.stiffness
        if k > stiffness_cap:
            f0, k = f0 * (stiffness_cap / k), stiffness_cap
        push = float(f0 @ n)
        if push <= 0.0:  # a frame that does not push the tool renders nothing
            return np.zeros(3)
        if k == 0.0:  # nothing probed: the frame's force, held
            return f0.copy()
        out = float(n @ (np.asarray(position, np.float64) - self.position))
        remaining = push - k * out  # the push along n left at x
        return (f0 / push) * remaining if remaining > 0.0 else np.zeros(3)
