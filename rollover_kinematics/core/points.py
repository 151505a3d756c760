"""Rigid-body kinematics of other points of the vehicle (METHOD.md, "Validation").

For a point P fixed in the body at r (m, base_link, relative to the CG), with body rate w
and angular acceleration alpha (base_link):
    p_P = p_CG + M r                                  # m, world
    v_P = v_CG + M (w x r)                            # m/s, world
    a_P = a_CG + M (alpha x r + w x (w x r))          # m/s^2, world, gravity-free
The same relation moves an accelerometer reading from P to the CG (specific force and
acceleration differ by gravity, which is the same at every point):
    f_CG = f_P - alpha x r - w x (w x r)              # base_link
Angular acceleration is the derivative of the conditioned rates by central differences
over the real stamps (numpy.gradient: second order inside, first order at the ends).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np


class PointKinematics(NamedTuple):
    position_world: np.ndarray   # m (N, 3)
    velocity_world: np.ndarray   # m/s (N, 3)
    accel_world: np.ndarray      # m/s^2 (N, 3), gravity-free
    accel_base: np.ndarray       # m/s^2 (N, 3), gravity-free, base_link


def angular_acceleration(t_s: np.ndarray, gyro_base: np.ndarray) -> np.ndarray:
    """d(omega)/dt (N, 3) in rad/s^2, base_link, by central differences over `t_s`."""
    gyro_base = np.asarray(gyro_base, dtype=float)
    if gyro_base.shape[0] < 2:
        return np.zeros_like(gyro_base)
    return np.gradient(gyro_base, np.asarray(t_s, dtype=float), axis=0)


def relative_acceleration_base(gyro_base: np.ndarray, alpha_base: np.ndarray,
                               r_base: np.ndarray) -> np.ndarray:
    """alpha x r + w x (w x r) (N, 3), m/s^2, base_link: a_P - a_CG in body axes."""
    r = np.broadcast_to(np.asarray(r_base, dtype=float), gyro_base.shape)
    return np.cross(alpha_base, r) + np.cross(gyro_base, np.cross(gyro_base, r))


def accel_at_cg(specific_force_at_point: np.ndarray, gyro_base: np.ndarray,
                alpha_base: np.ndarray, r_base: np.ndarray) -> np.ndarray:
    """Accelerometer reading moved from the point r (m, base_link) to the CG."""
    return specific_force_at_point - relative_acceleration_base(gyro_base, alpha_base, r_base)


def point_kinematics(rotation: np.ndarray, position_world: np.ndarray,
                     velocity_world: np.ndarray, accel_base: np.ndarray,
                     gyro_base: np.ndarray, alpha_base: np.ndarray,
                     r_base: np.ndarray) -> PointKinematics:
    """Kinematics of the body point r (m, base_link) from the CG's.

    `rotation`: M(q_world_base) (N, 3, 3); `accel_base`: gravity-free CG acceleration in
    base_link; the other CG quantities in world.
    """
    r = np.broadcast_to(np.asarray(r_base, dtype=float), gyro_base.shape)
    accel_point_base = accel_base + relative_acceleration_base(gyro_base, alpha_base, r)
    return PointKinematics(
        position_world=position_world + np.einsum('nij,nj->ni', rotation, r),
        velocity_world=velocity_world + np.einsum('nij,nj->ni', rotation,
                                                  np.cross(gyro_base, r)),
        accel_world=np.einsum('nij,nj->ni', rotation, accel_point_base),
        accel_base=accel_point_base)
