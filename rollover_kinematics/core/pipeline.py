"""The whole method on arrays: raw -> conditioned -> kinematics (METHOD.md procedure).

`Conditioner` (offset correction + CFC filters) and `KinematicsIntegrator` (attitude,
gravity removal, velocity, displacement) are streaming state objects, so the batch command
and the nodes compute the same thing. The batch reconstruction (core/record.py's
`reconstruct`, and the `reconstruct` command chunk by chunk to its bag) is its
`prepare_store` over the whole record (quality, offsets, the phaseless J211 filter, the
at-rest window), then passes of KinematicsStream over the conditioned record
(core/batch.py).
Frames: inputs and body outputs in base_link (REP-103 FLU), world outputs in world ENU.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.attitude import AttitudeIntegrator
from rollover_kinematics.core.batch import (
    kinematics_of_points,
)
from rollover_kinematics.core.causal import (
    DEFAULT_ALIGNMENT,
    CausalAlignment,
    History,
    causal_alignment,
    nlerp,
    predict_attitude,
    predict_position,
    predict_velocity,
    rotation_vector_quaternion,
    steady_past,
)
from rollover_kinematics.core.cfc import (
    CausalCfcFilter,
    ZeroPhaseCfcStream,
    check_cfc_rate,
)
from rollover_kinematics.core.drift import EndCorrection
from rollover_kinematics.core.navigation import TrapezoidIntegrator, remove_gravity
from rollover_kinematics.core.offsets import Offsets, offsets_from_params
from rollover_kinematics.core.params import ReconstructionParams
from rollover_kinematics.core.plausibility import Finding
from rollover_kinematics.core.points import PointKinematics, accel_at_cg, angular_acceleration
from rollover_kinematics.core.quality import QualityReport
from rollover_kinematics.core.rest import (
    RestAttitude,
)
from rollover_kinematics.errors import DataError, ParamError

FILTER_MODES = ('zero_phase', 'causal')


class ImuSamples(NamedTuple):
    """IMU samples at the CG: stamps and base_link vectors."""

    stamps_ns: np.ndarray   # int64 (N,), header stamps
    gyro: np.ndarray        # rad/s (N, 3), base_link
    accel: np.ndarray       # m/s^2 (N, 3), specific force, base_link


class Kinematics(NamedTuple):
    """CG kinematics at each sample."""

    stamps_ns: np.ndarray       # int64 (N,)
    q_world_base: np.ndarray    # (N, 4) scalar first
    rpy: np.ndarray             # rad (N, 3), ZYX roll, pitch, yaw
    position_world: np.ndarray  # m (N, 3), CG, world ENU, zero at the first sample
    velocity_world: np.ndarray  # m/s (N, 3)
    velocity_base: np.ndarray   # m/s (N, 3), CG velocity in base_link
    accel_world: np.ndarray     # m/s^2 (N, 3), gravity-free
    accel_base: np.ndarray      # m/s^2 (N, 3), gravity-free, base_link
    gyro_base: np.ndarray       # rad/s (N, 3), conditioned rates, base_link


class Reconstruction(NamedTuple):
    """Everything the offline reconstruction produces."""

    conditioned: ImuSamples
    kinematics: Kinematics
    offsets: Offsets
    sample_rate_hz: float
    quality: QualityReport
    alpha_base: np.ndarray                   # rad/s^2 (N, 3), angular acceleration, base_link
    points: dict[str, PointKinematics]       # kinematics of params.point_names
    end_correction: EndCorrection | None = None   # end_condition rest (core/drift.py)
    rest_attitude: tuple[RestAttitude, ...] = ()  # at-rest attitude checks (core/rest.py)
    findings: tuple[Finding, ...] = ()       # warnings: plausibility, then implausible offsets


def stamps_to_seconds(stamps_ns: np.ndarray, origin_ns: int) -> np.ndarray:
    """Seconds since `origin_ns` (float64; int arithmetic first to keep ns precision)."""
    return (np.asarray(stamps_ns, dtype=np.int64) - np.int64(origin_ns)) * 1e-9


def nominal_rate_hz(stamps_ns: np.ndarray) -> float:
    """Sample rate from the median stamp step, Hz."""
    steps = np.diff(np.asarray(stamps_ns, dtype=np.int64))
    if steps.size == 0 or np.median(steps) <= 0:
        raise DataError('cannot tell the sample rate: fewer than two increasing stamps')
    return 1e9 / float(np.median(steps))


def correct_offsets(samples: ImuSamples, offsets: Offsets) -> ImuSamples:
    """Samples with the biases subtracted."""
    return ImuSamples(samples.stamps_ns, samples.gyro - offsets.gyro_bias,
                      samples.accel - offsets.accel_bias)


class KinematicsIntegrator:
    """Attitude, gravity removal, velocity and displacement, chunk by chunk.

    Time is measured from `origin_ns` (the first sample's stamp); the first sample pushed
    gets the initial attitude, the initial velocity and zero displacement.

    `alignment` (core/causal.py, for causally filtered input): None or mode 'none' is the
    plain integration above; 'gravity' removes gravity with the attitude tau_a - tau_g
    earlier (so that attitude and specific force describe the same instant) and starts
    each state at the instant it describes; 'predict' also carries attitude, velocity and
    displacement forward to their stamps.
    """

    def __init__(self, params: ReconstructionParams, q_world_base0: np.ndarray,
                 origin_ns: int, alignment: CausalAlignment | None = None) -> None:
        self.params = params
        self.origin_ns = int(origin_ns)
        self.alignment = None if alignment is None or alignment.mode == 'none' else alignment
        v0 = np.asarray(params.initial_velocity_world, float)
        if self.alignment is None:
            self._attitude = AttitudeIntegrator(q_world_base0, params.integrator)
            self._velocity = TrapezoidIntegrator(v0)
            self._position = TrapezoidIntegrator(np.zeros(3))
        else:
            self._q0 = quat.normalize(np.asarray(q_world_base0, float))
            self._late_attitude: AttitudeIntegrator | None = None   # at the first sample
            self._q_history: History | None = None
            self._velocity = TrapezoidIntegrator(v0)
            self._position = TrapezoidIntegrator(-v0 * self.alignment.delays.accel_s)

    def push(self, conditioned: ImuSamples) -> Kinematics:
        """Kinematics of the chunk's samples."""
        if self.alignment is not None:
            return self._push_aligned(conditioned)
        t_s = stamps_to_seconds(conditioned.stamps_ns, self.origin_ns)
        q_world_base = self._attitude.push(t_s, conditioned.gyro)
        rotation = quat.to_rotation_matrix(q_world_base)
        inertial = remove_gravity(q_world_base, conditioned.accel, self.params.gravity, rotation)
        velocity_world = self._velocity.push(t_s, inertial.accel_world)
        position_world = self._position.push(t_s, velocity_world)
        return Kinematics(
            stamps_ns=np.asarray(conditioned.stamps_ns, dtype=np.int64),
            q_world_base=q_world_base, rpy=quat.to_rpy(q_world_base),
            position_world=position_world, velocity_world=velocity_world,
            velocity_base=np.einsum('nji,nj->ni', rotation, velocity_world),
            accel_world=inertial.accel_world, accel_base=inertial.accel_base,
            gyro_base=np.asarray(conditioned.gyro, dtype=float))

    def _push_aligned(self, conditioned: ImuSamples) -> Kinematics:
        """The causal path with the delays aligned (equations in core/causal.py)."""
        assert self.alignment is not None
        delays, mode = self.alignment.delays, self.alignment.mode
        t_s = stamps_to_seconds(conditioned.stamps_ns, self.origin_ns)
        gyro = np.asarray(conditioned.gyro, dtype=float).reshape(-1, 3)
        accel = np.asarray(conditioned.accel, dtype=float).reshape(-1, 3)
        if t_s.size == 0:
            return _empty_kinematics()
        if self._late_attitude is None:
            # the past is steady at the first rate, as the causal filters assume:
            # q^(t0) = q(t0 - tau_g) = q0 (x) exp(-w0 tau_g / 2)
            q_start = quat.multiply(self._q0, rotation_vector_quaternion(-gyro[0] * delays.gyro_s))
            self._late_attitude = AttitudeIntegrator(q_start, self.params.integrator)
            offsets, _ = steady_past(self.alignment.rate_hz, delays.gravity_s)
            past = quat.multiply(q_start, rotation_vector_quaternion(gyro[0] * offsets[:, None]))
            self._q_history = History(t_s[0] + offsets, past)
        assert self._q_history is not None
        q_late = self._late_attitude.push(t_s, gyro)               # q(t - tau_g)
        self._q_history.append(t_s, q_late)
        read_at = t_s - delays.gravity_s
        q_gravity = nlerp(self._q_history, read_at)                # q(t - tau_a)
        self._q_history.trim(float(read_at[-1]))
        inertial = remove_gravity(q_gravity, accel, self.params.gravity)
        velocity_late = self._velocity.push(t_s, inertial.accel_world)    # v(t - tau_a)
        position_late = self._position.push(t_s, velocity_late)           # p(t - tau_a)
        if mode == 'predict':
            q_world_base = quat.normalize(predict_attitude(q_late, gyro, delays.gyro_s))
            velocity_world = predict_velocity(velocity_late, inertial.accel_world,
                                              delays.accel_s)
            position_world = predict_position(position_late, velocity_late,
                                              inertial.accel_world, delays.accel_s)
        else:
            q_world_base, velocity_world, position_world = q_late, velocity_late, position_late
        rotation = quat.to_rotation_matrix(q_world_base)
        return Kinematics(
            stamps_ns=np.asarray(conditioned.stamps_ns, dtype=np.int64),
            q_world_base=q_world_base, rpy=quat.to_rpy(q_world_base),
            position_world=position_world, velocity_world=velocity_world,
            velocity_base=np.einsum('nji,nj->ni', rotation, velocity_world),
            accel_world=inertial.accel_world, accel_base=inertial.accel_base,
            gyro_base=gyro)


def _empty_kinematics() -> Kinematics:
    return Kinematics(np.empty(0, np.int64), np.empty((0, 4)), *(np.empty((0, 3)),) * 7)


class KinematicsChunk(NamedTuple):
    """Final results for a run of samples from `KinematicsStream`."""

    conditioned: ImuSamples                  # as conditioned, at the IMU
    kinematics: Kinematics                   # of the CG
    alpha_base: np.ndarray                   # rad/s^2 (n, 3), base_link
    points: dict[str, PointKinematics]


class KinematicsStream:
    """Conditioned samples in, CG and body-point kinematics out, chunk by chunk.

    Angular acceleration is the central difference of the rates (numpy.gradient), so each
    sample is final one sample later: `push` returns the samples before the newest one and
    `finish` the last. Over a whole record this equals differentiating the whole record at
    once, so `reconstruct` and the streaming integrator give the same results. With
    `imu_position_base` the accelerations are moved to the CG before integration.

    `filter_mode` says how the input was filtered (Conditioner): 'zero_phase' (default)
    integrates it as above; 'causal' needs `rate_hz` and applies `alignment`
    (core/causal.py: 'predict' by default, 'gravity', or 'none' for the plain integration
    of the lagging input). The aligned modes add no latency (nothing more is held back).
    """

    def __init__(self, params: ReconstructionParams, q_world_base0: np.ndarray,
                 origin_ns: int, filter_mode: str = 'zero_phase',
                 rate_hz: float | None = None, alignment: str = DEFAULT_ALIGNMENT) -> None:
        if filter_mode not in FILTER_MODES:
            raise ParamError(f"filter_mode must be one of {', '.join(FILTER_MODES)}, "
                             f'got {filter_mode!r}')
        self.params = params
        self.origin_ns = int(origin_ns)
        self.filter_mode = filter_mode
        self.lever_arm = np.asarray(params.imu_position_base, dtype=float)
        self.alignment: CausalAlignment | None = None
        if filter_mode == 'causal':
            if rate_hz is None:
                raise ParamError("filter_mode 'causal' needs the sample rate (rate_hz)")
            self.alignment = causal_alignment(params, rate_hz, alignment)
        self._integrator = KinematicsIntegrator(params, q_world_base0, origin_ns, self.alignment)
        # causal, aligned, with a lever arm: rates and angular accelerations Delta earlier
        self._delay_rates = (self._integrator.alignment is not None
                             and bool(self.lever_arm.any()))
        self._rate_history: History | None = None
        self._tail: ImuSamples | None = None   # the last two samples seen (or one)
        self._first = True

    def push(self, conditioned: ImuSamples) -> KinematicsChunk | None:
        """Results for all but the newest sample seen so far (None when there are none)."""
        if len(conditioned.stamps_ns) == 0:
            return None
        window = conditioned if self._tail is None else _concat([self._tail, conditioned])
        if len(window.stamps_ns) < 2:
            self._tail = window
            return None
        alpha = angular_acceleration(stamps_to_seconds(window.stamps_ns, self.origin_ns),
                                     window.gyro)
        start = 0 if self._first else 1        # the oldest tail sample was output already
        self._first = False
        self._tail = _take(window, -2, None)
        return self._finalise(_take(window, start, -1), alpha[start:-1])

    def finish(self) -> KinematicsChunk | None:
        """The newest sample, with a one-sided difference (as numpy.gradient at an end)."""
        if self._tail is None:
            return None
        tail, self._tail = self._tail, None
        if len(tail.stamps_ns) < 2:          # a single sample in all
            return self._finalise(tail, np.zeros((1, 3)))
        alpha = angular_acceleration(stamps_to_seconds(tail.stamps_ns, self.origin_ns), tail.gyro)
        if self._first:                       # two samples in all: both are still to output
            self._first = False
            return self._finalise(tail, alpha)
        return self._finalise(_take(tail, 1, None), alpha[1:])

    def _finalise(self, conditioned: ImuSamples, alpha: np.ndarray) -> KinematicsChunk:
        at_cg = conditioned
        if self.lever_arm.any():
            gyro, alpha_cg = conditioned.gyro, alpha
            if self._delay_rates:
                gyro, alpha_cg = self._rates_at_accel_instant(conditioned, alpha)
            at_cg = conditioned._replace(accel=accel_at_cg(conditioned.accel, gyro,
                                                           alpha_cg, self.lever_arm))
        kinematics = self._integrator.push(at_cg)
        return KinematicsChunk(conditioned, kinematics, alpha,
                               kinematics_of_points(kinematics, alpha, self.params))

    def _rates_at_accel_instant(self, conditioned: ImuSamples,
                                alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rates and angular accelerations Delta = tau_a - tau_g before each sample."""
        assert self.alignment is not None
        delta = self.alignment.delays.gravity_s
        t_s = stamps_to_seconds(conditioned.stamps_ns, self.origin_ns)
        rows = np.hstack([conditioned.gyro, alpha])
        if self._rate_history is None:          # steady past: the first rate, no alpha
            offsets, count = steady_past(self.alignment.rate_hz, delta)
            past = np.tile(np.concatenate([rows[0, :3], np.zeros(3)]), (count, 1))
            self._rate_history = History(t_s[0] + offsets, past)
        self._rate_history.append(t_s, rows)
        delayed = self._rate_history.read(t_s - delta)
        self._rate_history.trim(float(t_s[-1] - delta))
        return delayed[:, :3], delayed[:, 3:]


def _take(record, start, stop):
    """The same NamedTuple with every array field sliced [start:stop]."""
    return type(record)(*(field[start:stop] for field in record))


class Conditioner:
    """Streaming offset correction and CFC filtering.

    Buffers samples until the bias window has passed, estimates the offsets on it (as
    `condition` does), then streams. Without `rate_hz` the sample rate is taken, at that
    moment, from the buffered stamps (`nominal_rate_hz`) and the filters are built then: a
    CFC too high for that rate is a CfcError from `push` (or `finish`). `filter_mode`:
    - `zero_phase`: equals the offline phaseless filter (to about 1e-9 of the signal's range
      with the default look-ahead), output delayed by the look-ahead (`lag_samples`, or
      `lag_s` seconds at the sample rate; default automatic);
    - `causal`: forward section only, no look-ahead (for live use; it lags the signal).
    """

    def __init__(self, params: ReconstructionParams, rate_hz: float | None = None,
                 filter_mode: str = 'zero_phase', lag_samples: int | None = None,
                 lag_s: float | None = None) -> None:
        if filter_mode not in FILTER_MODES:
            raise ParamError(f"filter_mode must be one of {', '.join(FILTER_MODES)}, "
                             f'got {filter_mode!r}')
        if lag_samples is not None and lag_s is not None:
            raise ParamError('give the look-ahead as lag_samples or as lag_s, not both')
        self.params = params
        self.filter_mode = filter_mode
        self.rate_hz: float | None = None      # known once the filters are built
        self._lag_samples, self._lag_s = lag_samples, lag_s
        self._gyro_filter: ZeroPhaseCfcStream | CausalCfcFilter | None = None
        self._accel_filter: ZeroPhaseCfcStream | CausalCfcFilter | None = None
        self.offsets: Offsets | None = None
        self._pending: list[ImuSamples] = []
        self._stamps: list[np.ndarray] = []   # stamps in, not yet out (zero-phase delay)
        if rate_hz is not None:
            self._build_filters(rate_hz)

    def _build_filters(self, rate_hz: float) -> None:
        params = self.params
        check_cfc_rate(params.accel_cfc, rate_hz)
        check_cfc_rate(params.gyro_cfc, rate_hz)
        lag_samples = (self._lag_samples if self._lag_s is None
                       else int(round(self._lag_s * rate_hz)))
        if self.filter_mode == 'zero_phase':
            gyro = ZeroPhaseCfcStream(params.gyro_cfc, rate_hz, 3, lag_samples)
            accel = ZeroPhaseCfcStream(params.accel_cfc, rate_hz, 3, lag_samples)
            gyro.lag_samples = accel.lag_samples = max(gyro.lag_samples, accel.lag_samples)
            self._gyro_filter, self._accel_filter = gyro, accel
        else:
            self._gyro_filter = CausalCfcFilter(params.gyro_cfc, rate_hz, 3)
            self._accel_filter = CausalCfcFilter(params.accel_cfc, rate_hz, 3)
        self.rate_hz = rate_hz

    @property
    def lag_samples(self) -> int | None:
        """Look-ahead of the zero-phase filter in samples (0 when causal; None while the
        sample rate is not known yet)."""
        if self._gyro_filter is None:
            return None
        return getattr(self._gyro_filter, 'lag_samples', 0)

    def push(self, samples: ImuSamples) -> ImuSamples:
        """Feed raw samples; returns the conditioned samples now ready (maybe none)."""
        if self.offsets is None:
            if len(samples.stamps_ns) == 0:      # nothing to buffer (nor a first stamp)
                return _empty()
            self._pending.append(samples)
            buffered = _concat(self._pending)
            t_s = stamps_to_seconds(buffered.stamps_ns, buffered.stamps_ns[0])
            if t_s[-1] <= self.params.bias_window_s[1]:
                return _empty()
            samples = buffered
            offsets = self._start(buffered, t_s)
        else:
            offsets = self.offsets
        return self._filter(correct_offsets(samples, offsets), finish=False)

    def finish(self) -> ImuSamples:
        """End of stream: flush the filters. Raises if the bias window never completed
        (or, without a sample rate, if fewer than two samples came)."""
        if self.offsets is None:
            buffered = _concat(self._pending) if self._pending else None
            if buffered is None or len(buffered.stamps_ns) == 0:
                return _empty()
            offsets = self._start(buffered, stamps_to_seconds(buffered.stamps_ns,
                                                              buffered.stamps_ns[0]))
            ready = self._filter(correct_offsets(buffered, offsets), finish=False)
            return _concat([ready, self._filter(None, finish=True)])
        return self._filter(None, finish=True)

    def _start(self, buffered: ImuSamples, t_s: np.ndarray) -> Offsets:
        """Filters (if the rate was not given) and offsets from the buffered samples."""
        if self._gyro_filter is None:
            self._build_filters(nominal_rate_hz(buffered.stamps_ns))
        # raises if the window lies outside the data
        self.offsets = offsets_from_params(t_s, buffered.gyro, buffered.accel, self.params)
        self._pending = []
        return self.offsets

    def _filter(self, samples: ImuSamples | None, finish: bool) -> ImuSamples:
        gyro_filter, accel_filter = self._gyro_filter, self._accel_filter
        assert gyro_filter is not None and accel_filter is not None   # built by _start
        if samples is not None:
            self._stamps.append(np.asarray(samples.stamps_ns, dtype=np.int64))
            gyro = gyro_filter.push(samples.gyro)
            accel = accel_filter.push(samples.accel)
        else:
            gyro = accel = np.empty((0, 3))
        if finish and isinstance(gyro_filter, ZeroPhaseCfcStream) \
                and isinstance(accel_filter, ZeroPhaseCfcStream):
            gyro = np.concatenate([gyro, gyro_filter.finish()])
            accel = np.concatenate([accel, accel_filter.finish()])
        count = gyro.shape[0]
        stamps = np.concatenate(self._stamps) if self._stamps else np.empty(0, np.int64)
        self._stamps = [stamps[count:]]
        return ImuSamples(stamps[:count], gyro, accel)


def _concat(chunks: list[ImuSamples]) -> ImuSamples:
    return ImuSamples(np.concatenate([c.stamps_ns for c in chunks]),
                      np.concatenate([c.gyro for c in chunks]),
                      np.concatenate([c.accel for c in chunks]))


def _empty() -> ImuSamples:
    return ImuSamples(np.empty(0, np.int64), np.empty((0, 3)), np.empty((0, 3)))
