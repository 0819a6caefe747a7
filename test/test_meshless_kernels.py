"""Meshless kernels against their numpy oracles (reference/meshless.py), and the MLS patch
test: linear and quadratic fields, rigid rotations."""

import dataclasses

import numpy as np
import pytest
import warp as wp

from surgical_cut import load_scene
from surgical_cut.cut_surface import NODE_POINTS, NodeCoupling
from surgical_cut.meshless import Control, Model, Solver, sample_phyxels
from surgical_cut.meshless.mls import (SUPPORT_MAX_SPACINGS, SUPPORT_POINTS, SUPPORT_SCALE,
                                       find_neighbourhoods)
from surgical_cut.meshless.sampling import PhyxelSamples, clamp_anchors
from surgical_cut.reference import meshless as ref

SPACING = 0.004


def block_scene(size=(0.02, 0.016, 0.012), spacing=SPACING, **material):
    mat = {"youngs_modulus": 1.0e4, "poisson_ratio": 0.45, "density": 1000.0, "damping": 0.0}
    mat.update(material)
    return load_scene({
        "tissue": {"shape": {"type": "box", "size": list(size)}},
        "material": mat,
        "resolution": {"phyxel_spacing": spacing, "grid_cell": spacing},
        "gravity": [0.0, 0.0, 0.0],
        "tool": {"blade": {"start": [0, 0, 0], "end": [0, 0, 0.01]}, "shaft_radius": 0.001},
    })


@pytest.fixture(scope="module")
def cloud():
    """A jittered block: a model with irregular neighbourhoods, and its CSR rows on the host."""
    scene = block_scene()
    model = Model(sample_phyxels(scene, jitter=0.4, seed=3), scene.material, SPACING)
    rest = model.rest.numpy().astype(np.float64)
    return model, rest, model.rows(model.neighbours.numpy())


def host_rows(values, model):
    """Rows of a per-edge-slot array of the model (or of a coupling's CSR pairs)."""
    if isinstance(model, NodeCoupling):
        off = model.offsets.numpy()
        return [values[off[i]:off[i + 1]] for i in range(model.count)]
    return model.rows(values)


def model_weights(model):
    """The rows' d, hd, ho and c of ``model`` on the host (float64), the oracles' order."""
    return tuple(host_rows(getattr(model, name).numpy().astype(np.float64), model)
                 for name in ("d", "hd", "ho", "c"))


def test_support_radii_and_neighbours_match_brute_force(cloud):
    model, rest, rows = cloud
    r_max = SUPPORT_MAX_SPACINGS * SPACING / SUPPORT_SCALE
    radii = ref.support_radii(rest, rest, SUPPORT_POINTS, r_max, SUPPORT_SCALE, True)
    np.testing.assert_allclose(model.radii.numpy(), radii, rtol=1e-6)  # float32 round-off
    expected = ref.neighbour_rows(rest, rest, model.radii.numpy().astype(np.float64), True)
    assert [sorted(r.tolist()) for r in rows] == [r.tolist() for r in expected]
    # reverse rows: each phyxel's list holds exactly the slots of the rows that name it
    rev_base, rev_deg = model.rev_base.numpy(), model.rev_degree.numpy()
    rev = model.rev_edge.numpy()
    slots = np.arange(model.edge_slots)
    owner = np.full(model.edge_slots, -1)
    for i, r in enumerate(model.rows(slots)):
        owner[r] = i
    for j in range(model.count):
        mine = rev[rev_base[j] + model.edge_stride * np.arange(rev_deg[j])]
        assert (model.neighbours.numpy()[mine] == j).all()
        assert sorted(owner[mine].tolist()) == sorted(
            i for i, r in enumerate(rows) if j in r)


def test_every_phyxel_has_enough_spread_neighbours(cloud):
    model, _, _ = cloud
    assert model.neighbour_counts.min() >= SUPPORT_POINTS - 1
    assert model.regularised == 0 and model.few_neighbours == 0


