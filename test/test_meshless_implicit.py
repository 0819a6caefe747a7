"""The implicit meshless solver (backward Euler, CG): its tangent stiffness and one step
against the numpy oracles, the invariants of the tangent, and how it behaves over many
frames: dissipation, stability at a frame-sized step, the static state, contact."""

import numpy as np
import pytest

from surgical_cut.meshless import Control, ImplicitSolver, Model, Substepper, sample_phyxels
from surgical_cut.meshless.implicit.solver import CONTACT_MARGIN_SPACINGS
from surgical_cut.reference import meshless as ref

from test_meshless_kernels import (LONELY, SPACING, block_scene, model_weights,
                                  with_lonely_phyxels)
from test_meshless_solver import clamped_block, total_energy


@pytest.fixture(scope="module")
def cloud():
    """A jittered block, its implicit solver and the oracle's view of its rows."""
    scene = block_scene()
    model = Model(sample_phyxels(scene, jitter=0.4, seed=3), scene.material, SPACING)
    rest = model.rest.numpy().astype(np.float64)
    rows = model.rows(model.neighbours.numpy())
    args = model_weights(model) + (model.elastic_volume.numpy().astype(np.float64),
                                   model.lam_stvk, model.mu, model.kv, model.ks)
    return model, ImplicitSolver(model, [0, 0, 0], 0.0), rest, rows, args


def strained(model, x):
    state = model.state()
    state.x.assign(x.astype(np.float32))
    return state


def test_tangent_at_rest_is_the_derivative_of_the_oracle_forces(cloud):
    model, solver, rest, rows, args = cloud
    p = np.random.default_rng(1).normal(size=rest.shape)
    eps = 1e-7
    # K p = -df/dx p, central differences of the oracle forces (float64)
    fd = -(ref.elastic_forces(rest, rest + eps * p, rows, *args)
           - ref.elastic_forces(rest, rest - eps * p, rows, *args)) / (2 * eps)
    oracle = ref.tangent_stiffness_action(rest, rest, rows, *args, p)
    np.testing.assert_allclose(oracle, fd, atol=1e-6 * np.abs(fd).max())
    kernel = solver.stiffness_action(p, model.state())
    np.testing.assert_allclose(kernel, oracle, atol=1e-5 * np.abs(oracle).max())


def test_tangent_matches_the_oracle_at_a_strained_state(cloud):
    model, solver, rest, rows, args = cloud
    rng = np.random.default_rng(2)
    x = rest + rng.normal(size=rest.shape) * 3e-4  # about 10 % strain: stresses of both signs
    p = rng.normal(size=rest.shape)
    oracle = ref.tangent_stiffness_action(rest, x, rows, *args, p)
    kernel = solver.stiffness_action(p, strained(model, x))
    np.testing.assert_allclose(kernel, oracle, atol=1e-4 * np.abs(oracle).max())


def test_tangent_of_rows_with_a_linear_fit_matches_the_oracle():
    # rows without a cell term: their stabilisation term
    model = with_lonely_phyxels()
    rest = model.rest.numpy().astype(np.float64)
    rows = model.rows(model.neighbours.numpy())
    args = model_weights(model) + (model.elastic_volume.numpy().astype(np.float64),
                                   model.lam_stvk, model.mu, model.kv, model.ks)
    rng = np.random.default_rng(7)
    x = rest + rng.normal(size=rest.shape) * 2e-4
    p = rng.normal(size=rest.shape)
    oracle = ref.tangent_stiffness_action(rest, x, rows, *args, p)
    solver = ImplicitSolver(model, [0, 0, 0], 0.0)
    kernel = solver.stiffness_action(p, strained(model, x))
    np.testing.assert_allclose(kernel, oracle, atol=1e-4 * np.abs(oracle).max())
    assert np.abs(oracle[-len(LONELY):]).max() > 1e-3 * np.abs(oracle).max()


