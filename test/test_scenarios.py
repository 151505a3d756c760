"""The five simulated rollover scenarios: registry, parameters, rest windows, published ranges,
and reconstruction by core.record.reconstruct with each scenario's own parameters at 10 kHz.

Issue targets over the first 3 s: clean record <= 0.001 deg and <= 5 mm; realistic sensor
errors (sim.noise) <= 0.1 deg and <= 0.1 m. The measured figures are printed (pytest -s).
The ranges asserted here are those of docs/scenarios.md.
"""
from pathlib import Path

import numpy as np
import pytest
import scipy.signal
from scipy.spatial.transform import Rotation

from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.constants import DEFAULT_STAMP_BASE_NS
from rollover_kinematics.core.pipeline import ImuSamples
from rollover_kinematics.core.record import reconstruct
from rollover_kinematics.core.summary import Truth, truth_errors
from rollover_kinematics.errors import ParamError, RolloverError
from rollover_kinematics.io.params import default_config_path, load_params, params_from_mapping
from rollover_kinematics.sim import scenarios as registry
from rollover_kinematics.sim.dolly import DollyScenario, simulate_dolly
from rollover_kinematics.sim.noise import SensorNoise, add_sensor_noise
from rollover_kinematics.sim.rollover import FallOver, TrippedRollover
from rollover_kinematics.sim.scenarios import (
    SCENARIOS,
    scenario,
    scenario_parameters,
    simulate_scenario,
)

REPO = Path(__file__).resolve().parents[1]
NAMES = list(SCENARIOS)
NEW = [name for name in NAMES if name != 'dolly']
CLEAN_LIMITS = (0.001, 0.005)       # deg, m over the first 3 s
REALISTIC_LIMITS = (0.1, 0.1)       # deg, m over the first 3 s
REST_AT_END_S = 0.5


class Range:
    """Closed interval [low, high] (None: unbounded), for readable asserts."""

    def __init__(self, low=None, high=None):
        self.low, self.high = low, high

    def __contains__(self, value):
        return (self.low is None or value >= self.low) and (self.high is None or value <= self.high)

    def __repr__(self):
        return f'[{self.low}, {self.high}]'


# docs/scenarios.md, "Ranges asserted": rolls (net roll / 360 deg), peak |roll rate| (deg/s),
# initial speed (m/s) and direction (world: x is the initial heading, -y its right), peak |CG
# acceleration| (g).
RANGES = {
    'dolly': dict(rolls=Range(2.0, 4.0), peak_roll_rate=Range(400.0, 500.0),
                  speed=Range(13.0, 13.9), direction=(0.0, -1.0, 0.0), peak_accel_g=Range(5, 25)),
    'curb_trip': dict(rolls=Range(1.0, 2.0), peak_roll_rate=Range(200.0, 400.0),
                      speed=Range(5.0, 7.0), direction=(0.0, -1.0, 0.0), peak_accel_g=Range(5, 25)),
    'soil_trip': dict(rolls=Range(1.0, 2.0), peak_roll_rate=Range(200.0, 400.0),
                      speed=Range(5.0, 8.0), direction=(0.0, -1.0, 0.0), peak_accel_g=Range(5, 25)),
    'ditch': dict(rolls=Range(0.2, 1.0), peak_roll_rate=Range(None, 150.0),
                  speed=Range(1.0, 5.0), direction=(1.0, 0.0, 0.0), peak_accel_g=Range(None, 5)),
    'corkscrew': dict(rolls=Range(1.0, 3.0), peak_roll_rate=Range(250.0, 500.0),
                      speed=Range(13.0, 15.0), direction=(1.0, 0.0, 0.0),
                      peak_accel_g=Range(5, 25)),
}


def _rotation(q_world_base):
    return Rotation.from_quat(q_world_base[..., [1, 2, 3, 0]])  # scipy is scalar-last


def _params(record):
    return params_from_mapping(scenario_parameters(record), f'{record.name} parameters')[0]


def _stamps(sim):
    return DEFAULT_STAMP_BASE_NS + np.round(sim.t * 1e9).astype(np.int64)


def _truth(sim):
    return Truth(_stamps(sim), sim.position_world, sim.q_world_base,
                 quat.rotate_inverse(sim.q_world_base, sim.velocity_world), sim.gyro_body,
                 sim.accel_world)


