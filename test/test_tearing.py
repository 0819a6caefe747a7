"""Tearing (``surgical_cut.meshless.tearing``): a bond stretched past the material's
``tear_stretch`` breaks, as a cut's occlusion severs one; a piece a cut left hanging on a
bridge of a few bonds tears free, falls and is parked; ordinary use tears nothing."""

import dataclasses

import numpy as np
import pytest
import trimesh

from bench.robustness.stress_paths import bond_stretch, integrator_of, run_path
from bench.scenes import default_scene, push_poses, tool_path
from surgical_cut import Simulation
from surgical_cut.meshless import Model, sample_phyxels
from surgical_cut.meshless.tearing import Tearing

#: Path 589 of seed 0 of the stress bench: a jump that leaves a piece on a bridge of a few
#: bonds it nearly severed (held, they stretch to hundreds of rest lengths).
BRIDGE_PATH = 589


@pytest.fixture(scope="module")
def scene():
    return default_scene()


def test_a_bond_pulled_past_the_tearing_stretch_breaks_in_both_rows_and_no_other(scene):
    model = Model(sample_phyxels(scene, device="cpu"), scene.material,
                  scene.resolution.phyxel_spacing, "cpu")
    state = model.state()
    rest = model.rest.numpy()
    pulled = int(np.argmin(np.linalg.norm(rest - rest.mean(axis=0), axis=1)))  # a middle one
    x = rest.copy()
    x[pulled, 2] -= 20.0 * model.spacing  # [m] past twice the length of all its bonds
    state.x.assign(x)
    tearing = Tearing(model, scene.material.tear_stretch)
    before = model.pair_weights.numpy().copy()
    pairs = tearing.tear(state)
    owner, neighbour = model.slot_owner.numpy(), model.neighbours.numpy()
    weights = model.pair_weights.numpy()
    touches = ((owner == pulled) | (neighbour == pulled)) & (owner != neighbour)
    assert touches.sum() == tearing.torn > 0
    others = np.union1d(owner[touches], neighbour[touches])
    np.testing.assert_array_equal(  # each pair once, lower index first, sorted
        pairs, [sorted((pulled, int(j))) for j in sorted(set(others) - {pulled})])
    assert (weights[touches] == 0.0).all()
    np.testing.assert_array_equal(weights[~touches], before[~touches])
    changed = tearing.changed.numpy()[:model.count]
    assert set(np.flatnonzero(changed)) == set(others.tolist())
    assert len(tearing.tear(state)) == 0  # a broken bond breaks once
    assert bond_stretch(model, x) <= 1.0 + 1e-6  # what is left of the bonds is unstretched


def test_the_tearing_stretch_must_be_above_one(scene):
    model = Model(sample_phyxels(scene, device="cpu"), scene.material,
                  scene.resolution.phyxel_spacing, "cpu")
    with pytest.raises(ValueError, match="above 1"):
        Tearing(model, 1.0)


@pytest.fixture(scope="module")
def sims(scene):
    """The bridge path's integrator in the default scene, and with tearing out of reach."""
    name = integrator_of(BRIDGE_PATH)
    tough = dataclasses.replace(scene.material, tear_stretch=1e9)
    return {"tears": {name: Simulation(dataclasses.replace(scene, integrator=name), "cpu")},
            "holds": {name: Simulation(dataclasses.replace(scene, integrator=name,
                                                           material=tough), "cpu")}}


def test_a_piece_left_on_a_bridge_tears_free_falls_and_is_parked(sims):
    held = run_path(sims["holds"], 0, BRIDGE_PATH)
    assert held.failures == ["intact"] and held.bonds_torn == 0  # the thread it hung on
    record = run_path(sims["tears"], 0, BRIDGE_PATH)
    assert not record.failures, record
    assert record.bonds_torn > 0 and record.max_stretch < 2.0
    assert record.free_pieces == record.parked_pieces >= 1 and record.closed
    sim = next(iter(sims["tears"].values()))
    assert sim.status().bonds_torn == record.bonds_torn


def test_a_path_that_tears_runs_the_same_twice(sims):
    """Bit for bit: the tear and, after the first run parked its piece, the reset (which
    unfixes the parked phyxels before it refits the rows that read them)."""
    sim = next(iter(sims["tears"].values()))
    first = run_path(sims["tears"], 0, BRIDGE_PATH)
    x, weights = sim.body.state.x.numpy().copy(), sim.body.model.pair_weights.numpy().copy()
    vertices, _ = sim.surface()
    second = run_path(sims["tears"], 0, BRIDGE_PATH)
    assert first.bonds_torn == second.bonds_torn > 0
    np.testing.assert_array_equal(sim.body.state.x.numpy(), x)
    np.testing.assert_array_equal(sim.body.model.pair_weights.numpy(), weights)
    np.testing.assert_array_equal(sim.surface()[0], vertices)


def _incision(sim, frame):
    """The default scene's incision (``bench.scenes.tool_path``) and half a second after."""
    path = tool_path(sim.scene, "incision")
    t = 0.0
    while t < path.duration + 0.5:
        push_poses(sim, path, t, min(t + frame, path.duration))
        yield
        t += frame


def _press(sim, frame):
    """The blade upright, pressed tip first 2.4 mm into the top over 25 frames (as the
    press of ``test_simulation``), then held still for 30."""
    top = sim.scene.bounds[1, 2]
    for k in range(55):
        sim.push_tool_pose(k * frame, [0.0, 0.0, top + 0.0024 - 0.0002 * min(k, 24)],
                           [0, 0, 0, 1])
        yield


@pytest.mark.parametrize("integrator", ["implicit", "explicit"])
@pytest.mark.parametrize("use", [_incision, _press], ids=["incision", "press_and_hold"])
def test_the_default_scenes_incision_and_press_tear_nothing(scene, integrator, use):
    sim = Simulation(dataclasses.replace(scene, integrator=integrator), "cpu")
    frame, longest = 1 / 60, 0.0
    for _ in use(sim, frame):
        sim.step(frame)
        longest = max(longest, bond_stretch(sim.body.model, sim.body.state.x.numpy()))
    assert sim.status().bonds_torn == 0
    assert longest < 0.8 * scene.material.tear_stretch  # far from it (1.07 to 1.44)
    mesh = trimesh.Trimesh(*sim.surface(), process=False)
    assert mesh.is_watertight