def test_tangent_is_symmetric_semi_definite_and_blind_to_translation(cloud):
    model, solver, rest, rows, args = cloud
    rng = np.random.default_rng(3)
    state = strained(model, rest + rng.normal(size=rest.shape) * 3e-4)
    p, q = rng.normal(size=rest.shape), rng.normal(size=rest.shape)
    kp, kq = solver.stiffness_action(p, state), solver.stiffness_action(q, state)
    # q.Kp = p.Kq: K is the Hessian of an energy (Gauss-Newton keeps it one)
    assert (q * kp).sum() == pytest.approx((p * kq).sum(), rel=1e-4)
    # p.Kp >= 0 for any p: what CG needs (the full tangent is indefinite under compression)
    for _ in range(20):
        r = rng.normal(size=rest.shape)
        assert (r * solver.stiffness_action(r, state)).sum() > 0
    shift = solver.stiffness_action(np.tile([1.0, -2.0, 0.5], (model.count, 1)), state)
    assert np.abs(shift).max() < 1e-5 * np.abs(kp).max()


def test_one_step_matches_the_oracle_backward_euler_step():
    model, _ = clamped_block(damping=3.0)
    gravity = np.array([0.0, -2.0, -9.81])
    # CG run to convergence: the step itself must be the oracle's
    solver = ImplicitSolver(model, gravity, 3.0, tolerance=1e-7, max_iterations=1000)
    rest = model.rest.numpy().astype(np.float64)
    rng = np.random.default_rng(4)
    fixed = model.fixed.numpy() != 0
    x = rest + rng.normal(size=rest.shape) * 1e-4 * ~fixed[:, None]
    v = rng.normal(size=rest.shape) * 1e-2 * ~fixed[:, None]
    state, out = strained(model, x), model.state()
    state.v.assign(v.astype(np.float32))
    dt = 1 / 60
    solver.step(state, out, Control("cpu"), dt)

    rows = model.rows(model.neighbours.numpy())
    args = model_weights(model) + (model.elastic_volume.numpy().astype(np.float64),
                                   model.lam_stvk, model.mu, model.kv, model.ks)
    force = ref.elastic_forces(rest, x, rows, *args)
    basis = np.eye(3 * model.count)
    k = np.column_stack([ref.tangent_stiffness_action(rest, x, rows, *args,
                                                      e.reshape(-1, 3)).ravel()
                         for e in basis])
    x2, v2 = ref.implicit_step(x, v, model.mass.numpy().astype(np.float64), fixed, force, k,
                               gravity, 3.0, dt)
    # float32 forces are good to about 2e-3 of the largest (test_meshless_kernels)
    np.testing.assert_allclose(out.v.numpy(), v2, atol=3e-3 * np.abs(v2).max())
    np.testing.assert_allclose(out.x.numpy(), x2, atol=3e-3 * np.abs(v2).max() * dt)
    # at the default tolerance CG stops early, within a few percent of the step: this
    # white-noise state is all stiff modes, where the block-Jacobi norm stops about 2 % off
    solver = ImplicitSolver(model, gravity, 3.0)
    solver.step(state, out, Control("cpu"), dt)
    np.testing.assert_allclose(out.v.numpy(), v2, atol=3e-2 * np.abs(v2).max())