def _errors(record, sim, gyro, accel):
    """(max orientation error deg, max displacement error m) over the first 3 s, and full."""
    result = reconstruct(ImuSamples(_stamps(sim), gyro, accel), _params(record))
    errors = truth_errors(result.kinematics, _truth(sim), at_s=(3.0,))
    return (errors.orientation_deg[0], errors.displacement_m[0],
            errors.orientation_full_deg, errors.displacement_full_m)


def _impact_windows(record):
    """(start, end) s of each impact of a TrippedRollover or FallOver."""
    rows = record.impacts if isinstance(record, TrippedRollover) else (record.landing_s,)
    return [(record.release_time_s + row[0], record.release_time_s + row[0] + row[1])
            for row in rows]


@pytest.fixture(scope='module', params=NAMES)
def case(request):
    record = scenario(request.param)
    return record, simulate_scenario(record)


# ---------------------------------------------------------------- registry and parameters


def test_registry_names_and_records():
    assert NAMES == ['dolly', 'curb_trip', 'soil_trip', 'ditch', 'corkscrew']
    assert scenario('dolly') == DollyScenario()
    for name in NAMES:
        record = scenario(name)
        assert record.name == name and record.rate_hz == 10000.0
        assert 4.0 <= record.duration_s <= 8.0
        assert isinstance(record, (DollyScenario, TrippedRollover, FallOver))
    short = scenario('ditch', rate_hz=2000, duration_s=2.5)
    assert (short.rate_hz, short.duration_s) == (2000.0, 2.5)
    assert simulate_scenario(short).t.size == 5001
    with pytest.raises(ParamError, match=r"unknown scenario 'curb'; choose one of .*curb_trip"):
        scenario('curb')
    with pytest.raises(ParamError, match=r'rate_hz must be positive and finite, got 0\.0'):
        scenario('ditch', rate_hz=0.0)
    with pytest.raises(ParamError, match='duration_s must be positive and finite, got -1'):
        scenario('ditch', duration_s=-1)
    with pytest.raises(ParamError, match='rate_hz must be positive and finite, got inf'):
        scenario('ditch', rate_hz=float('inf'))
    assert issubclass(ParamError, RolloverError)   # the CLI prints it as one line, exit 2


def test_dolly_keeps_its_truth_and_default_parameters():
    record = scenario('dolly')
    for name, value in simulate_dolly()._asdict().items():
        np.testing.assert_array_equal(getattr(simulate_scenario(record), name), value)
    shipped, _ = load_params(default_config_path('j2114_dolly.yaml'))
    assert _params(record) == shipped
    np.testing.assert_array_equal(registry.impact_times_s(record), registry.impact_times_s())
    assert registry.rest_time_s(record) == registry.rest_time_s()


@pytest.mark.parametrize('name', NAMES)
def test_parameters_reconstruct_keys_and_file(name, tmp_path):
    record = scenario(name)
    params = scenario_parameters(record)
    assert set(params) == {'gravity', 'initial_orientation_mode', 'initial_orientation_rpy_deg',
                           'initial_velocity_world', 'bias_window_s', 'accel_cfc', 'gyro_cfc',
                           'integrator'}
    assert (params['initial_orientation_mode'], params['accel_cfc'], params['gyro_cfc'],
            params['integrator']) == ('fixed', 60.0, 1000.0, 'rk4')
    assert params['bias_window_s'] == list(registry.bias_window_s(record))
    assert params['bias_window_s'][1] < record.release_time_s
    path = tmp_path / f'{name}.yaml'
    path.write_text(registry.scenario_parameters_yaml(record))
    assert load_params(path)[0] == _params(record)


@pytest.mark.parametrize('name', NEW)
def test_shipped_parameter_files_match(name):
    shipped = REPO / 'config' / 'scenarios' / f'{name}.yaml'
    assert shipped.read_text() == registry.scenario_parameters_yaml(scenario(name)), (
        f'regenerate {shipped} from scenario_parameters_yaml')


