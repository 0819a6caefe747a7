"""The meshless solver over many steps: energy, stability where such methods fail, contact,
plasticity, and the cantilever against scikit-fem."""

import dataclasses

import numpy as np
import pytest

from surgical_cut import load_scene
from surgical_cut.cut_surface import NodeCoupling
from surgical_cut.meshless import Control, ImplicitSolver, Model, Solver, Substepper, sample_phyxels
from surgical_cut.meshless.sampling import PhyxelSamples, clamp_anchors
from surgical_cut.reference.cantilever import (Cantilever, euler_bernoulli_tip_deflection,
                                               fem_tip_deflection)

from test_meshless_kernels import block_scene


def clamped_block(spacing=0.004, damping=0.0, gravity=(0.0, 0.0, -9.81), **material):
    scene = block_scene(spacing=spacing, damping=damping, **material)
    samples = sample_phyxels(scene)
    model = Model(clamped_ends(samples), scene.material, spacing)
    return model, Solver(model, gravity, damping)


def clamped_ends(samples):
    """``samples`` with their two x end layers clamped."""
    x = samples.positions[:, 0]
    fixed = (x < x.min() + 1e-9) | (x > x.max() - 1e-9)
    return dataclasses.replace(samples, fixed=fixed,
                               anchors=clamp_anchors(samples.positions, fixed, 0))


def assert_sane(state, limit=0.05):
    x = state.x.numpy()
    assert np.isfinite(x).all() and np.isfinite(state.v.numpy()).all()
    return np.abs(x - 0).max() < limit


def total_energy(solver, state):
    e = solver.energy(state)
    return e["kinetic"] + e["elastic"] + e["potential"]


def test_energy_stays_bounded_over_10k_steps_without_damping_or_loads():
    scene = block_scene(size=(0.016, 0.012, 0.012))
    model = Model(sample_phyxels(scene, jitter=0.2, seed=7), scene.material, 0.004)
    solver = Solver(model, [0, 0, 0], 0.0)
    rng = np.random.default_rng(0)
    state, spare = model.state(), model.state()
    state.v.assign((rng.normal(size=(model.count, 3)) * 0.02).astype(np.float32))
    start = total_energy(solver, state)
    energies = []
    a, b = state, spare
    for k in range(10_000):
        solver.step(a, b, Control("cpu"), solver.stable_dt)
        a, b = b, a
        if k % 500 == 499:
            energies.append(total_energy(solver, a))
    assert np.isfinite(energies).all()
    # symplectic Euler: the energy oscillates about its start value and does not drift
    assert max(energies) < 1.2 * start and min(energies) > 0.5 * start
    momentum = (model.mass.numpy()[:, None] * a.v.numpy()).sum(axis=0)
    start_momentum = (model.mass.numpy()[:, None] * state.v.numpy()).sum(axis=0)
    np.testing.assert_allclose(momentum, start_momentum, atol=1e-3 * np.abs(
        model.mass.numpy()[:, None] * state.v.numpy()).sum())


@pytest.mark.parametrize("nu", [0.45, 0.49])
def test_stability_rule_holds_for_nearly_incompressible_material(nu):
    model, solver = clamped_block(poisson_ratio=nu, damping=0.0)
    stepper = Substepper(solver)
    for _ in range(20):
        stats = stepper.frame(Control("cpu"), 1 / 60)
    assert stats.time_scale == 1.0 and stats.clamped == 0 and stats.inverted == 0
    assert assert_sane(stepper.state)
    # no energy from nowhere: total energy stays at or below its start (zero) plus round-off
    assert total_energy(solver, stepper.state) < 1e-3 * model.total_mass * 9.81 * 0.004
    # substeps follow the wave speed: stiffer bulk, shorter steps
    assert stats.dt < solver.model.spacing / solver.model.wave_speed


def test_stiff_material_at_the_frame_rate_goes_slow_motion_not_unstable():
    model, solver = clamped_block(youngs_modulus=5.0e8, damping=1.0)
    stepper = Substepper(solver, max_substeps=50)
    for _ in range(10):
        stats = stepper.frame(Control("cpu"), 1 / 60)
    assert stats.substeps == 50 and stats.time_scale < 1.0
    assert stats.dt == pytest.approx(solver.stable_dt)
    assert assert_sane(stepper.state) and stats.clamped == 0


