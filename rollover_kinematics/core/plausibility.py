"""Plausibility checks: physically impossible data and implausible offsets (issue 8, part B).

Pure functions returning `Finding`s; each carries a level, 'error' (the data cannot be
right) or 'warning' (probably wrong, worth a look), and the callers decide what to do with
it. Inputs in SI units and base_link axes (rad/s, m/s^2 specific force), as in the core.

Rules:
- stuck channel (`stuck_channels`): a channel holding one value over the whole record is
  an 'error' (no real sensor reads exactly constant through a test: a dead or unconnected
  channel, a zero-filled column); a run of identical values at the start or at the end of
  the record of at least STUCK_MIN_SAMPLES samples *and* STUCK_MIN_S seconds is a
  'warning' (a sensor that died or was cut during the test and whose last value was
  repeated, a pre-trigger buffer that was never filled). The real enDAQ record in
  shared/data/real/impack_4mps_sphere_2 (three sensors at 2 to 20 kHz) has no run of
  identical values longer than 9 samples. Both thresholds must be met: 100 samples are
  5 ms at 20 kHz, so the 10 ms rule governs fast records and the count slow ones (100 ms
  at 1 kHz). Runs at the channel's extreme *inside* the record (clipped peaks) are
  core/quality.py's saturation finding and are not repeated here; a run at an end is
  flagged here whatever its value (and the message says when it is the channel's
  extreme). quality.py's run finding is written inline in its `_saturation` (runs at the
  extreme, ends excluded), so it cannot be imported; `end_runs` is the small helper for
  the ends;
- a noise-free record (`noise_free_rest`, applied by `check_imu`): where *all six*
  channels hold their values (to rounding, CONSTANT_RTOL) over such a run at an end of the
  record and read a body at rest (|w| <= REST_RATE_DEG_S, |f| within REST_FORCE_TOL of g),
  the source is noise-free: a real sensor at rest shows noise on every channel, a
  simulation (rollover_kinematics.sim without add_sensor_noise) starts with 0.5 s of
  exactly constant values and may end at rest. In a noise-free record identical values
  are no evidence of a fault (a pure roll has pitch and yaw rates of exactly 0, free
  flight a specific force of exactly 0), so its end runs are not flagged; a channel
  constant over the whole record is still an error unless the whole record is that rest.
  What is flagged: a channel constant over the whole record while another varies; in a
  record without such a rest (real data: noise on every channel), every end run; all
  channels frozen at values that are no rest (the zeros of a pre-trigger buffer never
  filled, a logger frozen in motion). What this cannot tell: a channel that froze at an
  end of a noise-free record;
- out of range (`out_of_range`): |acceleration| > MAX_ACCEL_G (2000 g: beyond the range of
  any crash accelerometer at the CG) or |angular rate| > MAX_RATE_DEG_S (50 000 deg/s:
  beyond any crash-test angular-rate sensor) on any sample is an 'error' (usually a unit
  error: m/s^2 read as g, deg/s read as rad/s);
- offsets (`implausible_offsets`): a calibrated sensor at rest has a small zero offset. An
  accelerometer bias beyond +-`accel_offset_warn_m_s2` (1.0 m/s^2) or a gyro bias beyond +-
  `gyro_offset_warn_deg_s` (1.0 deg/s) on an axis is a 'warning' naming the axis, the
  value and the likely causes: for an accelerometer wrong --axes, a wrong initial
  attitude, a missing parameter file (defaults used) or motion in the bias window; for a
  gyro (whose offset neither the axes nor the attitude change in size) motion in the bias
  window, a missing parameter file (a default window that is not quiet) or a zero-rate
  offset the lab did not remove. With `gravity_reading` (the window reading the initial
  attitude implies, R0^T (0, 0, g), core/offsets.py) an accelerometer bias of minus that
  reading (a record the lab zeroed before the test, io/axes.py: the window reads about 0)
  is the documented case and no finding, and a bias of about twice minus it on an axis
  (gravity read with the wrong sign) names the axes as the cause.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple, Protocol

import numpy as np

from rollover_kinematics.core.constants import STANDARD_GRAVITY
from rollover_kinematics.core.quality import CHANNELS
from rollover_kinematics.errors import DataError

LEVELS = ('error', 'warning')
STUCK_MIN_SAMPLES = 100
STUCK_MIN_S = 0.01
MAX_ACCEL_G = 2000.0
MAX_RATE_DEG_S = 50_000.0
ACCEL_OFFSET_WARN_M_S2 = 1.0
GYRO_OFFSET_WARN_DEG_S = 1.0
CONSTANT_RTOL = 1e-9           # a noise-free source: steady to rounding (x max(1, |value|))
REST_RATE_DEG_S = 5.0          # |w| of a body at rest (a MEMS gyro's zero-rate offset)
REST_FORCE_TOL = 0.05          # | |f| / g - 1 | of a body at rest
AXES = ('x', 'y', 'z')
OFFSET_CAUSES = ('wrong --axes (j211 or rep103), a wrong initial attitude '
                 '(initial_orientation_rpy_deg), a missing parameter file (defaults used) '
                 'or motion in the bias window')
GYRO_OFFSET_CAUSES = ('motion in the bias window, a missing parameter file (the default '
                      'window is not quiet) or a zero-rate offset the lab did not remove')


class Finding(NamedTuple):
    """One implausible property of the data."""

    channel: str            # e.g. 'gyro_x', 'accel_z'
    value: float            # the stuck value, the largest |value| beyond range (signed) or
                            # the offset, in the channel's SI unit (rad/s, m/s^2)
    start_s: float | None   # span, s from the first sample; None when there is no span
    end_s: float | None     # (an offset is estimated over the bias window, if given)
    level: str              # 'error' | 'warning'
    message: str            # one line, names the channel, the value and the span
    kind: str = ''          # 'stuck', 'range' or 'offset'


class ChannelSequence(Protocol):
    """Channels (N,) by index, each read when indexed (a list of arrays, or a
    core.store.Channels reading a store)."""

    def __len__(self) -> int: ...
    def __getitem__(self, j: int, /) -> np.ndarray: ...


def _t_s(stamps_ns: np.ndarray) -> np.ndarray:
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    return (stamps - stamps[0]) * 1e-9


def _columns(values: np.ndarray, names: Sequence[str]) -> np.ndarray:
    data = np.asarray(values, dtype=float)
    if data.ndim == 1:
        data = data[:, None]
    if data.shape[1] != len(names):
        raise ValueError(f'{data.shape[1]} columns of values but {len(names)} channel names '
                         f'({", ".join(names)})')      # a caller's bug, not bad data
    return data


def end_runs(channel: np.ndarray) -> tuple[int, int]:
    """(leading, trailing) run lengths of identical values of a 1-D channel, in samples.

    A constant channel gives (N, N). NaN never equals anything, so it ends a run.
    """
    x = np.asarray(channel)
    if x.size == 0:
        return 0, 0
    changes = np.flatnonzero(x[1:] != x[:-1])
    if changes.size == 0:
        return x.size, x.size
    return int(changes[0] + 1), int(x.size - 1 - changes[-1])


def _unit(name: str) -> tuple[str, float]:
    """Display unit and factor from SI for a channel name."""
    if name.startswith('gyro'):
        return 'deg/s', 180.0 / math.pi
    if name.startswith('accel'):
        return 'g', 1.0 / STANDARD_GRAVITY
    return '', 1.0


def _show(name: str, value: float) -> str:
    unit, factor = _unit(name)
    si = {'deg/s': 'rad/s', 'g': 'm/s^2'}.get(unit, '')
    if not unit:
        return f'{value:.6g}'
    return f'{value * factor:.6g} {unit} ({value:.6g} {si})'


def _steady(channel: np.ndarray, reverse: bool) -> int:
    """Samples from the start (or end) over which the channel stays within rounding
    (CONSTANT_RTOL) of its first (or last) value."""
    rows = channel[::-1] if reverse else channel
    tolerance = CONSTANT_RTOL * max(1.0, abs(float(rows[0])))
    moved = np.flatnonzero(~(np.abs(rows - rows[0]) <= tolerance))
    return int(moved[0]) if moved.size else int(rows.shape[0])


def noise_free_rest(stamps_ns: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
                    gravity: float = STANDARD_GRAVITY, min_samples: int = STUCK_MIN_SAMPLES,
                    min_s: float = STUCK_MIN_S) -> tuple[int, int]:
    """(leading, trailing) samples over which all six channels hold their values (to
    rounding) and read a body at rest (module doc); 0 for an end where that span is
    shorter than the stuck-run thresholds or reads no rest. `gyro` rad/s, `accel` m/s^2."""
    return _rest(_t_s(stamps_ns), _split(gyro, accel), gravity, min_samples, min_s)


def _split(gyro: np.ndarray, accel: np.ndarray) -> list[np.ndarray]:
    """The six channels of (N, 3) rates and (N, 3) specific force, as views."""
    return [np.asarray(group, float)[:, j] for group in (gyro, accel) for j in range(3)]


def _rest(t_s: np.ndarray, channels: ChannelSequence, gravity: float,
          min_samples: int = STUCK_MIN_SAMPLES, min_s: float = STUCK_MIN_S) -> tuple[int, int]:
    """`noise_free_rest` over six channels (each (N,), read one at a time): a row moves
    when any channel does, so the steady span is the shortest of the channels'."""
    n = t_s.size
    counts, first, last = [n, n], np.zeros(6), np.zeros(6)
    for j in range(6):
        channel = channels[j]
        if not n:
            break
        counts = [min(counts[0], _steady(channel, False)), min(counts[1], _steady(channel, True))]
        first[j], last[j] = channel[0], channel[-1]
    spans = []
    for reverse, count in zip((False, True), counts if n else (0, 0)):
        row = (last if reverse else first) if count else np.zeros(6)
        span = float(t_s[-1] - t_s[-count]) if reverse else float(t_s[count - 1] - t_s[0]) \
            if count else 0.0
        at_rest = (np.linalg.norm(row[:3]) <= math.radians(REST_RATE_DEG_S)
                   and abs(np.linalg.norm(row[3:]) / gravity - 1.0) <= REST_FORCE_TOL)
        spans.append(count if at_rest and count >= max(min_samples, 2) and span >= min_s
                     else 0)
    return spans[0], spans[1]