def test_gradient_weights_match_the_least_squares_oracle(cloud):
    model, rest, rows = cloud
    rng = np.random.default_rng(0)
    weights = rng.uniform(0.2, 1.0, model.edge_slots)  # as after occlusion
    model.pair_weights.assign(weights.astype(np.float32))
    model.update_mls()
    try:
        fit = ref.mls_vectors(rest, model.radii.numpy().astype(np.float64), rows,
                              model.volume.numpy().astype(np.float64), host_rows(weights, model))
        c_ref = ref.stabilisation_weights(rest, model.radii.numpy().astype(np.float64), rows,
                                          fit.basis, host_rows(weights, model))
        for name, want_rows in (("d", fit.d), ("hd", fit.hd), ("ho", fit.ho)):
            for got, want in zip(host_rows(getattr(model, name).numpy(), model), want_rows):
                np.testing.assert_allclose(got, want, rtol=2e-3, atol=2e-3 * np.abs(want).max())
        for got, want in zip(host_rows(model.c.numpy(), model), c_ref):
            np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-5 * want.max())
        assert model.linear_fallback == int((fit.basis == 1).sum())
    finally:
        model.pair_weights.fill_(1.0)
        model.update_mls()


def test_quadratic_fields_have_exact_gradients(cloud):
    # u = G x + x^T H x per component: grad u = G + (H + H^T) x, exact for the quadratic fit
    model, rest, rows = cloud
    rng = np.random.default_rng(1)
    g = rng.normal(size=(3, 3)) * 0.01
    h = rng.normal(size=(3, 3, 3)) * 0.5
    u = rest @ g.T + np.einsum("aij,ni,nj->na", h, rest, rest)
    solver = Solver(model, [0, 0, 0], 0.0)
    state = model.state()
    state.x.assign((rest + u).astype(np.float32))
    grad = solver.gradients(state).numpy()
    want = g[None] + np.einsum("aij,nj->nai", h + h.transpose(0, 2, 1), rest)
    # float32 positions: u is resolved to ~1e-9 m over neighbour offsets of ~4e-3 m
    np.testing.assert_allclose(grad, want, atol=5e-5)


def test_quadratic_fields_have_exact_scaled_second_derivatives(cloud):
    # u = G x + x^T H x per component: d2u/dx_b dx_c = H + H^T, times the cell's radius of
    # gyration vol^(1/3) / sqrt(12) in G_d = sum_j (u_j - u_i) hd_ij^T and G_o
    model, rest, rows = cloud
    rng = np.random.default_rng(1)
    h = rng.normal(size=(3, 3, 3)) * 0.5
    u = rest @ (rng.normal(size=(3, 3)) * 0.01).T + np.einsum("aij,ni,nj->na", h, rest, rest)
    second = h + h.transpose(0, 2, 1)
    gyration = np.cbrt(model.volume.numpy()[0]) / np.sqrt(12.0)
    want_d = gyration * np.stack([second[:, 0, 0], second[:, 1, 1], second[:, 2, 2]], axis=1)
    want_o = gyration * np.stack([second[:, 0, 1], second[:, 1, 2], second[:, 2, 0]], axis=1)
    _, hd, ho, _ = model_weights(model)
    for i, row in enumerate(rows):
        du = u[row] - u[i]
        np.testing.assert_allclose(du.T @ hd[i], want_d, atol=1e-4 * np.abs(want_d).max())
        np.testing.assert_allclose(du.T @ ho[i], want_o, atol=1e-4 * np.abs(want_o).max())


def one_end_clamped(anchored: bool):
    """A 6 x 4 x 4 block clamped on its low-x layer, its clamped phyxels anchored on the clamp
    face (as ``sample_phyxels`` does) or at their centres; and the face's x [m]."""
    scene = block_scene(size=(0.024, 0.016, 0.016))
    samples = sample_phyxels(scene)
    x = samples.positions[:, 0]
    fixed = x < x.min() + 1e-9
    anchors = clamp_anchors(samples.positions, fixed, 0) if anchored else samples.positions
    samples = dataclasses.replace(samples, fixed=fixed, anchors=anchors)
    return Model(samples, scene.material, SPACING), x.min() + SPACING / 2


