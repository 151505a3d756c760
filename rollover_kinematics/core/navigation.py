"""Gravity removal and CG velocity and displacement (METHOD.md eq. 6-7, procedure steps 2-3).

Recorded specific force = inertial acceleration - gravity vector; with the gravity vector
(0, 0, -g) in world ENU:
    accel_world = M(q) f_base + (0, 0, -g)        # m/s^2, world, gravity-free
    accel_base  = f_base - M(q)^T (0, 0, g)       # m/s^2, base_link, gravity-free
Velocity and displacement by the trapezoid rule with each sample's own time step, from the
initial CG velocity (world) and zero displacement at the first sample.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rollover_kinematics.core import quaternion as quat


class InertialAcceleration(NamedTuple):
    accel_world: np.ndarray   # m/s^2 (N, 3), world ENU, gravity removed
    accel_base: np.ndarray    # m/s^2 (N, 3), base_link, gravity removed


def remove_gravity(q_world_base: np.ndarray, specific_force_base: np.ndarray,
                   gravity: float, rotation: np.ndarray | None = None) -> InertialAcceleration:
    """Gravity-free CG acceleration in world and body from the accelerometer reading.

    `rotation`: M(q) (N, 3, 3) if the caller has it already.
    """
    rotation = quat.to_rotation_matrix(q_world_base) if rotation is None else rotation
    accel_world = np.einsum('nij,nj->ni', rotation, specific_force_base)
    accel_world[:, 2] -= gravity
    gravity_base = rotation[:, 2, :] * gravity      # M^T (0, 0, g): third row of M
    return InertialAcceleration(accel_world, np.asarray(specific_force_base) - gravity_base)


def trapezoid_integral(t_s: np.ndarray, rate: np.ndarray, initial: np.ndarray) -> np.ndarray:
    """Cumulative trapezoid integral (N, k) of `rate` (N, k) over `t_s`, starting at `initial`."""
    dt = np.diff(np.asarray(t_s, dtype=float))[:, None]
    increments = 0.5 * dt * (rate[1:] + rate[:-1])
    out = np.empty_like(rate, dtype=float)
    out[0] = initial
    np.cumsum(increments, axis=0, out=out[1:])
    out[1:] += initial
    return out


class TrapezoidIntegrator:
    """Streaming `trapezoid_integral`: carries the last sample across chunks."""

    def __init__(self, initial: np.ndarray) -> None:
        self._value = np.asarray(initial, dtype=float).copy()
        self._last_t: float | None = None
        self._last_rate: np.ndarray | None = None

    def push(self, t_s: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """Integral at the chunk's samples (n, k)."""
        t_s = np.asarray(t_s, dtype=float)
        rate = np.asarray(rate, dtype=float)
        if t_s.size == 0:
            return np.empty((0,) + self._value.shape)
        if self._last_t is None or self._last_rate is None:
            out = trapezoid_integral(t_s, rate, self._value)
        else:
            times = np.concatenate([[self._last_t], t_s])
            rates = np.concatenate([self._last_rate[None], rate])
            out = trapezoid_integral(times, rates, self._value)[1:]
        self._value = out[-1].copy()
        self._last_t = float(t_s[-1])
        self._last_rate = rate[-1].copy()
        return out
