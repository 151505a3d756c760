"""The rest end condition (core/drift.py), the end window (core/rest.py) and the at-rest
attitude check, on the five simulated scenarios (sim.scenarios, 10 kHz) and on synthetic
records where the answer is exact.

Issue 12 targets: every scenario still reconstructs from its clean record to <= 0.001 deg and
5 mm and from realistic records within 0.1 deg and 0.1 m over 3 s; on realistic records
(seeds 0..2) `end_condition: rest` at least halves the final displacement error; with
final_position_world = truth the final displacement error is below 1 cm; the at-rest check
flags wrong axes (> 3 deg, a warning) and not the correct ones (< 0.5 deg on clean data).
pytest -s prints the figures.
"""
import dataclasses

import numpy as np
import pytest

from rollover_kinematics.core.constants import DEFAULT_STAMP_BASE_NS
from rollover_kinematics.core.drift import MAX_PLAUSIBLE_BIAS_M_S2, correct_drift
from rollover_kinematics.core.offsets import Offsets
from rollover_kinematics.core.pipeline import ImuSamples
from rollover_kinematics.core.record import reconstruct
from rollover_kinematics.core.rest import EndWindow, detect_end_window
from rollover_kinematics.errors import DataError
from rollover_kinematics.io.params import params_from_mapping
from rollover_kinematics.sim import scenarios as registry
from rollover_kinematics.sim.noise import SensorNoise, add_sensor_noise

NAMES = list(registry.SCENARIOS)
SEEDS = (0, 1, 2)
CLEAN_LIMITS = (0.001, 0.005)       # deg, m
REALISTIC_LIMITS = (0.1, 0.1)       # deg, m
# The final displacement error left after the rest correction is noise-limited: the white
# accelerometer noise (0.1 m/s^2 rms per sample at 10 kHz) integrates to a random walk, and
# removing its drift with the rest condition leaves a Brownian-bridge residual of
# 0.1 m/s^2 * sqrt(1e-4 s) * T^1.5 / sqrt(12) = 1.3-2.2 mm per axis (T = 2.7-3.9 s), more with
# the bias left by the 0.3 s bias window. Over seeds 0..19 the corrected error has a median of
# 1.3-5.7 mm per scenario. A record whose uncorrected error is already at that floor (by
# chance: curb_trip seed 2 1.6 mm, soil_trip seed 0 3.6 mm) cannot be halved; there both
# errors must stay below NOISE_FLOOR_M instead.
NOISE_FLOOR_M = 0.005


def _stamps(sim):
    return DEFAULT_STAMP_BASE_NS + np.round(sim.t * 1e9).astype(np.int64)


def _params(record, **changes):
    params = params_from_mapping(registry.scenario_parameters(record))[0]
    return dataclasses.replace(params, **changes)


@pytest.fixture(scope='module', params=NAMES)
def case(request):
    record = registry.scenario(request.param)
    return record, registry.simulate_scenario(record)


def _run(record, sim, gyro, accel, **changes):
    return reconstruct(ImuSamples(_stamps(sim), gyro, accel), _params(record, **changes))


def _errors(result, sim, until_s=None):
    """(max orientation error deg, max displacement error m) up to until_s, final |dp| m."""
    from rollover_kinematics.core import quaternion as quat
    kin = result.kinematics
    mask = np.ones(sim.t.size, bool) if until_s is None else sim.t <= until_s + 1e-9
    angle = np.degrees(quat.angle_between(kin.q_world_base[mask], sim.q_world_base[mask]))
    dp = np.linalg.norm(kin.position_world - sim.position_world, axis=1)
    return float(angle.max()), float(dp[mask].max()), float(dp[-1])


# ---------------------------------------------------------------- scenarios


