"""Causal mode aligned in time (issue 9): the filters' delays, and what is done about them.

Causal mode runs only the forward J211 section (core/cfc.py `CausalCfcFilter`): no
look-ahead, so it can run live, but each channel is late by its section's group delay.

Group delay of the section H(z) = B(z) / A(z) at DC (the phase slope at 0 of the
numerator minus that of the denominator; exact for any biquad):

    tau0 = sum_k k b_k / sum_k b_k - sum_k k a_k / sum_k a_k               [samples]

For the J211 section b = a0 (1, 2, 1) and a = (1, -b1, -b2) this is

    tau0 = 1 - (a1 + 2 a2) / (1 + a1 + a2) = 1 / (sqrt(2) wa),  wa = tan(pi 2.0775 CFC T),

the prewarped analogue sqrt(2) / wc: CFC 60 at 10 kHz 18.048 samples = 1.805 ms, CFC 1000
0.925 samples = 0.0925 ms (checked against scipy.signal.group_delay in test_causal.py).
The group delay grows with frequency (CFC 60 at 10 kHz: +0.6 % at 10 Hz, +13 % at 50 Hz),
but over the motion's band the section is a pure delay to second order: the impulse
response's second central moment is zero (Butterworth), so for a smooth input

    y(t) = x(t - tau0) - (mu3 / 6) x'''(t - tau0) + ...,   mu3 = -2 sqrt(2) / wc^3

(CFC 60: -mu3 / 6 = 9.8e-10 s^3; gravity seen by a body rolling at w: |x'''| = g w^3,
0.08 mm/s^2 at 20 rad/s). The measured impulse-response moments are in the tests.

The model, with tau_a, tau_g the accelerometer and gyro delays and Delta = tau_a - tau_g:

    f^(t) = f(t - tau_a)                       filtered specific force, body
    w^(t) = w(t - tau_g)                       filtered body rate
    q^(t) = q(t - tau_g)                       RK4 of w^ from q^(t0) = q0 (x) exp(-w0 tau_g / 2)

Uncorrected (alignment 'none', the causal mode as it was): gravity is removed with q^(t),
which is Delta ahead of f^(t):

    a_none(t) = M(q^(t)) f^(t) - g_up = a(t - tau_a) + (M(q(t - tau_g)) M(q(t - tau_a))^T - I)
                                                          (a + g_up)(t - tau_a)

an error of about |w| Delta g that integrates twice (0.30 m on the dolly at 3 s). For a
steady roll the rate passes its filter unchanged and q^ = q exactly, so the mismatch is
tau_a: 2 g sin(w tau_a / 2) T^2 / 2 = 0.50 m at 1 rev/s after 3 s (test_causal.py).

Aligned (alignment 'gravity'): gravity is removed with the attitude Delta earlier,
interpolated (nlerp) in a short history of q^,

    a^(t) = M(q^(t - Delta)) f^(t) - g_up = a(t - tau_a)
    v^(t) = v0 + int a^ = v(t - tau_a),       p^(t) = -v0 tau_a + int v^ = p(t - tau_a)

(the initial values are those of the instant described, t0 - tau, with the past assumed
steady as the filters assume it at their start). These describe earlier instants than
their stamps: the attitude tau_g, velocity and position tau_a.

Predicted (alignment 'predict', the default in causal mode): each output is carried
forward to its stamp from quantities known at t (causal, no latency added):

    q(t) = q^(t) (x) exp((0, w^(t) tau_g) / 2)
    v(t) = v^(t) + a^(t) tau_a
    p(t) = p^(t) + v^(t) tau_a + a^(t) tau_a^2 / 2

with truncation residuals |dw/dt| tau_g^2 / 2 (attitude), |da/dt| tau_a^2 / 2 (velocity)
and |da/dt| tau_a^3 / 6 (position): at the dolly's peaks (60 rad/s^2, 5600 m/s^3)
1.5e-5 deg, 9.1 mm/s and 5 um. The acceleration and rate outputs (accel_world, accel_base,
gyro_base) are not
predicted (that would need their derivatives, i.e. amplify their noise): they stay the
filtered values, late by tau_a and tau_g. With a lever arm (imu_position_base) the rates
and angular accelerations used to move the accelerations to the CG are delayed by Delta
too, so that w x (w x r) and alpha x r describe the accelerometer's instant.

Measured (bench/causal.py; simulated dolly, 10 kHz, config/j2114_dolly.yaml), max error of
CG displacement / attitude up to 3 s:
    clean:             zero-phase 2.5e-6 m / 2.9e-6 deg; 'none' 0.30 m / 0.043 deg;
                       'predict' 1.9e-5 m / 1.2e-5 deg (velocity 9.8 mm/s: the jerk term)
    realistic, seed 0: zero-phase 0.0098 m / 0.0063 deg; 'none' 0.30 m / 0.042 deg;
                       'predict' 0.0098 m / 0.0064 deg (1.0x zero-phase)
Clean, the residual is the prediction's truncation above plus the filters' departure from a
pure delay; with the realistic errors it is the noise, as in zero-phase (the causal
section's 2-pole roll-off passes more of the ringing, which integrates to almost nothing).
The velocity prediction passes the acceleration's noise on as noise x tau_a (realistic:
0.024 m/s peak against 0.010 m/s zero-phase; with a lever arm the CG acceleration itself
carries the unfiltered alpha x r of the CFC 1000 rates, in zero-phase too, and the peak
velocity error becomes 0.41 m/s; displacement is unaffected, 0.012 m).

Restamping the outputs by the instant they describe (t - tau) was weighed and not
offered: pose would carry two instants (q at t - tau_g, p at t - tau_a) in one Odometry,
the stamps would fall between input stamps (off the recorder's and the truth's grid),
and the prediction reaches the same accuracy at the input stamps (bench/causal.py).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.cfc import Biquad, cfc_coefficients, check_cfc_rate
from rollover_kinematics.core.params import ReconstructionParams
from rollover_kinematics.errors import ParamError

ALIGNMENTS = ('none', 'gravity', 'predict')
DEFAULT_ALIGNMENT = 'predict'


def dc_group_delay_samples(section: Biquad) -> float:
    """Group delay of the section at DC, samples: sum k b_k / sum b_k - sum k a_k / sum a_k."""
    b, a = (np.asarray(c, dtype=float) for c in section)
    return float(np.arange(b.size) @ b / b.sum() - np.arange(a.size) @ a / a.sum())


class CausalDelays(NamedTuple):
    """DC group delays of the causal accelerometer and gyro sections, s."""

    accel_s: float
    gyro_s: float

    @property
    def gravity_s(self) -> float:
        """Delta = tau_a - tau_g: how much earlier the attitude for gravity removal is read."""
        return self.accel_s - self.gyro_s


def causal_delays(params: ReconstructionParams, rate_hz: float) -> CausalDelays:
    """tau_a and tau_g (s) of the causal CFC sections of `params` at `rate_hz`."""
    check_cfc_rate(params.accel_cfc, rate_hz)
    check_cfc_rate(params.gyro_cfc, rate_hz)
    return CausalDelays(
        dc_group_delay_samples(cfc_coefficients(params.accel_cfc, rate_hz)) / rate_hz,
        dc_group_delay_samples(cfc_coefficients(params.gyro_cfc, rate_hz)) / rate_hz)


class CausalAlignment(NamedTuple):
    """What the causal kinematics do about the delays: `mode` in ALIGNMENTS."""

    delays: CausalDelays
    mode: str
    rate_hz: float


def causal_alignment(params: ReconstructionParams, rate_hz: float,
                     mode: str = DEFAULT_ALIGNMENT) -> CausalAlignment:
    """The alignment of causal mode at `rate_hz` (raises ParamError for an unknown mode)."""
    if mode not in ALIGNMENTS:
        raise ParamError(f"alignment must be one of {', '.join(ALIGNMENTS)}, got {mode!r}")
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise ParamError(f'causal mode needs the sample rate, got {rate_hz!r}')
    return CausalAlignment(causal_delays(params, rate_hz), mode, float(rate_hz))


def rotation_vector_quaternion(phi: np.ndarray) -> np.ndarray:
    """exp((0, phi) / 2) (..., 4) for rotation vectors phi (..., 3), rad."""
    phi = np.asarray(phi, dtype=float)
    angle = np.linalg.norm(phi, axis=-1)
    half = 0.5 * angle
    # sin(a/2)/a, with its series near zero
    scale = np.where(angle > 1e-8, np.sin(half) / np.where(angle > 0, angle, 1.0),
                     0.5 - angle * angle / 48.0)
    return np.concatenate([np.cos(half)[..., None], scale[..., None] * phi], axis=-1)


def steady_past(rate_hz: float, span_s: float) -> tuple[np.ndarray, int]:
    """Offsets (s, < 0, oldest first) from the first sample of the virtual samples a
    History needs to be read `span_s` before it, at the nominal step; and their count.

    Their values are those of a steady past (what the causal filters assume at their
    start): the first rate held, the attitude turned back by it."""
    count = int(math.ceil(span_s * rate_hz)) + 2
    return -np.arange(count, 0, -1) / rate_hz, count


class History:
    """Recent rows (t, value) of a stream, read at earlier times by linear interpolation.

    `read(times)` needs every time to lie within the rows held (the caller seeds the rows
    before the first sample, see `steady_past`); `trim(keep_after_s)` drops the rows not
    needed for reads at or after that time. Reads depend only on the two rows around each
    time, so they do not depend on how the stream was chunked.
    """

    def __init__(self, t_s: np.ndarray, values: np.ndarray) -> None:
        self.t_s = np.asarray(t_s, dtype=float)
        self.values = np.asarray(values, dtype=float)

    def append(self, t_s: np.ndarray, values: np.ndarray) -> None:
        self.t_s = np.concatenate([self.t_s, np.asarray(t_s, dtype=float)])
        self.values = np.concatenate([self.values, np.asarray(values, dtype=float)])

    def read(self, times_s: np.ndarray) -> np.ndarray:
        """Values at `times_s` (m,): (1 - u) v[i] + u v[i+1] with t[i] <= time <= t[i+1]."""
        times = np.asarray(times_s, dtype=float)
        index = np.clip(np.searchsorted(self.t_s, times, side='right') - 1, 0,
                        self.t_s.size - 2)
        t_lo, t_hi = self.t_s[index], self.t_s[index + 1]
        span = t_hi - t_lo
        u = np.where(span > 0, (times - t_lo) / np.where(span > 0, span, 1.0), 1.0)[:, None]
        return (1.0 - u) * self.values[index] + u * self.values[index + 1]

    def trim(self, keep_after_s: float) -> None:
        """Keep the rows a read at `keep_after_s` or later can need."""
        first = max(int(np.searchsorted(self.t_s, keep_after_s, side='right')) - 1, 0)
        first = min(first, max(self.t_s.size - 2, 0))
        self.t_s, self.values = self.t_s[first:], self.values[first:]


def nlerp(history: History, times_s: np.ndarray) -> np.ndarray:
    """Unit quaternions at `times_s` from a History of unit quaternions (sign-continuous).

    Normalised linear interpolation between neighbouring samples; over one 0.1 ms step at
    20 rad/s (2 mrad) its angle differs from slerp's by under 1e-9 rad.
    """
    return quat.normalize(history.read(times_s))


def predict_attitude(q_late: np.ndarray, gyro_late: np.ndarray, ahead_s: float) -> np.ndarray:
    """q(t) = q^ (x) exp((0, w^ tau) / 2): the attitude carried `ahead_s` on by its rate."""
    return quat.multiply(q_late, rotation_vector_quaternion(np.asarray(gyro_late) * ahead_s))


def predict_velocity(v_late: np.ndarray, a_late: np.ndarray, ahead_s: float) -> np.ndarray:
    """v(t) = v^ + a^ tau."""
    return v_late + a_late * ahead_s


def predict_position(p_late: np.ndarray, v_late: np.ndarray, a_late: np.ndarray,
                     ahead_s: float) -> np.ndarray:
    """p(t) = p^ + v^ tau + a^ tau^2 / 2."""
    return p_late + v_late * ahead_s + a_late * (0.5 * ahead_s * ahead_s)
