"""The Python API of Simulation: pose queue, frame stats, surface, reset, errors."""

import dataclasses

import numpy as np
import pytest
import trimesh

from surgical_cut import Simulation, default_scene_path, load_scene
from surgical_cut.devices import resolve_device
from surgical_cut.simulation import STAGES


@pytest.fixture(scope="module")
def sim():
    return Simulation(load_scene(default_scene_path()), device="cpu")


def test_auto_device_is_cpu_without_cuda():
    import warp as wp

    wp.init()
    assert resolve_device("auto") == ("cuda:0" if wp.is_cuda_available() else "cpu")


def test_unknown_device_is_refused_with_the_choices():
    with pytest.raises(ValueError, match="'cuda:7' is not available.*auto, cpu"):
        resolve_device("cuda:7")


def test_push_queues_and_step_consumes_every_pose(sim):
    sim.reset()
    for k in range(17):
        sim.push_tool_pose(0.001 * k, [0.001 * k, 0.0, 0.02], [0.0, 0.0, 0.0, 1.0])
    stats = sim.step(1 / 60)
    assert stats.poses == 17
    assert set(stats.timings) <= set(STAGES) and "poses" in stats.timings
    assert sim.tool_pose.stamp == pytest.approx(0.016)
    np.testing.assert_allclose(sim.tool_pose.position, [0.016, 0.0, 0.02])
    assert sim.step(1 / 60).poses == 0


