"""Phyxel sampling: the lattice fills the shape, carries its mass, and knows the clamp."""

import numpy as np
import pytest

from surgical_cut import load_scene
from surgical_cut.meshless import sample_phyxels

from test_meshless_kernels import block_scene


def test_box_is_tiled_exactly_by_cell_centres():
    scene = block_scene(size=(0.02, 0.016, 0.012))
    s = sample_phyxels(scene)
    assert len(s.positions) == 5 * 4 * 3
    assert s.volume.sum() == pytest.approx(0.02 * 0.016 * 0.012)
    assert s.mass.sum() == pytest.approx(0.02 * 0.016 * 0.012 * 1000.0)
    lo, hi = scene.bounds
    assert (s.positions > lo).all() and (s.positions < hi).all()
    np.testing.assert_allclose(s.positions.min(axis=0), lo + 0.002)


def test_sphere_keeps_the_cells_inside_and_its_volume():
    scene = load_scene({
        "tissue": {"shape": {"type": "sphere", "radius": 0.02}, "center": [0.01, 0, 0]},
        "material": {"youngs_modulus": 1e4, "poisson_ratio": 0.4, "density": 1000.0},
        "resolution": {"phyxel_spacing": 0.002, "grid_cell": 0.004},
        "tool": {"blade": {"start": [0, 0, 0], "end": [0, 0, 0.01]}, "shaft_radius": 0.001},
    })
    s = sample_phyxels(scene)
    r = np.linalg.norm(s.positions - [0.01, 0, 0], axis=1)
    assert r.max() < 0.02
    assert s.volume.sum() == pytest.approx(4 / 3 * np.pi * 0.02 ** 3, rel=0.03)


def test_jitter_is_seeded_and_stays_inside_the_shape():
    scene = block_scene()
    a, b = sample_phyxels(scene, jitter=0.5, seed=1), sample_phyxels(scene, jitter=0.5, seed=1)
    np.testing.assert_array_equal(a.positions, b.positions)
    lo, hi = scene.bounds
    assert (a.positions > lo).all() and (a.positions < hi).all()
    assert not np.allclose(a.positions, sample_phyxels(scene).positions)


@pytest.mark.parametrize("ends, low, high", [("both", True, True), ("low", True, False),
                                             ("high", False, True)])
def test_fixed_region_clamps_the_chosen_end_slabs(ends, low, high):
    data = {
        "tissue": {"shape": {"type": "box", "size": [0.04, 0.01, 0.01]}},
        "material": {"youngs_modulus": 1e4, "poisson_ratio": 0.4, "density": 1000.0},
        "resolution": {"phyxel_spacing": 0.002, "grid_cell": 0.002},
        "fixed_region": {"type": "end_faces", "axis": "x", "depth": 0.004, "ends": ends},
        "tool": {"blade": {"start": [0, 0, 0], "end": [0, 0, 0.01]}, "shaft_radius": 0.001},
    }
    s = sample_phyxels(load_scene(data))
    x = s.positions[:, 0]
    assert s.fixed[x < -0.016].all() == low and s.fixed[x > 0.016].all() == high
    assert not s.fixed[np.abs(x) < 0.014].any()
    assert s.fixed.sum() == 5 * 5 * 2 * (int(low) + int(high))  # 2 cells deep: 2 layers
    # in their free neighbours' fits the clamped phyxels stand on the clamp faces, 2 cells in
    np.testing.assert_array_equal(s.anchors[~s.fixed], s.positions[~s.fixed])
    np.testing.assert_array_equal(s.anchors[:, 1:], s.positions[:, 1:])
    faces = s.anchors[s.fixed, 0]
    np.testing.assert_allclose(np.abs(faces), 0.016, atol=1e-12)
    assert ((faces < 0) == (x[s.fixed] < 0)).all()