def test_clean_records_with_and_without_rest(case):
    record, sim = case
    for end_condition in ('none', 'rest'):
        result = _run(record, sim, sim.gyro_body, sim.accel_body, end_condition=end_condition)
        angle, position, final = _errors(result, sim, 3.0)
        angle_full, position_full, _ = _errors(result, sim)
        print(f'\n{record.name} clean, end_condition {end_condition}: 3 s {angle:.2e} deg '
              f'{position * 1e3:.4f} mm; full {angle_full:.2e} deg {position_full * 1e3:.4f} mm; '
              f'final {final * 1e3:.4f} mm')
        assert angle <= CLEAN_LIMITS[0] and position <= CLEAN_LIMITS[1]
        assert angle_full <= CLEAN_LIMITS[0] and position_full <= CLEAN_LIMITS[1]
        if end_condition == 'rest':
            correction = result.end_correction
            # found the rest: within one 50 ms block after the motion stops
            assert 0.0 <= correction.window_s[0] - registry.rest_time_s(record) <= 0.05 + 1e-9
            assert correction.window_s[1] == pytest.approx(record.duration_s)
            assert np.abs(correction.velocity_m_s).max() < 1e-5
            assert not correction.warning
            rest = sim.t >= correction.window_s[0]
            np.testing.assert_array_equal(result.kinematics.velocity_world[rest], 0.0)


@pytest.mark.parametrize('seed', SEEDS)
def test_realistic_records_rest_halves_the_final_error(case, seed):
    record, sim = case
    gyro, accel = add_sensor_noise(sim, SensorNoise(), seed, registry.impact_times_s(record))
    figures = {}
    for end_condition in ('none', 'rest'):
        result = _run(record, sim, gyro, accel, end_condition=end_condition)
        figures[end_condition] = _errors(result, sim, 3.0) + _errors(result, sim)[:2]
        angle, position, final, angle_full, position_full = figures[end_condition]
        print(f'\n{record.name} seed {seed}, end_condition {end_condition}: 3 s {angle:.4f} deg '
              f'{position:.4f} m; full {angle_full:.4f} deg {position_full:.4f} m; final '
              f'{final * 1e3:.2f} mm')
        assert angle <= REALISTIC_LIMITS[0] and position <= REALISTIC_LIMITS[1]
        assert angle_full <= REALISTIC_LIMITS[0] and position_full <= REALISTIC_LIMITS[1]
    raw, rest = figures['none'][2], figures['rest'][2]
    assert rest <= 0.5 * raw or max(raw, rest) <= NOISE_FLOOR_M, (raw, rest)
    assert not result.end_correction.warning
    assert result.end_correction.peak_accel_m_s2 < 0.02 * MAX_PLAUSIBLE_BIAS_M_S2


def test_realistic_rest_halves_the_rms_final_error_of_every_scenario(case):
    record, sim = case
    raw, rest = [], []
    for seed in SEEDS:
        gyro, accel = add_sensor_noise(sim, SensorNoise(), seed, registry.impact_times_s(record))
        raw.append(_errors(_run(record, sim, gyro, accel), sim)[2])
        rest.append(_errors(_run(record, sim, gyro, accel, end_condition='rest'), sim)[2])
    rms_raw, rms_rest = np.sqrt(np.mean(np.square(raw))), np.sqrt(np.mean(np.square(rest)))
    print(f'\n{record.name}: rms final error over seeds {SEEDS}: {rms_raw * 1e3:.2f} mm -> '
          f'{rms_rest * 1e3:.2f} mm with end_condition rest')
    assert rms_rest <= 0.5 * rms_raw