def test_clamped_phyxels_enter_their_neighbours_fits_on_the_clamp_face():
    """Beside a clamp the displacement has a kink: zero on the clamped phyxels, the body's own
    field in front of the clamp's face. The fits of the free phyxels see the clamped ones on
    that face, where their zeros are boundary values of the body's smooth field: a quadratic
    field that vanishes on the face has exact gradients in every free row, the first layer
    included. Taken at their centres, half a spacing behind the face, the zeros smear the
    kink over the first free layers: the first layer's gradient is off by over a fifth of
    the field's largest (the clamp's softness that made the cantilever too soft,
    docs/accuracy_mls.md)."""
    coeffs = np.array([[0.02, 0.4, -0.3], [-0.01, 0.2, 0.5], [0.03, -0.6, 0.1]])

    def errors(anchored):
        model, face = one_end_clamped(anchored)
        rest = model.rest.numpy().astype(np.float64)
        fixed = model.fixed.numpy() != 0
        if anchored:
            anchors = model.anchors.numpy()
            np.testing.assert_allclose(anchors[fixed, 0], face, atol=1e-9)
            np.testing.assert_array_equal(anchors[~fixed], model.rest.numpy()[~fixed])
        # u_a = (x - face) (c_a + e_a y + f_a z): zero on the face, quadratic in front of it
        lever = np.column_stack([np.ones(len(rest)), rest[:, 1], rest[:, 2]]) @ coeffs.T
        u = (rest[:, :1] - face) * lever * ~fixed[:, None]
        want = np.zeros((len(rest), 3, 3))
        want[:, :, 0] = lever
        want[:, :, 1:] = (rest[:, 0] - face)[:, None, None] * coeffs[None, :, 1:]
        solver = Solver(model, [0, 0, 0], 0.0)
        state = model.state()
        state.x.assign((rest + u).astype(np.float32))
        err = np.abs(solver.gradients(state).numpy() - want).max(axis=(1, 2))
        first = ~fixed & (rest[:, 0] < face + SPACING)
        scale = np.abs(want[~fixed]).max()
        return err[~fixed].max() / scale, err[first].max() / scale

    anywhere, _ = errors(anchored=True)
    assert anywhere < 1e-3
    _, first_layer = errors(anchored=False)
    assert first_layer > 0.2


def test_the_cell_term_gives_a_bent_block_the_energy_that_nodal_quadrature_misses():
    """Pure bending, u = (-k x z, nu k y z, k/2 (x^2 + nu (z^2 - y^2))): a strain linear in z,
    sigma_xx = -E k z alone, an energy of E k^2 I L / 2. The fit's gradients are exact for it,
    so a one-point (nodal) quadrature counts E k^2 z_i^2 / 2 at each phyxel: (1 - 1/n^2) of
    the energy with n phyxels across the height (8/9 here); the cell term holds the rest.
    (These uncut rows of quadratic fits have no stabilisation term, which would add about
    0.55 / n^2 of the energy: the fit's misses of a quadratic field.)"""
    size = np.array([0.024, 0.016, 0.012])
    scene = block_scene(size=tuple(size))
    model = Model(sample_phyxels(scene), scene.material, SPACING)
    assert model.linear_fallback == 0 and model.regularised == 0  # a cell term in every row
    assert not model.c.numpy().any()  # and no stabilisation
    rest = model.rest.numpy().astype(np.float64)
    nu, youngs, k = 0.45, 1.0e4, 0.05  # [-], [Pa], [1/m]: strains below 3e-4
    x, y, z = rest.T
    u = np.column_stack([-k * x * z, nu * k * y * z, 0.5 * k * (x ** 2 + nu * (z ** 2 - y ** 2))])
    exact = 0.5 * youngs * k ** 2 * size[1] * size[2] ** 3 / 12 * size[0]
    rows = model.rows(model.neighbours.numpy())
    d, hd, ho, c = model_weights(model)
    material = (model.volume.numpy().astype(np.float64), model.lam_stvk, model.mu, model.kv)

    def energy(second=True):
        h = (hd, ho) if second else ([np.zeros_like(w) for w in hd],) * 2
        return ref.strain_energy(rest, rest + u, rows, d, *h, c, *material, model.ks)

    assert energy() == pytest.approx(exact, rel=3e-3)
    assert energy(second=False) == pytest.approx((1 - 1 / 3 ** 2) * exact, rel=3e-3)
    solver = Solver(model, [0, 0, 0], 0.0)
    state = model.state()
    state.x.assign((rest + u).astype(np.float32))
    assert solver.energy(state)["elastic"] == pytest.approx(energy(), rel=3e-3)


#: Phyxels far off the block of ``with_lonely_phyxels``, too few for a quadratic fit [m].
LONELY = np.array([[0.05, 0.0, 0.0], [0.051, 0.0, 0.0], [0.05, 0.0015, 0.0],
                   [0.05, 0.0, 0.001], [0.0515, 0.001, 0.001]])


