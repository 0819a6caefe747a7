"""Stage timings of a frame (``StageTimer``) and their summaries: median, p95 and max in
milliseconds."""

from __future__ import annotations

import time
from contextlib import contextmanager
from typing import Callable, Iterator, Mapping, Sequence

import numpy as np

__all__ = ["StageTimer", "summarize"]


class StageTimer:
    """Times the stages of one frame into ``timings`` [s], by stage name::

        with timer("cut"):
            ...

    A stage entered inside another pauses the outer one, so each second counts once, in the
    innermost stage: the surface's part of a cut that runs during the solve counts as the
    cut's, not the solve's. A stage run twice in a frame adds up.

    Args:
        timings: where the seconds go (a frame's ``FrameStats.timings``).
        clock: a monotonic clock [s].
    """

    def __init__(self, timings: dict[str, float],
                 clock: Callable[[], float] = time.perf_counter):
        self.timings = timings
        self._clock = clock
        self._open: list[str] = []  # the stages entered, innermost last
        self._since = 0.0  # when the innermost stage last started counting

    @contextmanager
    def __call__(self, stage: str) -> Iterator[None]:
        self._lap()
        self._open.append(stage)
        self.timings.setdefault(stage, 0.0)
        try:
            yield
        finally:
            self._lap()
            self._open.pop()

    def _lap(self) -> None:
        """Counts the time since the last lap to the innermost open stage."""
        now = self._clock()
        if self._open:
            self.timings[self._open[-1]] += now - self._since
        self._since = now


def summarize(samples: Mapping[str, Sequence[float]]) -> dict[str, dict[str, float]]:
    """Per stage: ``{"median_ms", "p95_ms", "p99_ms", "max_ms", "count"}`` from durations
    [s].

    Stages with no samples are left out.
    """
    out = {}
    for stage, values in samples.items():
        a = np.asarray(values, dtype=np.float64)
        if a.size:
            out[stage] = {"median_ms": float(np.median(a) * 1e3),
                          "p95_ms": float(np.percentile(a, 95) * 1e3),
                          "p99_ms": float(np.percentile(a, 99) * 1e3),
                          "max_ms": float(a.max() * 1e3),
                          "count": int(a.size)}
    return out
