"""What drives the body's steps from outside: the tool's contact capsule over a frame
(``ToolCapsule``, on the device) and where in the frame a step stands (``Control``)."""

from __future__ import annotations

import numpy as np
import warp as wp

__all__ = ["Control", "ToolCapsule"]


@wp.struct
class ToolCapsule:
    """The tool's contact capsule over one frame, as the kernels read it: the axis runs from
    ``a`` (the blade's tip) to ``b``, at the frame's start (``a_start``, ``b_start``) and end
    (``a_end``, ``b_end``) [m], with the tool's origin at both (``origin_start``,
    ``origin_end``) [m], the point torques are taken about; ``radius`` [m] (0: no contact).
    A step at ``Control.fraction`` of the frame sees each blended linearly between the two."""

    a_start: wp.vec3
    b_start: wp.vec3
    a_end: wp.vec3
    b_end: wp.vec3
    origin_start: wp.vec3
    origin_end: wp.vec3
    radius: float


class Control:
    """What drives a frame from outside: the tool's contact capsule.

    ``tool`` (1,) ``ToolCapsule`` on the device: the capsule the kernels read. ``radius`` is
    the host's copy of the radius [m] ``set_tool`` asked for; the device may lower its own to
    0 (a tool whose tip is in the tissue pushes nothing: ``RestMap.release_pierced``), so
    frames are told apart by the host's, and ``device_radius`` reads the device's back.
    ``fraction`` [-] is where in the frame the next step ends, 0 at its start and 1 at its
    end (the capsule is blended there): 1 unless a ``Substepper`` is stepping a frame, which
    sets it before each of its steps and leaves it at 1.
    """

    def __init__(self, device: str):
        self.tool = wp.zeros(1, dtype=ToolCapsule, device=device)
        self.radius = 0.0
        self.fraction = 1.0
        self._host = np.zeros(1, dtype=ToolCapsule.numpy_dtype())
        # a Warp array over ``_host``'s memory, made once: wrapping a structured array anew
        # at each copy costs several times the copy
        self._staging = wp.array(self._host, dtype=ToolCapsule, device="cpu", copy=False)

    def set_tool(self, start: np.ndarray, end: np.ndarray, radius: float) -> None:
        """Sets the capsule: ``start``/``end`` are (a, b, origin) (3, 3) [m] at the frame's start
        and end; ``radius`` [m] (one copy in)."""
        host = self._host
        host["a_start"], host["b_start"], host["origin_start"] = np.asarray(start)
        host["a_end"], host["b_end"], host["origin_end"] = np.asarray(end)
        host["radius"] = radius
        wp.copy(self.tool, self._staging)
        self.radius = float(radius)

    def release(self) -> None:
        """No contact from now on (the capsule stays where it was; one copy in)."""
        self._host["radius"] = 0.0
        wp.copy(self.tool, self._staging)
        self.radius = 0.0

    def device_radius(self) -> float:
        """The contact radius [m] the kernels read now: ``radius``, or 0 where the device
        released a tool whose tip is in the tissue (a read-back)."""
        return float(self.tool.numpy()[0]["radius"])
