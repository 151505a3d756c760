"""Attitude from body angular rates (METHOD.md eq. 4-5), vectorised over samples.

dq/dt = 1/2 q (x) (0, w) = 1/2 Omega(w) q is linear in q, so one integration step from
sample k to k+1 is a 4x4 matrix; every term of the RK4 step is a product of right
multiplications by quaternions (Omega(w) q = q (x) (0, w)), so that matrix is itself a right
multiplication, q_{k+1} = q_k (x) s_k, by a step quaternion s_k (not exactly unit for RK4).
The step quaternions are built for all samples at once and composed by a blocked prefix
product (two loops of about sqrt(N) vectorised products), so no Python loop runs over
samples. Each step uses its own time step h_k = t_{k+1} - t_k.

Integrators:
- `rk4`: the paper's fourth-order Runge-Kutta (eq. 5), one step per sample pair, with
  w(t + h/2) the mean of the two samples. With a = h/2 (0, w) at the start (1), middle (m)
  and end (2) of the step: k1 = q (x) a1, k2 = (q + k1/2) (x) am, k3 = (q + k2/2) (x) am,
  k4 = (q + k3) (x) a2, q_{k+1} = q + (k1 + 2 k2 + 2 k3 + k4) / 6;
- `exp`: the rotation-vector exponential with the two-sample coning correction,
  phi = h (w_k + w_{k+1}) / 2 + h^2 / 12 (w_k x w_{k+1}), q_{k+1} = q_k (x) exp(phi / 2)
  (the coning term is exact for a rate varying linearly over the step).
Renormalising once at the end equals renormalising every step (the steps are linear).
"""
from __future__ import annotations

import math

import numpy as np

from rollover_kinematics.core import quaternion as quat

INTEGRATORS = ('rk4', 'exp')
_ONE = np.array([1.0, 0.0, 0.0, 0.0])


def _pure(vector: np.ndarray) -> np.ndarray:
    """(0, v) quaternions (..., 4) from vectors (..., 3)."""
    return np.concatenate([np.zeros(vector.shape[:-1] + (1,)), vector], axis=-1)


def rk4_step_quaternions(omega_base: np.ndarray, dt_s: np.ndarray) -> np.ndarray:
    """RK4 step quaternions (N-1, 4) from rates (N, 3) in rad/s, base_link, and steps (N-1,) s."""
    omega = np.asarray(omega_base, dtype=float)
    half_h = 0.5 * np.asarray(dt_s, dtype=float)[:, None]
    a_start = _pure(half_h * omega[:-1])
    a_mid = _pure(half_h * 0.5 * (omega[:-1] + omega[1:]))
    a_end = _pure(half_h * omega[1:])
    stage2 = quat.multiply(_ONE + 0.5 * a_start, a_mid)     # k2 = q (x) stage2
    stage3 = quat.multiply(_ONE + 0.5 * stage2, a_mid)      # k3 = q (x) stage3
    stage4 = quat.multiply(_ONE + stage3, a_end)            # k4 = q (x) stage4
    return _ONE + (a_start + 2.0 * stage2 + 2.0 * stage3 + stage4) / 6.0


def exp_step_quaternions(omega_base: np.ndarray, dt_s: np.ndarray) -> np.ndarray:
    """Exponential-map step quaternions (N-1, 4) with the two-sample coning correction."""
    omega = np.asarray(omega_base, dtype=float)
    h = np.asarray(dt_s, dtype=float)[:, None]
    phi = h * 0.5 * (omega[:-1] + omega[1:]) + (h * h / 12.0) * np.cross(omega[:-1], omega[1:])
    angle = np.linalg.norm(phi, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(a/2)/a, with its series near zero
    scale = np.where(angle > 1e-8, np.sin(half) / np.where(angle > 0, angle, 1.0),
                     0.5 - angle * angle / 48.0)
    return np.concatenate([np.cos(half), scale * phi], axis=-1)


def step_quaternions(omega_base: np.ndarray, dt_s: np.ndarray, integrator: str) -> np.ndarray:
    """Step quaternions of the named integrator (`rk4` or `exp`)."""
    if integrator == 'rk4':
        return rk4_step_quaternions(omega_base, dt_s)
    if integrator == 'exp':
        return exp_step_quaternions(omega_base, dt_s)
    raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")


def apply_steps(q_start: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """[q_start, q_start (x) s_1, q_start (x) s_1 (x) s_2, ...]: (M+1, 4) for steps (M, 4).

    Blocked prefix product: within blocks of about sqrt(M) steps the running products are
    formed for all blocks at once, then the blocks are chained.
    """
    q_start = np.asarray(q_start, dtype=float)
    count = steps.shape[0]
    if count == 0:
        return q_start[None, :].copy()
    block = max(1, math.isqrt(count))
    n_blocks = -(-count // block)
    padded = np.broadcast_to(_ONE, (n_blocks * block, 4)).copy()
    padded[:count] = steps
    running = padded.reshape(n_blocks, block, 4)
    for j in range(1, block):
        running[:, j] = quat.multiply(running[:, j - 1], running[:, j])
    block_start = np.empty((n_blocks, 4))
    block_start[0] = q_start
    for b in range(1, n_blocks):
        block_start[b] = quat.multiply(block_start[b - 1], running[b - 1, -1])
    q_all = quat.multiply(block_start[:, None, :], running).reshape(-1, 4)[:count]
    return np.concatenate([q_start[None, :], q_all])


def integrate_orientation(q_world_base0: np.ndarray, t_s: np.ndarray, omega_base: np.ndarray,
                          integrator: str = 'rk4') -> np.ndarray:
    """q_world_base (N, 4) at every sample from q at the first one and rates (N, 3) rad/s."""
    dt = np.diff(np.asarray(t_s, dtype=float))
    steps = step_quaternions(omega_base, dt, integrator)
    return quat.normalize(apply_steps(quat.normalize(q_world_base0), steps))


class AttitudeIntegrator:
    """Streaming form of `integrate_orientation`: same results, chunk by chunk.

    The first sample pushed gets q_world_base0; each later sample one step from the one
    before it (across chunk boundaries too).
    """

    def __init__(self, q_world_base0: np.ndarray, integrator: str = 'rk4') -> None:
        step_quaternions(np.zeros((2, 3)), np.zeros(1), integrator)  # validate the name
        self.integrator = integrator
        self._q = quat.normalize(q_world_base0)   # unnormalised running value
        self._last_t: float | None = None
        self._last_omega: np.ndarray | None = None

    def push(self, t_s: np.ndarray, omega_base: np.ndarray) -> np.ndarray:
        """q_world_base (n, 4) for the chunk's samples (t in s, rates (n, 3) rad/s)."""
        t_s = np.asarray(t_s, dtype=float)
        omega = np.asarray(omega_base, dtype=float).reshape(-1, 3)
        if t_s.size == 0:
            return np.empty((0, 4))
        if self._last_t is None:
            q_all = apply_steps(self._q, step_quaternions(omega, np.diff(t_s), self.integrator))
        else:
            times = np.concatenate([[self._last_t], t_s])
            rates = np.concatenate([self._last_omega[None, :], omega])
            q_all = apply_steps(self._q, step_quaternions(rates, np.diff(times),
                                                          self.integrator))[1:]
        self._q = q_all[-1]
        self._last_t = float(t_s[-1])
        self._last_omega = omega[-1].copy()
        return quat.normalize(q_all)
