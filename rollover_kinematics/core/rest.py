"""At rest: the quiet window at the end of a record, and the attitude checked against gravity.

Times are in s from the first sample; rates rad/s and specific force m/s^2 in base_link.

End window (for `end_condition: rest` and the at-rest attitude check). At rest the angular
rate is zero and the specific force is gravity, constant in the body frame. The record is cut
into blocks of REST_BLOCK_S ending at its last sample; going back from the end, a block k is at
rest when

    rms_k |w - b_w|   <= MAX_WINDOW_GYRO_STD   (0.05 rad/s)   rates about the gyro bias
    rms_k |f - f_end| <= MAX_WINDOW_ACCEL_STD  (0.5 m/s^2)    specific force about its mean
                                                              over the last MIN_END_WINDOW_S

(the thresholds of the bias window's motion check, core/offsets.py, measured about the rest
values; the vector f is used because |f| hardly changes with a horizontal acceleration). The
window is the run of such blocks that ends at the last sample, at least MIN_END_WINDOW_S long,
and it must read gravity: ||f_end| - g| <= MAX_WINDOW_ACCEL_STD (raw, so that a wrong
initial attitude, which the accelerometer bias absorbs, does not hide the window; free fall is
not rest). A given window (`end_window_s`) must pass the same tests over its whole span.

At-rest attitude check. At rest the accelerometer reads R(q)^T (0, 0, g) (specific force,
REP-145), so the angle between the mean measured specific force f and the reconstructed
gravity direction g_b,

    angle = atan2(|f x g_b|, f . g_b)                         deg

tests the attitude and the axes with nothing else assumed:
- end window: f = mean of (f_k - b_f) (offset-corrected), g_b = mean of R(q_k)^T (0, 0, g) with
  the reconstructed q_k. It sees wrong axes, a wrong initial attitude and gyro scale errors.
- start (bias) window: the offset-corrected mean equals R(q0)^T (0, 0, g) by construction
  (that is how the accelerometer bias is defined), so the raw mean b_f + R(q0)^T (0, 0, g) is
  used: the angle is how far the stated initial attitude is from what the accelerometers read
  (a bias of g sin(angle) across gravity would explain it too). In `level` mode it is zero by
  construction. The streaming conditioner can call `start_rest_attitude` once it has the
  offsets.
"""
from __future__ import annotations

import math
from typing import NamedTuple, Protocol

import numpy as np

from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.offsets import (MAX_WINDOW_ACCEL_STD, MAX_WINDOW_GYRO_STD,
                                              Offsets)
from rollover_kinematics.errors import DataError

REST_BLOCK_S = 0.05        # s: the end window is found in blocks of this length
MIN_END_WINDOW_S = 0.2     # s: the shortest end window accepted
REST_SEGMENT_SAMPLES = 1 << 16   # rows read at a time while the end window is found
END_NOT_CHECKED = (f'at-rest attitude check, end window: not checked (the record does not end '
                   f'at rest for at least {MIN_END_WINDOW_S:g} s)')


class EndWindow(NamedTuple):
    """The at-rest window at the end of the record."""

    start: int            # index of its first sample
    stop: int             # index one past its last sample
    window_s: tuple[float, float]   # s from the first sample
    detected: bool        # found by detection (False: given as end_window_s)


