"""Occlusion disks (§7.1-7.2): the Warp ray casts against Embree's, the per-pair masks,
plain visibility, and the node-phyxel visibility of the surface."""

import numpy as np
import pytest

from surgical_cut import load_scene
from surgical_cut.cutting import plane_triangles
from surgical_cut.cut_surface import NodeCoupling
from surgical_cut.cut_surface.surface import OCCLUSION_NUDGE
from surgical_cut.meshless import Model, sample_phyxels
from surgical_cut.occlusion import OcclusionDisks, cut_mesh, disk_samples
from surgical_cut.reference.occlusion import EmbreeOccluder, disk_points
from surgical_cut.splitting_cubes.body import NUDGE_DIRECTION

SPACING = 0.004


def block(jitter=0.4, seed=5):
    scene = load_scene({
        "tissue": {"shape": {"type": "box", "size": [0.024, 0.02, 0.016]}},
        "material": {"youngs_modulus": 1.0e4, "poisson_ratio": 0.45, "density": 1000.0},
        "resolution": {"phyxel_spacing": SPACING, "grid_cell": SPACING},
        "gravity": [0.0, 0.0, 0.0],
        "tool": {"blade": {"start": [0, 0, 0], "end": [0, 0, 0.01]}, "shaft_radius": 0.001},
    })
    return Model(sample_phyxels(scene, jitter=jitter, seed=seed), scene.material, SPACING)


def pairs(model):
    """(slot, owner, neighbour) of every edge slot in use."""
    rows = model.rows(np.arange(model.edge_slots))
    owner = np.concatenate([np.full(len(r), i) for i, r in enumerate(rows)])
    slots = np.concatenate(rows)
    return slots, owner, model.neighbours.numpy()[slots]


def random_triangles(rng, count, size):
    centres = rng.uniform(-0.01, 0.01, size=(count, 1, 3))
    return centres + rng.normal(size=(count, 3, 3)) * size


def test_disk_samples_fill_the_disk_and_one_sample_is_the_midpoint():
    assert len(disk_samples(1)) == 1 and np.allclose(disk_samples(1), 0.0)
    uv = disk_samples(16)
    assert len(uv) == 208 and (np.hypot(*uv.T) <= 1.0).all()  # of the 256 cells of the square
    p = disk_points(np.zeros((1, 3)), np.array([[0.004, 0.0, 0.0]]), 16)[0]
    np.testing.assert_allclose(p[:, 0], 0.002)  # the disk is at the midpoint, normal to the pair
    assert np.hypot(p[:, 1], p[:, 2]).max() <= 0.5 * 0.002 + 1e-12


def test_warp_counts_match_embree_within_one_sample_per_disk():
    model = block()
    rng = np.random.default_rng(7)
    tri = random_triangles(rng, 40, 0.004)
    disks = OcclusionDisks(model, samples=16)
    stats = disks.update(tri)
    assert stats.pairs >= 1000
    slots, owner, neighbour = pairs(model)
    weights = model.pair_weights.numpy()[slots]
    touched = disks.mask_of_slot.numpy()[slots] >= 0
    origins = disks.origins(cut_mesh(tri, "cpu")).numpy().astype(np.float64)
    a, b = np.minimum(owner, neighbour)[touched], np.maximum(owner, neighbour)[touched]
    want = EmbreeOccluder(tri).obscured(origins[a], origins[b], 16)
    got = np.rint((1.0 - weights[touched]) * disks.disk_samples).astype(int)
    assert np.abs(got - want).max() <= 1
    assert (want > 0).sum() > 100 and (got == want).mean() > 0.99
    assert (weights[~touched] == 1.0).all()  # untouched pairs have no mask and full weight


def test_a_pair_both_phyxels_list_is_cast_once_and_weighs_the_same_both_ways():
    model = block()
    twin, owner = model.twin_slot.numpy(), model.slot_owner.numpy()
    neighbour = model.neighbours.numpy()
    slots, _, _ = pairs(model)
    both = slots[twin[slots] >= 0]
    assert len(both) > 0.5 * len(slots)
    np.testing.assert_array_equal(owner[twin[both]], neighbour[both])
    np.testing.assert_array_equal(twin[twin[both]], both)
    disks = OcclusionDisks(model, samples=16)
    stats = disks.update(random_triangles(np.random.default_rng(5), 30, 0.004))
    mask, weights = disks.mask_of_slot.numpy(), model.pair_weights.numpy()
    touched = both[mask[both] >= 0]
    assert len(touched) > 100
    np.testing.assert_array_equal(mask[twin[touched]], mask[touched])  # one mask a pair
    np.testing.assert_array_equal(weights[twin[touched]], weights[touched])
    assert stats.masks == len(np.unique(mask[mask >= 0])) == stats.pairs