def test_backward_euler_never_adds_energy_without_damping_or_loads():
    def energies(**options):
        scene = block_scene(size=(0.016, 0.012, 0.012))
        model = Model(sample_phyxels(scene, jitter=0.2, seed=7), scene.material, SPACING)
        solver = ImplicitSolver(model, [0, 0, 0], 0.0, **options)
        state, spare = model.state(), model.state()
        rng = np.random.default_rng(0)
        state.v.assign((rng.normal(size=(model.count, 3)) * 0.02).astype(np.float32))
        out = [total_energy(solver, state)]
        a, b = state, spare
        for _ in range(120):
            solver.step(a, b, Control("cpu"), 1 / 60)
            a, b = b, a
            out.append(total_energy(solver, a))
        momentum = (model.mass.numpy()[:, None] * a.v.numpy()).sum(axis=0)
        start = (model.mass.numpy()[:, None] * state.v.numpy()).sum(axis=0)
        np.testing.assert_allclose(momentum, start, atol=1e-3 * np.abs(
            model.mass.numpy()[:, None] * state.v.numpy()).sum())
        return np.array(out)

    # numerical damping of what a frame-sized step does not resolve: the energy only falls
    exact = energies(tolerance=1e-7, floor=1e-9, max_iterations=2000)
    assert np.isfinite(exact).all()
    assert (np.diff(exact) <= 1e-6 * exact[0]).all()
    assert exact[-1] < 0.5 * exact[0]
    # at the default tolerance CG's error moves the energy too: by far less than a step
    # takes out while the fast modes go, about as much as it takes out of the slow ones left
    default = energies()
    assert (np.diff(default) <= 2e-5 * default[0]).all()
    assert default[-1] < 0.5 * default[0]


@pytest.mark.parametrize("nu", [0.45, 0.49])
def test_a_frame_sized_step_is_stable_where_the_explicit_one_needs_hundreds(nu):
    model, _ = clamped_block(damping=2.0, youngs_modulus=1e5, poisson_ratio=nu)
    solver = ImplicitSolver(model, [0.0, 0.0, -9.81], 2.0)
    stepper = Substepper(solver)
    for _ in range(120):
        stats = stepper.frame(Control("cpu"), 1 / 60)
        assert stats.substeps == 1 and stats.time_scale == 1.0 and stats.clamped == 0
    x = stepper.state.x.numpy()
    assert np.isfinite(x).all() and np.abs(x - model.rest.numpy()).max() < 1e-3
    assert stats.max_speed < 1e-3  # [m/s] settled: the sag of a stiff block is static


def test_static_sag_equals_the_explicit_solvers():
    def settled(solver_class):
        model, _ = clamped_block(damping=30.0)
        solver = solver_class(model, [0.0, 0.0, -9.81], 30.0)
        stepper = Substepper(solver)
        stepper.settle(Control("cpu"), 1 / 60, 1e-5, 5.0)
        return stepper.state.x.numpy() - model.rest.numpy()

    from surgical_cut.meshless import Solver

    implicit, explicit = settled(ImplicitSolver), settled(Solver)
    sag = np.abs(explicit[:, 2]).max()
    assert sag > 5e-5
    # the same equilibrium f(x) + M g = 0: within the settling tolerance of both (CG's floor
    # leaves the implicit sag within about 1 % of the static one)
    np.testing.assert_allclose(implicit, explicit, atol=0.015 * sag)


def test_contact_holds_the_pressed_phyxels_on_the_tool_and_feels_their_force():
    model, _ = clamped_block(damping=10.0, gravity=(0.0, 0.0, 0.0))
    solver = ImplicitSolver(model, [0.0, 0.0, 0.0], 10.0)
    stepper = Substepper(solver)
    control = Control("cpu")
    top = model.rest.numpy()[:, 2].max()
    axis_z = top + 0.001  # a blade along y pressed 1 mm into the top row of phyxels
    blade = np.array([[0.0, -0.006, axis_z], [0.0, 0.006, axis_z], [0.0, 0.0, axis_z]])
    forces = []
    for _ in range(30):
        control.set_tool(blade, blade, 0.002)
        stats = stepper.frame(control, 1 / 60)
        forces.append(stats.force[2])
    assert stats.contacts > 0 and stats.force[2] > 0  # the tissue pushes the tool up
    assert abs(stats.force[2]) > 10 * np.abs(stats.force[:2]).max()
    # held, the pressed phyxels push with a steady force (not the on-off of a phyxel that
    # the step lets back in and the projection pushes out)
    assert np.ptp(forces[-10:]) < 0.05 * forces[-1]
    x = stepper.state.x.numpy()
    t = np.clip(x[:, 1], -0.006, 0.006)
    dist = np.linalg.norm(x - np.column_stack([np.zeros_like(t), t, np.full_like(t, axis_z)]),
                          axis=1)
    assert (dist >= 0.002 - 1e-6).all()  # nobody inside the capsule
    pressing = stepper.state.pressing.numpy() == 1
    assert pressing.any() and (dist[pressing] < 0.002 + 1e-6).all()  # held on its surface
    # drawn back beyond the margin, the tool lets go: no contact, no force, nobody held
    lift = CONTACT_MARGIN_SPACINGS * model.spacing + 0.003
    control.set_tool(blade + [0, 0, lift], blade + [0, 0, lift], 0.002)
    for _ in range(5):
        stats = stepper.frame(control, 1 / 60)
    assert stats.contacts == 0 and not stats.force.any()
    assert not stepper.state.pressing.numpy().any()


