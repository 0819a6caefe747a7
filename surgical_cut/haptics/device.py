"""A haptic device in a hand, for tests and the demo (``HapticDevice``): the device's mass on
a hand's spring and damper to a scripted target, integrated at the haptic rate from the
wrenches the simulation sends, and the script of a press, hold, cut and withdraw
(``press_cut_withdraw``).

Defaults: an effective mass of 0.08 kg (desktop devices such as the Touch are put at 0.05 to
0.1 kg at the handle), a hand that holds the handle with 300 N/m and 3 N s/m (a relaxed
grip; a firm one is several times stiffer).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = ["HapticDevice", "HandScript", "press_cut_withdraw"]


@dataclass(frozen=True)
class HandScript:
    """Where the hand draws the device: ``target(t)`` -> position [m] (3,) for time ``t``
    [s] in [0, ``duration``]; the tool keeps ``quat_xyzw``."""

    duration: float
    target: Callable[[float], np.ndarray]
    quat_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)


def press_cut_withdraw(top: np.ndarray, depth: float = 0.004, cut: float = 0.02,
                       speed: float = 0.02, approach: float = 0.005,
                       across: np.ndarray = (0.0, 1.0, 0.0)) -> HandScript:
    """The hand's script: from ``approach`` [m] above the point ``top`` [m] (3,) of the
    tissue's upper face, down ``depth`` [m] into it in 0.5 s, hold 0.5 s, cut ``cut`` [m]
    along ``across`` at ``speed`` [m/s], hold 0.25 s, withdraw back up in 0.5 s, a vertical
    blade throughout."""
    top = np.asarray(top, np.float64)
    across = np.asarray(across, np.float64) / np.linalg.norm(across)
    up = np.array([0.0, 0.0, 1.0])
    above, pressed = top + approach * up, top - depth * up
    t_cut = cut / speed
    times = np.cumsum([0.0, 0.5, 0.5, t_cut, 0.25, 0.5])
    stations = np.array([above, pressed, pressed, pressed + cut * across,
                         pressed + cut * across, above + cut * across])

    def target(t: float) -> np.ndarray:
        return np.array([np.interp(t, times, stations[:, i]) for i in range(3)])

    return HandScript(float(times[-1]), target)


class HapticDevice:
    """The device's handle: a point mass on the hand's spring and damper to the script's
    target, pushed by the rendered force; semi-implicit Euler at ``rate`` [Hz].

    ``position`` [m] and ``velocity`` [m/s] (3,) are its state; ``work_in`` sums the work
    [J] the rendered force has done on it (the energy the simulation gave the device).

    Args:
        script: the hand's target.
        mass: [kg]; hand_stiffness [N/m]; hand_damping [N s/m].
        rate: the haptic rate [Hz].
    """

    def __init__(self, script: HandScript, mass: float = 0.08, hand_stiffness: float = 300.0,
                 hand_damping: float = 3.0, rate: float = 1000.0):
        for name, value in (("mass", mass), ("hand_stiffness", hand_stiffness),
                            ("rate", rate)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not (np.isfinite(hand_damping) and hand_damping >= 0):
            raise ValueError(f"hand_damping must be a number >= 0, got {hand_damping!r}")
        self.script = script
        self.mass, self.hand_stiffness, self.hand_damping = mass, hand_stiffness, hand_damping
        self.dt = 1.0 / rate
        self.ticks = 0
        self._last_tick = int(round(script.duration * rate))
        self.time = 0.0
        self.position = script.target(0.0).astype(np.float64)
        self.velocity = np.zeros(3)
        self.work_in = 0.0

    @property
    def done(self) -> bool:
        """Whether the script has run its course (``duration`` times ``rate`` ticks)."""
        return self.ticks >= self._last_tick

    def step(self, force: np.ndarray) -> np.ndarray:
        """One tick under the rendered ``force`` [N] (3,); returns the new position [m]."""
        f = np.asarray(force, np.float64)
        hand = self.hand_stiffness * (self.script.target(self.time) - self.position) \
            - self.hand_damping * self.velocity
        self.velocity = self.velocity + self.dt * (hand + f) / self.mass
        step = self.dt * self.velocity
        self.work_in += float(f @ step)
        self.position = self.position + step
        self.ticks += 1
        self.time = self.ticks * self.dt
        return self.position.copy()
