"""Pieces of the bond graph: labelled again after cuts, the full look read back only when a
cut split something."""

import numpy as np
import pytest

from surgical_cut import Simulation, default_scene_path, load_scene


@pytest.fixture(scope="module")
def sim():
    return Simulation(load_scene(default_scene_path()), device="cpu")


def test_a_relabelling_that_finds_the_same_number_of_pieces_keeps_them(sim, monkeypatch):
    """Bonds only go between labellings, so as many pieces are the same pieces: the labels
    of every phyxel are read back (``_classify``) only when a piece was split."""
    sim.reset()
    pieces, m = sim.solver.pieces, sim.model
    classified = []
    classify = pieces._classify
    monkeypatch.setattr(pieces, "_classify", lambda: classified.append(1) or classify())
    assert pieces.update().pieces == 1 and len(classified) == 1  # the first labelling

    base, degree, nb = m.edge_base.numpy(), m.degree.numpy(), m.neighbours.numpy()
    free = np.flatnonzero(m.fixed.numpy() == 0)
    i = free[np.argmax(degree[free])]
    row = base[i] + m.edge_stride * np.arange(degree[i])
    weights = m.pair_weights.numpy()
    weights[row[:len(row) // 2]] = 0.0  # half of its bonds: still held by the others
    m.pair_weights.assign(weights)
    stats = pieces.update()
    assert stats.pieces == 1 and stats.rigid_pieces == 0 and len(classified) == 1

    toward = np.flatnonzero(nb[:len(weights)] == i)  # the slots of the rows that list it
    weights[row] = 0.0
    weights[toward] = 0.0
    m.pair_weights.assign(weights)
    stats = pieces.update()
    assert len(classified) == 2
    assert stats.pieces == 2 and stats.rigid_pieces == 1 and stats.rigid_phyxels == 1
    assert pieces.piece.numpy()[i] == 0 and (np.delete(pieces.piece.numpy(), i) < 0).all()
    sim.reset()
