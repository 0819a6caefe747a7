"""load_scene: the default file, and the messages for every kind of bad input."""

import copy

import numpy as np
import pytest
import yaml

from surgical_cut import SceneError, default_scene_path, load_scene
from surgical_cut.scene import DEFAULT_TEAR_STRETCH, BoxShape, MeshShape


@pytest.fixture
def scene_dict():
    return yaml.safe_load(default_scene_path().read_text())


def test_default_scene_is_the_liver_like_block():
    scene = load_scene(default_scene_path())
    assert isinstance(scene.shape, BoxShape)
    assert scene.shape.size == pytest.approx((0.060, 0.040, 0.020))
    assert 5e3 <= scene.material.youngs_modulus <= 20e3
    assert scene.material.poisson_ratio == pytest.approx(0.45, abs=0.02)
    assert scene.material.density == pytest.approx(1050, rel=0.05)
    assert scene.fixed_region.type == "end_faces" and scene.fixed_region.axis == 0
    assert scene.occlusion_samples_per_side == 16
    # the paper's scale: about 800 phyxels
    phyxels = np.prod(np.asarray(scene.shape.size) / scene.resolution.phyxel_spacing)
    assert 500 <= phyxels <= 1000
    np.testing.assert_allclose(scene.bounds, [[-0.03, -0.02, -0.01], [0.03, 0.02, 0.01]])
    assert scene.material.tear_stretch == DEFAULT_TEAR_STRETCH  # a bond tears at twice its length


def test_a_scene_may_set_the_tearing_stretch(scene_dict):
    scene_dict["material"]["tear_stretch"] = 3
    assert load_scene(scene_dict).material.tear_stretch == 3.0


@pytest.mark.parametrize("plasticity, key, words", [
    ({"yield": 0.1, "creep": 1.0}, "material.plasticity.max", "missing"),
    ({"yield": -0.1, "creep": 1.0, "max": 0.2}, "material.plasticity.yield", "[0.0, inf]"),
    ({"yield": 0.1, "creep": 1.0, "max": 0.2, "rate": 1}, "material.plasticity.rate",
     "unknown key"),
    (0.3, "material.plasticity", "mapping"),
])
def test_bad_plasticity_names_its_key(scene_dict, plasticity, key, words):
    bad = copy.deepcopy(scene_dict)
    bad["material"]["plasticity"] = plasticity
    with pytest.raises(SceneError, match=words.replace("[", r"\[").replace("]", r"\]")) as err:
        load_scene(bad)
    assert err.value.key == key


def test_plasticity_and_one_clamped_end_are_read(scene_dict):
    d = copy.deepcopy(scene_dict)
    d["material"]["plasticity"] = {"yield": 0.05, "creep": 2.0, "max": 0.3}
    d["fixed_region"]["ends"] = "low"
    scene = load_scene(d)
    p = scene.material.plasticity
    assert (p.yield_strain, p.creep, p.max_strain) == (0.05, 2.0, 0.3)
    assert scene.fixed_region.ends == "low"
    assert load_scene(scene_dict).material.plasticity is None
    lam, mu = scene.material.lame
    e, nu = scene.material.youngs_modulus, scene.material.poisson_ratio
    assert mu == pytest.approx(e / (2 * (1 + nu)))
    assert lam + 2 * mu / 3 == pytest.approx(e / (3 * (1 - 2 * nu)))  # the bulk modulus


def test_dict_and_file_give_the_same_scene(scene_dict):
    assert load_scene(scene_dict) == load_scene(default_scene_path())


def _set(d, path, value):
    *head, last = path.split(".")
    for k in head:
        d = d[k]
    if value is _DELETE:
        del d[last]
    else:
        d[last] = value


_DELETE = object()


@pytest.mark.parametrize("path, value, key, words", [
    ("material.stiffness", 1.0, "material.stiffness", "unknown key"),
    ("material.youngs_modulus", "soft", "material.youngs_modulus", "finite number"),
    ("material.youngs_modulus", True, "material.youngs_modulus", "finite number"),
    ("material.youngs_modulus", _DELETE, "material.youngs_modulus", "missing"),
    ("material.poisson_ratio", 0.5, "material.poisson_ratio", "(-1.0, 0.5)"),
    ("material.poisson_ratio", -1.0, "material.poisson_ratio", "(-1.0, 0.5)"),
    ("material.density", -1050.0, "material.density", "(0.0, inf]"),
    ("material.tear_stretch", 1.0, "material.tear_stretch", "(1.0, inf]"),
    ("material.tear_stretch", 0.5, "material.tear_stretch", "(1.0, inf]"),
    ("material.tear_stretch", float("inf"), "material.tear_stretch", "finite number"),
    ("material.tear_stretch", "2", "material.tear_stretch", "finite number"),
    ("tissue.shape.size", [0.06, -0.04, 0.02], "tissue.shape.size[1]", "(0.0, inf]"),
    ("tissue.shape.size", [0.06, 0.04], "tissue.shape.size", "list of 3"),
    ("tissue.shape.type", "torus", "tissue.shape.type", "box, sphere, cylinder, mesh"),
    ("resolution.phyxel_spacing", 0.05, "resolution.phyxel_spacing", "smallest extent, 0.02"),
    ("resolution.grid_cell", 0.021, "resolution.grid_cell", "smallest extent"),
    ("fixed_region.axis", "w", "fixed_region.axis", "x, y, z"),
    ("fixed_region.depth", 0.04, "fixed_region.depth", "allowed range"),
    ("fixed_region.ends", "left", "fixed_region.ends", "both, low, high"),
    ("tool.blade.end", [0.0, 0.0, 0.0], "tool.blade.end", "length > 0"),
    ("occlusion.samples_per_side", 16.5, "occlusion.samples_per_side", "integer in [1, 32]"),
    ("occlusion.samples_per_side", 33, "occlusion.samples_per_side", "integer in [1, 32]"),
    ("gravity", "down", "gravity", "list of 3"),
    ("tool", _DELETE, "tool", "missing"),
    ("frame_rate", 60, "frame_rate", "unknown key"),
])
def test_bad_value_names_key_value_and_what_is_allowed(scene_dict, path, value, key, words):
    bad = copy.deepcopy(scene_dict)
    _set(bad, path, value)
    with pytest.raises(SceneError) as err:
        load_scene(bad)
    assert err.value.key == key
    assert f"'{key}'" in str(err.value) and words in str(err.value)
    assert repr(err.value.value) in str(err.value)
    if value is not _DELETE:  # the value named is the one given, or its bad element
        assert err.value.value == value or err.value.value in value


