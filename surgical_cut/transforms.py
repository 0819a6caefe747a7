"""A fixed rigid transform between a device's frame and the tissue's."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .quaternions import quat_product, quat_to_matrix

__all__ = ["RigidTransform"]


class RigidTransform:
    """The pose of a frame D in the tissue frame: ``p_tissue = R p_D + t``.

    Args:
        translation: t [m], (3,).
        quat_xyzw: R as a unit quaternion (4,); normalised here.

    Raises:
        ValueError: wrong lengths, non-finite values or a zero quaternion.
    """

    def __init__(self, translation: Sequence[float], quat_xyzw: Sequence[float]):
        t = np.asarray(translation, dtype=np.float64)
        q = np.asarray(quat_xyzw, dtype=np.float64)
        if t.shape != (3,) or q.shape != (4,) or not (np.isfinite(t).all()
                                                      and np.isfinite(q).all()):
            raise ValueError("a transform is 3 finite translation values [m] and 4 quaternion "
                             f"values (x, y, z, w), got {list(t.ravel())} and {list(q.ravel())}")
        if not np.linalg.norm(q) > 1e-9:
            raise ValueError("the transform's quaternion is zero")
        self.translation = t
        self.quat_xyzw = q / np.linalg.norm(q)
        self.rotation = quat_to_matrix(self.quat_xyzw)

    @property
    def is_identity(self) -> bool:
        return not self.translation.any() and abs(self.quat_xyzw[3]) == 1.0

    def apply(self, position: np.ndarray, quat_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A pose in D [m], unit xyzw -> the same pose in the tissue frame."""
        q = quat_product(self.quat_xyzw, quat_xyzw)
        return self.rotation @ position + self.translation, q / np.linalg.norm(q)

    def to_frame(self, vector: np.ndarray) -> np.ndarray:
        """A free vector (a force, a torque) in the tissue frame -> in D."""
        return self.rotation.T @ vector
