"""Quaternion maths (xyzw) against scipy's rotations."""

import numpy as np
from scipy.spatial.transform import Rotation

from surgical_cut.quaternions import quat_product, quat_to_matrix, shortest_arc, slerp, yaw_quat

RNG = np.random.default_rng(7)
Q = Rotation.random(5, random_state=3).as_quat()  # xyzw, unit


def test_matrices_are_scipys_rotations():
    np.testing.assert_allclose(quat_to_matrix(Q), Rotation.from_quat(Q).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(Q[0]), Rotation.from_quat(Q[0]).as_matrix(),
                               atol=1e-12)


def test_a_product_is_the_second_rotation_then_the_first():
    want = (Rotation.from_quat(Q[0]) * Rotation.from_quat(Q[1])).as_matrix()
    np.testing.assert_allclose(quat_to_matrix(quat_product(Q[0], Q[1])), want, atol=1e-12)


def test_slerp_goes_the_shorter_way_at_constant_speed():
    s = np.linspace(0.0, 1.0, 5)
    got = slerp(Q[0], -Q[1], s)  # -q is the same rotation: the same path
    np.testing.assert_allclose(quat_to_matrix(got[[0, -1]]),
                               Rotation.from_quat(Q[:2]).as_matrix(), atol=1e-12)
    angles = (Rotation.from_quat(got[1:]) * Rotation.from_quat(got[:-1]).inv()).magnitude()
    np.testing.assert_allclose(angles, angles[0], rtol=1e-9)
    near = slerp(Q[0], Q[0] + 1e-6, s)  # nearly equal: linear, still unit
    np.testing.assert_allclose(np.linalg.norm(near, axis=1), 1.0)


def test_yaw_turns_about_z():
    yaw = RNG.uniform(-np.pi, np.pi, 4)
    np.testing.assert_allclose(yaw_quat(yaw),
                               Rotation.from_euler("z", yaw[:, None]).as_quat(),
                               atol=1e-12)


def test_the_shortest_arc_turns_one_direction_onto_the_other():
    for a, b in [(RNG.normal(size=3), RNG.normal(size=3)), ([0, 0, 1.0], [0, 0, 2.0]),
                 ([0, 0, 1.0], [0, 0, -3.0]), ([1.0, 0, 0], [-1.0, 0, 0])]:
        q = shortest_arc(a, b)
        assert abs(np.linalg.norm(q) - 1.0) < 1e-12
        np.testing.assert_allclose(quat_to_matrix(q) @ (np.asarray(a) / np.linalg.norm(a)),
                                   np.asarray(b) / np.linalg.norm(b), atol=1e-12)
