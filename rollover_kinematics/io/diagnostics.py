"""The reconstruction's data-quality report and offsets as diagnostic_msgs/DiagnosticArray.

Stored in the output bag as one message on /rollover/data_quality (stamped at the first
sample) and published the same way by the streaming conditioner on /diagnostics. The batch
reconstruction adds the end condition (core/drift.py) and the at-rest attitude checks
(core/rest.py), one status each, WARN when they warn; vectors are space-separated x y z.

The offsets status is WARN when an offset removed is one no calibrated sensor has
(core/plausibility.implausible_offsets, found by core/offsets.py): its message is the
warnings' text (naming axis, value and likely causes), its values the policies
(accel_offset, gyro_offset), the biases removed and the window's raw means. The batch
reconstruction also adds the plausibility status (stuck channels, samples out of range:
WARN with each finding, OK when there is none).
"""
from __future__ import annotations

import numpy as np

from rollover_kinematics.core.drift import MAX_PLAUSIBLE_BIAS_M_S2, EndCorrection
from rollover_kinematics.core.offsets import Offsets
from rollover_kinematics.core.plausibility import MAX_ACCEL_G, MAX_RATE_DEG_S, Finding
from rollover_kinematics.core.quality import QualityReport
from rollover_kinematics.core.rest import END_NOT_CHECKED, RestAttitude
from rollover_kinematics.io.cdr import jazzy_typestore
from rollover_kinematics.io.mcap_writer import TopicArrays
from rollover_kinematics.io.outputs import DATA_QUALITY_TOPIC, DIAGNOSTIC_ARRAY

OK, WARN, ERROR = b'\x00', b'\x01', b'\x02'


def _status(store, level: bytes, name: str, message: str, values: dict[str, str]):
    key_value = store.types['diagnostic_msgs/msg/KeyValue']
    status = store.types['diagnostic_msgs/msg/DiagnosticStatus']
    return status(level=level[0], name=name, message=message, hardware_id='rollover_kinematics',
                  values=[key_value(key=k, value=v) for k, v in values.items()])


END_CONDITION_STATUS = 'rollover_kinematics: end condition'
OFFSETS_STATUS = 'rollover_kinematics: offsets'
PLAUSIBILITY_STATUS = 'rollover_kinematics: plausibility'
REST_ATTITUDE_STATUS = 'rollover_kinematics: at-rest attitude ({window})'   # bias / end window


def _vector(values, digits: int = 9) -> str:
    return ' '.join(f'{float(v):.{digits}g}' for v in values)


def _end_condition_status(store, end_condition: str, correction: EndCorrection | None,
                          gravity: float | None):
    known = {} if gravity is None else {'gravity_m_s2': f'{gravity:.9g}'}
    if correction is None:
        return _status(store, OK, END_CONDITION_STATUS, f'{end_condition}: velocity and '
                       'displacement as integrated (no drift correction)',
                       {'end_condition': end_condition, **known})
    values = {'end_condition': 'rest', **known, 'end_window_s': _vector(correction.window_s),
              'end_window_detected': str(correction.detected).lower(),
              'event_s': _vector(correction.event_s),
              'velocity_correction_m_s': _vector(correction.velocity_m_s),
              'accel_bias_m_s2': _vector(correction.accel_bias_m_s2),
              'accel_bias_g': _vector(correction.accel_bias_m_s2 / correction.gravity),
              'window_drift_m_s': _vector(correction.window_drift_m_s),
              'peak_accel_correction_m_s2': f'{correction.peak_accel_m_s2:.9g}',
              'plausible_accel_bias_m_s2': f'{MAX_PLAUSIBLE_BIAS_M_S2:g}'}
    survey = correction.survey
    if survey is not None:
        values.update({'final_position_world_m': _vector(survey.survey_m),
                       'residual_before_correction_m': _vector(survey.residual_before_m),
                       'residual_after_velocity_correction_m': _vector(survey.residual_m),
                       'position_accel_at_event_start_m_s2': _vector(survey.position_accel_m_s2)})
    return _status(store, WARN if correction.warning else OK, END_CONDITION_STATUS,
                   ' '.join(correction.lines()), values)


def _rest_attitude_status(store, check: RestAttitude):
    window = 'bias window' if check.window == 'start' else 'end window'
    source = ('raw mean (the offset-corrected mean equals gravity by construction)'
              if check.window == 'start' else 'offset-corrected mean')
    return _status(store, WARN if check.warning else OK,
                   REST_ATTITUDE_STATUS.format(window=window), check.line(), {
                       'window_s': _vector(check.window_s), 'angle_deg': f'{check.angle_deg:.6g}',
                       'warn_deg': f'{check.warn_deg:g}',
                       'specific_force_base_m_s2': _vector(check.specific_force_base),
                       'specific_force': source,
                       'gravity_base_m_s2': _vector(check.gravity_base)})