def test_a_slender_beam_settles_without_swaying():
    from surgical_cut import load_scene
    from surgical_cut.cut_surface import NodeCoupling
    from surgical_cut.reference.cantilever import Cantilever

    # slow bending is what a CG solve cut short leaves behind: capped at 100 iterations, CG
    # leaves this tip swinging about its 2 mm sag by over half of it
    beam = Cantilever()
    spacing = beam.height / 5
    scene = load_scene(beam.scene(spacing, damping=175.0))
    model = Model(sample_phyxels(scene), scene.material, spacing)
    solver = ImplicitSolver(model, scene.gravity, 175.0)
    stepper = Substepper(solver)
    probe = NodeCoupling(model, beam.tip[None])
    tips = []
    for _ in range(40):
        stepper.frame(Control("cpu"), 0.01)
        tips.append(-float(probe.displacements(solver, stepper.state)[0].numpy()[0, 2]))
    assert np.ptp(tips[-15:]) < 0.01 * tips[-1]
    assert tips[-1] == pytest.approx(2.04e-3, rel=0.02)  # the explicit solver's settled tip


def test_the_coarse_space_takes_fewer_iterations_to_a_sag_at_least_as_accurate():
    """A clamped 480-phyxel block sagging from rest under gravity for 40 frames: CG with the
    two-level preconditioner takes fewer iterations than with Jacobi alone, and ends as near
    the state that tightly converged solves reach: both within 1 % of the sag, and which of
    the two is nearer is round-off (the order of a sum in the stiffness product decides
    it), so the two-level error may be up to twice Jacobi's."""
    def sag(**options):
        model, _ = clamped_block(spacing=0.002, damping=30.0)
        solver = ImplicitSolver(model, [0.0, 0.0, -9.81], 30.0, **options)
        stepper = Substepper(solver)
        iterations = sum(stepper.frame(Control("cpu"), 1 / 60).iterations for _ in range(40))
        return stepper.state.x.numpy()[:, 2] - model.rest.numpy()[:, 2], iterations, solver

    exact, _, _ = sag(tolerance=1e-6, floor=1e-6)
    jacobi, jacobi_iterations, alone = sag(coarse=False)
    two_level, iterations, solver = sag()
    assert alone.coarse_size == 0 and solver.coarse_size >= 3 * 8
    assert iterations < jacobi_iterations
    sag_depth = np.abs(exact).max()
    assert sag_depth > 1e-4
    assert np.abs(jacobi - exact).max() < 0.01 * sag_depth
    assert np.abs(two_level - exact).max() < min(0.01 * sag_depth,
                                                 2.0 * np.abs(jacobi - exact).max())