def test_scene_error_is_a_value_error():
    assert issubclass(SceneError, ValueError)


def test_unreadable_or_missing_file(tmp_path):
    with pytest.raises(SceneError, match="readable YAML file"):
        load_scene(tmp_path / "nope.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("tissue: [unclosed\n")
    with pytest.raises(SceneError, match="not valid YAML"):
        load_scene(broken)
    broken.write_text("- a list\n")
    with pytest.raises(SceneError, match="expected a mapping"):
        load_scene(broken)


def _write_mesh_scene(tmp_path, scene_dict, mesh):
    mesh.export(tmp_path / "organ.stl")
    d = copy.deepcopy(scene_dict)
    d["tissue"]["shape"] = {"type": "mesh", "path": "organ.stl", "scale": 0.001}
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


def test_watertight_mesh_file_is_loaded_relative_to_the_scene(tmp_path, scene_dict):
    trimesh = pytest.importorskip("trimesh")
    scene = load_scene(_write_mesh_scene(tmp_path, scene_dict, trimesh.creation.icosphere(2, 25.0)))
    assert isinstance(scene.shape, MeshShape)
    np.testing.assert_allclose(scene.shape.extents, 0.05, rtol=0.02)  # 25 mm radius, mm -> m


def test_inward_mesh_is_turned_outward(tmp_path, scene_dict):
    trimesh = pytest.importorskip("trimesh")
    sphere = trimesh.creation.icosphere(2, 25.0)
    sphere.invert()
    scene = load_scene(_write_mesh_scene(tmp_path, scene_dict, sphere))
    turned = trimesh.Trimesh(scene.shape.vertices, scene.shape.triangles, process=False)
    assert turned.volume > 0


def test_mesh_with_a_hole_is_refused(tmp_path, scene_dict):
    trimesh = pytest.importorskip("trimesh")
    sphere = trimesh.creation.icosphere(2, 25.0)
    holed = trimesh.Trimesh(sphere.vertices, sphere.faces[1:])
    with pytest.raises(SceneError, match="watertight") as err:
        load_scene(_write_mesh_scene(tmp_path, scene_dict, holed))
    assert err.value.key == "tissue.shape.path"


def test_missing_mesh_file_is_refused(scene_dict):
    d = copy.deepcopy(scene_dict)
    d["tissue"]["shape"] = {"type": "mesh", "path": "/nonexistent/organ.stl"}
    with pytest.raises(SceneError, match="file not found"):
        load_scene(d)


def test_solver_integrator_is_read_and_checked(scene_dict):
    assert load_scene(scene_dict).integrator == "implicit"
    d = copy.deepcopy(scene_dict)
    del d["solver"]
    assert load_scene(d).integrator == "implicit"  # the default
    d["solver"] = {"integrator": "explicit"}
    assert load_scene(d).integrator == "explicit"
    d["solver"] = {"integrator": "verlet"}
    with pytest.raises(SceneError, match="explicit, implicit") as err:
        load_scene(d)
    assert err.value.key == "solver.integrator"
    d["solver"] = {"integrator": "implicit", "substeps": 4}
    with pytest.raises(SceneError, match="unknown key") as err:
        load_scene(d)
    assert err.value.key == "solver.substeps"


def test_implicit_scene_runs_the_implicit_solver_one_step_a_frame(scene_dict):
    from surgical_cut import Simulation
    from surgical_cut.meshless import ImplicitSolver

    d = copy.deepcopy(scene_dict)
    d["solver"] = {"integrator": "implicit"}
    sim = Simulation(load_scene(d), device="cpu")
    stats = sim.step(1 / 60)
    assert isinstance(sim.body.solver, ImplicitSolver)
    assert stats.solver.substeps == 1 and stats.solver.iterations > 0
