"""Stage timing summaries."""

import pytest

from surgical_cut.timing import summarize


def test_median_p95_max_in_milliseconds():
    s = summarize({"step": [i * 1e-3 for i in range(1, 101)], "idle": []})
    assert set(s) == {"step"}
    assert s["step"]["median_ms"] == pytest.approx(50.5)
    assert s["step"]["p95_ms"] == pytest.approx(95.05)
    assert s["step"]["max_ms"] == pytest.approx(100.0)
    assert s["step"]["count"] == 100
