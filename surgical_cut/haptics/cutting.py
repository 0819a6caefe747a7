"""The force of cutting (Mahvash and Hayward, "Haptic rendering of cutting: a fracture
mechanics approach", Haptics-e 2001): a blade advancing by dx through tissue opens new cut
area depth x dx, and that takes the tissue's fracture toughness J [J/m^2] times the area,
so the blade needs the force J depth across its axis; its sides, closed on by the tissue,
add Coulomb friction mu N, with N the tissue's squeeze on a blade of thickness t: a slit
held open by t/2 on each side presses on each side with about E' (t / 2) / L over depth x
L (L the blade's length in contact along the cut, which cancels), E' = E / (1 - nu^2), so
N = E' t depth.

``CuttingProxy`` renders it as a proxy on a stiff spring that the blade drags: while the
spring's pull is below the limit the blade is held (the tissue deforms before it tears,
Mahvash and Hayward's deformation phase); at the limit the proxy slides with the blade (the
fracture phase). It never gives the device energy: what its spring stores it loses as the
proxy slides, and it holds at most limit^2 / (2 k) [J].
"""

from __future__ import annotations

import numpy as np

from ..scene import Scene

__all__ = ["cutting_limits", "CuttingProxy"]


def cutting_limits(scene: Scene, depth: float) -> tuple[float, float]:
    """The forces [N] that move a blade ``depth`` [m] deep in the scene's tissue: across its
    axis (fracture J depth plus side friction mu E' t depth) and along it (the friction)."""
    m, tool = scene.material, scene.tool
    squeeze = m.youngs_modulus / (1.0 - m.poisson_ratio ** 2) * tool.blade_thickness * depth
    friction = tool.friction * squeeze
    return m.fracture_toughness * depth + friction, friction


class CuttingProxy:
    """The blade's drag through the tissue, one pose at a time.

    Args:
        stiffness: the proxy spring [N/m] (the stiffest the device renders).
    """

    def __init__(self, stiffness: float):
        if not (np.isfinite(stiffness) and stiffness > 0):
            raise ValueError(f"the proxy stiffness must be a positive number of N/m, got "
                             f"{stiffness!r}")
        self.stiffness = float(stiffness)
        self._proxy: np.ndarray | None = None

    def reset(self) -> None:
        """The blade is out of the tissue: the proxy lets go."""
        self._proxy = None

    def force(self, position: np.ndarray, axis: np.ndarray, cut_limit: float,
              slide_limit: float) -> np.ndarray:
        """The tissue's drag [N] (3,) on a blade whose tool origin is at ``position`` [m]
        (3,), with its axis ``axis`` (unit), given the force to cut across the axis and to
        slide along it [N]; both 0: no drag, and the proxy lets go."""
        x = np.asarray(position, np.float64)
        if cut_limit <= 0.0 and slide_limit <= 0.0:
            self._proxy = None
            return np.zeros(3)
        if self._proxy is None:
            self._proxy = x.copy()
        pull = self.stiffness * (self._proxy - x)
        along = float(pull @ axis) * axis
        across = pull - along
        across = _capped(across, cut_limit)
        along = _capped(along, slide_limit)
        force = across + along
        self._proxy = x + force / self.stiffness
        return force


def _capped(v: np.ndarray, limit: float) -> np.ndarray:
    """``v`` no longer than ``limit``."""
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v
