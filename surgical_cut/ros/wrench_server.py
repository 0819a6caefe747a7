"""The answer to each pose (``WrenchServer``): the pose validated as the node validates it,
taken into the tissue frame, rendered by the haptic renderer from the latest frame's local
model, and encoded as the WrenchStamped CDR bytes that go out. No ROS objects: the node's
haptic process hosts it (``haptic_process``), or the node itself (``haptic_process: false``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from msg_adapters import POSE_DECODERS, PoseValidator, encode_wrench_stamped
from surgical_cut.haptics import HapticRenderer, LocalModel
from surgical_cut.transforms import RigidTransform

__all__ = ["WrenchConfig", "WrenchServer"]


@dataclass(frozen=True)
class WrenchConfig:
    """What the answers need from the node's parameters: ``pose_type`` (a key of
    ``POSE_DECODERS``), ``pose_frame_id`` (the frame poses must be in and wrenches go out
    in), ``pose_frame_transform`` (x, y, z, qx, qy, qz, qw: that frame in the tissue's),
    ``quaternion_tolerance``, the renderer's ``haptic_mode``, ``ramp_s`` [s] and
    ``max_stiffness`` [N/m], and the simulation's reach: ``workspace_center`` [m] (3,),
    tissue frame, and ``workspace_radius`` [m] (``Simulation.reaches``)."""

    pose_type: str
    pose_frame_id: str
    pose_frame_transform: tuple[float, ...]
    quaternion_tolerance: float
    haptic_mode: str
    ramp_s: float
    max_stiffness: float
    workspace_center: tuple[float, float, float]
    workspace_radius: float


class WrenchServer:
    """Validates poses and renders their wrenches (one thread at a time).

    Args:
        config: the node's settings for it.
    """

    def __init__(self, config: WrenchConfig):
        self.config = config
        self._decode = POSE_DECODERS[config.pose_type]
        transform = RigidTransform(config.pose_frame_transform[:3],
                                   config.pose_frame_transform[3:])
        self._frame = None if transform.is_identity else transform
        self._poses = PoseValidator(config.quaternion_tolerance, config.pose_frame_id,
                                    self._reaches)
        self.renderer = HapticRenderer(config.haptic_mode, config.ramp_s, config.max_stiffness)
        self._last: tuple[int, np.ndarray] | None = None  # the newest pose: stamp, position

    def _reaches(self, position: np.ndarray) -> bool:
        """Whether a position [m] in the poses' frame is within the simulation's reach."""
        if self._frame is not None:
            position = self._frame.apply(position, np.array([0.0, 0.0, 0.0, 1.0]))[0]
        offset = np.asarray(position) - np.asarray(self.config.workspace_center)
        radius = self.config.workspace_radius
        return bool(np.abs(offset).max() <= radius and np.linalg.norm(offset) <= radius)

    def update(self, model: LocalModel) -> None:
        """A new frame's local model."""
        self.renderer.update(model)

    def reset(self) -> None:
        """The simulation was reset: no model, and a new stream may start at any stamp."""
        self.renderer.reset()
        self._poses.restart()
        self._last = None

    def answer(self, data: bytes) -> tuple[int, bytes] | None:
        """The wrench for one pose message (CDR bytes): its stamp [ns] and the WrenchStamped
        bytes, or None for a pose the node rejects (not counted here: the node counts)."""
        sample = self._poses.from_cdr(data, self._decode)
        if sample is None:
            return None
        position = np.asarray(sample.position, np.float64)
        if self._frame is not None:
            position, _ = self._frame.apply(position, np.asarray(sample.quat_xyzw))
        self._last = (sample.stamp_ns, position)
        return sample.stamp_ns, self._encode(sample.stamp_ns, position)

    def latest(self) -> tuple[int, bytes] | None:
        """The wrench for the newest pose again (a fixed-rate sender), None before any."""
        if self._last is None:
            return None
        return self._last[0], self._encode(*self._last)

    def _encode(self, stamp_ns: int, position: np.ndarray) -> bytes:
        force, torque = self.renderer.wrench(position, stamp_ns * 1e-9)
        if self._frame is not None:
            force, torque = self._frame.to_frame(force), self._frame.to_frame(torque)
        return encode_wrench_stamped(force, torque, stamp_ns=stamp_ns,
                                     frame_id=self.config.pose_frame_id)