@pytest.mark.parametrize('seed', SEEDS)
def test_surveyed_final_position(case, seed):
    record, sim = case
    gyro, accel = add_sensor_noise(sim, SensorNoise(), seed, registry.impact_times_s(record))
    rest = _run(record, sim, gyro, accel, end_condition='rest')
    surveyed = _run(record, sim, gyro, accel, end_condition='rest',
                    final_position_world=tuple(sim.position_world[-1]))
    _angle, position, final = _errors(surveyed, sim)
    assert final < 0.01
    assert final < 1e-9                      # equal to the survey up to rounding
    assert position <= _errors(rest, sim)[1] + 0.002
    np.testing.assert_array_equal(surveyed.kinematics.velocity_world[-1], 0.0)
    correction = surveyed.end_correction
    np.testing.assert_allclose(correction.survey.residual_before_m,
                               _run(record, sim, gyro, accel).kinematics.position_world[-1]
                               - sim.position_world[-1], atol=1e-12)
    np.testing.assert_allclose(correction.survey.residual_m, rest.kinematics.position_world[-1]
                               - sim.position_world[-1], atol=1e-12)
    assert not correction.warning


# ---------------------------------------------------------------- the at-rest attitude check

YZ_FLIP = np.array([1.0, -1.0, -1.0])   # SAE J211 data imported as if REP-103 (wrong --axes)


def test_at_rest_check_passes_correct_clean_records(case):
    record, sim = case
    checks = _run(record, sim, sim.gyro_body, sim.accel_body).rest_attitude
    assert [c.window for c in checks] == ['start', 'end']
    for check in checks:
        assert check.angle_deg < 0.5 and not check.warning
        assert 'WARNING' not in check.line()


def test_at_rest_check_flags_wrong_axes(case):
    record, sim = case
    result = _run(record, sim, sim.gyro_body * YZ_FLIP, sim.accel_body * YZ_FLIP)
    start = result.rest_attitude[0]
    assert start.window == 'start' and start.angle_deg > 3.0 and start.warning
    assert start.line().startswith('WARNING') and 'bias window' in start.line()
    assert f'{start.angle_deg:.3f} deg' in start.line()


@pytest.mark.parametrize('name', ['dolly', 'curb_trip', 'corkscrew'])
def test_at_rest_check_flags_a_gyro_scale_error_in_the_end_window(name):
    record = registry.scenario(name)
    sim = registry.simulate_scenario(record)
    checks = _run(record, sim, sim.gyro_body * 1.02, sim.accel_body).rest_attitude
    assert not checks[0].warning              # the start cannot see it
    assert checks[1].window == 'end' and checks[1].angle_deg > 3.0 and checks[1].warning
    assert 'end window' in checks[1].line() and 'gyro scale' in checks[1].line()


def test_at_rest_check_flags_a_wrong_initial_attitude():
    record = registry.scenario('dolly')
    sim = registry.simulate_scenario(record)
    result = _run(record, sim, sim.gyro_body, sim.accel_body,
                  initial_orientation_rpy_deg=(0.0, 0.0, 0.0))
    assert result.rest_attitude[0].angle_deg == pytest.approx(23.0, abs=1e-6)
    assert result.rest_attitude[0].warning
    quiet = _run(record, sim, sim.gyro_body, sim.accel_body, rest_attitude_warn_deg=30.0)
    assert not any(c.warning for c in quiet.rest_attitude)


# ---------------------------------------------------------------- exact, synthetic


def _offsets():
    return Offsets(np.zeros(3), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), 10, np.zeros(3),
                   np.zeros(3))


