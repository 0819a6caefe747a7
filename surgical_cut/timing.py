"""Summaries of per-frame stage timings: median, p95 and max in milliseconds."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

__all__ = ["summarize"]


def summarize(samples: Mapping[str, Sequence[float]]) -> dict[str, dict[str, float]]:
    """Per stage: ``{"median_ms", "p95_ms", "max_ms", "count"}`` from durations [s].

    Stages with no samples are left out.
    """
    out = {}
    for stage, values in samples.items():
        a = np.asarray(values, dtype=np.float64)
        if a.size:
            out[stage] = {"median_ms": float(np.median(a) * 1e3),
                          "p95_ms": float(np.percentile(a, 95) * 1e3),
                          "max_ms": float(a.max() * 1e3),
                          "count": int(a.size)}
    return out