def stuck_channels(stamps_ns: np.ndarray, values: np.ndarray,
                   names: Sequence[str] = CHANNELS, min_samples: int = STUCK_MIN_SAMPLES,
                   min_s: float = STUCK_MIN_S, rest: tuple[int, int] = (0, 0)
                   ) -> list[Finding]:
    """Channels constant over the whole record ('error') or holding one value over a run of
    at least `min_samples` samples and `min_s` s at the start or end ('warning').

    `stamps_ns` int64 (N,), `values` (N, k) with k = len(names), any unit. `rest`: the
    (leading, trailing) samples of a noise-free rest (`noise_free_rest`): with one, no end
    run is flagged (a noise-free record), nor a whole-record run when the rest spans the
    record.
    """
    data = _columns(values, names)
    return _stuck(_t_s(stamps_ns), [data[:, j] for j in range(len(names))], names,
                  min_samples, min_s, rest)


def _stuck(t_s: np.ndarray, channels: ChannelSequence, names: Sequence[str],
           min_samples: int, min_s: float, rest: tuple[int, int]) -> list[Finding]:
    """`stuck_channels` over channels (N,) read one at a time."""
    n = t_s.size
    found = []
    for column, name in enumerate(names):
        channel = channels[column]
        lead, trail = end_runs(channel)
        if n >= 2 and lead == n:
            if rest[0] < n:
                found.append(Finding(name, float(channel[0]), 0.0, float(t_s[-1]), 'error',
                                     f'{name} holds one value, {_show(name, channel[0])}, over '
                                     f'the whole record ({n} samples, {t_s[-1]:.6f} s): a dead '
                                     f'or unconnected channel', 'stuck'))
            continue
        finite = channel[np.isfinite(channel)]
        extremes = (finite.min(), finite.max()) if finite.size else ()
        del finite
        for where, count, first, last in (('start', lead, 0, lead - 1),
                                          ('end', trail, n - trail, n - 1)):
            span = float(t_s[last] - t_s[first])
            if count < max(min_samples, 2) or span < min_s or any(rest):
                continue
            value = float(channel[first])
            extreme = ' (the channel\'s extreme: clipped?)' if value in extremes else ''
            found.append(Finding(
                name, value, float(t_s[first]), float(t_s[last]), 'warning',
                f'{name} holds one value, {_show(name, value)}{extreme}, for {count} samples '
                f'at the {where} of the record ({t_s[first]:.6f} to {t_s[last]:.6f} s): a '
                f'stuck or disconnected sensor, or a sensor at rest quieter than its '
                f'quantisation step', 'stuck'))
    return found


