"""Quaternion conventions against scipy.spatial.transform.Rotation and analytic cases."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rollover_kinematics.core import quaternion as quat

rng = np.random.default_rng(11)
Q = quat.normalize(rng.normal(size=(500, 4)))
SCIPY = Rotation.from_quat(Q[:, [1, 2, 3, 0]])   # scipy is scalar last


def test_rotation_matrix_and_rotate_match_scipy():
    v = rng.normal(size=(500, 3))
    np.testing.assert_allclose(quat.to_rotation_matrix(Q), SCIPY.as_matrix(), atol=1e-14)
    np.testing.assert_allclose(quat.rotate(Q, v), SCIPY.apply(v), atol=1e-13)
    np.testing.assert_allclose(quat.rotate_inverse(Q, v), SCIPY.inv().apply(v), atol=1e-13)


def test_product_matches_scipy_composition():
    p = quat.normalize(rng.normal(size=(500, 4)))
    composed = SCIPY * Rotation.from_quat(p[:, [1, 2, 3, 0]])
    ours = quat.multiply(Q, p)
    np.testing.assert_allclose(np.abs(np.sum(ours[:, [1, 2, 3, 0]] * composed.as_quat(), axis=1)),
                               1.0, atol=1e-13)
    np.testing.assert_allclose(np.einsum('nij,nj->ni', quat.right_multiplication_matrix(p), Q),
                               ours, atol=1e-15)


def test_rpy_round_trip_and_scipy_zyx():
    rpy = quat.to_rpy(Q)
    np.testing.assert_allclose(rpy, SCIPY.as_euler('ZYX')[:, ::-1], atol=1e-12)
    back = quat.from_rpy(rpy[:, 0], rpy[:, 1], rpy[:, 2])
    np.testing.assert_allclose(np.degrees(quat.angle_between(back, Q)), 0.0, atol=1e-9)


def test_paper_initial_value_on_the_dolly():
    """METHOD.md: the paper's q on the dolly is (0.9799247, 0.1993679, 0, 0)."""
    q_world_base = quat.from_rpy(np.radians(23.0), 0.0, 0.0)
    paper = quat.to_paper_euler_parameters(q_world_base)
    np.testing.assert_allclose(np.abs(paper), [0.9799247, 0.1993679, 0, 0], atol=5e-8)
    # the paper's M(q) maps earth to body: gravity on the vehicle axes
    g_body = quat.to_rotation_matrix(paper) @ np.array([0, 0, 9.80665])
    np.testing.assert_allclose(g_body, quat.rotate_inverse(q_world_base, [0, 0, 9.80665]))
    assert g_body[2] == pytest.approx(9.80665 * np.cos(np.radians(23)))


def test_rate_matrix_is_the_kinematic_equation():
    """1/2 Omega(w) q equals the paper's eq. (4) written for the conjugate."""
    w = rng.normal(size=3)
    q = Q[0]
    ours = 0.5 * quat.rate_matrix(w) @ q
    p0, p1, p2, p3 = quat.conjugate(q)
    wx, wy, wz = w
    paper_dot = 0.5 * np.array([p1 * wx + p2 * wy + p3 * wz, -p0 * wx - p3 * wy + p2 * wz,
                                p3 * wx - p0 * wy - p1 * wz, -p2 * wx + p1 * wy - p0 * wz])
    np.testing.assert_allclose(quat.conjugate(ours), paper_dot, atol=1e-15)
