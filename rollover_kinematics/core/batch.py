"""The batch reconstruction chunk by chunk (issue 10): memory flat in the record's length.

What must see the whole record sees it channel by channel (core/record.prepare_store): the
data-quality rules, the plausibility checks, the offsets, the phaseless SAE J211 filter
(core/cfc.cfc_filter, block by block) and the at-rest window, over the record's channels
in a core/store.ColumnStore (scratch files in the `reconstruct` command). They leave the
conditioned record there. Everything after it runs chunk by chunk over that record
(`Prepared.sweep`, SWEEP_SAMPLES rows read at a time): the attitude, gravity removal and
integration (pipeline.KinematicsStream), the end condition, the body points, the
validation accelerometer, and in the command the encoding and writing.

Passes. `end_condition: rest` needs the velocity at the end window (core/drift.py): pass 1
integrates the record for v(t1), v(t2) and the attitude over the end window; with
`final_position_world` pass 2 integrates up to t2 for step 1's miss of the survey; the last
pass (`final_chunks`) applies the corrections, closed-form per sample given those figures
(drift.DriftPlan), re-integrates the displacement and adds the body points. A pass
recomputes the kinematics from the conditioned record rather than keeping them (about 200
bytes a sample); without the end condition there is one pass.

Exactness. The whole-record steps compute per channel what they computed over (N, 6)
arrays; the filter's blocks carry its state (rounding aside: core/cfc.py). The chunked
passes are per sample (gravity removal, the corrections, the rotations, the body points,
the validation's rotation), or carried exactly: `CumulativeTrapezoid` continues numpy's
sequential running sum, so the re-integrated displacement and the validation's double
integral equal navigation.trapezoid_integral over the whole record bit for bit, and
`EndAttitude` continues the sequential mean of numpy.mean(axis=0). The attitude and the
two integrators inside KinematicsStream carry their state across chunks: the same
recurrences, but the attitude's blocked prefix products and the integrators' running sums
restart at each chunk, so their results differ from one call over the whole record by
rounding (tests: test_batch.py).
"""
from __future__ import annotations

from collections.abc import Iterator
from typing import Any, NamedTuple

import numpy as np

from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.cfc import cfc_filter
from rollover_kinematics.core.drift import (
    DriftPlan,
    EndCorrection,
    SurveyCorrection,
    drift_plan,
    event_indices,
)
from rollover_kinematics.core.navigation import remove_gravity
from rollover_kinematics.core.offsets import window_mask
from rollover_kinematics.core.params import ReconstructionParams, point_positions
from rollover_kinematics.core.points import PointKinematics, point_kinematics
from rollover_kinematics.core.store import ColumnStore
from rollover_kinematics.core.rest import EndWindow, RestAttitude, angle_deg, start_rest_attitude
from rollover_kinematics.core.validation import PointValidation
from rollover_kinematics.errors import DataError

SWEEP_SAMPLES = 8192     # samples per chunk of a pass
TO_BASE = 'nji,nj->ni'   # M(q)^T v, row by row


def kinematics_of_points(kin: Any, alpha_base: np.ndarray,
                         params: ReconstructionParams) -> dict[str, PointKinematics]:
    """Rigid-body kinematics of each named body point (core/points.py) from the CG's
    (a pipeline.Kinematics, whole or a chunk: per sample)."""
    positions = point_positions(params)
    if not positions:
        return {}
    rotation = quat.to_rotation_matrix(kin.q_world_base)
    return {name: point_kinematics(rotation, kin.position_world, kin.velocity_world,
                                   kin.accel_base, kin.gyro_base, alpha_base, r)
            for name, r in positions.items()}


class CumulativeTrapezoid:
    """navigation.trapezoid_integral chunk by chunk, bit for bit: the increments are those
    of the whole record (the last sample of a chunk is carried to the next), their running
    sum is continued in the order numpy.cumsum adds them, and the initial value is added
    last, as there."""

    def __init__(self) -> None:
        self.initial: np.ndarray | None = None
        self._last: tuple[float, np.ndarray] | None = None   # last time and rate pushed
        self._sum: np.ndarray | None = None                  # running sum of increments

    def push(self, t_s: np.ndarray, rate: np.ndarray, initial: np.ndarray) -> np.ndarray:
        """The integral at the chunk's samples (n, k); `initial` (k,) counts at the first
        sample pushed only."""
        t_s = np.asarray(t_s, dtype=float)
        rate = np.asarray(rate, dtype=float)
        if t_s.size == 0:
            return np.empty((0, rate.shape[1]))
        if self._last is None:
            self.initial = np.asarray(initial, dtype=float).copy()
            times, rates = t_s, rate
        else:
            times = np.concatenate([[self._last[0]], t_s])
            rates = np.concatenate([self._last[1][None], rate])
        dt = np.diff(times)[:, None]
        increments = 0.5 * dt * (rates[1:] + rates[:-1])
        if self._sum is None:
            sums = np.cumsum(increments, axis=0)
        else:
            sums = np.cumsum(np.concatenate([self._sum[None], increments]), axis=0)[1:]
        if sums.shape[0]:
            self._sum = sums[-1].copy()
        assert self.initial is not None
        out = sums + self.initial
        if self._last is None:
            out = np.concatenate([self.initial[None], out])
        self._last = (float(t_s[-1]), rate[-1].copy())
        return out


