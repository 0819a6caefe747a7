"""Pieces of the bond graph: labelled again after cuts, the full look read back only when a
cut split something."""

import numpy as np
import pytest

from surgical_cut import Simulation, default_scene_path, load_scene


@pytest.fixture(scope="module")
def sim():
    return Simulation(load_scene(default_scene_path()), device="cpu")


def test_a_relabelling_that_finds_the_same_number_of_pieces_keeps_them(sim):
    """Bonds only go between labellings, so as many pieces are the same pieces: the labels
    of every phyxel are read back (``classifications`` counts it) only when a piece was
    split."""
    sim.reset()
    pieces, m = sim.body.pieces, sim.body.model
    assert pieces.update().pieces == 1 and pieces.classifications == 1  # the first labelling

    base, degree, nb = m.edge_base.numpy(), m.degree.numpy(), m.neighbours.numpy()
    free = np.flatnonzero(m.fixed.numpy() == 0)
    i = free[np.argmax(degree[free])]
    row = base[i] + m.edge_stride * np.arange(degree[i])
    weights = m.pair_weights.numpy()
    weights[row[:len(row) // 2]] = 0.0  # half of its bonds: still held by the others
    m.pair_weights.assign(weights)
    stats = pieces.update()
    assert stats.pieces == 1 and stats.rigid_pieces == 0 and pieces.classifications == 1

    toward = np.flatnonzero(nb[:len(weights)] == i)  # the slots of the rows that list it
    weights[row] = 0.0
    weights[toward] = 0.0
    m.pair_weights.assign(weights)
    stats = pieces.update()
    assert pieces.classifications == 2
    assert stats.pieces == 2 and stats.rigid_pieces == 1 and stats.rigid_phyxels == 1
    assert pieces.piece.numpy()[i] == 0 and (np.delete(pieces.piece.numpy(), i) < 0).all()
    sim.reset()


def cut_loose(model, phyxels):
    """Severs every bond of ``phyxels`` (both ways): each becomes a piece of its own."""
    base, degree, nb = model.edge_base.numpy(), model.degree.numpy(), model.neighbours.numpy()
    weights = model.pair_weights.numpy()
    for i in phyxels:
        weights[base[i] + model.edge_stride * np.arange(degree[i])] = 0.0
        weights[np.flatnonzero(nb[:len(weights)] == i)] = 0.0
    model.pair_weights.assign(weights)


def test_new_rigid_pieces_within_the_capacity_keep_the_frames_graph(sim):
    """Each phyxel cut loose changes the set of rigid pieces; the frame's graph depends on
    the room for them (``capacity``), not on the set, so ``version`` (the Substepper's key)
    changes only when that room grows, and the pieces still move rigidly."""
    from surgical_cut.meshless.pieces import RIGID_CAPACITY

    sim.reset()
    pieces, m = sim.body.pieces, sim.body.model
    free = np.flatnonzero(m.fixed.numpy() == 0)
    pieces.update()
    start, room = pieces.version, pieces.capacity
    versions, capacities = [], []
    for k in range(2 * RIGID_CAPACITY + 1):
        cut_loose(m, [free[3 * k]])
        assert pieces.update().rigid_pieces == k + 1
        versions.append(pieces.version)
        capacities.append(pieces.capacity)
    assert capacities[-1] == 4 * RIGID_CAPACITY
    growths = np.cumsum(np.diff([room] + capacities) > 0)
    assert versions == list(start + growths)
    assert versions[-1] - start <= 3  # 33 new sets of rigid pieces, at most 3 new graphs
    for _ in range(3):
        stats = sim.step(1.0 / 60.0)
        assert np.isfinite(sim.body.state.x.numpy()).all()
    loose = free[3 * np.arange(2 * RIGID_CAPACITY + 1)]
    v = sim.body.state.v.numpy()[loose]
    assert (v[:, 2] < 0).all()  # they fall
    assert stats.solver.substeps == 1
    sim.reset()


@pytest.mark.parametrize("lanes", [2, 3, 4])
def test_labels_spread_in_lanes_are_the_one_thread_labels(sim, lanes):
    """A GPU's labelling runs several threads a phyxel, each on every lanes-th bond: the
    same pieces, each labelled by its smallest index."""
    from surgical_cut.meshless.pieces import Pieces

    sim.reset()
    m = sim.body.model
    free = np.flatnonzero(m.fixed.numpy() == 0)
    cut_loose(m, free[[0, 7, 40]])
    one, several = Pieces(m, lanes=1), Pieces(m, lanes=lanes)
    assert one.update().pieces == several.update().pieces == 4
    assert np.array_equal(one.labels.numpy(), several.labels.numpy())
    sim.reset()


def test_lanes_of_the_labelling_must_be_at_least_one(sim):
    from surgical_cut.meshless.pieces import Pieces

    with pytest.raises(ValueError, match="lanes must be at least 1"):
        Pieces(sim.body.model, lanes=0)
