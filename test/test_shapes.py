"""Rest surfaces of the scene shapes: closed, outward, the right volume, edges ~ one cell."""

import copy

import numpy as np
import pytest
import trimesh
import yaml

from surgical_cut import default_scene_path, load_scene
from surgical_cut.shapes import shape_surface

BASE = yaml.safe_load(default_scene_path().read_text())


def _scene(shape, center=(0.0, 0.0, 0.0)):
    d = copy.deepcopy(BASE)
    d["tissue"] = {"shape": shape, "center": list(center)}
    d["fixed_region"] = {"type": "none"}
    d["resolution"]["phyxel_spacing"] = 0.003  # thinner than the thinnest case
    return load_scene(d)


CASES = [
    ({"type": "box", "size": [0.06, 0.04, 0.02]}, 0.06 * 0.04 * 0.02, 1e-12),
    ({"type": "box", "size": [0.0031, 0.02, 0.0045]}, 0.0031 * 0.02 * 0.0045, 1e-12),
    # inscribed polyhedra: volume below the exact one by O((cell / r)^2)
    ({"type": "sphere", "radius": 0.02}, 4 / 3 * np.pi * 0.02 ** 3, 0.01),
    ({"type": "cylinder", "radius": 0.015, "height": 0.03}, np.pi * 0.015 ** 2 * 0.03, 0.01),
]


@pytest.mark.parametrize("shape, volume, rtol", CASES)
def test_surface_is_closed_outward_with_the_shape_volume(shape, volume, rtol):
    v, t = shape_surface(_scene(shape))
    mesh = trimesh.Trimesh(v, t, process=False)
    assert t.dtype == np.int32 and v.shape[1] == 3
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 0  # outward: positive signed volume
    assert mesh.volume == pytest.approx(volume, rel=rtol)
    assert mesh.area_faces.min() > 0


@pytest.mark.parametrize("shape, volume, rtol", CASES)
def test_edges_are_about_one_grid_cell(shape, volume, rtol):
    scene = _scene(shape)
    v, t = shape_surface(scene)
    edges = np.linalg.norm(v[t] - v[np.roll(t, 1, axis=1)], axis=2)
    # the longest edge of a cell-sized triangle is its diagonal
    assert edges.max() <= np.sqrt(2) * scene.resolution.grid_cell * 1.05


def test_center_moves_the_surface():
    v0, _ = shape_surface(_scene({"type": "sphere", "radius": 0.01}))
    v1, _ = shape_surface(_scene({"type": "sphere", "radius": 0.01}, center=(0.1, 0.0, -0.2)))
    np.testing.assert_allclose(v1 - v0, np.broadcast_to([0.1, 0.0, -0.2], v0.shape), atol=1e-12)


def test_default_box_surface_regression():
    v, t = shape_surface(load_scene(default_scene_path()))
    # 30 x 20 x 10 cells of 2 mm: 2 (600 + 300 + 200) quads, 2 triangles each
    assert len(t) == 4400
    assert len(v) == 2 * (31 * 21 + 31 * 11 + 21 * 11) - 4 * (31 + 21 + 11) + 8