def test_a_body_of_more_aggregates_than_the_coarse_limit_takes_cubes_of_5_then_jacobi(
        monkeypatch):
    """Aggregates are cubes of 3 spacings, or of 5 where those would be more than
    ``COARSE_MAX``, never larger: a body that needs more runs Jacobi alone, as one with too
    few does."""
    from surgical_cut.meshless.implicit import coarse

    model, _ = clamped_block(spacing=0.002, size=(0.06, 0.04, 0.02))
    rest, fixed = model.rest.numpy().astype(np.float64), model.fixed.numpy() != 0
    count = {side: len(coarse.coarse_aggregates(rest, fixed, model.spacing, side)[1]) - 1
             for side in (3, 5)}
    assert coarse.COARSE_MIN <= count[5] < count[3] <= coarse.COARSE_MAX["cpu"]

    def solver():
        return ImplicitSolver(model, [0.0, 0.0, -9.81], 30.0)

    assert (solver().coarse_side, solver().coarse_size) == (3, 3 * count[3])
    monkeypatch.setitem(coarse.COARSE_MAX, "cpu", count[3] - 1)
    assert (solver().coarse_side, solver().coarse_size) == (5, 3 * count[5])
    monkeypatch.setitem(coarse.COARSE_MAX, "cpu", count[5] - 1)
    assert solver().coarse_size == 0


