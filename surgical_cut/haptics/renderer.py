"""The haptic loop's renderer: a wrench for every tool pose from the latest frame's
``LocalModel``, whatever the frame is doing (``HapticRenderer``).

Mode ``local``: the frame's contact, linearised (``LocalModel.contact_force``, its stiffness
capped at what the device can render stably), plus the blade's drag (``CuttingProxy``).
When a new frame's model arrives, the difference between the old model's force and the new
one's at the tool's position fades out over ``ramp_s`` (one frame period by default), and the
cutting limits blend from the old to the new over the same time: a frame's update is never a
jump, and nothing it adds outlives a frame. Mode ``hold``: the frame's force and torque as
they are until the next frame (a zero-order hold, for comparison).

A lock keeps each call whole, so one renderer may be updated and rendered from different
threads. The local mode's force is at most ``MAX_FORCE_N``.
"""

from __future__ import annotations

import threading

import numpy as np

from .cutting import CuttingProxy
from .local_model import LocalModel

__all__ = ["HapticRenderer", "RENDER_MODES", "DEFAULT_MAX_STIFFNESS", "MAX_FORCE_N"]

RENDER_MODES = ("local", "hold")
#: [N/m] the stiffest contact and cutting proxy rendered by default: about what desktop
#: haptic devices render stably at 1 kHz (1 N/mm).
DEFAULT_MAX_STIFFNESS = 1000.0
#: [N] the strongest force rendered: above what desktop devices exert (a few N) and what
#: soft tissue gives a scalpel, so only a pose far inside the tissue reaches it.
MAX_FORCE_N = 20.0


class HapticRenderer:
    """Wrenches at the haptic rate from the frames' local models.

    Args:
        mode: ``"local"`` or ``"hold"`` (``RENDER_MODES``).
        ramp_s: [s] how long a new frame's change takes to fade in (0: at once).
        max_stiffness: [N/m] cap of the contact's stiffness and the cutting proxy's spring.
    """

    def __init__(self, mode: str = "local", ramp_s: float = 1.0 / 60.0,
                 max_stiffness: float = DEFAULT_MAX_STIFFNESS):
        if mode not in RENDER_MODES:
            raise ValueError(f"mode must be one of {', '.join(RENDER_MODES)}, got {mode!r}")
        if not (np.isfinite(ramp_s) and ramp_s >= 0):
            raise ValueError(f"ramp_s must be a number of seconds >= 0, got {ramp_s!r}")
        if not (np.isfinite(max_stiffness) and max_stiffness > 0):
            raise ValueError(f"max_stiffness must be a positive, finite number of N/m (what "
                             f"the device renders stably), got {max_stiffness!r}")
        self.mode = mode
        self.ramp_s = float(ramp_s)
        self.max_stiffness = float(max_stiffness)
        self._proxy = CuttingProxy(max_stiffness)
        self._lock = threading.Lock()
        self._model = LocalModel()
        self._offset = np.zeros(3)  # the old model's force less the new one's, fading
        self._limits = (0.0, 0.0)  # the old model's cutting limits, fading into the new
        self._ramp_end = -np.inf  # [s] stamp at which the fade is done
        self._position: np.ndarray | None = None  # the last pose rendered [m]
        self._stamp = 0.0  # its stamp [s]
        self._latest = (np.zeros(3), np.zeros(3))  # the last wrench rendered
        self._contact = np.zeros(3)  # its contact part [N]

    @property
    def model(self) -> LocalModel:
        """The latest frame's model."""
        return self._model

    @property
    def latest(self) -> tuple[np.ndarray, np.ndarray]:
        """The last wrench rendered: force [N] (3,) and torque [N m] (3,) (copies)."""
        force, torque = self._latest
        return force.copy(), torque.copy()

    def update(self, model: LocalModel) -> None:
        """Takes a new frame's model; its change fades in from the last pose rendered."""
        with self._lock:
            if self._position is not None and self.ramp_s > 0 and self.mode == "local":
                # the fade starts from what was rendered last (a push, never a pull)
                self._offset = self._contact - model.contact_force(self._position,
                                                                   self.max_stiffness)
                self._limits = self._blended_limits(self._weight(self._stamp))
                self._ramp_end = self._stamp + self.ramp_s
            self._model = model

    def wrench(self, position: np.ndarray, stamp_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The tissue's force [N] (3,) and torque about the tool origin [N m] (3,) on a tool
        at ``position`` [m] (3,) at ``stamp_s`` [s], tissue frame."""
        x = np.asarray(position, np.float64)
        with self._lock:
            self._position, self._stamp = x, float(stamp_s)
            model = self._model
            if self.mode == "hold":
                self._latest = (model.force.copy(), model.torque.copy())
                return self.latest
            weight = self._weight(stamp_s)
            contact = model.contact_force(x, self.max_stiffness) + weight * self._offset
            if model.in_contact and (inward := float(contact @ model.normal)) < 0.0:
                contact = contact - inward * model.normal  # the fade never pulls the tool in
            self._contact = contact
            cut_limit, slide_limit = self._blended_limits(weight)
            drag = self._proxy.force(x, model.blade_axis, cut_limit, slide_limit)
            # the drag acts halfway along the blade's part in the tissue, from its tip
            middle = model.blade_tip + model.blade_axis * (0.5 * model.depth)
            force = contact + drag
            size = float(np.linalg.norm(force))
            if size > MAX_FORCE_N:  # a runaway pose never reaches the device as a blow
                force, contact, drag = (v * (MAX_FORCE_N / size) for v in (force, contact,
                                                                           drag))
            torque = np.cross(model.lever, contact) + np.cross(middle, drag)
            self._latest = (force, torque)
            return self.latest

    def reset(self) -> None:
        """No model, no fade, the proxy let go (a reset simulation)."""
        with self._lock:
            self._model = LocalModel()
            self._offset = np.zeros(3)
            self._limits = (0.0, 0.0)
            self._ramp_end = -np.inf
            self._position = None
            self._latest = (np.zeros(3), np.zeros(3))
            self._contact = np.zeros(3)
            self._proxy.reset()

    def _weight(self, stamp_s: float) -> float:
        """How much of the fade is left at ``stamp_s`` [s]: 1 at the update, 0 after
        ``ramp_s``."""
        if self.ramp_s <= 0:
            return 0.0
        return float(np.clip((self._ramp_end - stamp_s) / self.ramp_s, 0.0, 1.0))

    def _blended_limits(self, weight: float) -> tuple[float, float]:
        """The cutting limits [N], ``weight`` of the old model's and the rest the new's."""
        m = self._model
        return (weight * self._limits[0] + (1 - weight) * m.cut_limit,
                weight * self._limits[1] + (1 - weight) * m.slide_limit)
