"""The device hash-table grid against its numpy oracle (sorted keys), through growth."""

import numpy as np
import pytest

from surgical_cut.reference.splitting_cubes import SparseGridOracle
from surgical_cut.splitting_cubes.grid import SparseGrid

DIMS = np.array([23, 17, 11])


def _random_edges(rng, grid, n):
    ijk = np.stack([rng.integers(0, d - 1, n) for d in DIMS], axis=1)
    low = grid.key(ijk)
    axes = rng.integers(0, 3, n).astype(np.int32)
    edge = np.unique(low * 3 + axes)  # distinct edges
    return edge // 3, (edge % 3).astype(np.int32)


@pytest.mark.parametrize("seed", range(3))
def test_grid_matches_its_oracle_through_growth(seed):
    rng = np.random.default_rng(seed)
    grid = SparseGrid(np.zeros(3), 0.002, DIMS, capacity=8)  # grows many times
    oracle = SparseGridOracle(np.zeros(3), 0.002, DIMS)
    for step in range(6):
        low, axes = _random_edges(rng, grid, 150)
        t = rng.uniform(0.01, 0.99, len(low))
        n = rng.normal(size=(len(low), 3))
        alive = rng.random((len(low), 2)) < 0.8
        args = (low, axes, t, n, alive[:, 0], alive[:, 1], bool(step % 2))
        assert grid.add_cut_edges(*args) == oracle.add_cut_edges(*args)
    keys, t, alive = grid.nodes()
    order = np.argsort(keys)
    np.testing.assert_array_equal(keys[order], oracle.keys)
    np.testing.assert_array_equal(t[order], oracle.t)
    np.testing.assert_array_equal(alive[order], oracle.alive)
    probe = rng.integers(0, int(np.prod(DIMS)), 500)
    found, expected = grid.lookup(probe) >= 0, oracle.lookup(probe) >= 0
    np.testing.assert_array_equal(found, expected)
    cells = grid.key(np.stack([rng.integers(0, d - 1, 300) for d in DIMS], axis=1))
    got = grid.gather_cells(cells)
    idx, alive_c, t_c, n_c, fc = oracle.gather_cells(cells)
    np.testing.assert_array_equal(got.corner_index >= 0, idx >= 0)
    np.testing.assert_array_equal(got.alive, alive_c)
    np.testing.assert_array_equal(got.t, t_c)
    np.testing.assert_allclose(got.normals, n_c, rtol=1e-6)
    np.testing.assert_array_equal(got.from_cut, fc)
    sort_edges = lambda k, a, tt: np.lexsort((a, k))  # noqa: E731
    mine, ref = grid.cut_edges(), oracle.cut_edges()
    i, j = sort_edges(*mine), sort_edges(*ref)
    for a, b in zip(mine, ref):
        np.testing.assert_array_equal(a[i], b[j])


def test_an_edge_keeps_its_first_crossing():
    grid = SparseGrid(np.zeros(3), 0.002, DIMS)
    key = grid.key([[3, 4, 5]])
    assert grid.add_cut_edges(key, [1], [0.25], [[0, 1, 0]], [True], [True], False) == 1
    assert grid.add_cut_edges(key, [1], [0.75], [[0, 1, 0]], [True], [True], True) == 0
    _, t, _ = grid.nodes()
    low, high = grid.lookup(key)[0], grid.lookup(key + grid.strides[1])[0]
    assert t[low, 3] == pytest.approx(0.25) and t[high, 2] == pytest.approx(0.75)
    cut, known, alive = grid.edge_state(key, np.array([1]))
    assert cut.all() and known.all() and alive.all()


def test_copy_is_independent():
    grid = SparseGrid(np.zeros(3), 0.002, DIMS)
    grid.add_cut_edges(grid.key([[1, 1, 1]]), [0], [0.5], [[1, 0, 0]], [True], [True], False)
    twin = grid.copy()
    twin.add_cut_edges(grid.key([[5, 5, 5]]), [2], [0.5], [[0, 0, 1]], [True], [True], True)
    assert grid.node_count == 2 and twin.node_count == 4
    assert grid.lookup(grid.key([[5, 5, 5]]))[0] == -1