def test_initial_state_matches_parameters(case):
    record, sim = case
    params = _params(record)
    assert sim.initial_rpy_deg == params.initial_orientation_rpy_deg
    assert sim.initial_velocity_world == params.initial_velocity_world
    np.testing.assert_allclose(sim.velocity_world[0], params.initial_velocity_world, atol=1e-12)
    expected = _rotation(np.array([1.0, 0.0, 0.0, 0.0])) * Rotation.from_euler(
        'ZYX', params.initial_orientation_rpy_deg[::-1], degrees=True)
    np.testing.assert_allclose(
        (_rotation(sim.q_world_base[0]).inv() * expected).magnitude(), 0.0, atol=1e-12)


# ---------------------------------------------------------------- rest before and after


def test_at_rest_in_the_bias_window(case):
    record, sim = case
    start, end = registry.bias_window_s(record)
    window = (sim.t >= start) & (sim.t <= end)
    assert window.sum() >= 0.3 * record.rate_hz
    np.testing.assert_array_equal(sim.gyro_body[window], 0.0)
    np.testing.assert_array_equal(sim.accel_world[window], 0.0)
    np.testing.assert_array_equal(sim.angular_accel_body[window], 0.0)
    gravity_reading = _rotation(sim.q_world_base[0]).inv().apply([0.0, 0.0, sim.gravity])
    np.testing.assert_allclose(sim.accel_body[window], np.tile(gravity_reading, (window.sum(), 1)),
                               rtol=0, atol=1e-12)
    # ... and nothing moves until release: the event starts there.
    moving = np.flatnonzero(np.any(sim.gyro_body != 0.0, axis=1))
    assert sim.t[moving[0]] == pytest.approx(record.release_time_s, abs=2.0 / record.rate_hz)


def test_at_rest_for_the_last_half_second(case):
    record, sim = case
    assert registry.rest_time_s(record) <= record.duration_s - REST_AT_END_S
    rest = sim.t >= record.duration_s - REST_AT_END_S - 1e-9
    assert rest.sum() >= REST_AT_END_S * record.rate_hz
    np.testing.assert_allclose(sim.velocity_world[rest], 0.0, atol=1e-9)
    np.testing.assert_allclose(sim.accel_world[rest], 0.0, atol=1e-12)
    np.testing.assert_allclose(sim.gyro_body[rest], 0.0, atol=1e-12)
    np.testing.assert_allclose(sim.q_world_base[rest],
                               np.tile(sim.q_world_base[-1], (rest.sum(), 1)), atol=1e-12)
    gravity_reading = _rotation(sim.q_world_base[-1]).inv().apply([0.0, 0.0, sim.gravity])
    np.testing.assert_allclose(sim.accel_body[rest], np.tile(gravity_reading, (rest.sum(), 1)),
                               rtol=0, atol=1e-9)


# ---------------------------------------------------------------- published ranges


def test_kinematics_in_the_documented_ranges(case):
    record, sim = case
    expected = RANGES[record.name]
    roll = np.unwrap(quat.to_rpy(sim.q_world_base)[:, 0])
    rolls = (roll[-1] - roll[0]) / (2 * np.pi)
    peak_roll_rate = np.degrees(np.max(np.abs(sim.gyro_body[:, 0])))
    speed = np.linalg.norm(sim.velocity_world[0])
    direction = sim.velocity_world[0] / speed   # world x is the initial heading
    peak_accel_g = np.max(np.linalg.norm(sim.accel_world, axis=1)) / sim.gravity
    print(f'\n{record.name}: {rolls:.3f} rolls, peak roll rate {peak_roll_rate:.1f} deg/s, '
          f'speed {speed:.3f} m/s, peak |a| {peak_accel_g:.1f} g')
    assert rolls in expected['rolls']
    assert peak_roll_rate in expected['peak_roll_rate']
    assert speed in expected['speed']
    np.testing.assert_allclose(direction, expected['direction'], atol=1e-12)
    assert peak_accel_g in expected['peak_accel_g']
    # It rolls one way only (toward its right: +roll, REP-103), never back.
    assert np.degrees(sim.gyro_body[:, 0]).min() > -1.0


def test_corkscrew_combines_roll_with_yaw_and_pitch():
    sim = simulate_scenario(scenario('corkscrew'))
    yaw, pitch, _ = _rotation(sim.q_world_base).as_euler('ZYX', degrees=True).T
    rates = np.degrees(np.max(np.abs(sim.gyro_body), axis=0))
    assert abs(yaw[-1] - yaw[0]) >= 20.0
    assert np.max(np.abs(pitch)) >= 8.0
    assert rates[1] >= 30.0 and rates[2] >= 30.0
    # Launched off the ramp: the CG flies clearly higher than on the flat-ground scenarios.
    assert 0.5 <= sim.position_world[:, 2].max() <= 1.5