class EndAttitude:
    """The end window's at-rest attitude check (rest.end_rest_attitude) chunk by chunk:
    `measured` is its offset-corrected mean specific force (of the raw record, known before
    the passes); the mean of R(q)^T (0, 0, g) over the window is summed chunk by chunk in
    numpy.mean's order."""

    def __init__(self, window: EndWindow, measured: np.ndarray, gravity: float,
                 warn_deg: float) -> None:
        self.window, self.measured = window, measured
        self.gravity, self.warn_deg = float(gravity), float(warn_deg)
        self._sum: np.ndarray | None = None
        self._count = 0

    def push(self, start: int, q_world_base: np.ndarray) -> None:
        """The attitudes of samples start, start + 1, ... (those in the window count)."""
        lo = max(self.window.start - start, 0)
        hi = min(self.window.stop - start, len(q_world_base))
        if lo >= hi:
            return
        rows = quat.rotate_inverse(q_world_base[lo:hi], np.array([0.0, 0.0, self.gravity]))
        if self._sum is not None:
            rows = np.concatenate([self._sum[None], rows])
        self._sum = np.add.reduce(rows, axis=0)
        self._count += hi - lo

    def check(self) -> RestAttitude:
        assert self._sum is not None
        expected = self._sum / self._count
        return RestAttitude('end', self.window.window_s, angle_deg(self.measured, expected),
                            self.measured, expected, self.warn_deg)


class EndPlan(NamedTuple):
    """What the last pass needs of the end condition (`plan_end`)."""

    drift: DriftPlan | None                  # end_condition rest: the corrections
    correction: EndCorrection | None         # and what they changed
    checks: tuple[RestAttitude, ...]         # the at-rest attitude checks known so far
    attitude: EndAttitude | None = None      # the end window's check, for the last pass

    def rest_attitude(self) -> tuple[RestAttitude, ...]:
        """All the checks (after the last pass)."""
        return self.checks + ((self.attitude.check(),) if self.attitude is not None else ())


def plan_end(prepared: Any) -> EndPlan:
    """The end condition's passes over `prepared` (a record.Prepared): none without
    `end_condition: rest` (the end window's attitude is then checked in the last pass)."""
    params, window = prepared.params, prepared.window
    checks: tuple[RestAttitude, ...] = (start_rest_attitude(
        prepared.offsets, params.gravity, params.bias_window_s, params.rest_attitude_warn_deg),)
    attitude = None if window is None else EndAttitude(
        window, prepared.window_accel, params.gravity, params.rest_attitude_warn_deg)
    if params.end_condition != 'rest' or window is None or attitude is None:
        return EndPlan(None, None, checks, attitude)
    elapsed = prepared.seconds()
    i0, i1, i2 = event_indices(elapsed, params.bias_window_s[1], window)
    found: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for start, chunk in prepared.sweep():                       # pass 1
        kin = chunk.kinematics
        attitude.push(start, kin.q_world_base)
        for i in (i1, i2):
            if start <= i < start + len(kin.stamps_ns):
                found[i] = (kin.velocity_world[i - start].copy(),
                            kin.position_world[i - start].copy())
    plan = drift_plan(elapsed, i0, i1, i2, found[i1][0], found[i2][0])
    correction = plan.correction(window, params.gravity)
    if params.final_position_world:                            # pass 2, up to t2
        survey = np.asarray(params.final_position_world, dtype=float)
        plan, residual = plan.with_survey(elapsed, survey, _step_one_at(prepared, plan, i2))
        correction = correction._replace(survey=SurveyCorrection(
            survey, found[i2][1] - survey, residual, plan.survey_accel_m_s2))
    return EndPlan(plan, correction, checks + (attitude.check(),))


def _step_one_at(prepared: Any, plan: DriftPlan, index: int) -> np.ndarray:
    """The displacement at sample `index` after step 1 alone (re-integrated)."""
    position = CumulativeTrapezoid()
    for start, chunk in prepared.sweep():
        kin = chunk.kinematics
        fixed = corrected(kin, plan, start, prepared.seconds(start, start + len(kin.stamps_ns)),
                          position, in_base=False)
        if index < start + len(kin.stamps_ns):
            return fixed.position_world[index - start]
    raise AssertionError('the sweep ended before the end window')  # pragma: no cover


def corrected(kin: Any, plan: DriftPlan, start: int, elapsed: np.ndarray,
              position: CumulativeTrapezoid, in_base: bool = True) -> Any:
    """A chunk of pipeline.Kinematics (samples start, ...; `elapsed` their s from the first
    sample) after the end condition: world velocity and acceleration corrected in place of
    copies, the displacement re-integrated by `position`, the base_link velocity and
    acceleration rotated back (`in_base`)."""
    velocity = np.array(kin.velocity_world, dtype=float)
    accel = np.array(kin.accel_world, dtype=float)
    plan.correct(start, elapsed, velocity, accel)
    fixed = kin._replace(position_world=position.push(elapsed, velocity, kin.position_world[0]),
                         velocity_world=velocity, accel_world=accel)
    if not in_base:
        return fixed
    rotation = quat.to_rotation_matrix(kin.q_world_base)
    removed = np.asarray(kin.accel_world) - accel
    return fixed._replace(velocity_base=np.einsum(TO_BASE, rotation, velocity),
                          accel_base=kin.accel_base - np.einsum(TO_BASE, rotation, removed))


