"""Stage timings: the frame's stage timer and the summaries."""

import pytest

from surgical_cut.timing import StageTimer, summarize


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_a_stage_inside_another_pauses_it_and_each_second_counts_once():
    clock, timings = Clock(), {}
    timer = StageTimer(timings, clock)
    with timer("substeps"):
        clock.now += 1.0
        with timer("cut"):  # the surface's part of a cut, run during the solve
            clock.now += 0.25
        clock.now += 2.0
    with timer("cut"):  # a stage run again in the frame adds up
        clock.now += 0.5
    with timer("idle"):
        pass
    assert timings == {"substeps": 3.0, "cut": 0.75, "idle": 0.0}


def test_a_stage_that_raises_is_counted_and_closed():
    clock, timings = Clock(), {}
    timer = StageTimer(timings, clock)
    with pytest.raises(RuntimeError):
        with timer("cut"):
            clock.now += 1.0
            raise RuntimeError("a kernel failed")
    with timer("surface"):
        clock.now += 1.0
    assert timings == {"cut": 1.0, "surface": 1.0}


def test_median_p95_max_in_milliseconds():
    s = summarize({"step": [i * 1e-3 for i in range(1, 101)], "idle": []})
    assert set(s) == {"step"}
    assert s["step"]["median_ms"] == pytest.approx(50.5)
    assert s["step"]["p95_ms"] == pytest.approx(95.05)
    assert s["step"]["max_ms"] == pytest.approx(100.0)
    assert s["step"]["count"] == 100
