"""The splitting-cubes table: structure, orientation, local closure, cube symmetry, freshness."""

import itertools

import numpy as np
import pytest

from surgical_cut.splitting_cubes import cube
from surgical_cut.splitting_cubes.lut import (DEPENDENCE, FACE_CLASSES, FACE_COMPONENTS,
                                              NONMANIFOLD_CENTRES, TRIANGLE_COUNTS, TRIANGLES)

RNG = np.random.default_rng(12)
SAMPLE = np.unique(np.concatenate([[0, 1, 4095, 0b101, 0b111111000000],
                                   RNG.integers(0, 4096, 300)]))


def _cut(config):
    return [(config >> e) & 1 for e in range(12)]


def _kind(v):
    return "E" if v < 24 else ("F" if v < 48 else "C")


def test_shapes_and_padding():
    assert TRIANGLES.shape == (4096, 8, 6, 3) and TRIANGLE_COUNTS.shape == (4096, 8)
    for config in range(4096):
        for n in range(8):
            k = TRIANGLE_COUNTS[config, n]
            assert (TRIANGLES[config, n, :k] < cube.N_LOCAL_VERTICES).all()
            assert (TRIANGLES[config, n, k:] == 255).all()


def test_two_triangles_per_cut_edge_of_the_corner():
    cut = (np.arange(4096)[:, None] >> np.arange(12)) & 1
    expected = 2 * cut[:, cube.CORNER_EDGES].sum(axis=2)  # (4096, 8)
    np.testing.assert_array_equal(TRIANGLE_COUNTS, expected)
    assert TRIANGLE_COUNTS.max() == 6  # at most 3 quads per corner (Fig. 4)


@pytest.mark.parametrize("config", SAMPLE)
def test_each_triangle_is_edge_face_centre_of_a_cut_edge_at_its_corner(config):
    cut = _cut(config)
    for n in range(8):
        for tri in TRIANGLES[config, n, :TRIANGLE_COUNTS[config, n]]:
            assert sorted(map(_kind, tri)) == ["C", "E", "F"]
            e_vertex = next(v for v in tri if v < 24)
            e = e_vertex // 2
            assert cut[e] and n in cube.EDGES[e] and cube.EDGES[e, e_vertex % 2] == n
            f = (next(v for v in tri if 24 <= v < 48) - 24) // 4
            assert e in cube.FACE_EDGES[f]
            # every vertex depends on the corner it was built for
            assert all(DEPENDENCE[config, v] >> n & 1 for v in tri)


def _canonical(v):
    from surgical_cut.splitting_cubes.lut_generator import _canonical_position

    return _canonical_position(int(v))


@pytest.mark.parametrize("config", SAMPLE)
def test_triangles_face_away_from_their_corner(config):
    for n in range(8):
        for tri in TRIANGLES[config, n, :TRIANGLE_COUNTS[config, n]]:
            p = [_canonical(v) for v in tri]
            normal = np.cross(p[1] - p[0], p[2] - p[0])
            e = next(v for v in tri if v < 24) // 2
            other = cube.EDGES[e][cube.EDGES[e] != n][0]
            assert normal @ (cube.CORNER_OFFSETS[other] - cube.CORNER_OFFSETS[n]) > 0


@pytest.mark.parametrize("config", SAMPLE)
def test_inside_the_cell_every_edge_is_shared_by_two_triangles(config):
    """Edges face-centre run inside the cell: closed locally. Edges edge-face lie on the
    cell's faces: used once here, once by the neighbour cell across that face."""
    inner, on_face = {}, {}
    for n in range(8):
        for tri in TRIANGLES[config, n, :TRIANGLE_COUNTS[config, n]]:
            for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
                key = tuple(sorted((int(a), int(b))))
                kinds = {_kind(a), _kind(b)}
                (inner if "C" in kinds else on_face).setdefault(key, []).append((a, b))
    for key, uses in inner.items():
        assert len(uses) == 2 and uses[0] == uses[1][::-1], key  # opposite directions
    assert all(len(uses) == 1 for uses in on_face.values())


def _symmetries():
    """The 48 symmetries of the cube: corner permutation and whether it reflects."""
    for perm in itertools.permutations(range(3)):
        parity = sum(perm[i] > perm[j] for i in range(3) for j in range(i + 1, 3)) % 2
        for flips in itertools.product((0, 1), repeat=3):
            corner = []
            for c in range(8):
                o = cube.CORNER_OFFSETS[c]
                new = [0, 0, 0]
                for a in range(3):
                    new[perm[a]] = o[a] ^ flips[a]
                corner.append(new[0] + 2 * new[1] + 4 * new[2])
            yield corner, (parity + sum(flips)) % 2 == 1


def _edge_of(pair):
    return next(e for e in range(12) if set(cube.EDGES[e]) == set(pair))


def _key(config, v, corner_map):
    mask = DEPENDENCE[config, v]
    deps = frozenset(corner_map[c] for c in range(8) if mask >> c & 1)
    if v < 24:
        e = v // 2
        return ("E", _edge_of([corner_map[c] for c in cube.EDGES[e]]), next(iter(deps)))
    if v < 48:
        f = (v - 24) // 4
        return ("F", frozenset(corner_map[c] for c in cube.FACE_CORNERS[f]), deps)
    return ("C", deps)


def _surface(config, corner, corner_map, reflect):
    tris = set()
    for tri in TRIANGLES[config, corner, :TRIANGLE_COUNTS[config, corner]]:
        keys = [_key(config, v, corner_map) for v in tri]
        if reflect:
            keys = keys[::-1]
        i = min(range(3), key=lambda j: repr(keys[j]))
        tris.add(tuple(keys[i:] + keys[:i]))
    return tris


@pytest.mark.parametrize("config", SAMPLE[::6])
def test_table_is_symmetric_under_the_48_cube_symmetries(config):
    identity = list(range(8))
    for corner_map, reflect in _symmetries():
        image = sum(((config >> e) & 1) << _edge_of([corner_map[c] for c in cube.EDGES[e]])
                    for e in range(12))
        for n in range(8):
            assert _surface(config, n, corner_map, reflect) == \
                _surface(image, corner_map[n], identity, False)


def test_face_table_has_the_six_classes_of_fig_3():
    # classes by number of cut edges: A 0, B 1, C 2 adjacent, D 2 opposite, E 3, F 4
    assert np.bincount(FACE_CLASSES, minlength=6).tolist() == [1, 4, 4, 2, 4, 1]
    assert FACE_COMPONENTS[0].tolist() == [0, 0, 0, 0]  # no cut: one component
    assert FACE_COMPONENTS[15].tolist() == [0, 1, 2, 3]  # all cut: four


def test_non_manifold_centres_are_flagged_as_in_fig_4():
    assert NONMANIFOLD_CENTRES[0] == 0 and NONMANIFOLD_CENTRES[1] == 0
    # isolated corners only (every edge cut): every centre is a proper disk
    assert NONMANIFOLD_CENTRES[4095] == 0
    # two cracks on diagonally opposite edges of one cell, the corners all still joined:
    # both cracks' quads share the one centre vertex, two fans meeting at a point
    config = (1 << _edge_of([0, 1])) | (1 << _edge_of([6, 7]))
    assert NONMANIFOLD_CENTRES[config] == 1  # the centre of the component of corner 0
    # one crack alone is a disk
    assert NONMANIFOLD_CENTRES[1 << _edge_of([0, 1])] == 0


def test_generated_module_is_what_the_generator_writes():
    from surgical_cut.splitting_cubes.lut_generator import TABLE_PATH, generate, render_module

    assert TABLE_PATH.read_text() == render_module(generate())
