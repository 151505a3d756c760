"""Offset (bias) correction over a quiet window (METHOD.md, procedure step 1).

gyro bias = window mean of the rates; accelerometer bias = window mean minus the gravity
reading that the initial attitude implies, R0^T (0, 0, g) (specific force, REP-145), so that
a tilt such as the dolly's 23 deg is not removed as if it were an offset.
Modes of the initial attitude:
- `fixed`: from `initial_orientation_rpy_deg` (ZYX roll, pitch, yaw);
- `level`: roll and pitch from the window-mean accelerometer, yaw 0, no accelerometer
  bias (the window mean is taken as pure gravity).

Offset policy, per sensor group (`accel_offset`, `gyro_offset`):
- `window` (default): the bias is estimated over the window as above and removed;
- `none`: a calibrated sensor is trusted: nothing is removed from that group. With
  `accel_offset: none` in fixed mode the accelerometer is taken as it reads, gravity
  included (the at-rest attitude check, core/rest.py, still compares the window's raw mean
  with the stated attitude); in level mode roll and pitch still come from the window mean
  (and level mode removes no accelerometer bias anyway). With `gyro_offset: none` the
  window's mean rate is taken as motion (a hand-held unit is never still) and the turn
  before the window is integrated from the raw rates.
The window is always used (level attitude, the motion check, the at-rest attitude check),
so its motion check applies under both policies.

Implausible offsets: the biases actually removed are checked against the limits of a
calibrated sensor (core/plausibility.implausible_offsets; `accel_offset_warn_m_s2`,
`gyro_offset_warn_deg_s`) and each axis beyond them is a warning in `Offsets.findings`.
"""
from __future__ import annotations

import math
from typing import NamedTuple, Protocol

import numpy as np

from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.constants import STANDARD_GRAVITY
from rollover_kinematics.core.plausibility import (
    ACCEL_OFFSET_WARN_M_S2,
    GYRO_OFFSET_WARN_DEG_S,
    Finding,
    implausible_offsets,
)
from rollover_kinematics.errors import OffsetError

ORIENTATION_MODES = ('fixed', 'level')
OFFSET_POLICIES = ('window', 'none')
MIN_WINDOW_SAMPLES = 10
MAX_WINDOW_GYRO_STD = 0.05    # rad/s: std of |rate| inside the window above this is motion
MAX_WINDOW_ACCEL_STD = 0.5    # m/s^2: the same for |specific force|
MAX_TURN_BEFORE_WINDOW_DEG = 1.0   # the initial attitude holds from the first sample


class Offsets(NamedTuple):
    """What offset correction found."""

    gyro_bias: np.ndarray        # rad/s (3,), base_link
    accel_bias: np.ndarray       # m/s^2 (3,), base_link
    q_world_base0: np.ndarray    # initial attitude (4,), scalar first
    window_samples: int          # samples averaged
    gyro_window_std: np.ndarray   # rad/s (3,): motion or noise inside the window
    accel_window_std: np.ndarray  # m/s^2 (3,)
    gyro_window_mean: np.ndarray = np.zeros(3)    # rad/s (3,): raw mean over the window
    accel_window_mean: np.ndarray = np.zeros(3)   # m/s^2 (3,): raw mean over the window
    gyro_offset: str = 'window'   # the policies applied (OFFSET_POLICIES)
    accel_offset: str = 'window'
    findings: tuple[Finding, ...] = ()   # implausible offsets removed (warnings)


def window_mask(t_s: np.ndarray, window_s: tuple[float, float]) -> np.ndarray:
    """Samples with window[0] <= t - t[0] <= window[1] (seconds from the first sample)."""
    start, end = window_s
    if not end > start:
        raise OffsetError('bias_window_s must be [start, end] with end > start, '
                          f'got {list(window_s)}')
    elapsed = np.asarray(t_s, dtype=float) - float(t_s[0])
    if start < 0 or end > elapsed[-1] + 1e-9:
        raise OffsetError(f'bias_window_s {list(window_s)} lies outside the data, which span '
                          f'0 to {elapsed[-1]:.6g} s from the first sample')
    mask = (elapsed >= start - 1e-12) & (elapsed <= end + 1e-12)
    if mask.sum() < MIN_WINDOW_SAMPLES:
        raise OffsetError(f'bias_window_s {list(window_s)} holds {int(mask.sum())} samples; '
                          f'at least {MIN_WINDOW_SAMPLES} are needed')
    return mask


def check_quiet(gyro_window: np.ndarray, accel_window: np.ndarray,
                window_s: tuple[float, float]) -> None:
    """Raise OffsetError if the window holds motion (std of |rate| or |specific force|)."""
    gyro_std = float(np.std(np.linalg.norm(gyro_window, axis=1)))
    accel_std = float(np.std(np.linalg.norm(accel_window, axis=1)))
    if gyro_std > MAX_WINDOW_GYRO_STD or accel_std > MAX_WINDOW_ACCEL_STD:
        raise OffsetError(
            f'bias_window_s {list(window_s)} contains motion: std of |angular rate| '
            f'{math.degrees(gyro_std):.3g} deg/s (limit {math.degrees(MAX_WINDOW_GYRO_STD):.3g}), '
            f'of |acceleration| {accel_std:.3g} m/s^2 (limit {MAX_WINDOW_ACCEL_STD:g}): '
            f'choose a quiet window before the event')


