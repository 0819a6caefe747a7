"""A cut body against FEM of its cut shape (issue 26): the slit cantilever of
``bench/accuracy/cut_body_fem.py`` at 4 and 5 (the default) phyxels across, the scene's
default weighting, against scikit-fem on a TetGen mesh of the exact slit (manifold3d)."""

import pytest

from bench.accuracy.cut_body_fem import SAMPLES, cantilever_case, fem, meshless
from surgical_cut import default_scene_path, load_scene

#: The FEM mesh's largest edge [m]: within 0.3 % of the bench's finer reference on both
#: quantities (docs/results/cut_body_fem.md), in a tenth of its time.
FEM_EDGE = 0.003


@pytest.fixture(scope="module")
def slit_beam():
    case = cantilever_case("slit cantilever", (4,))
    cut = case.quantities(fem(case.body, case.points, FEM_EDGE)["u"])
    uncut = case.quantities(fem(case.body.uncut(), case.points, FEM_EDGE)["u"])
    return case, cut, uncut


def test_the_default_weighting_is_the_disks_that_the_bench_measures():
    assert load_scene(default_scene_path()).occlusion_samples_per_side == \
        SAMPLES["occlusion disks"]


def test_a_slit_cantilever_sags_and_opens_as_fem_of_its_cut_shape(slit_beam):
    case, cut, uncut = slit_beam
    disks = case.quantities(meshless(case, 4, "occlusion disks")["u"])
    plain = case.quantities(meshless(case, 4, "plain visibility")["u"])
    body = case.quantities(meshless(case, 4, None)["u"])["tip deflection"]
    # the uncut beam within 5 %: the cut's error below is the weighting's, not the material's
    assert body == pytest.approx(uncut["tip deflection"], rel=0.05)
    # 4 across, the slit's front halfway between two rows of phyxels: the cut body is too
    # stiff, by 5.5 % at the tip and 14 % in the opening with the disks (the bench's table),
    # and plain visibility is stiffer still
    for quantity, error in (("tip deflection", -0.055), ("opening", -0.137)):
        assert disks[quantity] / cut[quantity] - 1 == pytest.approx(error, abs=0.03)
        assert plain[quantity] < disks[quantity] < cut[quantity]


def test_at_the_default_resolution_the_slit_cantilever_is_within_the_goal(slit_beam):
    # 5 across: the slit's plane holds a layer of phyxels and its front a row, so every pair
    # the slit separates crosses it at a phyxel (docs/accuracy_cut_bodies.md); the goal is 5 %
    # on the deflection and 10 % on the opening with the default weighting
    case, cut, _ = slit_beam
    disks = case.quantities(meshless(case, 5, "occlusion disks")["u"])
    assert disks["tip deflection"] == pytest.approx(cut["tip deflection"], rel=0.05)
    assert disks["opening"] == pytest.approx(cut["opening"], rel=0.10)