def rest_statuses(store, end_condition: str | None, correction: EndCorrection | None,
                  rest_attitude: tuple[RestAttitude, ...], gravity: float | None = None,
                  end_note: str = END_NOT_CHECKED) -> list:
    """The end-condition status (when `end_condition` is given; it records `gravity`, m/s^2,
    for the report) and one per at-rest check (`end_note` when there is no end window's:
    by default that the record does not end at rest)."""
    statuses = [] if end_condition is None else [
        _end_condition_status(store, end_condition, correction, gravity)]
    statuses += [_rest_attitude_status(store, check) for check in rest_attitude]
    if rest_attitude and all(check.window != 'end' for check in rest_attitude):
        statuses.append(_status(store, OK, REST_ATTITUDE_STATUS.format(window='end window'),
                                end_note, {}))
    return statuses


def _offsets_status(store, offsets: Offsets):
    findings = offsets.findings
    values = {'gyro_offset': offsets.gyro_offset, 'accel_offset': offsets.accel_offset,
              'gyro_bias_rad_s': _vector(offsets.gyro_bias),
              'accel_bias_m_s2': _vector(offsets.accel_bias),
              'gyro_window_mean_rad_s': _vector(offsets.gyro_window_mean),
              'accel_window_mean_m_s2': _vector(offsets.accel_window_mean),
              'q_world_base0_wxyz': _vector(offsets.q_world_base0, 12),
              'window_samples': str(offsets.window_samples)}
    values.update({f'warning_{i}': f.message for i, f in enumerate(findings)})
    message = '; '.join(f.message for f in findings) if findings else (
        f'bias window (gyro_offset {offsets.gyro_offset}, accel_offset {offsets.accel_offset})')
    return _status(store, WARN if findings else OK, OFFSETS_STATUS, message, values)


def _plausibility_status(store, findings: tuple[Finding, ...]):
    values = {f'warning_{i}': f.message for i, f in enumerate(findings)}
    return _status(store, WARN if findings else OK, PLAUSIBILITY_STATUS,
                   '; '.join(f.message for f in findings) if findings else
                   f'no stuck channel, nothing beyond {MAX_ACCEL_G:g} g or '
                   f'{MAX_RATE_DEG_S:g} deg/s', values)


def rest_attitude_array_cdr(stamp_ns: int, checks: tuple[RestAttitude, ...]) -> bytes:
    """One DiagnosticArray of the at-rest attitude checks alone (a stream reports each on
    /diagnostics when it is made: the bias window's when the offsets are estimated)."""
    store = jazzy_typestore()
    time_type = store.types['builtin_interfaces/msg/Time']
    header = store.types['std_msgs/msg/Header'](
        stamp=time_type(sec=int(stamp_ns // 10**9), nanosec=int(stamp_ns % 10**9)), frame_id='')
    message = store.types[DIAGNOSTIC_ARRAY](
        header=header, status=[_rest_attitude_status(store, check) for check in checks])
    return bytes(store.serialize_cdr(message, DIAGNOSTIC_ARRAY))


def diagnostic_array_cdr(stamp_ns: int, report: QualityReport, offsets: Offsets | None, *,
                         end_condition: str | None = None,
                         end_correction: EndCorrection | None = None,
                         rest_attitude: tuple[RestAttitude, ...] = (),
                         gravity: float | None = None,
                         plausibility: tuple[Finding, ...] | None = None,
                         end_note: str = END_NOT_CHECKED) -> bytes:
    """One DiagnosticArray: a data-quality status, (if known) an offsets status, (if
    checked) the plausibility status and the statuses of `rest_statuses`."""
    store = jazzy_typestore()
    time_type = store.types['builtin_interfaces/msg/Time']
    header = store.types['std_msgs/msg/Header'](
        stamp=time_type(sec=int(stamp_ns // 10**9), nanosec=int(stamp_ns % 10**9)), frame_id='')
    findings = report.lines()
    values = {'samples': str(report.samples_in),
              'nominal_rate_hz': f'{1.0 / report.nominal_step_s:.6g}',
              'max_jitter': f'{report.max_jitter:.4g}', 'gaps': str(len(report.gaps)),
              'non_finite_channels': str(len(report.non_finite)),
              'saturated_spans': str(len(report.saturation))}
    values.update({f'finding_{i}': line for i, line in enumerate(findings)})
    statuses = [_status(store, WARN if findings else OK, 'rollover_kinematics: data quality',
                        '; '.join(findings) if findings else 'no gaps, non-finite values or '
                        'saturation', values)]
    if offsets is not None:
        statuses.append(_offsets_status(store, offsets))
    if plausibility is not None:
        statuses.append(_plausibility_status(store, tuple(plausibility)))
    statuses += rest_statuses(store, end_condition, end_correction, rest_attitude, gravity,
                              end_note)
    message = store.types[DIAGNOSTIC_ARRAY](header=header, status=statuses)
    return bytes(store.serialize_cdr(message, DIAGNOSTIC_ARRAY))


def data_quality_topic(stamp_ns: int, report: QualityReport, offsets: Offsets | None,
                       **rest) -> TopicArrays:
    """The /rollover/data_quality topic with its single message (`rest`: the keyword
    arguments of diagnostic_array_cdr)."""
    from rollover_kinematics.io.cdr import CdrBlock
    block = CdrBlock.from_messages([diagnostic_array_cdr(stamp_ns, report, offsets, **rest)])
    return TopicArrays(DATA_QUALITY_TOPIC, DIAGNOSTIC_ARRAY, np.array([stamp_ns], np.int64), block)
