"""Stability in bulk (issue 23): a seeded sample of the stress bench's random blade paths, each
checked as the bench checks it (``bench/robustness/stress_paths.py``: no NaN, bounded energy,
a closed surface, a body that settles, no bond left stretched), and the path generator's
promises. The bench runs 1,000 (``python -m bench stress_paths``); this runs the first
``SAMPLE`` (the 50 the issue asks for: each kind under each integrator four times and more),
about 2 s of CPU each."""

import numpy as np
import pytest

from bench.robustness.blade_paths import (CLEARANCE, KINDS, MAX_DURATION, MARGIN, POSE_PERIOD,
                                          V_MAX, V_MIN, blade_path)
from bench.robustness.stress_paths import (INTEGRATORS, PathRecord, bond_stretch,
                                           integrator_of, run_path, simulations)
from bench.scenes import default_scene

SEED = 0
SAMPLE = 50
#: Paths of the sample that fail a check for a known reason; strict: one that passes is news.
KNOWN: dict[int, str] = {}
BOUNDS = default_scene().bounds


@pytest.fixture(scope="module")
def sims():
    return simulations()


@pytest.mark.parametrize("index", [
    pytest.param(i, marks=pytest.mark.xfail(strict=True, reason=KNOWN[i])) if i in KNOWN else i
    for i in range(SAMPLE)])
def test_a_random_blade_path_leaves_the_body_finite_closed_and_at_rest(sims, index):
    record = run_path(sims, SEED, index)
    assert not record.failures, record


def test_the_sample_holds_every_kind_under_every_integrator():
    assert {(blade_path(BOUNDS, SEED, i).kind, integrator_of(i)) for i in range(SAMPLE)} == {
        (k, name) for k in KINDS for name in INTEGRATORS}


def test_a_path_is_the_same_for_its_seed_and_index_and_another_for_another():
    a, b = blade_path(BOUNDS, SEED, 7), blade_path(BOUNDS, SEED, 7)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.times, b.times)
    assert not np.array_equal(blade_path(BOUNDS, SEED + 1, 7).positions, a.positions)


@pytest.mark.parametrize("index", range(60))
def test_a_path_starts_outside_the_block_and_ends_still_above_it(index):
    path = blade_path(BOUNDS, SEED, index)
    lo, hi = BOUNDS
    stamps, positions, quats = path.poses()
    start, end = positions[0], positions[-1]
    assert ((start < lo - MARGIN + 1e-9) | (start > hi + MARGIN - 1e-9)).any()
    assert end[2] >= hi[2] + CLEARANCE - 1e-9
    assert path.duration <= MAX_DURATION + 0.01 and V_MIN <= path.speed <= V_MAX
    np.testing.assert_allclose(np.diff(stamps), POSE_PERIOD)  # 1 kHz, from 0 to its end
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0)
    assert np.allclose(path.times / POSE_PERIOD, np.round(path.times / POSE_PERIOD))


def test_jumps_teleport_in_one_pose_and_moves_keep_the_paths_speed():
    jumps = 0
    for index in range(KINDS.index("jump"), 120, len(KINDS)):
        path = blade_path(BOUNDS, SEED, index)
        _, positions, _ = path.poses()
        step = np.linalg.norm(np.diff(positions, axis=0), axis=1)
        jumps += (step >= 0.01).sum()  # [m] 10 to 40 mm in one pose
        assert np.median(step) == pytest.approx(path.speed * POSE_PERIOD, rel=0.05)
    assert jumps == 20


def test_a_paths_trajectory_is_its_poses():
    path = blade_path(BOUNDS, SEED, 3)
    stamps, positions, quats = path.poses()
    p, q = path.trajectory.pose(stamps)
    np.testing.assert_array_equal(p, positions)
    np.testing.assert_array_equal(q, quats)


def test_bonds_at_rest_are_their_rest_length_and_a_pulled_phyxel_stretches_its_own(sims):
    model = sims["implicit"].body.model
    rest = model.rest.numpy()
    assert bond_stretch(model, rest) == pytest.approx(1.0)
    pulled = rest.copy()
    pulled[0, 2] -= 0.04  # [m] 10 spacings below its place
    assert bond_stretch(model, pulled) > 5.0


def test_a_record_fails_the_checks_its_values_break():
    ok = PathRecord(0, "incision", "implicit", 0.5, 0.2, closed=True, energy_max=0.0,
                    energy_bound=1.0, kinetic_end=0.0, kinetic_left=1e-8, max_stretch=1.0)
    assert ok.failures == []
    assert PathRecord(**{**ok.__dict__, "energy_max": 2.0}).failures == ["bounded"]
    assert PathRecord(**{**ok.__dict__, "settle_rise": 1e-6}).failures == ["settled"]
    assert PathRecord(**{**ok.__dict__, "kinetic_end": 1e-7}).failures == ["settled"]
    assert PathRecord(**{**ok.__dict__, "free_pieces": 1}).failures == ["settled"]
    assert PathRecord(**{**ok.__dict__, "max_stretch": 4.0}).failures == ["intact"]
    assert PathRecord(**{**ok.__dict__, "finite": False}).failures == ["finite"]
    assert PathRecord(**{**ok.__dict__, "error": "ValueError: x"}).failures == [
        "ran", "finite", "settled"]