def test_masks_count_a_sample_once_and_cuts_in_pieces_add_up():
    rng = np.random.default_rng(3)
    tri = random_triangles(rng, 30, 0.004)
    whole, halves, twice = block(), block(), block()
    disks = OcclusionDisks(whole)
    disks.update(tri)
    d = OcclusionDisks(halves)
    d.update(tri[:15])
    second = d.update(tri[15:])
    d2 = OcclusionDisks(twice)
    d2.update(tri)
    again = d2.update(tri)
    np.testing.assert_array_equal(twice.pair_weights.numpy(), whole.pair_weights.numpy())
    # in pieces, a phyxel within the standoff of a cut sees each piece from the point off
    # that piece's triangles: its pairs may differ by a few samples; all others add up exactly
    origins = disks.origins(cut_mesh(tri, "cpu")).numpy()
    moved = np.flatnonzero((origins != whole.rest.numpy()).any(axis=1))
    slots, owner, neighbour = pairs(whole)
    near = np.isin(owner, moved) | np.isin(neighbour, moved)
    assert near.sum() < 0.1 * len(slots)
    got, want = halves.pair_weights.numpy()[slots], whole.pair_weights.numpy()[slots]
    np.testing.assert_array_equal(got[~near], want[~near])
    assert (np.abs(got[near] - want[near]) <= 8 / disks.disk_samples).all()
    assert again.rows == 0 and again.new_masks == 0 and second.new_masks > 0


def test_plain_visibility_drops_a_pair_once_its_segment_is_cut():
    model = block(jitter=0.0)
    plane = plane_triangles([0.0011, 0.0, 0.0], [1.0, 0.0, 0.0], 0.05)  # between two columns
    OcclusionDisks(model, samples=1).update(plane)
    slots, owner, neighbour = pairs(model)
    rest = model.rest.numpy()
    across = (rest[owner, 0] - 0.0011) * (rest[neighbour, 0] - 0.0011) < 0
    weights = model.pair_weights.numpy()[slots]
    np.testing.assert_array_equal(weights[across], 0.0)
    np.testing.assert_array_equal(weights[~across], 1.0)


def test_disks_weaken_a_bond_gradually_as_a_cut_advances_past_it():
    model = block(jitter=0.0)
    disks = OcclusionDisks(model, samples=16)
    slots, owner, neighbour = pairs(model)
    rest = model.rest.numpy()
    pair = np.flatnonzero((rest[owner, 0] < 0) & (rest[neighbour, 0] > 0)
                          & (rest[owner, 1] == rest[neighbour, 1])
                          & (rest[owner, 2] == rest[neighbour, 2]))[0]
    y, z = rest[owner[pair], 1], rest[owner[pair], 2]
    seen = []
    for edge in np.linspace(z - 0.002, z + 0.002, 9):  # a cut x = 0 whose edge rises past it
        disks.update(np.array([[[0.0, y - 0.05, -0.05], [0.0, y + 0.05, -0.05],
                                [0.0, y + 0.05, edge]],
                               [[0.0, y - 0.05, -0.05], [0.0, y + 0.05, edge],
                                [0.0, y - 0.05, edge]]]))
        seen.append(float(model.pair_weights.numpy()[slots[pair]]))
    assert seen[0] == 1.0 and seen[-1] == 0.0
    assert (np.diff(seen) <= 0).all() and len(set(seen)) >= 5  # smooth: several steps


def test_a_node_follows_only_the_phyxels_it_sees_past_a_cut():
    model = block(jitter=0.0)
    from surgical_cut.occlusion import cut_mesh

    plane = plane_triangles([0.0011, 0.0, 0.0], [1.0, 0.0, 0.0], 0.05)
    points = np.array([[0.0005, 0.0, 0.0], [0.02, 0.0, 0.0]])
    plain = NodeCoupling(model, points)
    hidden = NodeCoupling(model, points, cut_mesh(plane, "cpu"))
    rest = model.rest.numpy()
    off, phyx = hidden.offsets.numpy(), hidden.phyxels.numpy()
    w, w0 = hidden.weights.numpy(), plain.weights.numpy()
    row = slice(off[0], off[1])
    beyond = rest[phyx[row], 0] > 0.0011
    assert beyond.any() and (w[row][beyond] == 0).all() and (w[row][~beyond] > 0).all()
    np.testing.assert_array_equal(w[off[1]:off[2]], w0[off[1]:off[2]])  # nothing in the way
    assert hidden.blind == 0