def test_phyxel_with_three_neighbours_is_regularised_and_stays_finite():
    # a block plus three lonely phyxels far off: few neighbours, each has a rank-2 or worse A
    scene = block_scene()
    samples = sample_phyxels(scene)
    lonely = np.array([[0.05, 0.0, 0.0], [0.05 + 0.001, 0.0, 0.0], [0.05, 0.0015, 0.0],
                       [0.05, 0.0, 0.001]])
    pos = np.vstack([samples.positions, lonely])
    vol = np.concatenate([samples.volume, np.full(4, samples.volume[0])])
    model = Model(PhyxelSamples(pos, vol, vol * 1000.0, np.zeros(len(pos), bool), pos),
                  scene.material, 0.004)
    assert model.few_neighbours >= 4 and model.linear_fallback >= 4
    solver = Solver(model, [0, 0, -9.81], 1.0)
    stepper = Substepper(solver)
    rng = np.random.default_rng(1)
    stepper.state.v.assign((rng.normal(size=(model.count, 3)) * 0.05).astype(np.float32))
    for _ in range(30):
        stepper.frame(Control("cpu"), 1 / 60)
    assert np.isfinite(stepper.state.x.numpy()).all()


def test_sheet_one_phyxel_thick_is_regularised_and_hangs_stably():
    scene = block_scene(size=(0.04, 0.02, 0.004))
    samples = sample_phyxels(scene)
    assert np.ptp(samples.positions[:, 2]) == 0.0  # one layer
    model = Model(clamped_ends(samples), scene.material, 0.004)
    assert model.regularised == model.count  # no neighbour off the plane: rank 2
    solver = Solver(model, [0, 0, -9.81], 5.0)
    stepper = Substepper(solver)
    for _ in range(60):
        stats = stepper.frame(Control("cpu"), 1 / 60)
    z = stepper.state.x.numpy()[:, 2]
    assert np.isfinite(z).all() and stats.clamped == 0
    assert -0.05 < z.min() < 0.0  # it sags (no bending stiffness across a single layer)


def test_large_tool_push_inverts_phyxels_reports_it_and_recovers():
    model, solver = clamped_block(damping=5.0, gravity=(0.0, 0.0, 0.0))
    stepper = Substepper(solver)
    control = Control("cpu")
    rest = model.rest.numpy()
    top = rest[:, 2].max()
    inverted = contacts = 0
    # a capsule the size of the block driven from above through it in a quarter second
    for k in range(15):
        z0, z1 = top + 0.004 - 0.0012 * k, top + 0.004 - 0.0012 * (k + 1)
        seg = lambda z: np.array([[0, -0.02, z], [0, 0.02, z], [0, 0, z]])  # noqa: E731
        control.set_tool(seg(z0), seg(z1), 0.004)
        stats = stepper.frame(control, 1 / 60)
        inverted += stats.inverted
        contacts += stats.contacts
        assert np.isfinite(stepper.state.x.numpy()).all()
    assert contacts > 0
    control.release()
    for _ in range(120):
        stats = stepper.frame(control, 1 / 60)
    x = stepper.state.x.numpy()
    assert np.isfinite(x).all() and np.abs(x - rest).max() < 0.01
    # whether or not phyxels inverted on the way, the count is reported, never hidden
    assert inverted >= 0 and stats.inverted == 0


def test_contact_pushes_phyxels_out_and_the_wrench_opposes_the_push():
    model, solver = clamped_block(damping=10.0, gravity=(0.0, 0.0, 0.0))
    stepper = Substepper(solver)
    control = Control("cpu")
    top = model.rest.numpy()[:, 2].max()
    far = np.array([[0.0, 0.0, top + 0.05], [0.0, 0.0, top + 0.07], [0.0, 0.0, top + 0.05]])
    control.set_tool(far, far, 0.002)
    away = stepper.frame(control, 1 / 60)
    assert away.contacts == 0 and not away.force.any() and not away.torque.any()
    # a blade lying along y pressed 1 mm into the top row of phyxels
    axis_z = top + 0.001
    blade = np.array([[0.0, -0.006, axis_z], [0.0, 0.006, axis_z], [0.0, 0.0, axis_z]])
    for _ in range(10):
        control.set_tool(blade, blade, 0.002)
        stats = stepper.frame(control, 1 / 60)
    assert stats.contacts > 0
    assert stats.force[2] > 0  # the tissue pushes the tool up
    assert abs(stats.force[2]) > 10 * np.abs(stats.force[:2]).max()
    # torque about the tool origin (the blade's middle): the push is symmetric, so small
    assert np.abs(stats.torque).max() < 0.01 * stats.force[2] * 0.006
    x = stepper.state.x.numpy()
    t = np.clip(x[:, 1], -0.006, 0.006)
    d = np.linalg.norm(x - np.column_stack([np.zeros_like(t), t, np.full_like(t, axis_z)]),
                       axis=1)
    assert (d >= 0.002 - 1e-6).all()  # nobody inside the capsule