def test_bias_and_bias_drift_are_removed_exactly():
    """A drift of the modelled form (a constant plus a linear-in-time acceleration error over
    the event, the vehicle at rest afterwards) is removed to rounding."""
    t = np.arange(0, 40001) * 1e-4                  # 4 s at 10 kHz
    t0, t1 = 0.3, 3.0
    true_v = np.where(t[:, None] < 1.0, np.array([5.0, -1.0, 0.0]) * (1.0 - t[:, None]), 0.0)
    true_v[t < t0] = [5.0 * 0.7, -1.0 * 0.7, 0.0]
    tau = np.clip(t - t0, 0.0, t1 - t0)[:, None]
    bias, drift = np.array([0.02, -0.01, 0.03]), np.array([0.004, 0.002, -0.003])
    v = true_v + bias * tau + 0.5 * drift * tau ** 2
    v[t > t1] = v[t <= t1][-1] + bias * 0.0       # at rest: no further drift
    from rollover_kinematics.core.navigation import trapezoid_integral
    p = trapezoid_integral(t, v, np.zeros(3))
    p_true = trapezoid_integral(t, true_v, np.zeros(3))
    a = np.gradient(v, t, axis=0)
    i1 = int(np.searchsorted(t, t1))
    window = EndWindow(i1, t.size, (float(t[i1]), float(t[-1])), True)
    fixed = correct_drift(t, a, v, p, t0, window, tuple(p_true[-1]))
    np.testing.assert_allclose(fixed.position_world, p_true, atol=1e-9)
    np.testing.assert_allclose(fixed.velocity_world, true_v, atol=1e-9)
    np.testing.assert_array_equal(fixed.velocity_world[i1:], 0.0)
    np.testing.assert_allclose(fixed.position_world[-1], p_true[-1], rtol=0, atol=1e-12)
    correction = fixed.correction
    np.testing.assert_allclose(correction.velocity_m_s, v[i1], atol=1e-12)
    T = t[i1] - t0
    np.testing.assert_allclose(correction.accel_bias_m_s2, v[i1] / T, atol=1e-12)
    # bias + drift: the acceleration correction at t0 is bias, at t1 bias + drift T
    step2 = correction.survey.position_accel_m_s2
    np.testing.assert_allclose(correction.accel_bias_m_s2 + step2, bias, atol=1e-6)
    np.testing.assert_allclose(correction.accel_bias_m_s2 - step2, bias + drift * T, atol=1e-6)


def test_velocity_step_only_without_survey():
    t = np.arange(0, 20001) * 1e-4
    bias = np.array([0.01, 0.0, -0.02])
    v = bias * np.clip(t - 0.1, 0.0, None)[:, None]
    a = np.tile(bias, (t.size, 1))
    a[t < 0.1] = 0.0
    from rollover_kinematics.core.navigation import trapezoid_integral
    p = trapezoid_integral(t, v, np.zeros(3))
    i1 = int(np.searchsorted(t, 1.5))
    fixed = correct_drift(t, a, v, p, 0.1, EndWindow(i1, t.size, (1.5, 2.0), False))
    np.testing.assert_allclose(fixed.velocity_world, 0.0, atol=1e-12)
    np.testing.assert_allclose(fixed.position_world, 0.0, atol=1e-12)
    np.testing.assert_allclose(fixed.accel_world, 0.0, atol=1e-12)
    np.testing.assert_allclose(fixed.accel_removed, a, atol=1e-12)
    assert fixed.correction.survey is None and not fixed.correction.detected


def test_window_ending_before_the_record_goes_on_from_rest():
    t = np.arange(0, 30001) * 1e-4
    v = np.zeros((t.size, 3))
    v[:, 0] = 0.01 * t                                  # drift throughout
    v[t > 2.5, 1] = 1.0 * (t[t > 2.5] - 2.5)            # moved again after the window
    a = np.gradient(v, t, axis=0)
    from rollover_kinematics.core.navigation import trapezoid_integral
    p = trapezoid_integral(t, v, np.zeros(3))
    i1, i2 = int(np.searchsorted(t, 2.0)), int(np.searchsorted(t, 2.5))
    fixed = correct_drift(t, a, v, p, 0.3, EndWindow(i1, i2 + 1, (2.0, 2.5), False))
    after = t > 2.5
    np.testing.assert_allclose(fixed.velocity_world[after], v[after] - v[i2], atol=1e-12)
    np.testing.assert_array_equal(fixed.velocity_world[i1:i2 + 1], 0.0)