def test_a_coupling_update_takes_only_points_that_extend_its_own():
    """An update keeps the rows of the coupling's points and appends the new ones' (a cut
    appends the grid nodes it needs), taken from a coupling that every cut so far hid, or
    made fresh where none is given; other keys are refused, and with no new point the
    coupling is hidden by the new cut in place."""
    from surgical_cut.occlusion import cut_mesh

    model = block(jitter=0.0)
    plane = cut_mesh(plane_triangles([0.0011, 0.0, 0.0], [1.0, 0.0, 0.0], 0.05), "cpu")
    points = np.array([[0.0005, 0.0, 0.0], [0.02, 0.0, 0.0], [-0.01, 0.0, 0.0]])
    coupling = NodeCoupling(model, points[:2], plane, np.array([5, 9]))
    want = NodeCoupling(model, points, plane, np.array([5, 9, 2]))
    reached = NodeCoupling(model, points[::-1], plane, np.array([2, 9, 5]))
    grown = coupling.update(np.array([5, 9, 2]), points, reached, plane)
    for name in ("points", "offsets", "phyxels", "raw", "weights"):
        np.testing.assert_array_equal(getattr(grown, name).numpy(), getattr(want, name).numpy())
    assert grown.blind == want.blind
    fresh = coupling.update(np.array([5, 9, 2]), points, None, plane)
    np.testing.assert_array_equal(fresh.weights.numpy(), want.weights.numpy())
    open_coupling = NodeCoupling(model, points[:2], None, np.array([5, 9]))
    same = open_coupling.update(np.array([5, 9]), points[:2], None, plane)
    assert same is open_coupling  # no new point: hidden in place
    np.testing.assert_array_equal(same.weights.numpy(),
                                  NodeCoupling(model, points[:2], plane).weights.numpy())
    with pytest.raises(ValueError, match="begin with"):
        coupling.update(np.array([9, 5]), points[:2], plane, plane)
    with pytest.raises(ValueError, match="does not have"):
        coupling.update(np.array([5, 9, 7]), points, reached, plane)


def test_rows_taken_from_a_coupling_are_its_rows_in_the_order_asked():
    from surgical_cut.occlusion import cut_mesh

    model = block(jitter=0.0)
    plane = cut_mesh(plane_triangles([0.0011, 0.0, 0.0], [1.0, 0.0, 0.0], 0.05), "cpu")
    points = np.array([[0.0005, 0.0, 0.0], [0.02, 0.0, 0.0], [-0.01, 0.0, 0.0]])
    whole = NodeCoupling(model, points, plane, np.array([5, 9, 2]))
    taken = whole.rows(np.array([2, 5]))
    want = NodeCoupling(model, points[[2, 0]], plane, np.array([2, 5]))
    for name in ("points", "offsets", "phyxels", "raw", "weights"):
        np.testing.assert_array_equal(getattr(taken, name).numpy(), getattr(want, name).numpy())
    assert (taken.weights.numpy() == 0).any() and taken.count == 2
    assert whole.rows(np.zeros(0, np.int64)).count == 0


def test_a_rows_phyxels_lie_within_its_radius():
    """``row_radii`` is the radius of the row a coupling gives a point: how near a cut must
    come to hide anything from it."""
    from surgical_cut.cut_surface import NodeCoupling
    from surgical_cut.cut_surface.coupling import row_radii, row_reach

    model = block(jitter=0.3)
    points = np.random.default_rng(3).uniform(-0.02, 0.02, (200, 3))
    radii = row_radii(model, points)
    coupling = NodeCoupling(model, points)
    off, phyx, rest = coupling.offsets.numpy(), coupling.phyxels.numpy(), model.rest.numpy()
    farthest = np.array([np.linalg.norm(rest[phyx[a:b]] - p, axis=1).max(initial=0.0)
                         for p, a, b in zip(points, off[:-1], off[1:])])
    assert (farthest < radii).all() and (radii <= row_reach(model) * (1 + 1e-6)).all()
    assert (farthest > 0.8 * radii).mean() > 0.5  # the radius is the row's, not a bound


@pytest.mark.parametrize("samples", [0, 33])
def test_disks_refuse_a_sample_count_a_mask_row_cannot_hold(samples):
    with pytest.raises(ValueError, match="samples per side"):
        OcclusionDisks(block(), samples)


def test_probe_pairs_count_like_embree():
    from surgical_cut.occlusion import cut_mesh, obscured_samples

    rng = np.random.default_rng(11)
    tri = random_triangles(rng, 20, 0.004)
    pa = rng.uniform(-0.01, 0.01, size=(300, 3))
    pb = pa + rng.normal(size=(300, 3)) * 0.003
    got = obscured_samples(cut_mesh(tri, "cpu"), pa, pb, 16, "cpu")
    want = EmbreeOccluder(tri).obscured(pa, pb, 16)
    assert np.abs(got - want).max() <= 1 and want.sum() > 0