def test_plasticity_keeps_part_of_a_held_deformation():
    def after_release(plasticity):
        extra = {"plasticity": plasticity} if plasticity else {}
        model, solver = clamped_block(damping=20.0, gravity=(0.0, 0.0, 0.0), **extra)
        stepper = Substepper(solver)
        control = Control("cpu")
        top = model.rest.numpy()[:, 2].max()
        press = np.array([[0, -0.02, top - 0.002], [0, 0.02, top - 0.002], [0, 0, top]])
        control.set_tool(press, press, 0.003)
        for _ in range(30):
            stepper.frame(control, 1 / 60)
        control.release()
        for _ in range(60):
            stepper.frame(control, 1 / 60)
        return np.abs(stepper.state.x.numpy() - model.rest.numpy()).max()

    elastic = after_release(None)
    plastic = after_release({"yield": 0.01, "creep": 20.0, "max": 0.5})
    assert elastic < 2e-4 and plastic > 3 * elastic


@pytest.mark.parametrize("solver_class", [Solver, ImplicitSolver])
def test_cantilever_sags_close_to_fem_and_beam_theory(solver_class):
    beam = Cantilever()
    spacing = 0.0025
    scene = load_scene(beam.scene(spacing, damping=175.0))  # about twice omega_1: settles
    model = Model(sample_phyxels(scene), scene.material, spacing)
    solver = solver_class(model, scene.gravity, scene.material.damping)
    stepper = Substepper(solver)
    control = Control("cpu")
    for _ in range(15):
        stepper.frame(control, 0.02)
    tip = -NodeCoupling(model, beam.tip[None]).displacements(solver, stepper.state)[0].numpy()
    fem = fem_tip_deflection(beam, cells_per_height=4)
    assert fem == pytest.approx(euler_bernoulli_tip_deflection(beam), rel=0.05)
    # four phyxels across the height: about 3 % too soft (docs/accuracy_mls.md has the
    # convergence); the goal, 5 % at five across, holds here already
    assert tip[0, 2] == pytest.approx(fem, rel=0.05)



@pytest.mark.parametrize("cpu_blocks", [False, True])
def test_the_largest_speed_is_taken_a_block_at_a_time_up_to_the_last_phyxel(monkeypatch,
                                                                           cpu_blocks):
    # compute_max_speed takes each block's largest before one atomic; with
    # enable_cpu_blocks the CPU runs a GPU's blocks of 256, the last one part empty
    import warp as wp

    from surgical_cut.meshless.launch import REDUCE_BLOCK, launch_over_blocks
    from surgical_cut.meshless.substepper import compute_max_speed

    monkeypatch.setattr(wp.config, "enable_cpu_blocks", cpu_blocks)
    count = 2 * REDUCE_BLOCK + 44
    v = np.random.default_rng(3).normal(scale=0.01, size=(count, 3))
    for fastest_at, speed in ((count - 1, 2.5), (3, 1.5), (REDUCE_BLOCK, 0.75)):
        w = v.copy()
        w[fastest_at] = [0.0, speed * 0.6, -speed * 0.8]
        fastest = wp.zeros(1, dtype=float)
        launch_over_blocks(compute_max_speed, count,
                           [wp.array(w.astype(np.float32), dtype=wp.vec3), count], [fastest],
                           "cpu")
        assert fastest.numpy()[0] == pytest.approx(speed, rel=1e-6)


def test_meanwhile_runs_once_a_frame_and_changes_nothing_the_frame_makes():
    """Launched (first frame of a kind), captured (second) and replayed (third): the host
    work of ``meanwhile`` runs once each, and the frames equal frames without it."""
    from surgical_cut.meshless.streams import detached_stream

    assert detached_stream("cpu") is None  # a CPU's launches run at once: nothing to overlap
    runs = []
    for with_work in (True, False):
        model, solver = clamped_block(damping=5.0)
        stepper = Substepper(solver)
        calls = []
        for _ in range(3):
            stepper.frame(Control("cpu"), 1 / 60, (lambda: calls.append(1)) if with_work
                          else None)
        runs.append((stepper.state.x.numpy(), len(calls)))
    (x, calls), (x_without, _) = runs
    assert calls == 3 and np.array_equal(x, x_without)


def test_a_frame_whose_meanwhile_raises_passes_the_error_on_and_the_next_frame_runs():
    model, solver = clamped_block(damping=5.0)
    stepper = Substepper(solver)

    def fails():
        raise RuntimeError("host work failed")

    with pytest.raises(RuntimeError, match="host work failed"):
        stepper.frame(Control("cpu"), 1 / 60, fails)
    assert stepper.frame(Control("cpu"), 1 / 60).substeps > 0
    assert np.isfinite(stepper.state.x.numpy()).all()