def test_no_event_before_the_end_window_is_an_error():
    t = np.arange(0, 5001) * 1e-4
    zeros = np.zeros((t.size, 3))
    with pytest.raises(DataError, match='end_condition rest: the end window starts at'):
        correct_drift(t, zeros, zeros, zeros, 0.3, EndWindow(1000, t.size, (0.1, 0.5), True))


def test_detection_needs_rest_and_gravity():
    t = np.arange(0, 10001) * 1e-4
    gyro = np.zeros((t.size, 3))
    accel = np.tile([0.0, 0.0, 9.80665], (t.size, 1))
    window = detect_end_window(t, gyro, accel, _offsets(), 9.80665, True, 0.3)
    assert window.window_s == (pytest.approx(0.3), 1.0) and window.detected
    gyro[t > 0.9, 0] = 0.5                              # turning at the end
    assert detect_end_window(t, gyro, accel, _offsets(), 9.80665, False) is None
    with pytest.raises(DataError, match=r'end_condition rest: the record does not end at rest'
                                        r'.*give end_window_s, or end_condition: none'):
        detect_end_window(t, gyro, accel, _offsets(), 9.80665, True)
    gyro[:] = 0.0
    gyro[(t > 0.85) & (t < 0.86), 0] = 0.15             # a knock: the quiet run is too short
    with pytest.raises(DataError, match=r'the quiet run at the end lasts 0\.1'):
        detect_end_window(t, gyro, accel, _offsets(), 9.80665, True)
    falling = np.zeros((t.size, 3))                      # free fall is quiet but not rest
    assert detect_end_window(t, np.zeros((t.size, 3)), falling, _offsets(), 9.80665,
                             False) is None
    sliding = accel.copy()                               # a horizontal deceleration stops
    sliding[t < 0.5, 0] = 3.0
    window = detect_end_window(t, np.zeros((t.size, 3)), sliding, _offsets(), 9.80665, True)
    assert window.window_s[0] == pytest.approx(0.5, abs=0.05)


def test_implausible_correction_is_a_warning():
    record = registry.scenario('dolly')
    sim = registry.simulate_scenario(record)
    result = _run(record, sim, sim.gyro_body, sim.accel_body, end_condition='rest',
                  initial_velocity_world=(0.0, 0.0, 0.0))      # forgot the dolly's speed
    correction = result.end_correction
    assert correction.peak_accel_m_s2 > MAX_PLAUSIBLE_BIAS_M_S2 and correction.warning
    warning = correction.lines()[-1]
    assert warning.startswith('WARNING: end condition rest') and 'initial velocity' in warning


def test_given_end_window_is_checked():
    record = registry.scenario('curb_trip')
    sim = registry.simulate_scenario(record)
    ok = _run(record, sim, sim.gyro_body, sim.accel_body, end_condition='rest',
              end_window_s=(3.5, 4.5))
    assert ok.end_correction.window_s == pytest.approx((3.5, 4.5))
    assert not ok.end_correction.detected
    assert _errors(ok, sim)[2] < 1e-5
    with pytest.raises(DataError, match=r'end_window_s \[2.0, 3.0\] is not at rest'):
        _run(record, sim, sim.gyro_body, sim.accel_body, end_condition='rest',
             end_window_s=(2.0, 3.0))
    with pytest.raises(DataError, match=r'end_window_s \[4.0, 5.0\] lies outside the data'):
        _run(record, sim, sim.gyro_body, sim.accel_body, end_window_s=(4.0, 5.0))
    with pytest.raises(DataError, match=r'shorter than 0\.2 s'):
        _run(record, sim, sim.gyro_body, sim.accel_body, end_window_s=(4.0, 4.1))


# ---------------------------------------------------------------- parameters