def test_a_cutting_frames_stages_add_up_to_no_more_than_the_frame(sim):
    """The surface's part of a cut runs while the substeps do (on a GPU, beside them) and
    counts as the cut's time, not again as the substeps'."""
    import time

    sim.reset()
    for k in range(30):  # the blade down through the top face
        sim.push_tool_pose(0.001 * k, [0.0, 0.0, 0.03 - 0.001 * k], [0.0, 0.0, 0.0, 1.0])
    sim.step(1 / 60)
    for k in range(17):  # then along x
        sim.push_tool_pose(0.03 + 0.001 * k, [0.001 * k, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
    t0 = time.perf_counter()
    stats = sim.step(1 / 60)
    frame = time.perf_counter() - t0
    assert stats.cut is not None and stats.cut.new_edges > 0 and stats.surface_changed
    assert {"cut", "occlusion", "substeps", "surface"} <= set(stats.timings)
    assert sum(stats.timings.values()) <= frame


def test_idle_frame_skips_poses_and_cut_but_the_body_moves(sim):
    sim.reset()
    first = sim.step(1 / 60)
    assert first.surface_changed
    idle = sim.step(1 / 60)
    assert set(idle.timings) == {"substeps", "surface"} and idle.poses == 0 and idle.cut is None
    assert idle.surface_changed  # sagging under gravity
    assert sim.time == pytest.approx(2 / 60) and sim.frame == 2


def test_surface_is_the_closed_rest_shape(sim):
    sim.reset()
    stats = sim.step(1 / 60)
    v, t = sim.surface()
    assert v.dtype == np.float32 and v.shape[1] == 3 and t.dtype == np.int32
    assert stats.triangles == len(t)
    mesh = trimesh.Trimesh(v, t, process=False)
    assert mesh.is_watertight and mesh.volume > 0
    lo, hi = sim.scene.bounds
    rest = sim.cut_surface.cubes.rest_surface.vertices
    assert (rest >= lo - 1e-7).all() and (rest <= hi + 1e-7).all()


def test_quaternion_is_normalised_within_tolerance(sim):
    sim.reset()
    sim.push_tool_pose(0.0, [0, 0, 0], [0.0, 0.0, 0.0, 1.0005])
    sim.step(1 / 60)
    assert np.linalg.norm(sim.tool_pose.quat_xyzw) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("stamp, pos, quat, words", [
    (0.0, [0, 0], [0, 0, 0, 1], "shape"),
    (0.0, [0, np.nan, 0], [0, 0, 0, 1], "non-finite"),
    (np.inf, [0, 0, 0], [0, 0, 0, 1], "non-finite"),
    (0.0, [0, 0, 0], [0, 0, 0, 2], "quaternion norm"),
])
def test_bad_pose_raises_and_is_not_queued(sim, stamp, pos, quat, words):
    sim.reset()
    with pytest.raises(ValueError, match=words):
        sim.push_tool_pose(stamp, pos, quat)
    assert sim.step(1 / 60).poses == 0


@pytest.mark.parametrize("dt", [0.0, -0.01, float("nan")])
def test_step_refuses_bad_dt(sim, dt):
    with pytest.raises(ValueError, match="dt must be"):
        sim.step(dt)


def test_cut_changes_the_surface_and_reset_undoes_it(sim):
    from surgical_cut.cutting import plane_triangles

    sim.reset()
    sim.step(1 / 60)
    before = len(sim.surface()[1])
    stats = sim.cut(plane_triangles([0.0, 0.0, 0.0], [1.0, 0.2, 0.1], 0.1))
    assert stats.cut.new_edges > 0 and len(sim.surface()[1]) > before
    assert sim.step(1 / 60).surface_changed
    mesh = trimesh.Trimesh(*sim.surface(), process=False)
    assert mesh.is_watertight and len(mesh.split(only_watertight=False)) == 2
    sim.reset()
    assert len(sim.surface()[1]) == before


def test_a_cut_reports_its_triangles_in_rest_space_and_an_idle_frame_none(sim):
    from surgical_cut.cutting import plane_triangles

    sim.reset()  # the body at rest: its deformation is the identity
    tri = plane_triangles([0.0, 0.0, 0.0], [1.0, 0.2, 0.1], 0.1)
    rest = sim.cut(tri).cut_triangles
    assert rest.ndim == 3 and rest.shape[1:] == (3, 3) and len(rest) > 0
    nearest = np.abs(rest[:, None] - tri[None]).max(axis=(2, 3)).min(axis=1)
    spacing = sim.scene.resolution.phyxel_spacing
    assert nearest.max() < 2e-3 * spacing  # each one of those given, nudged by the tie rule
    assert sim.step(1 / 60).cut_triangles.shape == (0, 3, 3)
    sim.reset()


def test_status_counts_what_the_body_and_the_surface_hold(sim):
    from surgical_cut.cutting import plane_triangles

    sim.reset()
    status = sim.status()
    assert (status.device, status.integrator) == ("cpu", sim.scene.integrator)
    assert status.phyxels == sim.phyxel_count and status.bonds_severed == 0
    assert status.pieces == 1 and status.frame == 0 and status.kernels_s >= 0.0
    sim.cut(plane_triangles([0.0, 0.0, 0.0], [1.0, 0.2, 0.1], 0.1))  # through the middle
    sim.push_tool_pose(0.0, [0.0, 0.0, 0.1], [0.0, 0.0, 0.0, 1.0])
    status = sim.status()
    assert status.triangles == len(sim.surface()[1]) and status.bonds_severed > 0
    assert status.pieces == 2 and status.queued_poses == 1
    assert status.substep_s == sim.body.solver.stable_dt
    sim.step(1 / 60)
    assert sim.status().queued_poses == 0 and sim.status().frame == 1
    sim.reset()


@pytest.mark.parametrize("bad", [np.zeros((3, 3)), np.zeros((2, 4, 3))])
def test_cut_refuses_badly_shaped_triangles(sim, bad):
    with pytest.raises(ValueError, match=r"\(K, 3, 3\)"):
        sim.cut(bad)


def test_reset_returns_to_time_zero_and_drops_the_queue(sim):
    sim.push_tool_pose(0.0, [0, 0, 0], [0, 0, 0, 1])
    sim.step(0.5)
    sim.push_tool_pose(0.6, [0, 0, 0], [0, 0, 0, 1])
    sim.reset()
    assert sim.time == 0.0 and sim.frame == 0 and sim.tool_pose is None
    stats = sim.step(1 / 60)
    assert stats.poses == 0 and stats.surface_changed


def test_default_scene_sags_under_gravity_and_the_surface_follows(sim):
    sim.reset()
    rest = sim.cut_surface.cubes.rest_surface.vertices
    for _ in range(20):
        stats = sim.step(1 / 60)
    assert stats.solver.substeps > 0 and stats.solver.time_scale == 1.0
    v, t = sim.surface()
    middle = np.abs(rest[:, 0]) < 0.005
    ends = np.abs(rest[:, 0]) > 0.029
    assert v[middle, 2].mean() - rest[middle, 2].mean() < -5e-4  # the middle sags
    assert np.abs(v[ends] - rest[ends]).max() < 2e-4  # the clamped ends hold
    assert trimesh.Trimesh(v, t, process=False).is_watertight
    force, torque = sim.contact_wrench()
    assert not force.any() and not torque.any()  # no tool yet


def test_tool_pressed_on_the_top_dents_it_and_feels_the_push(sim):
    def top_under_tool(with_tool):
        sim.reset()
        top = sim.scene.bounds[1, 2]
        # the blade upright, pressed tip first 2.4 mm into the top (along its axis it
        # pushes; sideways, or pierced deeper than its contact radius, it cuts)
        for k in range(25):
            if with_tool:
                sim.push_tool_pose(k / 60, [0.0, 0.0, top + 0.0024 - 0.0002 * k], [0, 0, 0, 1])
            stats = sim.step(1 / 60)
        v, _ = sim.surface()
        rest = sim.cut_surface.cubes.rest_surface.vertices
        under = (np.abs(rest[:, 1]) < 0.003) & (np.abs(rest[:, 0]) < 0.003) & (
            rest[:, 2] > top - 1e-6)
        return stats, (v[under, 2] - rest[under, 2]).mean()

    free_stats, free_sag = top_under_tool(False)
    stats, pressed_sag = top_under_tool(True)
    assert free_stats.solver.contacts == 0 and stats.solver.contacts > 0
    # [m] a dent beyond the sag under gravity: settled, 0.47 mm under the implicit solver
    # and 0.28 mm under the explicit one, whose block still rings here (0.3 to 1.5 mm)
    assert pressed_sag - free_sag < -2e-4
    force, _ = sim.contact_wrench()
    assert force[2] > 1e-3  # [N] the tissue pushes the tool up


def test_a_tool_whose_tip_is_in_the_tissue_pushes_nothing(sim):
    sim.reset()
    # upright, its tip 6 mm below the top and going down along its axis: it has pierced
    # the tissue, and the device drops its contact (no copy back). (At 4 mm the point a
    # contact radius, 3.5 mm, up the blade is outside the body once it has sagged for a
    # frame: such a tool presses the tissue.)
    top = sim.scene.bounds[1, 2]
    for k in range(6):
        sim.push_tool_pose(k / 60, [0.0, 0.0, top - 0.006 - 0.0001 * k], [0, 0, 0, 1])
        stats = sim.step(1 / 60)
    assert stats.solver.contacts == 0
    assert sim.control.radius > 0 and sim.control.device_radius() == 0.0
    force, _ = sim.contact_wrench()
    assert not force.any()


def test_incision_leaves_a_slit_with_two_walls_of_their_own(sim):
    from surgical_cut.trajectories import make_trajectory

    sim.reset()
    traj = make_trajectory("incision", sim.scene.bounds, speed=0.05)
    t = 0.0
    while t < traj.duration:
        for s in np.arange(t, t + 1 / 60, 1 / 1000):  # a 1 kHz stream into 60 Hz frames
            p, q = traj.pose(s)
            sim.push_tool_pose(s, p[0], q[0])
        stats = sim.step(1 / 60)
        t += 1 / 60
        assert stats.solver.clamped == 0 and stats.solver.inverted == 0
    v, tri = sim.surface()
    mesh = trimesh.Trimesh(v, tri, process=False)
    assert mesh.is_watertight and len(mesh.split(only_watertight=False)) == 1
    walls = sim.cut_walls()
    normal_x = mesh.face_normals[walls, 0]
    left, right = tri[walls][normal_x < -0.9], tri[walls][normal_x > 0.9]
    assert len(left) > 50 and len(right) > 50  # both walls of the slit, facing apart
    # each wall has its own vertices, but where the cut ends inside (the slit's floor)
    rest = sim.cut_surface.cubes.rest_surface.vertices
    shared = np.intersect1d(left, right)
    floor = rest[np.union1d(left, right), 2].min() + 2 * sim.scene.resolution.grid_cell
    assert (rest[shared, 2] < floor).all() and len(shared) < 0.2 * len(np.unique(left))
    assert sim.body.occlusion.severed > 0  # and the bonds across it are gone


def test_a_body_at_rest_sleeps_and_a_moving_tool_wakes_it():
    import yaml

    data = yaml.safe_load(default_scene_path().read_text())
    data["material"]["damping"] = 60.0  # rings down in a few frames
    data["resolution"]["phyxel_spacing"] = 0.008
    data["fixed_region"]["depth"] = 0.009  # a layer of these coarser phyxels
    sim = Simulation(load_scene(data), device="cpu")
    asleep = 0
    for k in range(600):
        sim.push_tool_pose(k / 60, [0.0, 0.0, 0.05], [0, 0, 0, 1])  # a still tool, far above
        stats = sim.step(1 / 60)
        if stats.solver.substeps == 0:
            asleep += 1
            if asleep == 3:
                break
    assert asleep == 3 and "substeps" not in stats.timings and "surface" not in stats.timings
    assert not stats.surface_changed and not stats.solver.force.any()
    sim.push_tool_pose(k / 60 + 0.1, [0.0, 0.0, 0.04], [0, 0, 0, 1])  # the tool moves: awake
    assert sim.step(1 / 60).solver.substeps > 0


@pytest.fixture(scope="module", params=["implicit", "explicit"])
def either_sim(request, sim):
    """The default scene's simulation under each integrator (the default's is ``sim``)."""
    if request.param == sim.scene.integrator:
        return sim
    return Simulation(dataclasses.replace(sim.scene, integrator=request.param), device="cpu")


def test_circle_cuts_out_a_cylinder_that_falls_free(either_sim):
    from surgical_cut.trajectories import make_trajectory

    sim = either_sim
    sim.reset()
    blade = np.linalg.norm(np.subtract(sim.scene.tool.blade_end, sim.scene.tool.blade_start))
    traj = make_trajectory("circle", sim.scene.bounds, blade_length=blade)  # 20 mm/s
    plunge = blade / 0.02  # [s] the lift at the end, skipped
    t, clamped = 0.0, 0
    while t < traj.duration - plunge + 0.5:  # until the turn is done and half a second on
        for s in np.arange(t, t + 1 / 60, 1 / 1000):
            p, q = traj.pose(s)
            sim.push_tool_pose(s, p[0], q[0])
        stats = sim.step(1 / 60)
        clamped += stats.solver.clamped > 0
        t += 1 / 60
    # the last bonds tear under the hanging cylinder's weight: a few phyxels of the bridge
    # invert and a frame or two clamp their speed, no more
    assert clamped <= 3 and np.isfinite(sim.body.state.x.numpy()).all()
    mesh = trimesh.Trimesh(*sim.surface(), process=False)
    sizes = sorted(len(piece.faces) for piece in mesh.split(only_watertight=False))
    assert mesh.is_watertight and sizes[-2] > 5000  # the block and the cylinder, apart
    rest = sim.body.model.rest.numpy()
    drop = (sim.body.state.x.numpy() - rest)[:, 2]
    inner = np.hypot(rest[:, 0], rest[:, 1]) < 0.009
    outer = np.hypot(rest[:, 0], rest[:, 1]) > 0.016
    assert drop[inner].mean() < -0.02 and drop[outer].mean() > -0.004  # [m] it falls, alone
    assert sim.body.pieces.stats.pieces >= 2


def _drive(sim, traj, start_s, end_s):
    """Feeds ``traj``'s poses at 1 kHz and steps 60 Hz frames from ``start_s`` to
    ``end_s`` [s]."""
    t = start_s
    while t < end_s:
        for s in np.arange(t, t + 1 / 60, 1 / 1000):
            p, q = traj.pose(s)
            sim.push_tool_pose(s, p[0], q[0])
        sim.step(1 / 60)
        t += 1 / 60


@pytest.mark.parametrize("session", ["slow incision", "fast back and forth"])
def test_the_surface_coupling_updated_cut_by_cut_equals_one_built_at_once(sim, monkeypatch,
                                                                          session):
    """No cut is kept once its frame is done, and the nodes the surface takes on later (a
    slow incision's, through the thin strips of its earlier frames; a blade going back
    through its own cut) follow the phyxels exactly as a coupling built at once against
    every cut triangle so far: the same pairs and weights, bit for bit, so the same
    surface."""
    from surgical_cut.cut_surface import NodeCoupling
    from surgical_cut.occlusion import cut_mesh
    from surgical_cut.trajectories import back_and_forth, make_trajectory

    sim.reset()
    surface = sim.cut_surface
    taken, record = [], surface.record

    def record_and_keep(triangles):  # the cut triangles as the coupling takes them
        nudged, mesh = record(triangles)
        taken.append(nudged.copy())
        return nudged, mesh

    monkeypatch.setattr(surface, "record", record_and_keep)
    if session == "slow incision":
        traj = make_trajectory("incision", sim.scene.bounds, speed=0.01)
        _drive(sim, traj, 0.0, 0.35 * traj.duration)
    else:
        traj = make_trajectory("incision", sim.scene.bounds, speed=0.05)
        _drive(sim, back_and_forth(traj, 2.2 * traj.duration), 0.0, 2.2 * traj.duration)
    assert surface.cut_count == len(taken) > 20
    got = surface.coupling
    cubes = surface.cubes
    want = NodeCoupling(sim.body.model, cubes.node_positions(),
                        cut_mesh(np.concatenate(taken), sim.device), cubes.node_keys())
    for name in ("points", "offsets", "phyxels", "raw", "weights"):
        assert np.array_equal(getattr(got, name).numpy(), getattr(want, name).numpy()), name
    assert (got.weights.numpy() == 0).sum() > 100  # the cut hid pairs from nodes
    assert got.blind == want.blind and got.alone == want.alone
    vertices = sim.surface()[0].copy()
    u, grad = want.displacements(sim.body.solver, sim.body.state)
    assert np.array_equal(cubes.deform(u, grad), vertices)


def test_a_blade_sweeping_through_its_own_incision_keeps_no_more_rows(sim):
    """What the surface keeps of the cuts is the rows of the grid nodes they reach and a
    batch of triangles those have not taken yet: a blade going back and forth through an
    incision reaches no new node once they have taken its first pass (forth and back, in
    the batch the second pass fills), and the batch stays bounded."""
    from surgical_cut.cut_surface.surface import REACH_BATCH_TRIANGLES
    from surgical_cut.trajectories import back_and_forth, make_trajectory

    sim.reset()
    traj = make_trajectory("incision", sim.scene.bounds, speed=0.05)
    passes = back_and_forth(traj, 8 * traj.duration)
    reached, cuts, kept = [], [], 0
    for start, end in ((0, 2), (2, 4), (4, 6), (6, 8)):
        t = start * traj.duration
        while t < end * traj.duration:
            _drive(sim, passes, t, t + 1 / 60)
            kept = max(kept, sim.cut_surface.kept_triangles)
            t += 1 / 60
        reached.append(sim.cut_surface.reached_nodes)
        cuts.append(sim.cut_surface.cut_count)
    assert reached[0] > 0 and reached[2:] == reached[1:2] * 2, reached
    assert cuts[0] > 20 and all(b - a > 20 for a, b in zip(cuts, cuts[1:]))  # cut all along
    assert 0 < kept <= 2 * REACH_BATCH_TRIANGLES


def test_pieces_are_relabelled_only_in_frames_that_sever_a_bond(sim, monkeypatch):
    """A bond weakened cannot split a piece: frames whose cut only weakens bonds skip the
    labelling and report the pieces as they were."""
    from surgical_cut.trajectories import make_trajectory

    sim.reset()
    labelled = []
    update = sim.body.pieces.update
    monkeypatch.setattr(sim.body.pieces, "update", lambda: labelled.append(1) or update())
    traj = make_trajectory("incision", sim.scene.bounds, speed=0.05)
    t, frames = 0.0, []
    while t < 0.6 * traj.duration:
        for s in np.arange(t, t + 1 / 60, 1 / 1000):
            p, q = traj.pose(s)
            sim.push_tool_pose(s, p[0], q[0])
        before = len(labelled)
        stats = sim.step(1 / 60)
        t += 1 / 60
        if stats.occlusion is not None and stats.occlusion.rows:
            frames.append((stats.occlusion.newly_severed, len(labelled) - before))
            assert stats.pieces == sim.body.pieces.stats
    severing = [n for severed, n in frames if severed]
    weakening = [n for severed, n in frames if not severed]
    assert severing and weakening
    assert all(n == 1 for n in severing) and not any(weakening)