def with_lonely_phyxels():
    """The block of ``block_scene`` and the ``LONELY`` phyxels: rows with linear fits."""
    scene = block_scene()
    samples = sample_phyxels(scene)
    pos = np.vstack([samples.positions, LONELY])
    vol = np.concatenate([samples.volume, np.full(len(LONELY), samples.volume[0])])
    model = Model(PhyxelSamples(pos, vol, vol * 1000.0, np.zeros(len(pos), bool), pos),
                  scene.material, SPACING)
    assert model.linear_fallback + model.regularised >= len(LONELY)
    return model


def test_rows_with_a_linear_fit_have_no_cell_term_and_match_the_oracle():
    """Phyxels with too few neighbours for the quadratic fit (a block and a few lonely ones)
    have no second derivatives, no cell term: the stabilisation energy resists their
    zero-energy modes instead (and only theirs). Their forces are the oracle's, and minus
    its energy's gradient."""
    model = with_lonely_phyxels()
    lonely = LONELY
    rest = model.rest.numpy().astype(np.float64)
    rows = model.rows(model.neighbours.numpy())
    weights = model_weights(model)
    curved = np.array([np.abs(h).sum() > 0 for h in weights[1]])
    assert (~curved).sum() == model.linear_fallback + model.regularised
    stabilised = np.array([np.abs(ci).sum() > 0 for ci in weights[3]])
    np.testing.assert_array_equal(stabilised, ~curved)
    args = (model.volume.numpy().astype(np.float64), model.lam_stvk, model.mu, model.kv,
            model.ks)
    rng = np.random.default_rng(6)
    x = rest + rng.normal(size=rest.shape) * 2e-4
    force = ref.elastic_forces(rest, x, rows, *weights, *args)
    _assert_minus_the_energy_gradient(force, rest, x, rows, weights, args, rng)
    solver = Solver(model, [0, 0, 0], 0.0)
    state, out = model.state(), model.state()
    state.x.assign(x.astype(np.float32))
    solver.step(state, out, Control("cpu"), 1e-6)
    got = out.v.numpy().astype(np.float64) * model.mass.numpy()[:, None] / 1e-6
    np.testing.assert_allclose(got, force, atol=2e-3 * np.abs(force).max())
    # the lonely phyxels' forces come from their rows of linear fits
    assert np.abs(force[-len(lonely):]).max() > 1e-3 * np.abs(force).max()


def test_patch_linear_field_gives_constant_strain_and_no_interior_force():
    scene = block_scene()
    model = Model(sample_phyxels(scene, jitter=0.3, seed=5), scene.material, SPACING)
    rest = model.rest.numpy().astype(np.float64)
    g = np.array([[0.01, 0.002, -0.003], [0.0, -0.004, 0.001], [0.002, 0.0, 0.006]])
    state = model.state()
    state.x.assign((rest + rest @ g.T + [1e-4, 0, 0]).astype(np.float32))
    solver = Solver(model, [0, 0, 0], 0.0)
    grad = solver.gradients(state).numpy()
    np.testing.assert_allclose(grad, np.broadcast_to(g, grad.shape), atol=2e-5)
    f = np.eye(3) + g
    strain = 0.5 * (f.T @ f - np.eye(3))  # eq. 1, Green-Saint-Venant
    e = 0.5 * (np.eye(3) + grad).transpose(0, 2, 1) @ (np.eye(3) + grad) - 0.5 * np.eye(3)
    np.testing.assert_allclose(e, np.broadcast_to(strain, e.shape), atol=2e-5)


def test_rigid_rotation_has_no_strain_energy_and_no_force(cloud):
    model, rest, _ = cloud
    angle = 0.7
    rot = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0],
                    [0, 0, 1.0]])
    axis = np.array([1.0, 2.0, 2.0]) / 3.0  # and a second rotation about a skew axis
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rot = rot @ (np.eye(3) + np.sin(1.1) * k + (1 - np.cos(1.1)) * k @ k)
    solver = Solver(model, [0, 0, 0], 0.0)
    state, out = model.state(), model.state()
    state.x.assign((rest @ rot.T + [0.01, -0.02, 0.003]).astype(np.float32))
    energy = solver.energy(state)
    scale = model.mu * float(model.volume.numpy().sum()) * 1e-2 ** 2  # 1 % strain
    assert energy["elastic"] < 1e-6 * scale
    solver.step(state, out, Control("cpu"), 1e-6)
    accel = out.v.numpy() / 1e-6
    # float32 positions of a rotated body are off by ~1e-9 m; through the gradient weights
    # that is a strain below 1e-4, so the force stays below what such a strain would make
    assert np.abs(accel).max() < model.mu * 1e-4 / (model.density * SPACING)


