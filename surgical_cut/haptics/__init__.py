"""Force feedback at the haptic rate: what each frame tells the haptic loop
(``LocalModel``: the contact linearised at the frame's tool pose, the blade's cut), the
force of cutting (``cutting``), the renderer that answers every pose from the latest model
(``HapticRenderer``), a device on a hand's spring for tests and the demo (``HapticDevice``)
and the closed loop of the three (``closed_loop``)."""

from .closed_loop import LoopTrace, closed_loop
from .cutting import CuttingProxy, cutting_limits
from .device import HapticDevice, HandScript, press_cut_withdraw
from .local_model import LocalModel
from .renderer import DEFAULT_MAX_STIFFNESS, MAX_FORCE_N, RENDER_MODES, HapticRenderer

__all__ = ["LocalModel", "HapticRenderer", "RENDER_MODES", "DEFAULT_MAX_STIFFNESS",
           "MAX_FORCE_N", "CuttingProxy", "cutting_limits", "HapticDevice", "HandScript",
           "press_cut_withdraw", "LoopTrace", "closed_loop"]
