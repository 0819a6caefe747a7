"""Where meshless cutting is known to fail (§9: isolated phyxels), and the other hard cuts:
each must leave no NaN, an energy that stays bounded over the following 2,000 solver steps
(elastic and kinetic energy never above what gravity released), a closed surface, and
frame stats that say what happened. Each runs under both integrators: the explicit one's
2,000 substeps are about 34 frames, the implicit one's 2,000 steps 2,000 frames (33 s; a
frame asleep counts as a step in which nothing moved)."""

import dataclasses

import numpy as np
import pytest
import trimesh

from surgical_cut import Simulation, default_scene_path, load_scene
from surgical_cut.cutting import plane_triangles

STEPS = 2000
FRAME = 1 / 60
LATTICE = 0.004  # the default scene's phyxels sit at multiples of 4 mm in x, 2 + 4k in y


def box_triangles(lo, hi):
    """The closed surface of an axis-aligned box [m], 12 triangles."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    c = np.array([[x, y, z] for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])])
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    return np.array([[c[a], c[b], c[d]] for a, b, cc, d in quads for b, d in ((b, cc), (cc, d))])


@pytest.fixture(scope="module", params=["explicit", "implicit"])
def sim(request):
    scene = dataclasses.replace(load_scene(default_scene_path()), integrator=request.param)
    return Simulation(scene, device="cpu")


def _run(sim):
    """Frames until STEPS solver steps ran; asserts finite states throughout. Returns the
    largest energy excess [J]: elastic + kinetic energy beyond what gravity released
    (damping only takes energy away, so that is at most integration error), the largest
    speed of an elastic phyxel [m/s], and the last frame's stats."""
    done, excess, fastest, stats = 0, -np.inf, 0.0, None
    rigid = sim.body.pieces.piece
    while done < STEPS:
        stats = sim.step(FRAME)
        done += max(stats.solver.substeps, 1)
        state = sim.body.state
        x, v = state.x.numpy(), state.v.numpy()
        assert np.isfinite(x).all() and np.isfinite(v).all()
        e = sim.body.solver.energy(state)
        excess = max(excess, e["elastic"] + e["kinetic"] + e["potential"])
        elastic = rigid.numpy() < 0
        fastest = max(fastest, float(np.linalg.norm(v[elastic], axis=1).max()))
    return excess, fastest, stats


def _check(sim):
    excess, fastest, stats = _run(sim)
    assert excess < 1e-5  # [J] no energy from nowhere (gravity releases ~1e-3 J here)
    assert fastest < 0.5  # [m/s] sagging tissue moves at cm/s; an instability at m/s
    assert stats.solver.clamped == 0 and stats.solver.inverted == 0
    mesh = trimesh.Trimesh(*sim.surface(), process=False)
    assert mesh.is_watertight
    return mesh


@pytest.mark.parametrize("count", [1, 2, 3])
def test_a_cut_that_isolates_a_few_phyxels_moves_them_rigidly(sim, count):
    sim.reset()
    # around the top phyxels at x = 0, 4, 8 mm, y = 2 mm, z = 8 mm (and out through the top)
    lo = [-0.5 * LATTICE, 0.0, 0.006]
    hi = [(count - 0.5) * LATTICE, LATTICE, 0.012]
    stats = sim.cut(box_triangles(lo, hi))
    assert stats.pieces.rigid_pieces == 1 and stats.pieces.rigid_phyxels == count
    assert stats.pieces.pieces == 2 and stats.occlusion.severed > 0
    mesh = _check(sim)
    assert len(mesh.split(only_watertight=False)) == 2  # the block and the cut-out piece
    rigid = sim.body.pieces.piece.numpy() >= 0
    fall = (sim.body.state.x.numpy() - sim.body.model.rest.numpy())[rigid, 2]
    assert (fall < -0.005).all()  # [m] loose, it falls out under gravity