def _assert_minus_the_energy_gradient(force, rest, x, rows, weights, args, rng):
    """The oracle's forces at ``x`` are minus its energy's gradient: central differences of
    the oracle energy along a random direction."""
    delta = rng.normal(size=rest.shape)
    eps = 1e-7
    slope = (ref.strain_energy(rest, x + eps * delta, rows, *weights, *args)
             - ref.strain_energy(rest, x - eps * delta, rows, *weights, *args)) / (2 * eps)
    assert -(force * delta).sum() == pytest.approx(slope, rel=1e-5)


def test_forces_match_oracle_and_are_minus_the_energy_gradient(cloud):
    model, rest, rows = cloud
    radii = model.radii.numpy().astype(np.float64)
    fit = ref.mls_vectors(rest, radii, rows, model.volume.numpy().astype(np.float64))
    weights = (fit.d, fit.hd, fit.ho, ref.stabilisation_weights(rest, radii, rows, fit.basis))
    args = (model.volume.numpy().astype(np.float64), model.lam_stvk, model.mu, model.kv,
            model.ks)
    rng = np.random.default_rng(2)
    x = rest + rng.normal(size=rest.shape) * 3e-4  # about 10 % strain, well nonlinear
    force = ref.elastic_forces(rest, x, rows, *weights, *args)
    _assert_minus_the_energy_gradient(force, rest, x, rows, weights, args, rng)
    # momentum: internal forces sum to zero, and so do their torques (rotation invariance)
    np.testing.assert_allclose(force.sum(axis=0), 0.0, atol=1e-9 * np.abs(force).max())
    np.testing.assert_allclose(np.cross(x, force).sum(axis=0), 0.0,
                               atol=1e-9 * np.abs(force).max())
    # kernel: one substep from rest velocity, no gravity or damping -> v = dt f / m
    solver = Solver(model, [0, 0, 0], 0.0)
    state, out = model.state(), model.state()
    state.x.assign(x.astype(np.float32))
    dt = 1e-6
    solver.step(state, out, Control("cpu"), dt)
    got = out.v.numpy().astype(np.float64) * model.mass.numpy()[:, None] / dt
    np.testing.assert_allclose(got, force, atol=2e-3 * np.abs(force).max())
    energy = solver.energy(state)["elastic"]
    assert energy == pytest.approx(ref.strain_energy(rest, x, rows, *weights, *args),
                                   rel=2e-3)


def test_integration_matches_oracle_substep():
    scene = block_scene(damping=3.0)
    samples = sample_phyxels(scene)
    fixed = samples.fixed.copy()
    fixed[:5] = True
    samples = dataclasses.replace(samples, fixed=fixed)
    model = Model(samples, scene.material, SPACING)
    gravity = np.array([0.0, -2.0, -9.81])
    solver = Solver(model, gravity, 3.0)
    rng = np.random.default_rng(4)
    state, out = model.state(), model.state()
    rest = model.rest.numpy().astype(np.float64)
    x = rest + rng.normal(size=rest.shape) * 1e-4
    v = rng.normal(size=rest.shape) * 1e-2
    state.x.assign(x.astype(np.float32))
    state.v.assign(v.astype(np.float32))
    dt = 1e-4
    solver.step(state, out, Control("cpu"), dt)
    rows = model.rows(model.neighbours.numpy())
    force = ref.elastic_forces(rest, x, rows, *model_weights(model),
                               model.volume.numpy().astype(np.float64), model.lam_stvk,
                               model.mu, model.kv, model.ks)
    x2, v2 = ref.integrate(x, v, model.mass.numpy().astype(np.float64), fixed, force, gravity,
                           3.0, dt)
    np.testing.assert_allclose(out.v.numpy(), v2, atol=1e-5)
    np.testing.assert_allclose(out.x.numpy(), x2, atol=1e-8)