def _rows(record: Any, keep: np.ndarray) -> Any:
    return type(record)(*(field[keep] for field in record))


def final_chunks(prepared: Any, end: EndPlan) -> Iterator[Any]:
    """The last pass: pipeline.KinematicsChunk after the end condition, without the bridged
    samples (core/quality.py), with the body points; the end window's attitude is checked
    on the way when pass 1 did not."""
    position = CumulativeTrapezoid()
    keep = prepared.keep
    for start, chunk in prepared.sweep():
        kin, conditioned, alpha = chunk.kinematics, chunk.conditioned, chunk.alpha_base
        stop = start + len(kin.stamps_ns)
        if end.attitude is not None:
            end.attitude.push(start, kin.q_world_base)
        if end.drift is not None:
            kin = corrected(kin, end.drift, start, prepared.seconds(start, stop), position)
        if keep is not None and not keep[start:stop].all():
            rows = keep[start:stop]
            kin, conditioned, alpha = _rows(kin, rows), _rows(conditioned, rows), alpha[rows]
        yield chunk._replace(conditioned=conditioned, kinematics=kin, alpha_base=alpha,
                             points=kinematics_of_points(kin, alpha, prepared.params))


class PointValidationStream:
    """core/validation.validate_point_accelerometer (the paper's second accelerometer)
    chunk by chunk, bit for bit: its window offset and J211 filter over the whole record
    here, then per chunk of the final CG kinematics (`push`) the rotation, the rigid-body
    prediction and the double integral (`CumulativeTrapezoid`)."""

    def __init__(self, params: ReconstructionParams, q_world_base0: np.ndarray, rate_hz: float,
                 output_stamps_ns: np.ndarray, stamps_ns: np.ndarray,
                 specific_force: np.ndarray | ColumnStore) -> None:
        stamps = np.asarray(stamps_ns, dtype=np.int64)
        if stamps.shape != output_stamps_ns.shape or np.any(stamps != output_stamps_ns):
            raise DataError('the validation accelerometer must be sampled at the stamps of the '
                            'CG IMU (same data acquisition)')
        store = (specific_force if isinstance(specific_force, ColumnStore)
                 else ColumnStore.of(specific_force))
        window = window_mask((stamps - stamps[0]) * 1e-9, params.bias_window_s)
        head = int(np.flatnonzero(window)[-1]) + 1       # the rows up to the window's end
        expected = quat.rotate_inverse(q_world_base0, np.array([0.0, 0.0, params.gravity]))
        offset = store.rows(0, head)[window[:head]].mean(axis=0) - expected
        for j in range(3):                               # one channel in memory at a time
            channel = store.column(j)
            channel -= offset[j]
            store.set_column(j, cfc_filter(channel, params.accel_cfc, rate_hz))
        self.filtered = store                            # m/s^2 (N, 3), base_link
        self.stamps_ns, self.gravity = stamps, params.gravity
        self.position_base = np.array(params.validation_accel_position_base, dtype=float)
        self._velocity, self._position = CumulativeTrapezoid(), CumulativeTrapezoid()
        self._done = 0
        self._largest: dict[float, float] = {}

    def push(self, kin: Any, alpha_base: np.ndarray) -> PointValidation:
        """The validation at the chunk's samples (the next ones of the record)."""
        rows = slice(self._done, self._done + len(kin.stamps_ns))
        self._done = rows.stop
        t_s = (self.stamps_ns[rows] - self.stamps_ns[0]) * 1e-9
        rotation = quat.to_rotation_matrix(kin.q_world_base)
        accel_world = remove_gravity(kin.q_world_base, self.filtered.rows(rows.start, rows.stop),
                                     self.gravity, rotation).accel_world
        predicted = point_kinematics(rotation, kin.position_world, kin.velocity_world,
                                     kin.accel_base, kin.gyro_base, alpha_base,
                                     self.position_base)
        velocity = self._velocity.push(t_s, accel_world, predicted.velocity_world[0])
        position = self._position.push(t_s, velocity, predicted.position_world[0])
        difference = np.linalg.norm(position - predicted.position_world, axis=1)
        for at in (1.0, 2.0, 3.0):
            upto = difference[t_s <= at + 1e-9]
            if upto.size:
                self._largest[at] = max(self._largest.get(at, -np.inf), float(upto.max()))
        return PointValidation(self.position_base, self.stamps_ns[rows], position,
                               predicted.position_world, difference)

    def difference_at(self) -> tuple[float, ...]:
        """PointValidation.difference_at((1, 2, 3)) of the whole record (after every push)."""
        return tuple(self._largest[at] for at in (1.0, 2.0, 3.0))