def out_of_range(stamps_ns: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
                 gyro_names: Sequence[str] = CHANNELS[:3],
                 accel_names: Sequence[str] = CHANNELS[3:],
                 max_accel_g: float = MAX_ACCEL_G,
                 max_rate_deg_s: float = MAX_RATE_DEG_S) -> list[Finding]:
    """'error' per channel with a sample beyond the range of any crash sensor.

    `gyro` rad/s and `accel` m/s^2, (N, 3). The finding's value is the sample of largest
    magnitude (signed, SI); its span runs from the first to the last sample beyond range.
    """
    gyro_columns, accel_columns = _columns(gyro, gyro_names), _columns(accel, accel_names)
    channels = ([gyro_columns[:, j] for j in range(len(gyro_names))]
                + [accel_columns[:, j] for j in range(len(accel_names))])
    return _beyond(_t_s(stamps_ns), channels, gyro_names, accel_names, max_accel_g,
                   max_rate_deg_s)


def _beyond(t_s: np.ndarray, channels: ChannelSequence, gyro_names: Sequence[str],
            accel_names: Sequence[str], max_accel_g: float = MAX_ACCEL_G,
            max_rate_deg_s: float = MAX_RATE_DEG_S) -> list[Finding]:
    """`out_of_range` over the rate channels then the specific-force channels (N,)."""
    found = []
    groups = ((range(len(gyro_names)), gyro_names, math.radians(max_rate_deg_s),
               f'{max_rate_deg_s:g} deg/s', 'deg/s read as rad/s?'),
              (range(len(gyro_names), len(gyro_names) + len(accel_names)), accel_names,
               max_accel_g * STANDARD_GRAVITY, f'{max_accel_g:g} g', 'm/s^2 read as g?'))
    for indices, names, limit, limit_text, cause in groups:
        for index, name in zip(indices, names):
            channel = channels[index]
            beyond = np.flatnonzero(np.abs(channel) > limit)
            if not beyond.size:
                continue
            peak = float(channel[beyond[np.argmax(np.abs(channel[beyond]))]])
            first, last = float(t_s[beyond[0]]), float(t_s[beyond[-1]])
            found.append(Finding(
                name, peak, first, last, 'error',
                f'{name} reaches {_show(name, peak)}, beyond the {limit_text} of any crash-test '
                f'sensor, on {beyond.size} samples from {first:.6f} to {last:.6f} s: a unit '
                f'error ({cause}) or a corrupt record', 'range'))
    return found


