"""Attitude from body angular rates (METHOD.md eq. 4-5), vectorised over samples.

dq/dt = 1/2 q (x) (0, w) = 1/2 Omega(w) q is linear in q, so one integration step from
sample k to k+1 is a 4x4 matrix; every term of the RK4 step is a product of right
multiplications by quaternions (Omega(w) q = q (x) (0, w)), so that matrix is itself a right
multiplication, q_{k+1} = q_k (x) s_k, by a step quaternion s_k (not exactly unit for RK4).
The step quaternions are built for all samples at once and composed by a recursive
blocked prefix product (`prefix_products`), so no Python loop runs over samples. Each step
uses its own time step h_k = t_{k+1} - t_k.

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

import numpy as np

from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.errors import ParamError

INTEGRATORS = ('rk4', 'exp')
_ONE = np.array([1.0, 0.0, 0.0, 0.0])


def _pure(vector: np.ndarray) -> np.ndarray:
    """(0, v) quaternions (..., 4) from vectors (..., 3)."""
    return np.concatenate([np.zeros(vector.shape[:-1] + (1,)), vector], axis=-1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for component-first (3, N) arrays."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a . b for component-first (3, N) arrays."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def rk4_step_quaternions(omega_base: np.ndarray, dt_s: np.ndarray) -> np.ndarray:
    """RK4 step quaternions (N-1, 4) from rates (N, 3) in rad/s, base_link, and steps (N-1,) s.

    With u = h/2 w at the start (u1), middle (um, from the mean rate) and end (u2) of a
    step, a = (0, u), and (0, a) (x) (0, b) = (-a.b, a x b), the stages above expand to
        s2 = am + a1 (x) am / 2
        s3 = am - |um|^2 / 2 - |um|^2 a1 / 4
        s4 = a2 + am (x) a2 - |um|^2 a2 / 2 - |um|^2 a1 (x) a2 / 4
        s  = 1 + (a1 + 2 s2 + 2 s3 + s4) / 6,
    i.e. scalar 1 - (u1.um + |um|^2 + um.u2 - |um|^2 u1.u2 / 4) / 6 and vector
    (u1 + 4 um + u2 + u1 x um + um x u2 - |um|^2 (u1 + u2) / 2 - |um|^2 u1 x u2 / 4) / 6.
    (Tested against the stage-by-stage quaternion products of the paper's loop.)
    """
    return _rk4_steps(np.ascontiguousarray(np.asarray(omega_base, dtype=float).T),
                      np.asarray(dt_s, dtype=float)).T


def _rk4_steps(omega: np.ndarray, dt_s: np.ndarray) -> np.ndarray:
    """`rk4_step_quaternions` on component-first arrays: rates (3, N) -> steps (4, N-1)."""
    half_h = 0.5 * dt_s
    u_start = half_h * omega[:, :-1]
    u_end = half_h * omega[:, 1:]
    u_sum = u_start + u_end
    u_mid = 0.5 * u_sum
    mid_sq = _dot(u_mid, u_mid)
    steps = np.empty((4, omega.shape[1] - 1))
    steps[0] = 1.0 - (_dot(u_sum, u_mid) + mid_sq * (1.0 - 0.25 * _dot(u_start, u_end))) / 6.0
    steps[1:] = (u_sum * (1.0 - 0.5 * mid_sq) + 4.0 * u_mid + _cross(u_start, u_mid)
                 + _cross(u_mid, u_end) - (0.25 * mid_sq) * _cross(u_start, u_end)) / 6.0
    return steps


def exp_step_quaternions(omega_base: np.ndarray, dt_s: np.ndarray) -> np.ndarray:
    """Exponential-map step quaternions (N-1, 4) with the two-sample coning correction."""
    return _exp_steps(np.ascontiguousarray(np.asarray(omega_base, dtype=float).T),
                      np.asarray(dt_s, dtype=float)).T


def _exp_steps(omega: np.ndarray, dt_s: np.ndarray) -> np.ndarray:
    """`exp_step_quaternions` on component-first arrays: rates (3, N) -> steps (4, N-1)."""
    h = dt_s
    phi = h * 0.5 * (omega[:, :-1] + omega[:, 1:]) + (h * h / 12.0) * _cross(omega[:, :-1],
                                                                           omega[:, 1:])
    angle = np.sqrt(_dot(phi, phi))
    half = 0.5 * angle
    # sin(a/2)/a, with its series near zero
    scale = np.where(angle > 1e-8, np.sin(half) / np.where(angle > 0, angle, 1.0),
                     0.5 - angle * angle / 48.0)
    steps = np.empty((4, phi.shape[1]))
    steps[0] = np.cos(half)
    steps[1:] = scale * phi
    return steps


def step_quaternions(omega_base: np.ndarray, dt_s: np.ndarray, integrator: str) -> np.ndarray:
    """Step quaternions (N-1, 4) of the named integrator (`rk4` or `exp`)."""
    return _steps(np.ascontiguousarray(np.asarray(omega_base, dtype=float).T),
                  np.asarray(dt_s, dtype=float), integrator).T


def _steps(omega: np.ndarray, dt_s: np.ndarray, integrator: str) -> np.ndarray:
    if integrator == 'rk4':
        return _rk4_steps(omega, dt_s)
    if integrator == 'exp':
        return _exp_steps(omega, dt_s)
    raise ParamError(f"integrator must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")


SCAN_BLOCK = 32   # steps per block of the prefix product
# Up to this many steps the running products are formed one after another in Python
# floats (0.44 us a product) rather than by the blocked scan (about 375 us whatever the
# count below a thousand: 32 numpy products and the recursion); measured crossover
# about 900 steps. A live tick's 10-200 samples take 5-90 us instead of 375.
SEQUENTIAL_STEPS = 512


def prefix_products(steps: np.ndarray) -> np.ndarray:
    """Running products P_k = s_1 (x) s_2 (x) ... (x) s_k, (M, 4) for steps (M, 4)."""
    return _prefix_products(np.ascontiguousarray(np.asarray(steps, dtype=float).T)).T


def _prefix_products(steps: np.ndarray) -> np.ndarray:
    """`prefix_products` on component-first arrays (4, M).

    Recursive blocked scan: the running products inside blocks of SCAN_BLOCK steps are
    formed for all blocks at once (SCAN_BLOCK vectorised products), the blocks' own
    products are scanned the same way, and each block is then premultiplied by the
    product of the blocks before it. About SCAN_BLOCK x log_SCAN_BLOCK(M) numpy calls.
    """
    count = steps.shape[1]
    if count <= max(SEQUENTIAL_STEPS, SCAN_BLOCK):
        return _sequential_products(steps)
    n_blocks = -(-count // SCAN_BLOCK)
    padded = np.zeros((4, n_blocks * SCAN_BLOCK))
    padded[0] = 1.0
    padded[:, :count] = steps
    # layout (4, position in block, block): each position is a contiguous run of blocks
    running = np.ascontiguousarray(padded.reshape(4, n_blocks, SCAN_BLOCK).transpose(0, 2, 1))
    for j in range(1, SCAN_BLOCK):
        running[:, j] = quat.multiply_components(running[:, j - 1], running[:, j])
    before = np.empty((4, n_blocks))
    before[:, 0] = _ONE
    before[:, 1:] = _prefix_products(running[:, -1, :-1])
    combined = quat.multiply_components(before[:, None, :], running)   # (4, block, n_blocks)
    return combined.transpose(0, 2, 1).reshape(4, -1)[:, :count]


def _sequential_products(steps: np.ndarray) -> np.ndarray:
    """Running products of a few steps (4, M), one after another in Python floats: the
    same operations, in the same order, as `quat.multiply_components` on each pair (so
    the same IEEE results), without a numpy call per product (a live tick's 10-20 steps)."""
    w, x, y, z = (list(row) for row in np.asarray(steps, dtype=float).tolist())
    for k in range(1, len(w)):
        p0, p1, p2, p3 = w[k - 1], x[k - 1], y[k - 1], z[k - 1]
        q0, q1, q2, q3 = w[k], x[k], y[k], z[k]
        w[k] = p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3
        x[k] = p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2
        y[k] = p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1
        z[k] = p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0
    return np.array([w, x, y, z], dtype=float).reshape(4, -1)


def apply_steps(q_start: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """[q_start, q_start (x) s_1, q_start (x) s_1 (x) s_2, ...]: (M+1, 4) for steps (M, 4)."""
    return _apply_steps(np.asarray(q_start, dtype=float),
                        np.ascontiguousarray(np.asarray(steps, dtype=float).T)).T


def _apply_steps(q_start: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """`apply_steps` on component-first arrays: steps (4, M) -> q (4, M+1)."""
    out = np.empty((4, steps.shape[1] + 1))
    out[:, 0] = q_start
    if steps.shape[1]:
        out[:, 1:] = quat.multiply_components(q_start[:, None], _prefix_products(steps))
    return out


def _normalized_rows(q_components: np.ndarray) -> np.ndarray:
    """(4, N) component-first -> (N, 4) unit quaternions."""
    return (q_components / np.sqrt(np.einsum('ij,ij->j', q_components, q_components))).T


def integrate_orientation(q_world_base0: np.ndarray, t_s: np.ndarray, omega_base: np.ndarray,
                          integrator: str = 'rk4') -> np.ndarray:
    """q_world_base (N, 4) at every sample from q at the first one and rates (N, 3) rad/s."""
    omega = np.ascontiguousarray(np.asarray(omega_base, dtype=float).T)
    steps = _steps(omega, np.diff(np.asarray(t_s, dtype=float)), integrator)
    return _normalized_rows(_apply_steps(quat.normalize(q_world_base0), steps))


class AttitudeIntegrator:
    """Streaming form of `integrate_orientation`: same results, chunk by chunk.

    The first sample pushed gets q_world_base0; each later sample one step from the one
    before it (across chunk boundaries too).
    """

    def __init__(self, q_world_base0: np.ndarray, integrator: str = 'rk4') -> None:
        _steps(np.zeros((3, 2)), np.zeros(1), integrator)  # validate the name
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
        if self._last_t is None or self._last_omega is None:
            times, rates = t_s, omega
        else:
            times = np.concatenate([[self._last_t], t_s])
            rates = np.concatenate([self._last_omega[None, :], omega])
        steps = _steps(np.ascontiguousarray(rates.T), np.diff(times), self.integrator)
        q_all = _apply_steps(self._q, steps)
        if self._last_t is not None:
            q_all = q_all[:, 1:]
        self._q = q_all[:, -1].copy()
        self._last_t = float(t_s[-1])
        self._last_omega = omega[-1].copy()
        return _normalized_rows(q_all)