@pytest.mark.parametrize('body,message', [
    ('end_condition: stop', "end_condition must be one of none, rest, got 'stop'"),
    ('end_condition: 1', "'end_condition' must be a string"),
    ('end_window_s: [4.0]', r'end_window_s must be \[\] \(detect\) or \[start, end\]'),
    ('end_window_s: [5.0, 4.0]', r'end_window_s must be .* got \[5.0, 4.0\]'),
    ('end_window_s: [0.05, 4.0]', r'end_window_s must be .*bias window end \(0.1\) <= start'),
    ('end_window_s: 4.0', "'end_window_s' must be a list of numbers"),
    ('final_position_world: [1.0, 2.0]', r'final_position_world must be \[\] or \[x, y, z\]'),
    ('final_position_world: [1.0, 2.0, 0.0]', 'final_position_world needs end_condition: rest'),
    ('final_position_world: [1.0, x, 0.0]', r"'final_position_world': a list mixing floats and strings"),
    ('rest_attitude_warn_deg: 0', r'rest_attitude_warn_deg must be in \(0, 180\) deg, got 0.0'),
    ('rest_attitude_warn_deg: many', "'rest_attitude_warn_deg' must be a number"),
])
def test_bad_end_condition_parameters_name_the_file_and_key(tmp_path, body, message):
    from rollover_kinematics.errors import ParamError
    from rollover_kinematics.io.params import load_params
    path = tmp_path / 'p.yaml'
    path.write_text(f'/**:\n  ros__parameters:\n    bias_window_s: [0.0, 0.1]\n    {body}\n')
    with pytest.raises(ParamError, match=message) as info:
        load_params(path)
    assert str(path) in str(info.value) and '\n' not in str(info.value)


def test_end_condition_parameters_load(tmp_path):
    from rollover_kinematics.io.params import load_params
    path = tmp_path / 'p.yaml'
    path.write_text('/**:\n  ros__parameters:\n    end_condition: rest\n'
                    '    end_window_s: [4.0, 6.0]\n    final_position_world: [1.0, -19.5, 0.0]\n'
                    '    rest_attitude_warn_deg: 2\n')
    params = load_params(path)[0]
    assert (params.end_condition, params.end_window_s, params.final_position_world,
            params.rest_attitude_warn_deg) == ('rest', (4.0, 6.0), (1.0, -19.5, 0.0), 2.0)
    defaults = load_params(None)[0]
    assert (defaults.end_condition, defaults.end_window_s, defaults.final_position_world,
            defaults.rest_attitude_warn_deg) == ('none', (), (), 3.0)


@pytest.mark.parametrize('body,fragment', [
    ('end_condition: rest', 'end_condition rest: the record does not end at rest'),
    ('end_window_s: [0.5, 0.9]', 'end_window_s [0.5, 0.9] is not at rest'),
    ('end_condition: maybe', 'end_condition must be one of none, rest'),
])
def test_cli_end_condition_errors_are_one_line(tmp_path, capsys, body, fragment):
    from rollover_kinematics.commands.main import main
    from rollover_kinematics.commands.simulate import simulate_bag
    simulate_bag(tmp_path / 'sim', 10_000.0, 1.0, 'none', 0)   # ends mid-roll
    params = tmp_path / 'p.yaml'
    params.write_text('/**:\n  ros__parameters:\n    initial_orientation_rpy_deg: [23.0, 0.0, 0.0]\n'
                      f'    bias_window_s: [0.0, 0.3]\n    {body}\n')
    out = tmp_path / 'out'
    code = main(['reconstruct', str(tmp_path / 'sim'), '-o', str(out), '--params', str(params),
                 '--quiet'])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith('rollover-kinematics reconstruct: error: ') and err.count('\n') == 1
    assert fragment in err, err
    assert not out.exists()


def test_streaming_nodes_refuse_or_note_the_rest_condition():
    from rollover_kinematics.core.drift import streaming_end_condition
    from rollover_kinematics.errors import ParamError
    assert streaming_end_condition('none', 'causal') is None
    assert streaming_end_condition('none', 'zero_phase') is None
    with pytest.raises(ParamError, match='end_condition rest needs the end of the record: not '
                                         'with filter_mode causal'):
        streaming_end_condition('rest', 'causal')
    assert 'offline only' in streaming_end_condition('rest', 'zero_phase')