def implausible_offsets(gyro_bias: np.ndarray, accel_bias: np.ndarray, *,
                        accel_offset_warn_m_s2: float = ACCEL_OFFSET_WARN_M_S2,
                        gyro_offset_warn_deg_s: float = GYRO_OFFSET_WARN_DEG_S,
                        gravity_reading: np.ndarray | None = None,
                        window_s: tuple[float, float] | None = None) -> list[Finding]:
    """'warning' per axis whose bias no calibrated sensor has.

    `gyro_bias` rad/s (3,), `accel_bias` m/s^2 (3,), base_link (core.offsets.Offsets
    gyro_bias, accel_bias). `gravity_reading` m/s^2 (3,): the window reading implied by the
    initial attitude, R0^T (0, 0, g), if known. `window_s`: the bias window, the findings'
    span.
    """
    gyro_bias = np.asarray(gyro_bias, dtype=float).reshape(3)
    accel_bias = np.asarray(accel_bias, dtype=float).reshape(3)
    start, end = (None, None) if window_s is None else (float(window_s[0]), float(window_s[1]))
    window = '' if window_s is None else f' (bias window {start:g} to {end:g} s)'
    found = []
    gyro_limit = math.radians(gyro_offset_warn_deg_s)
    for axis, bias in zip(AXES, gyro_bias):
        if abs(bias) > gyro_limit:
            name = f'gyro_{axis}'
            found.append(Finding(name, float(bias), start, end, 'warning',
                                 f'{name} offset {_show(name, bias)}{window} is beyond +-'
                                 f'{gyro_offset_warn_deg_s:g} deg/s, more than a calibrated '
                                 f'gyro has; likely causes: {GYRO_OFFSET_CAUSES}', 'offset'))
    reading = None if gravity_reading is None else np.asarray(gravity_reading, float).reshape(3)
    if reading is not None and np.all(np.abs(accel_bias + reading) <= accel_offset_warn_m_s2):
        return found                   # a zeroed record: the window reads about 0
    for axis, bias, index in zip(AXES, accel_bias, range(3)):
        if abs(bias) <= accel_offset_warn_m_s2:
            continue
        name = f'accel_{axis}'
        causes = OFFSET_CAUSES
        if (reading is not None and abs(reading[index]) > accel_offset_warn_m_s2
                and abs(bias + 2.0 * reading[index]) <= accel_offset_warn_m_s2):
            causes = (f'the axis reads gravity with the wrong sign (expected '
                      f'{reading[index]:.4g} m/s^2): wrong --axes (j211 or rep103)')
        found.append(Finding(name, float(bias), start, end, 'warning',
                             f'{name} offset {bias:.4g} m/s^2 ({bias / STANDARD_GRAVITY:.3g} g)'
                             f'{window} is beyond +-{accel_offset_warn_m_s2:g} m/s^2, more than a '
                             f'calibrated accelerometer has; likely causes: {causes}', 'offset'))
    return found