def check_still_before(t_s: np.ndarray, gyro: np.ndarray, gyro_bias: np.ndarray,
                       window_s: tuple[float, float]) -> None:
    """Raise OffsetError if the body turns before a window that starts after the first
    sample: the initial attitude (fixed or level) is the attitude at the first sample.

    The turn is bounded by the integral of |rate - bias| from the first sample to the
    window's start, in deg.
    """
    elapsed = np.asarray(t_s, dtype=float) - float(t_s[0])
    before = elapsed <= window_s[0]
    if before.sum() < 2:
        return
    rate = np.linalg.norm(gyro[before] - gyro_bias, axis=1)
    turn_deg = math.degrees(float(np.sum(0.5 * (rate[1:] + rate[:-1]) * np.diff(elapsed[before]))))
    if turn_deg > MAX_TURN_BEFORE_WINDOW_DEG:
        raise OffsetError(
            f'the body turns by up to {turn_deg:.3g} deg between the first sample and the bias '
            f'window {list(window_s)}; the initial attitude applies at the first sample: start '
            f'the record at the quiet part (import --start) or move the window to the start')


def level_rpy(mean_specific_force: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch (rad) of a body at rest reading `mean_specific_force` (m/s^2); yaw 0.

    At rest f = g (-sin pitch, sin roll cos pitch, cos roll cos pitch) in base_link.
    """
    fx, fy, fz = (float(v) for v in mean_specific_force)
    return math.atan2(fy, fz), math.atan2(-fx, math.hypot(fy, fz)), 0.0


def estimate_offsets(t_s: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
                     window_s: tuple[float, float], mode: str = 'fixed',
                     initial_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0),
                     gravity: float = STANDARD_GRAVITY, *, accel_offset: str = 'window',
                     gyro_offset: str = 'window',
                     accel_offset_warn_m_s2: float = ACCEL_OFFSET_WARN_M_S2,
                     gyro_offset_warn_deg_s: float = GYRO_OFFSET_WARN_DEG_S) -> Offsets:
    """Biases and initial attitude from the samples inside `window_s`, with the offset
    policies and the implausible-offset warnings of the module doc.

    `gyro` rad/s and `accel` m/s^2 specific force, (N, 3), base_link; `t_s` (N,) in s.
    """
    for name, policy in (('accel_offset', accel_offset), ('gyro_offset', gyro_offset)):
        if policy not in OFFSET_POLICIES:
            raise OffsetError(f"{name} must be one of {', '.join(OFFSET_POLICIES)}, "
                              f'got {policy!r}')
    mask = window_mask(t_s, window_s)
    gyro_window = np.asarray(gyro, dtype=float)[mask]
    accel_window = np.asarray(accel, dtype=float)[mask]
    check_quiet(gyro_window, accel_window, window_s)
    gyro_mean, accel_mean = gyro_window.mean(axis=0), accel_window.mean(axis=0)
    gyro_bias = gyro_mean if gyro_offset == 'window' else np.zeros(3)
    check_still_before(t_s, np.asarray(gyro, dtype=float), gyro_bias, window_s)
    if mode == 'fixed':
        roll, pitch, yaw = np.radians(np.asarray(initial_rpy_deg, dtype=float))
        q0 = quat.from_rpy(roll, pitch, yaw)
    elif mode == 'level':
        q0 = quat.from_rpy(*level_rpy(accel_mean))
    else:
        raise OffsetError(f"initial_orientation_mode must be one of "
                          f"{', '.join(ORIENTATION_MODES)}, got {mode!r}")
    reading = quat.rotate_inverse(q0, np.array([0.0, 0.0, gravity]))
    removed = mode == 'fixed' and accel_offset == 'window'
    accel_bias = accel_mean - reading if removed else np.zeros(3)
    findings = implausible_offsets(gyro_bias, accel_bias,
                                   accel_offset_warn_m_s2=accel_offset_warn_m_s2,
                                   gyro_offset_warn_deg_s=gyro_offset_warn_deg_s,
                                   gravity_reading=reading, window_s=window_s)
    return Offsets(gyro_bias=gyro_bias, accel_bias=accel_bias,
                   q_world_base0=q0, window_samples=int(mask.sum()),
                   gyro_window_std=gyro_window.std(axis=0),
                   accel_window_std=accel_window.std(axis=0), gyro_window_mean=gyro_mean,
                   accel_window_mean=accel_mean, gyro_offset=gyro_offset,
                   accel_offset=accel_offset, findings=tuple(findings))


class OffsetParams(Protocol):
    """What `offsets_from_params` reads (core.params.ReconstructionParams has it)."""

    @property
    def bias_window_s(self) -> tuple[float, float]: ...
    @property
    def initial_orientation_mode(self) -> str: ...
    @property
    def initial_orientation_rpy_deg(self) -> tuple[float, float, float]: ...
    @property
    def gravity(self) -> float: ...
    @property
    def accel_offset(self) -> str: ...
    @property
    def gyro_offset(self) -> str: ...
    @property
    def accel_offset_warn_m_s2(self) -> float: ...
    @property
    def gyro_offset_warn_deg_s(self) -> float: ...


def offsets_from_params(t_s: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
                        params: OffsetParams) -> Offsets:
    """`estimate_offsets` with the window, attitude, policies and limits of `params`
    (the one call of the batch reconstruction and the streaming conditioner)."""
    return estimate_offsets(t_s, gyro, accel, params.bias_window_s,
                            params.initial_orientation_mode, params.initial_orientation_rpy_deg,
                            params.gravity, accel_offset=params.accel_offset,
                            gyro_offset=params.gyro_offset,
                            accel_offset_warn_m_s2=params.accel_offset_warn_m_s2,
                            gyro_offset_warn_deg_s=params.gyro_offset_warn_deg_s)
