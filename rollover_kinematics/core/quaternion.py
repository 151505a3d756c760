"""Unit quaternions, scalar first (w, x, y, z), Hamilton convention (METHOD.md, eq. 1-3, 6).

Inside the package a quaternion is always q_world_base: it maps base_link (body) vector
components to world (ENU) components, v_world = q (x) v_base (x) q*, as geometry_msgs/
Quaternion does in ROS (whose field order is x, y, z, w). The paper's Euler parameters are
the conjugate of this (its eq. 1 has a minus sign): see `to_paper_euler_parameters`.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p (x) q of (..., 4) arrays (broadcasting)."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    p0, p1, p2, p3 = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    q0, q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(np.broadcast_shapes(p.shape, q.shape))
    out[..., 0] = p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3
    out[..., 1] = p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2
    out[..., 2] = p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1
    out[..., 3] = p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0
    return out


def multiply_components(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions stored component-first, (4, ...) arrays.

    The same as `multiply`, but each component is a contiguous array: faster in the
    vectorised scans of core.attitude.
    """
    p0, p1, p2, p3 = p
    q0, q1, q2, q3 = q
    w = p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3
    out = np.empty((4,) + np.shape(w))
    out[0] = w
    out[1] = p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2
    out[2] = p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1
    out[3] = p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0
    return out


def conjugate(q: np.ndarray) -> np.ndarray:
    """q* = (w, -x, -y, -z)."""
    return np.asarray(q, dtype=float) * np.array([1.0, -1.0, -1.0, -1.0])


def normalize(q: np.ndarray) -> np.ndarray:
    """q / |q| along the last axis."""
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


# q (x) p = R(p) q with R(p)[i, j] = _RIGHT_SIGN[i, j] * p[_RIGHT_INDEX[i, j]]
_RIGHT_INDEX = np.array([[0, 1, 2, 3], [1, 0, 3, 2], [2, 3, 0, 1], [3, 2, 1, 0]])
_RIGHT_SIGN = np.array([[1.0, -1.0, -1.0, -1.0], [1.0, 1.0, 1.0, -1.0],
                        [1.0, -1.0, 1.0, 1.0], [1.0, 1.0, -1.0, 1.0]])


def right_multiplication_matrix(p: np.ndarray) -> np.ndarray:
    """Matrix R(p) (..., 4, 4) with q (x) p = R(p) q.

    R(p) = [[p0, -p1, -p2, -p3], [p1, p0, p3, -p2], [p2, -p3, p0, p1], [p3, p2, -p1, p0]].
    """
    return np.asarray(p, dtype=float)[..., _RIGHT_INDEX] * _RIGHT_SIGN


def rate_matrix(omega_base: np.ndarray) -> np.ndarray:
    """Omega(w) (..., 4, 4) with q (x) (0, w) = Omega(w) q; so dq/dt = 1/2 Omega(w) q (eq. 4).

    `omega_base`: body angular rate (..., 3) in rad/s, base_link.
    """
    omega = np.asarray(omega_base, dtype=float)
    padded = np.concatenate([np.zeros(omega.shape[:-1] + (1,)), omega], axis=-1)
    return right_multiplication_matrix(padded)


def to_rotation_matrix(q_world_base: np.ndarray) -> np.ndarray:
    """Direction cosine matrix M(q) (..., 3, 3) of eq. 6: v_world = M v_base."""
    q = np.asarray(q_world_base, dtype=float)
    q0, q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
    m[..., 0, 1] = 2 * (q1 * q2 - q0 * q3)
    m[..., 0, 2] = 2 * (q1 * q3 + q0 * q2)
    m[..., 1, 0] = 2 * (q1 * q2 + q0 * q3)
    m[..., 1, 1] = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
    m[..., 1, 2] = 2 * (q2 * q3 - q0 * q1)
    m[..., 2, 0] = 2 * (q1 * q3 - q0 * q2)
    m[..., 2, 1] = 2 * (q2 * q3 + q0 * q1)
    m[..., 2, 2] = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    return m


def rotate(q_world_base: np.ndarray, v_base: np.ndarray) -> np.ndarray:
    """v_world = M(q) v_base for (..., 4) and (..., 3) arrays."""
    return np.einsum('...ij,...j->...i', to_rotation_matrix(q_world_base), v_base)


def rotate_inverse(q_world_base: np.ndarray, v_world: np.ndarray) -> np.ndarray:
    """v_base = M(q)^T v_world."""
    return np.einsum('...ji,...j->...i', to_rotation_matrix(q_world_base), v_world)


def from_rpy(roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike) -> np.ndarray:
    """q_world_base of ZYX (REP-103) roll, pitch, yaw in rad: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = np.cos(np.asarray(roll) / 2), np.sin(np.asarray(roll) / 2)
    cp, sp = np.cos(np.asarray(pitch) / 2), np.sin(np.asarray(pitch) / 2)
    cy, sy = np.cos(np.asarray(yaw) / 2), np.sin(np.asarray(yaw) / 2)
    return np.stack([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ], axis=-1)


def to_rpy(q_world_base: np.ndarray) -> np.ndarray:
    """ZYX roll, pitch, yaw (..., 3) in rad from q_world_base (pitch in [-pi/2, pi/2])."""
    q0, q1, q2, q3 = np.moveaxis(np.asarray(q_world_base, dtype=float), -1, 0)
    roll = np.arctan2(2 * (q0 * q1 + q2 * q3), 1 - 2 * (q1 * q1 + q2 * q2))
    pitch = np.arcsin(np.clip(2 * (q0 * q2 - q3 * q1), -1.0, 1.0))
    yaw = np.arctan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2 * q2 + q3 * q3))
    return np.stack([roll, pitch, yaw], axis=-1)


def to_paper_euler_parameters(q_world_base: np.ndarray) -> np.ndarray:
    """The paper's Euler parameters (q0, q1, q2, q3) = conjugate of q_world_base (eq. 1).

    With the paper's q, M(q) of eq. 6 maps earth components to body components. On the
    dolly (roll 23 deg) this gives (cos 11.5 deg, -sin 11.5 deg, 0, 0) in REP-103 axes.
    """
    return conjugate(q_world_base)


def angle_between(q_a: np.ndarray, q_b: np.ndarray) -> np.ndarray:
    """Rotation angle (rad, in [0, pi]) of q_a* (x) q_b: the attitude difference.

    2 atan2(|vector part|, |scalar part|), accurate for small angles (arccos is not).
    """
    delta = multiply(conjugate(normalize(q_a)), normalize(q_b))
    return 2.0 * np.arctan2(np.linalg.norm(delta[..., 1:], axis=-1), np.abs(delta[..., 0]))