def check_imu(stamps_ns: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
              names: Sequence[str] = CHANNELS, gravity: float = STANDARD_GRAVITY
              ) -> list[Finding]:
    """`stuck_channels` (a noise-free rest at an end exempted, `noise_free_rest`) and
    `out_of_range` over the six IMU channels (gyro rad/s, accel m/s^2, (N, 3) each,
    base_link); `names` gyro x, y, z then accel x, y, z."""
    return check_channels(stamps_ns, _split(gyro, accel), names, gravity)


def check_channels(stamps_ns: np.ndarray, channels: ChannelSequence,
                   names: Sequence[str] = CHANNELS, gravity: float = STANDARD_GRAVITY
                   ) -> list[Finding]:
    """`check_imu` over the six channels (N,) of `channels` (gyro x, y, z, accel x, y, z),
    each read when needed (a core.store.Channels reads them from a store)."""
    t_s = _t_s(stamps_ns)
    rest = _rest(t_s, channels, gravity)
    return (_stuck(t_s, channels, names, STUCK_MIN_SAMPLES, STUCK_MIN_S, rest)
            + _beyond(t_s, channels, names[:3], names[3:]))


ALLOW = {'stuck': ('allow_stuck', '--allow-stuck'),
         'range': ('allow_out_of_range', '--allow-out-of-range')}


def judge(findings: Sequence[Finding], source: str, allowed: Sequence[str] = ()
          ) -> list[Finding]:
    """The findings as warnings; raises DataError on the first 'error' whose kind is not in
    `allowed` ('stuck', 'range': the `ALLOW` parameters set), naming its parameter and
    flag. Allowed errors become warnings that say so."""
    errors = [f for f in findings if f.level == 'error' and f.kind not in allowed]
    if errors:
        first = errors[0]
        name, flag = ALLOW.get(first.kind, ('', ''))
        more = f' (and {len(errors) - 1} more such errors)' if len(errors) > 1 else ''
        how = (f'; if the record is right after all, give {flag} (parameter {name}: true) to '
               f'reconstruct it with a warning') if name else ''
        raise DataError(f'{source}: {first.message}{more}{how}')
    return [f._replace(level='warning', message=f'{f.message} (an error, allowed by '
                                                f'{ALLOW[f.kind][0]}: true)')
            if f.level == 'error' else f for f in findings]


__all__ = ['ACCEL_OFFSET_WARN_M_S2', 'ALLOW', 'CONSTANT_RTOL', 'GYRO_OFFSET_CAUSES',
           'GYRO_OFFSET_WARN_DEG_S', 'LEVELS', 'MAX_ACCEL_G', 'MAX_RATE_DEG_S', 'OFFSET_CAUSES',
           'REST_FORCE_TOL', 'REST_RATE_DEG_S', 'STUCK_MIN_S', 'STUCK_MIN_SAMPLES', 'Finding',
           'check_channels', 'check_imu', 'end_runs', 'implausible_offsets', 'judge',
           'noise_free_rest', 'out_of_range', 'stuck_channels']
