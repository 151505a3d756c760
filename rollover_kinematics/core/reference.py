"""The paper's algorithm as written, one sample at a time: the baseline of tests and benchmarks.

Slow on purpose (a Python loop over samples); `core.attitude` must reproduce it.
"""
from __future__ import annotations

import numpy as np

from rollover_kinematics.core import quaternion as quat


def rk4_loop(q_world_base0: np.ndarray, t_s: np.ndarray, omega_base: np.ndarray) -> np.ndarray:
    """Eq. (4)-(5): one RK4 step per sample pair, w(t + h/2) the mean of the two samples.

    q_world_base (N, 4) from rates (N, 3) in rad/s, base_link, at times t_s (N,) in s.
    """
    def rate(q, w):
        return 0.5 * quat.multiply(q, np.r_[0.0, w])
    q = np.array(q_world_base0, float)
    out = [q]
    for k in range(len(t_s) - 1):
        h = t_s[k + 1] - t_s[k]
        w_mid = 0.5 * (omega_base[k] + omega_base[k + 1])
        k1 = h * rate(q, omega_base[k])
        k2 = h * rate(q + k1 / 2, w_mid)
        k3 = h * rate(q + k2 / 2, w_mid)
        k4 = h * rate(q + k3, omega_base[k + 1])
        q = q + (k1 + 2 * k2 + 2 * k3 + k4) / 6
        out.append(q)
    return quat.normalize(np.array(out))