def test_numpy_oracle_agrees_with_embree():
    from surgical_cut.reference.occlusion import obscured

    rng = np.random.default_rng(4)
    tri = random_triangles(rng, 15, 0.004)
    pa = rng.uniform(-0.01, 0.01, size=(60, 3))
    pb = pa + rng.normal(size=(60, 3)) * 0.003
    want = EmbreeOccluder(tri).obscured(pa, pb, 16)
    assert np.abs(obscured(tri, pa, pb, 16) - want).max() <= 1 and want.sum() > 0


def slit_on_a_layer(x, front, top=0.05):
    """A cut on the plane x [m] from z = ``front`` [m] up past the block, through its width,
    nudged as ``CutSurface.record`` nudges what the disks meet: two triangles (2, 3, 3)."""
    a, b, c, d = ([x, -top, front], [x, top, front], [x, top, top], [x, -top, top])
    nudge = OCCLUSION_NUDGE * SPACING * NUDGE_DIRECTION
    return np.array([[a, b, c], [a, c, d]], np.float64) + nudge


@pytest.mark.parametrize("samples", [1, 16])
def test_a_slit_through_a_layer_ending_on_a_row_cuts_the_pairs_that_rise_past_its_front(samples):
    # the lattice's layer x = 2 mm holds the cut, its row z = 2 mm the front: every pair the
    # cut separates crosses it at a phyxel. Seen from the phyxels themselves, the nudge left
    # all the front phyxels' pairs uncut (a slit a row shorter than it is); seen from just off
    # the cut, those rising past the front are cut, those along it half, those below it not,
    # as for a slit between two layers
    model = block(jitter=0.0)
    disks = OcclusionDisks(model, samples=samples)
    disks.update(slit_on_a_layer(0.002, 0.002))
    slots, owner, neighbour = pairs(model)
    rest, weights = model.rest.numpy(), model.pair_weights.numpy()[slots]
    a, b = rest[owner], rest[neighbour]
    same_y = np.isclose(a[:, 1], b[:, 1])
    from_front = np.isclose(a[:, 0], 0.002) & np.isclose(a[:, 2], 0.002) & same_y
    beyond = np.isclose(b[:, 0], 0.006)
    rising, level, falling = (from_front & beyond & np.isclose(b[:, 2], z)
                              for z in (0.006, 0.002, -0.002))
    assert rising.sum() == level.sum() == falling.sum() > 0
    np.testing.assert_array_equal(weights[rising], 0.0)
    np.testing.assert_array_equal(weights[falling], 1.0)
    assert (weights[level] > 0.0).all()
    if samples > 1:  # about half: the nudge lifts the front a little into the cones
        assert (np.abs(weights[level] - 0.5) < 0.2).all()
    # above the front, the phyxels of the cut's plane are on its low-x side (the nudge)
    above = np.isclose(a[:, 0], 0.002) & (a[:, 2] > 0.003) & same_y
    np.testing.assert_array_equal(weights[above & beyond & (b[:, 2] > 0.001)], 0.0)
    np.testing.assert_array_equal(weights[above & np.isclose(b[:, 0], -0.002)], 1.0)


def test_a_cut_never_raises_a_weight_a_torn_bond_stays_torn():
    from surgical_cut.meshless.tearing import Tearing

    torn, uncut = block(), block()
    state = torn.state()
    x = torn.rest.numpy().copy()
    pulled = int(np.argmin(np.linalg.norm(x, axis=1)))  # the middle phyxel
    x[pulled, 2] -= 20 * SPACING  # [m] past twice the length of its every bond
    state.x.assign(x)
    assert len(Tearing(torn, 2.0).tear(state))
    broken = torn.pair_weights.numpy() == 0.0
    tri = plane_triangles(torn.rest.numpy()[pulled] + [0.0011, 0.0, 0.0], [1, 0, 0], 0.05)
    stats = OcclusionDisks(torn).update(tri)  # across half of the pulled phyxel's bonds
    OcclusionDisks(uncut).update(tri)
    weights, want = torn.pair_weights.numpy(), uncut.pair_weights.numpy()
    assert stats.pairs > 0 and ((want > 0) & broken).any()  # the disks saw some of them
    np.testing.assert_array_equal(weights[broken], 0.0)
    np.testing.assert_array_equal(weights[~broken], want[~broken])