class RestAttitude(NamedTuple):
    """The at-rest attitude check of one window."""

    window: str                    # 'start' (the bias window) or 'end'
    window_s: tuple[float, float]  # s from the first sample
    angle_deg: float               # between measured specific force and reconstructed gravity
    specific_force_base: np.ndarray   # m/s^2 (3,), the mean measured (see the module text)
    gravity_base: np.ndarray       # m/s^2 (3,), the reconstructed R(q)^T (0, 0, g)
    warn_deg: float                # rest_attitude_warn_deg

    @property
    def warning(self) -> bool:
        return self.angle_deg > self.warn_deg

    def line(self) -> str:
        """One line for the summary and the logs."""
        start, end = self.window_s
        what = 'bias window' if self.window == 'start' else 'end window'
        text = (f'at-rest attitude check, {what} [{start:.3f}, {end:.3f}] s: measured specific '
                f'force and reconstructed gravity differ by {self.angle_deg:.3f} deg')
        if not self.warning:
            return text + f' (limit {self.warn_deg:g} deg)'
        cause = ('the initial attitude (initial_orientation_rpy_deg), the axes (import --axes) '
                 f'or an accelerometer bias of {self.bias_equivalent_m_s2:.3g} m/s^2'
                 if self.window == 'start' else
                 'the axes (import --axes), the initial attitude or the gyro scale')
        return (f'WARNING: {text}, more than rest_attitude_warn_deg = {self.warn_deg:g} deg: '
                f'check {cause}')

    @property
    def bias_equivalent_m_s2(self) -> float:
        """The accelerometer bias across gravity that would explain the angle, m/s^2."""
        return float(np.linalg.norm(self.gravity_base) * math.sin(math.radians(self.angle_deg)))


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two 3-vectors in deg (atan2 form: accurate near 0 and 180)."""
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), float(np.dot(a, b))))


def start_rest_attitude(offsets: Offsets, gravity: float, window_s: tuple[float, float],
                        warn_deg: float) -> RestAttitude:
    """The check of the bias window from the offsets alone (the live check of a stream):
    raw window mean (b_f + R(q0)^T (0, 0, g) when the bias is removed; also with
    accel_offset none, which removes no bias) against R(q0)^T (0, 0, g)."""
    expected = quat.rotate_inverse(offsets.q_world_base0, np.array([0.0, 0.0, gravity]))
    measured = np.asarray(offsets.accel_window_mean, dtype=float)
    return RestAttitude('start', (float(window_s[0]), float(window_s[1])),
                        angle_deg(measured, expected), measured, expected, float(warn_deg))


def end_rest_attitude(window: EndWindow, accel: np.ndarray, accel_bias: np.ndarray,
                      q_world_base: np.ndarray, gravity: float, warn_deg: float) -> RestAttitude:
    """The check of the end window: offset-corrected mean specific force against the mean of
    R(q_k)^T (0, 0, g) over the window (`accel` raw (N, 3), `q_world_base` (N, 4))."""
    span = slice(window.start, window.stop)
    measured = np.mean(np.asarray(accel[span], dtype=float), axis=0) - accel_bias
    expected = np.mean(quat.rotate_inverse(q_world_base[span], np.array([0.0, 0.0, gravity])),
                       axis=0)
    return RestAttitude('end', window.window_s, angle_deg(measured, expected), measured,
                        expected, float(warn_deg))


class _RestFigures(NamedTuple):
    rate_rms: float       # rad/s, rms |w - b_w|
    force_rms: float      # m/s^2, rms |f - f_ref|
    gravity_error: float  # m/s^2, ||f_ref| - g|

    def at_rest(self) -> bool:
        return (self.rate_rms <= MAX_WINDOW_GYRO_STD and self.force_rms <= MAX_WINDOW_ACCEL_STD
                and self.gravity_error <= MAX_WINDOW_ACCEL_STD)

    def text(self) -> str:
        return (f'rms |angular rate - bias| {math.degrees(self.rate_rms):.3g} deg/s (limit '
                f'{math.degrees(MAX_WINDOW_GYRO_STD):.3g}), rms |specific force - its mean| '
                f'{self.force_rms:.3g} m/s^2 (limit {MAX_WINDOW_ACCEL_STD:g}), |specific force| '
                f'off g by {self.gravity_error:.3g} m/s^2 (limit {MAX_WINDOW_ACCEL_STD:g})')


def _figures(gyro: np.ndarray, accel: np.ndarray, offsets: Offsets, gravity: float,
             reference: np.ndarray | None = None) -> _RestFigures:
    f_ref = accel.mean(axis=0) if reference is None else reference
    return _RestFigures(
        float(np.sqrt(np.mean(np.sum((gyro - offsets.gyro_bias) ** 2, axis=1)))),
        float(np.sqrt(np.mean(np.sum((accel - f_ref) ** 2, axis=1)))),
        abs(float(np.linalg.norm(f_ref)) - gravity))


class Rows(Protocol):
    """(N, 3) samples only ever sliced by rows: an array, or a core.store.RowSlices that
    reads the rows from a store."""

    def __getitem__(self, rows: slice, /) -> np.ndarray: ...


def given_end_window(t_s: np.ndarray, gyro: Rows, accel: Rows, offsets: Offsets,
                     gravity: float, window_s: tuple[float, ...]) -> EndWindow:
    """`end_window_s` checked against the data; raises DataError naming it."""
    start_s, end_s = (float(v) for v in window_s)
    elapsed = np.asarray(t_s, dtype=float) - float(t_s[0])
    if end_s > elapsed[-1] + 1e-9:
        raise DataError(f'end_window_s {list(window_s)} lies outside the data, which span 0 to '
                        f'{elapsed[-1]:.6g} s from the first sample')
    start = int(np.searchsorted(elapsed, start_s - 1e-12))
    stop = int(np.searchsorted(elapsed, end_s + 1e-12, side='right'))
    if elapsed[stop - 1] - elapsed[start] < MIN_END_WINDOW_S - 1e-9:
        raise DataError(f'end_window_s {list(window_s)} is shorter than {MIN_END_WINDOW_S:g} s')
    figures = _figures(gyro[start:stop], accel[start:stop], offsets, gravity)
    if not figures.at_rest():
        raise DataError(f'end_window_s {list(window_s)} is not at rest: {figures.text()}')
    return EndWindow(start, stop, (float(elapsed[start]), float(elapsed[stop - 1])), False)


def detect_end_window(t_s: np.ndarray, gyro: Rows, accel: Rows, offsets: Offsets,
                      gravity: float, required: bool, earliest_s: float = 0.0) -> EndWindow | None:
    """The longest at-rest run of blocks that ends at the last sample (module text), starting
    no earlier than `earliest_s` (the bias window's end: a record quiet throughout has no
    event before its end window).

    Without one: a DataError naming end_condition when `required`, else None.
    """
    elapsed = np.asarray(t_s, dtype=float) - float(t_s[0])
    n = elapsed.size
    step = float(np.median(np.diff(elapsed)))
    block = max(10, int(round(REST_BLOCK_S / step)))
    last = int(np.searchsorted(elapsed, elapsed[-1] - MIN_END_WINDOW_S + 0.5 * step))
    tail_gyro, tail_accel = gyro[last:], accel[last:]     # the last MIN_END_WINDOW_S
    f_end = tail_accel.mean(axis=0)
    tail = _figures(tail_gyro, tail_accel, offsets, gravity, f_end)
    count = n // block
    run_s = 0.0
    if tail.at_rest() and count:
        first = n - count * block
        quiet = np.concatenate([_quiet_blocks(gyro, accel, start, stop, block, offsets, f_end)
                                for start, stop in _segments(first, n, block)])
        moving = np.flatnonzero(~quiet)
        run = count - (int(moving[-1]) + 1 if moving.size else 0)
        start = max(n - run * block, int(np.searchsorted(elapsed, earliest_s - 1e-12)))
        run_s = (n - start) * step              # the time its samples cover
        if run_s >= MIN_END_WINDOW_S - 1e-9:
            return EndWindow(start, n, (float(elapsed[start]), float(elapsed[-1])), True)
    if not required:
        return None
    found = (f'the quiet run at the end lasts {run_s:.3g} s' if tail.at_rest() else
             f'last {MIN_END_WINDOW_S:g} s: {tail.text()}')
    raise DataError(f'end_condition rest: the record does not end at rest for at least '
                    f'{MIN_END_WINDOW_S:g} s ({found}); give end_window_s, or end_condition: none')


def _segments(first: int, n: int, block: int) -> list[tuple[int, int]]:
    """Rows first..n in runs of whole blocks of about REST_SEGMENT_SAMPLES."""
    size = max(1, REST_SEGMENT_SAMPLES // block) * block
    return [(start, min(start + size, n)) for start in range(first, n, size)]


def _quiet_blocks(gyro: Rows, accel: Rows, start: int, stop: int, block: int,
                  offsets: Offsets, f_end: np.ndarray) -> np.ndarray:
    """Whether each block of rows start..stop is quiet (rms |w - b_w| and rms |f - f_end|
    within the bias window's limits); per block, so the same whatever the segment."""
    count = (stop - start) // block
    w = (gyro[start:stop] - offsets.gyro_bias).reshape(count, block, 3)
    f = (accel[start:stop] - f_end).reshape(count, block, 3)
    return ((np.sqrt(np.mean(np.sum(w ** 2, axis=2), axis=1)) <= MAX_WINDOW_GYRO_STD)
            & (np.sqrt(np.mean(np.sum(f ** 2, axis=2), axis=1)) <= MAX_WINDOW_ACCEL_STD))


END_TAIL_S = 2.0           # s: a stream keeps this much of its end for the end window
END_BY_STREAM = ('at-rest attitude check, end window: checked by kinematics_integrator at '
                 'the end of the stream (its log and /diagnostics)')


class RestTail:
    """The last `keep_s` of a stream's conditioned samples (offsets removed) and their
    attitudes, for the end window's at-rest attitude check when the stream ends (a stream
    does not keep the whole record: the end window is at most about `keep_s` long).

    The window is found as `detect_end_window` finds it, but from quietness alone (rates
    and specific force steady): the samples have the accelerometer bias removed, which
    shifts |f| away from g when that bias is wrong (a wrong initial attitude), so the
    batch criterion |f| = g is not applied here; the angle is the batch check's
    (offset-corrected mean specific force against the mean reconstructed gravity)."""

    def __init__(self, keep_s: float = END_TAIL_S) -> None:
        self.keep_ns = int(keep_s * 1e9)
        self.chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    def push(self, stamps_ns: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
             q_world_base: np.ndarray) -> None:
        """Samples in stamp order: rad/s and m/s^2 (N, 3) base_link, q (N, 4) w first."""
        if len(stamps_ns) == 0:
            return
        self.chunks.append((np.asarray(stamps_ns, np.int64), np.asarray(gyro, float),
                            np.asarray(accel, float), np.asarray(q_world_base, float)))
        last = int(self.chunks[-1][0][-1])
        while len(self.chunks) > 1 and int(self.chunks[1][0][0]) <= last - self.keep_ns:
            self.chunks.pop(0)         # whole chunks older than keep_s

    def check(self, origin_ns: int, gravity: float, warn_deg: float,
              earliest_s: float) -> RestAttitude | None:
        """The end window's check (`detect_end_window` on the tail, no earlier than
        `earliest_s` from the first sample `origin_ns`); None when the stream does not end
        at rest for MIN_END_WINDOW_S."""
        if not self.chunks:
            return None
        stamps, gyro, accel, q = (np.concatenate(parts) for parts in zip(*self.chunks))
        keep = stamps > stamps[-1] - self.keep_ns
        stamps, gyro, accel, q = stamps[keep], gyro[keep], accel[keep], q[keep]
        if stamps.size < 2:
            return None
        start_s = (int(stamps[0]) - int(origin_ns)) / 1e9
        t_s = (stamps - stamps[0]) / 1e9
        zero = np.zeros(3)
        removed = Offsets(zero, zero, np.array([1.0, 0.0, 0.0, 0.0]), 0, zero, zero)
        last = t_s >= t_s[-1] - MIN_END_WINDOW_S
        steady = float(np.linalg.norm(accel[last].mean(axis=0)))   # |f| = g: not a criterion
        window = detect_end_window(t_s, gyro, accel, removed, steady, False,
                                   max(0.0, earliest_s - start_s))
        if window is None:
            return None
        check = end_rest_attitude(window, accel, zero, q, gravity, warn_deg)
        return check._replace(window_s=(window.window_s[0] + start_s,
                                        window.window_s[1] + start_s))
