"""StampFrames: frames by the poses' stamps, whatever the delivery timing."""

import numpy as np
import pytest

from surgical_cut.stamp_frames import StampFrames
from surgical_cut.transforms import RigidTransform

MS = 1_000_000


def _ready(grid):
    frames = []
    while (frame := grid.next_frame()) is not None:
        frames.append(frame)
    return frames


def _frames(stamps, chunks, gap=100 * MS):
    """All frames of ``stamps`` delivered in ``chunks`` pieces, then closed."""
    grid, frames = StampFrames(period_ns=16 * MS, max_gap_ns=gap), []
    for part in np.array_split(np.asarray(stamps), chunks):
        for s in part:
            grid.push(int(s), int(s))
        frames += _ready(grid)
    grid.close()
    return frames + _ready(grid)


def test_same_stamps_make_the_same_frames_however_they_are_delivered():
    rng = np.random.default_rng(3)
    stamps = np.cumsum(rng.integers(1, 3 * MS, size=500)) + 10**18
    first = _frames(stamps, 1)
    for chunks in (3, 50, 500):
        assert _frames(stamps, chunks) == first
    assert sum(map(len, first)) == 500
    t0 = stamps[0]
    for k, frame in enumerate(first):  # frame k holds [t0 + kP, t0 + (k+1)P)
        assert all(t0 + k * 16 * MS <= s < t0 + (k + 1) * 16 * MS for s in frame)


def test_a_frame_is_ready_only_once_a_later_stamp_arrives():
    grid = StampFrames(period_ns=16 * MS, max_gap_ns=100 * MS)
    grid.push(0, "a")
    grid.push(15 * MS, "b")
    assert grid.next_frame() is None and grid.open
    grid.push(40 * MS, "c")  # closes frame 0 and the empty frame 1
    assert _ready(grid) == [["a", "b"], []]


def test_a_long_gap_starts_a_new_grid_instead_of_empty_frames():
    frames = _frames([0, 5 * MS, 3_600_000 * MS, 3_600_020 * MS], 1)
    assert frames == [[0, 5 * MS], [3_600_000 * MS], [3_600_020 * MS]]


def test_stamps_must_increase():
    grid = StampFrames(period_ns=16 * MS, max_gap_ns=100 * MS)
    grid.push(5, None)
    with pytest.raises(ValueError, match="increase"):
        grid.push(5, None)


def test_rigid_transform_maps_poses_and_forces_back():
    h = np.sqrt(0.5)
    frame = RigidTransform([0.1, 0.0, 0.0], [0.0, 0.0, h, h])  # 90 deg about z
    p, q = frame.apply(np.array([0.01, 0.0, 0.0]), np.array([0.0, 0.0, 0.0, 1.0]))
    np.testing.assert_allclose(p, [0.1, 0.01, 0.0], atol=1e-15)
    np.testing.assert_allclose(q, [0, 0, h, h])
    np.testing.assert_allclose(frame.to_frame(np.array([0.0, 1.0, 0.0])), [1, 0, 0], atol=1e-15)
    with pytest.raises(ValueError, match="quaternion"):
        RigidTransform([0, 0, 0], [0, 0, 0, 0])