def test_live_start_window_check_from_the_offsets_alone():
    """The conditioner node has only the offsets when the bias window has passed."""
    from rollover_kinematics.core.offsets import estimate_offsets
    from rollover_kinematics.core.rest import start_rest_attitude
    record = registry.scenario('dolly')
    sim = registry.simulate_scenario(record)
    window = registry.bias_window_s(record)
    for rpy, expected in (((23.0, 0.0, 0.0), 0.0), ((0.0, 0.0, 0.0), 23.0)):
        offsets = estimate_offsets(sim.t, sim.gyro_body, sim.accel_body, window, 'fixed', rpy)
        check = start_rest_attitude(offsets, 9.80665, window, 3.0)
        assert check.angle_deg == pytest.approx(expected, abs=1e-9)
        assert check.warning == (expected > 3.0)
        batch = _run(record, sim, sim.gyro_body, sim.accel_body,
                     initial_orientation_rpy_deg=rpy).rest_attitude[0]
        assert check.angle_deg == pytest.approx(batch.angle_deg, abs=1e-12)


def test_a_streams_rest_tail_checks_the_end_window_as_the_batch_check_does():
    """core/rest.RestTail (the integrator's end-window check of a stream): the last 2 s of
    conditioned samples, pushed in small pieces, give the batch check's end window and
    angle; a tilted specific force warns; a record that does not end at rest: None."""
    from rollover_kinematics.core import quaternion as quat
    from rollover_kinematics.core.rest import END_TAIL_S, RestTail, end_rest_attitude
    rate, g = 1000.0, 9.80665
    t = np.arange(int(5.0 * rate) + 1) / rate
    stamps = DEFAULT_STAMP_BASE_NS + np.round(t * 1e9).astype(np.int64)
    q = np.tile(quat.from_rpy(*np.radians([30.0, -10.0, 5.0])), (t.size, 1))
    gyro = np.zeros((t.size, 3))
    gyro[t < 4.2] = [1.0, 0.5, 0.0]                    # moving until 4.2 s, then at rest
    accel = quat.rotate_inverse(q, np.array([0.0, 0.0, g]))
    for tilt_deg, warns in ((0.0, False), (5.0, True)):
        measured = accel.copy()
        rest = t >= 4.2
        measured[rest] = quat.rotate(quat.from_rpy(*np.radians([tilt_deg, 0.0, 0.0])),
                                     accel[rest])
        tail = RestTail()
        for a in range(0, t.size, 37):                 # a live stream's small pieces
            tail.push(stamps[a:a + 37], gyro[a:a + 37], measured[a:a + 37], q[a:a + 37])
        check = tail.check(int(stamps[0]), g, 3.0, 0.3)
        zero = np.zeros(3)
        window = detect_end_window(t, gyro, measured, Offsets(zero, zero, q[0], 0, zero, zero),
                                   g, True, 0.3)
        batch = end_rest_attitude(window, measured, zero, q, g, 3.0)
        assert check.window == 'end' and check.warning == warns
        assert abs(check.window_s[0] - batch.window_s[0]) <= 0.05      # block boundaries
        assert check.window_s[1] == pytest.approx(batch.window_s[1], abs=1e-9)
        assert check.angle_deg == pytest.approx(batch.angle_deg, abs=1e-6)
        assert (check.angle_deg > 3.0) if warns else (check.angle_deg < 1e-6)
        assert sum(len(c[0]) for c in tail.chunks) <= END_TAIL_S * rate + 2 * 37
    moving = RestTail()
    moving.push(stamps, np.ones((t.size, 3)), accel, q)
    assert moving.check(int(stamps[0]), g, 3.0, 0.3) is None