@pytest.mark.parametrize("cpu_blocks", [False, True])
def test_the_coarse_operator_probed_a_colour_at_a_time_is_p_t_a_p(monkeypatch, cpu_blocks):
    """A product with A per colour of aggregates and axis gives every column of
    A_c = P^T A P at once: the same operator as a product per column. The bar is long
    enough for aggregates 7 cubes apart to share a colour. The coarse solve A_c^-1 P^T r
    sums by blocks, run here as a GPU's too (``enable_cpu_blocks``)."""
    import warp as wp

    monkeypatch.setattr(wp.config, "enable_cpu_blocks", cpu_blocks)
    model, _ = clamped_block(spacing=0.002, size=(0.06, 0.008, 0.008))
    solver = ImplicitSolver(model, [0.0, 0.0, -9.81], 30.0)
    colours = solver.aggregate_colours
    assert len(np.unique(colours)) < len(colours)
    solver.linearise(model.state(), 1.0 / 60.0)
    solver.probe_coarse()
    aggregate = solver.aggregates
    product = np.zeros((model.count, 3, solver.coarse_size))
    for col in range(solver.coarse_size):
        column = np.zeros((model.count, 3), np.float32)
        column[aggregate == col // 3, col % 3] = 1.0
        out, _ = solver.apply_matrix(wp.array(column, dtype=wp.vec3))
        product[:, :, col] = out.numpy()
    coarse = np.zeros((solver.coarse_size, solver.coarse_size))
    for a in range(solver.coarse_size // 3):
        coarse[3 * a:3 * a + 3] = product[aggregate == a].sum(axis=0)
    coarse = 0.5 * (coarse + coarse.T)
    inverse = solver.coarse_inverse
    assert inverse.shape[1] % 4 == 0 and not inverse[:, solver.coarse_size:].any()
    np.testing.assert_allclose(inverse[:, :solver.coarse_size] @ coarse,
                               np.eye(solver.coarse_size), atol=1e-4)
    r = np.random.default_rng(5).normal(size=(model.count, 3))
    restricted = np.stack([r[aggregate == a].sum(axis=0)
                           for a in range(solver.coarse_size // 3)]).ravel()
    coarse_r, coarse_z = solver.coarse_solve(wp.array(r.astype(np.float32), dtype=wp.vec3))
    np.testing.assert_allclose(coarse_r[:solver.coarse_size], restricted,
                               rtol=1e-5, atol=1e-5)
    assert not coarse_r[solver.coarse_size:].any()  # the fours' padding
    np.testing.assert_allclose(coarse_z, np.linalg.solve(coarse, restricted),
                               rtol=1e-3, atol=1e-3 * np.abs(coarse_z).max())


@pytest.mark.parametrize("body", ["jittered", "clamped"])
def test_the_block_jacobi_preconditioner_inverts_the_diagonal_blocks_of_a(cloud, body):
    """The preconditioner is the inverse of A's exact 3 x 3 diagonal blocks with damping, A
    probed column by column through the solver's own product: the jittered block strained
    (stretched along x, squeezed along y and sheared: stresses of both signs, so S+ drops
    some), the clamped one at rest; identity on fixed phyxels (the clamped block's ends).
    (Where the body is also curved, the blocks leave out the cell term's share of the
    curvature, ``compute_cell_block``: an affine strain of the clamped block is curved at
    its clamps, whose phyxels its fits see on the clamp faces.)"""
    import warp as wp

    model = cloud[0] if body == "jittered" else clamped_block(spacing=0.004)[0]
    rest = model.rest.numpy().astype(np.float64)
    solver = ImplicitSolver(model, [0.0, 0.0, -9.81], 3.0)
    stretch = np.array([[1.06, 0.02, 0.0], [0.01, 0.95, 0.03], [0.0, -0.02, 1.0]])
    state = strained(model, rest @ stretch.T if body == "jittered" else rest)
    solver.step(state, model.state(), Control("cpu"), 1.0 / 60.0)
    blocks = np.zeros((model.count, 3, 3))
    for axis in range(3):
        for j in range(model.count):
            e = np.zeros((model.count, 3), np.float32)
            e[j, axis] = 1.0
            blocks[j, :, axis] = solver.matrix_action(wp.array(e, dtype=wp.vec3))[j]
    inverse = solver.block_inverse.astype(np.float64)
    fixed = model.fixed.numpy() != 0
    assert fixed.any() == (body == "clamped")
    np.testing.assert_array_equal(inverse[fixed], np.broadcast_to(np.eye(3), (fixed.sum(), 3, 3)))
    free = inverse[~fixed] @ blocks[~fixed]
    np.testing.assert_allclose(free, np.broadcast_to(np.eye(3), free.shape), atol=1e-4)
    # not a multiple of the identity: the stiffness couples the axes
    assert (np.abs(blocks[~fixed, 0, 1]) > 1e-2 * blocks[~fixed, 0, 0]).mean() > 0.5


@pytest.mark.parametrize("cpu_blocks", [False, True])
def test_the_matrix_product_sums_x_dot_ax_over_every_phyxel_by_blocks(cloud, monkeypatch,
                                                                      cpu_blocks):
    # the dot products of CG are by-products of the kernels that make a vector, summed a
    # block at a time; the blocks of 256 threads of a GPU also run on the CPU with
    # enable_cpu_blocks, where the last block is part empty (the cloud's count is not a
    # multiple of 256)
    import warp as wp

    from surgical_cut.meshless.launch import REDUCE_BLOCK

    model, solver, rest, *_ = cloud
    assert model.count % REDUCE_BLOCK
    monkeypatch.setattr(wp.config, "enable_cpu_blocks", cpu_blocks)
    solver.linearise(model.state(), 1.0 / 60.0)
    x = wp.array(np.random.default_rng(4).normal(size=rest.shape).astype(np.float32),
                 dtype=wp.vec3)
    ax, dot = solver.apply_matrix(x)
    expected = np.sum(x.numpy().astype(np.float64) * ax.numpy().astype(np.float64))
    assert dot == pytest.approx(expected, rel=1e-6)


@pytest.mark.parametrize("cpu_blocks", [False, True])
@pytest.mark.parametrize("lanes", [2, 3, 4])
def test_the_matrix_product_in_lanes_is_the_one_thread_product(cloud, monkeypatch, lanes,
                                                               cpu_blocks):
    """A x gathered by several threads a phyxel (``lanes``, as on a GPU) sums to the
    one-thread product, x.A x too (its blocks of a GPU also run on the CPU with
    ``enable_cpu_blocks``), and a step is the same step (the sums' order differs: float32
    round-off apart). The cloud's rows are of uneven length, so some lanes of a row have one
    slot fewer than others."""
    import warp as wp

    monkeypatch.setattr(wp.config, "enable_cpu_blocks", cpu_blocks)
    model, one, rest, *_ = cloud
    assert len(np.unique(model.rev_degree.numpy() % lanes)) > 1
    several = ImplicitSolver(model, [0, 0, 0], 0.0, lanes=lanes)
    x = wp.array(np.random.default_rng(6).normal(size=rest.shape).astype(np.float32),
                 dtype=wp.vec3)
    products, dots = [], []
    for solver in (one, several):
        solver.linearise(model.state(), 1.0 / 60.0)
        product, dot = solver.apply_matrix(x)
        products.append(product.numpy())
        dots.append(dot)
    np.testing.assert_allclose(products[1], products[0], rtol=0,
                               atol=1e-5 * np.abs(products[0]).max())
    assert dots[1] == pytest.approx(dots[0], rel=1e-5)

    # CG run to convergence: stopped at the default tolerance, the two would stop at
    # different iterations. Converged, each is float32 round-off from a float64 solve of
    # this stiff cloud (A's condition 4e4): 6e-5 of the largest, in opposite directions
    state = strained(model, rest + np.random.default_rng(7).normal(size=rest.shape) * 1e-4)
    outs = [model.state(), model.state()]
    for k, out in enumerate(outs):
        solver = ImplicitSolver(model, [0, 0, 0], 0.0, tolerance=1e-6, lanes=[1, lanes][k])
        solver.step(state, out, Control("cpu"), 1.0 / 60.0)
    np.testing.assert_allclose(outs[1].v.numpy(), outs[0].v.numpy(), rtol=0,
                               atol=2e-4 * np.abs(outs[0].v.numpy()).max())


def test_lanes_must_be_at_least_one(cloud):
    with pytest.raises(ValueError, match="lanes"):
        ImplicitSolver(cloud[0], [0, 0, 0], 0.0, lanes=0)


def test_phyxels_fixed_after_the_coarse_space_was_made_stay_out_of_cg():
    """A piece parked after the aggregates were made (its phyxels fixed): the coarse
    correction must not reach them, where A's identity rows would make it unsymmetric (and
    make CG on a clamped block with its middle slice fixed take several times Jacobi's
    iterations): CG takes no more than Jacobi's."""
    def iterations(coarse):
        model, _ = clamped_block(spacing=0.002, damping=30.0)
        solver = ImplicitSolver(model, [0.0, 0.0, -9.81], 30.0, coarse=coarse)
        stepper = Substepper(solver, use_graphs=False)
        for _ in range(3):
            stepper.frame(Control("cpu"), 1 / 60)
        fixed = model.fixed.numpy().copy()
        x = model.rest.numpy()[:, 0]
        parked = (np.abs(x - np.median(x)) < 0.0015) & (fixed == 0)
        fixed[parked] = 1
        model.fixed.assign(fixed)
        count = sum(stepper.frame(Control("cpu"), 1 / 60).iterations for _ in range(5))
        assert parked.sum() > 0 and not np.abs(solver.velocity_change[parked]).any()
        return count, solver.coarse_size

    (two_level, size), (jacobi, _) = iterations(True), iterations(False)
    assert size > 0
    assert two_level <= jacobi


def test_a_new_step_length_after_an_aggregate_was_parked_whole_probes_without_it():
    """A step of a new length probes A_c again; an aggregate whose phyxels were all fixed
    since (a piece parked) then has rows and columns of 0, which must not make A_c
    singular: the solve goes on with the other aggregates."""
    model, _ = clamped_block(spacing=0.002, damping=30.0)
    solver = ImplicitSolver(model, [0.0, 0.0, -9.81], 30.0)
    stepper = Substepper(solver, use_graphs=False)
    stepper.frame(Control("cpu"), 1 / 60)
    aggregate = solver.aggregates
    fixed = model.fixed.numpy().copy()
    fixed[aggregate == aggregate.max()] = 1
    model.fixed.assign(fixed)
    stats = stepper.frame(Control("cpu"), 1 / 120)  # a new step length: probed again
    assert solver.coarse_step == 1 / 120 and stats.iterations > 0
    assert np.isfinite(solver.coarse_inverse).all()
    assert np.isfinite(stepper.state.x.numpy()).all()
