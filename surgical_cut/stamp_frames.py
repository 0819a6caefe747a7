"""Frames cut from a pose stream by the poses' own stamps, so that a replay is exact.

A node that steps on its wall clock hands each frame whatever poses arrived before it, so
the same stream split differently gives another cut and another surface. Cut by the stamps
instead, frame k holds the poses stamped in ``[t0 + k P, t0 + (k + 1) P)`` (``t0`` the
stream's first stamp, ``P`` the frame period): the same poses always make the same frames,
whatever the delivery timing, the machine's speed or a replay factor.
"""

from __future__ import annotations

from typing import Generic, TypeVar

__all__ = ["StampFrames"]

Pose = TypeVar("Pose")


class StampFrames(Generic[Pose]):
    """Groups stamped poses into frames of ``period_ns`` of stream time.

    Args:
        period_ns: frame period [ns], > 0.
        max_gap_ns: a stamp more than this after the last one ends the stream (its open
            frame is closed) and starts a new grid at that stamp, instead of filling the gap
            with empty frames (a device paused, or a stamp far in the future). > 0.

    Stamps must increase (the node's ``PoseValidator`` rejects the others).
    """

    def __init__(self, period_ns: int, max_gap_ns: int):
        if period_ns <= 0 or max_gap_ns <= 0:
            raise ValueError(f"period and gap must be > 0 ns, got {period_ns}, {max_gap_ns}")
        self.period_ns = int(period_ns)
        self.max_gap_ns = int(max_gap_ns)
        self._origin: int | None = None  # t0 of the current grid [ns]
        self._frame = 0  # index of the open frame in the grid
        self._open: list[Pose] = []
        self._closed: list[list[Pose]] = []
        self._last: int | None = None
        self._count = 0  # poses held, open and completed frames

    def push(self, stamp_ns: int, pose: Pose) -> None:
        """Adds a pose; frames it completes become available from :meth:`next_frame`."""
        if self._last is not None and stamp_ns <= self._last:
            raise ValueError(f"stamps must increase: {stamp_ns} after {self._last} ns")
        if self._last is not None and stamp_ns - self._last > self.max_gap_ns:
            self.close()
        self._last = stamp_ns
        if self._origin is None:
            self._origin, self._frame = stamp_ns, 0
        index = (stamp_ns - self._origin) // self.period_ns
        while self._frame < index:
            self._closed.append(self._open)
            self._open = []
            self._frame += 1
        self._open.append(pose)
        self._count += 1

    def next_frame(self) -> list[Pose] | None:
        """The oldest completed frame, the list of its poses (possibly empty); None when no
        frame is complete."""
        if not self._closed:
            return None
        frame = self._closed.pop(0)
        self._count -= len(frame)
        return frame

    def close(self) -> None:
        """Ends the stream (it went stale): the open frame is completed as it is, and the
        next pose starts a new grid."""
        if self._origin is not None:
            self._closed.append(self._open)
        self._open, self._origin = [], None

    def __len__(self) -> int:
        """Completed frames not yet taken."""
        return len(self._closed)

    @property
    def poses(self) -> int:
        """Poses held, in the open frame and the completed ones not yet taken."""
        return self._count

    @property
    def open(self) -> bool:
        """Whether a frame is waiting for more poses."""
        return self._origin is not None

    def restart(self) -> None:
        """Drops everything (a reset): the next pose starts a new grid."""
        self._open, self._closed, self._origin, self._last = [], [], None, None
        self._count = 0
