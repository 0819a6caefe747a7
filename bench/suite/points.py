"""What the suite measures and where its results lie: the configurations of the sweep and
the scaling runs, the paper's figures, the JSON files and the summary of a run's frames.
The runner (``bench.suite.runner``) and the report (``bench.suite.report``) both read
them here; neither imports the other."""

from __future__ import annotations

import statistics
from pathlib import Path

import numpy as np

from bench.machine import RESULTS
from bench.scenes import BLOCK_SIZE, PHYXEL_COUNTS, default_resolution

INTEGRATORS = ("explicit", "implicit")
PARTS = ("sweep", "scaling", "paper", "publish")
#: (phyxel spacing, grid cell) [m] of the speed/accuracy sweep on the default block; the
#: default scene is DEFAULT.
SWEEP = {"cpu": [(0.008, 0.004), (0.006, 0.003), (0.004, 0.002), (0.004, 0.004),
                 (0.004, 0.001), (0.003, 0.0015)],
         "cuda": [(0.008, 0.004), (0.006, 0.003), (0.004, 0.002), (0.004, 0.004),
                  (0.004, 0.001), (0.003, 0.0015), (0.002, 0.001), (0.0015, 0.00075)]}
DEFAULT = default_resolution()
#: phyxel counts of the scaling chart (the default block's proportions, cell = spacing / 2)
SCALING = PHYXEL_COUNTS
#: timed frames with the blade in the tissue, per configuration: the incision's first 60 of
#: about 125 in the default block (its first dozen are the blade pressing in and piercing,
#: dearer than the steady cut)
CUTTING_FRAMES = 60
IDLE_FRAMES = 8      # timed frames right after, no poses (the body awake, settling)
BLOCK_HEIGHT = float(BLOCK_SIZE[2])  # [m] the cantilever is compared at the same number
#                                      of phyxels across its height
#: The paper's scene (Pietroni et al.) and its reported frame rates.
PAPER = {"phyxels": 800, "cubes": 2400, "idle_fps": 40.0, "cutting_fps": 20.0}


def result_path(kind: str, integrator: str) -> Path:
    """Where one device kind's run of one integrator goes."""
    return RESULTS / (f"benchmarks-{kind}.json" if integrator == "explicit"
                      else f"benchmarks-{kind}-{integrator}.json")


def summary(frames: list[dict], key: str = "frame") -> dict:
    """Median and p95 [ms] of ``key`` over the frames that have it (None when none do)."""
    values = [f[key] for f in frames if key in f]
    if not values:
        return {"median": None, "p95": None}
    return {"median": statistics.median(values), "p95": float(np.percentile(values, 95))}