def test_node_displacements_match_oracle_and_reproduce_affine_fields(cloud):
    model, rest, rows = cloud
    rng = np.random.default_rng(6)
    lo, hi = rest.min(axis=0) - SPACING, rest.max(axis=0) + SPACING  # also just outside
    nodes = rng.uniform(lo, hi, (60, 3))
    coupling = NodeCoupling(model, nodes)
    r_max = SUPPORT_MAX_SPACINGS * SPACING / SUPPORT_SCALE
    radii = ref.support_radii(rest, nodes, NODE_POINTS, r_max, SUPPORT_SCALE, False)
    node_rows = ref.neighbour_rows(rest, nodes, radii, False)
    got_rows = host_rows(coupling.phyxels.numpy(), coupling)
    assert [sorted(r.tolist()) for r in got_rows] == [r.tolist() for r in node_rows]
    solver = Solver(model, [0, 0, 0], 0.0)
    state = model.state()
    x = rest + rng.normal(size=rest.shape) * 2e-4
    state.x.assign(x.astype(np.float32))
    u, g = coupling.displacements(solver, state)
    grads = solver.gradients(state).numpy().astype(np.float64)
    weights = host_rows(coupling.weights.numpy().astype(np.float64), coupling)
    want_u, want_g = ref.node_displacements(nodes, rest, x, grads, got_rows, weights)
    np.testing.assert_allclose(u.numpy(), want_u, atol=1e-7)
    np.testing.assert_allclose(g.numpy(), want_g, atol=1e-4)
    # an affine field moves every node exactly with it (eq. 5 with exact gradients)
    a = np.array([[0.02, -0.01, 0.0], [0.01, 0.0, 0.03], [0.0, 0.02, -0.01]])
    state.x.assign((rest + rest @ a.T + 1e-4).astype(np.float32))
    u, g = coupling.displacements(solver, state)
    np.testing.assert_allclose(u.numpy(), nodes @ a.T + 1e-4, atol=2e-7)
    np.testing.assert_allclose(g.numpy(), np.broadcast_to(a, (len(nodes), 3, 3)), atol=2e-5)


def test_neighbourhoods_of_no_queries_are_empty(cloud):
    model, _, _ = cloud
    empty = wp.zeros(0, dtype=wp.vec3, device="cpu")
    hood = find_neighbourhoods(model.grid, model.rest, empty, 4, 0.01, 1.5, False, "cpu")
    assert hood.offsets.numpy().tolist() == [0] and len(hood.counts) == 0


@pytest.mark.parametrize("stride", [1, 4, 32])
def test_sliced_rows_interleave_chunks_without_overlap(stride):
    from surgical_cut.meshless.model import sliced_rows

    counts = np.random.default_rng(stride).integers(0, 9, 37)
    base, total = sliced_rows(counts, stride)
    slots = np.concatenate([base[i] + stride * np.arange(c) for i, c in enumerate(counts)])
    assert len(np.unique(slots)) == counts.sum() and slots.max() < total
    if stride == 1:  # plain CSR
        np.testing.assert_array_equal(base, np.concatenate([[0], np.cumsum(counts)[:-1]]))


def test_gpu_row_layout_gives_the_same_substep_bit_for_bit():
    # the interleaved rows CUDA uses, run on the CPU: same sums in the same order
    scene = block_scene(damping=1.0)
    samples = sample_phyxels(scene, jitter=0.3, seed=2)
    rng = np.random.default_rng(9)
    x0 = samples.positions + rng.normal(size=samples.positions.shape) * 2e-4
    out = []
    for stride in (1, 32):
        model = Model(samples, scene.material, SPACING, edge_stride=stride)
        assert model.edge_stride == stride and model.edge_slots >= model.edge_count
        solver = Solver(model, [0, 0, -9.81], 1.0)
        a, b = model.state(), model.state()
        a.x.assign(x0.astype(np.float32))
        for _ in range(5):
            solver.step(a, b, Control("cpu"), 1e-4)
            a, b = b, a
        out.append((a.x.numpy(), a.v.numpy(), solver.energy(a)["elastic"]))
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])
    assert out[0][2] == out[1][2]


def test_neighbourhoods_refuse_more_nearest_points_than_the_kernel_keeps(cloud):
    from surgical_cut.meshless.mls import find_neighbourhoods
    from surgical_cut.meshless.mls_kernels import MAX_SUPPORT_POINTS

    model, _, _ = cloud
    with pytest.raises(ValueError, match="k_min must be in"):
        find_neighbourhoods(model.grid, model.rest, model.rest, MAX_SUPPORT_POINTS + 1, 0.01,
                            1.5, True, model.device)