def test_cutting_the_same_region_fifty_times_changes_it_once(sim):
    sim.reset()
    plane = plane_triangles([0.0, 0.0, 0.01], [1.0, 0.0, 0.0], 0.01)  # 10 mm deep from the top
    first = sim.cut(plane)
    for _ in range(49):
        again = sim.cut(plane)
        sim.step(FRAME)
    # the plane is given in the world: as the body sags its rest image drifts a little, so
    # later cuts may touch a few more samples, never the same ones twice
    assert first.cut.new_edges > 0 and first.occlusion.new_masks > 0
    assert again.cut.new_edges == 0 and again.cut.already_cut > 0
    assert again.occlusion.new_masks == 0 and again.occlusion.rows == 0
    assert again.occlusion.masks < 1.5 * first.occlusion.masks
    mesh = _check(sim)
    assert len(mesh.split(only_watertight=False)) == 1


def test_a_tool_that_jumps_30_mm_between_two_poses_cuts_all_it_swept(sim):
    sim.reset()
    sim.push_tool_pose(0.0, [0.0, -0.015, 0.0], [0, 0, 0, 1])
    sim.push_tool_pose(FRAME, [0.0, 0.015, 0.0], [0, 0, 0, 1])
    stats = sim.step(FRAME)
    assert stats.cut.new_edges > 0
    walls = sim.surface()[0][sim.cut_surface.cubes.surface()[1][sim.cut_walls()].ravel()]
    assert walls[:, 1].min() < -0.013 and walls[:, 1].max() > 0.013  # all the way
    _check(sim)


def test_a_blade_that_grazes_the_surface_is_harmless(sim):
    sim.reset()
    for k in range(20):  # the tip 0.3 mm into the top face, sideways
        sim.push_tool_pose(k * FRAME, [-0.01 + 0.001 * k, 0.0, 0.0097], [0, 0, 0, 1])
        sim.step(FRAME)
    mesh = _check(sim)
    assert len(mesh.split(only_watertight=False)) == 1


def test_a_cut_that_ends_inside_the_body_leaves_one_closed_piece(sim):
    sim.reset()
    for k in range(40):  # in from the -y face, stopping at the centre
        sim.push_tool_pose(k * FRAME, [0.0, -0.025 + 0.025 * k / 39, 0.0], [0, 0, 0, 1])
        stats = sim.step(FRAME)
    assert sim.cut_walls().any() and stats.occlusion.rows > 0
    mesh = _check(sim)
    assert len(mesh.split(only_watertight=False)) == 1


def test_two_crossing_cuts_make_four_walls_and_stay_stable(sim):
    sim.reset()
    sim.cut(plane_triangles([0.0, 0.0, 0.01], [1.0, 0.0, 0.0], 0.01))
    stats = sim.cut(plane_triangles([0.0, 0.0, 0.01], [0.0, 1.0, 0.0], 0.01))
    assert stats.cut.new_edges > 0 and stats.occlusion.rows > 0
    mesh = _check(sim)
    assert len(mesh.split(only_watertight=False)) == 1


def test_a_piece_that_fell_away_is_parked_and_the_body_comes_to_rest(sim):
    """Nothing is below the tissue, so a loose piece would fall (and keep the body awake)
    for ever: once it lies farther below the body than the body is tall, it is fixed where
    it is and the rest settles and sleeps."""
    sim.reset()
    stats = sim.cut(box_triangles([-0.5 * LATTICE, 0.0, 0.006], [2.5 * LATTICE, LATTICE, 0.012]))
    assert stats.pieces.free_pieces == 1 and stats.pieces.parked_pieces == 0
    loose = sim.body.pieces.piece.numpy() >= 0
    parked = None
    for _ in range(60):
        frame = sim.step(FRAME)
        if frame.pieces is not None and frame.pieces.parked_pieces:
            parked = sim.body.state.x.numpy()[loose].copy()
            break
    assert parked is not None, "the loose piece was never parked"
    assert (parked[:, 2] < sim.scene.bounds[0, 2] - 0.02).all()  # 20 mm below the block
    assert frame.pieces.free_pieces == 1 and frame.pieces.rigid_pieces == 0
    for _ in range(600):
        frame = sim.step(FRAME)
        if frame.solver.substeps == 0:
            break
    assert frame.solver.substeps == 0, "the body never came to rest"  # asleep
    np.testing.assert_array_equal(sim.body.state.x.numpy()[loose], parked)
    sim.reset()
    assert sim.body.pieces.parked == 0 and sim.body.model.fixed.numpy()[loose].sum() == 0