def test_ditch_is_a_slow_fall_under_one_roll():
    record = scenario('ditch')
    sim = simulate_scenario(record)
    roll_deg = np.degrees(np.unwrap(quat.to_rpy(sim.q_world_base)[:, 0]))
    assert 90.0 <= roll_deg[-1] < 180.0          # comes to rest on its side
    z = sim.position_world[:, 2]
    assert z.max() <= 1e-12 and -1.0 <= z[-1] <= -0.3    # never airborne, ends down in the ditch
    assert registry.impact_times_s(record).size == 1


@pytest.mark.parametrize('name', NEW)
def test_impacts_are_short_doublets(name):
    record = scenario(name)
    sim = simulate_scenario(record)
    # Horizontal part: every impact takes speed off, and free fall (-g) does not show there.
    magnitude = np.linalg.norm(sim.accel_world[:, :2], axis=1)
    windows = _impact_windows(record)
    assert len(windows) == registry.impact_times_s(record).size
    for (start, end), centre in zip(windows, registry.impact_times_s(record)):
        assert start < centre < end
        assert end - start <= 0.25
        inside = (sim.t >= start) & (sim.t <= end)
        peaks, _ = scipy.signal.find_peaks(magnitude[inside], prominence=0.02 * sim.gravity)
        assert peaks.size == 2, (start, end, peaks)


def test_content_below_cfc_cutoffs(case):
    record, sim = case
    b, a = scipy.signal.butter(2, 2.0775 * 60.0, fs=record.rate_hz)
    inner = slice(1000, -1000)
    for signal in (sim.accel_world, sim.accel_body):
        distortion = np.abs(scipy.signal.filtfilt(b, a, signal, axis=0) - signal)[inner]
        assert distortion.max() < 0.005 * np.abs(signal).max()
    b, a = scipy.signal.butter(2, 2.0775 * 1000.0, fs=record.rate_hz)
    filtered = scipy.signal.filtfilt(b, a, sim.gyro_body, axis=0)
    assert np.max(np.abs(filtered - sim.gyro_body)[inner]) < 1e-4


# ---------------------------------------------------------------- reconstruction


def test_clean_record_reconstructs(case):
    record, sim = case
    angle, position, angle_full, position_full = _errors(record, sim, sim.gyro_body,
                                                         sim.accel_body)
    print(f'\n{record.name} clean: first 3 s {angle:.2e} deg, {position * 1e3:.4f} mm; '
          f'full record {angle_full:.2e} deg, {position_full * 1e3:.4f} mm')
    assert angle <= CLEAN_LIMITS[0] and position <= CLEAN_LIMITS[1]


@pytest.mark.parametrize('seed', [0, 1])
def test_realistic_record_reconstructs(case, seed):
    record, sim = case
    gyro, accel = add_sensor_noise(sim, SensorNoise(), seed, registry.impact_times_s(record))
    angle, position, angle_full, position_full = _errors(record, sim, gyro, accel)
    print(f'\n{record.name} realistic (seed {seed}): first 3 s {angle:.4f} deg, {position:.4f} m;'
          f' full record {angle_full:.4f} deg, {position_full:.4f} m')
    assert angle <= REALISTIC_LIMITS[0] and position <= REALISTIC_LIMITS[1]
    assert angle > 1e-4   # the noise is really there


def test_ringing_follows_each_scenarios_impacts(case):
    record, sim = case
    quiet = SensorNoise(accel_white_mps2=0.0, gyro_white_rad_s=0.0, accel_bias_mps2=0.0,
                        gyro_bias_rad_s=0.0)
    _, accel = add_sensor_noise(sim, quiet, 3, registry.impact_times_s(record))
    error = np.linalg.norm(accel - sim.accel_body, axis=1)
    for t_impact in registry.impact_times_s(record):
        near = (sim.t >= t_impact) & (sim.t < t_impact + quiet.ringing_duration_s)
        assert error[near].max() > 0.5 * sim.gravity
    assert error[sim.t < record.release_time_s].max() <= 0.03   # only quantisation before
