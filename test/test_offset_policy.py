"""Offset policy (accel_offset, gyro_offset), implausible offsets (warned on stderr, in
/rollover/data_quality and in the report), the note of a reconstruction without --params,
the plausibility errors and their --allow flags, and the one-line errors of the new
parameters."""
from __future__ import annotations

import math

import numpy as np
import pytest
from fixtures_import import dolly_csv_columns, write_csv

from rollover_kinematics.commands.main import main
from rollover_kinematics.commands.simulate import simulate_bag
from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.params import ReconstructionParams
from rollover_kinematics.core.pipeline import ImuSamples
from rollover_kinematics.core.record import reconstruct
from rollover_kinematics.io.diagnostics import OFFSETS_STATUS, PLAUSIBILITY_STATUS
from rollover_kinematics.io.mcap_writer import write_rosbag2_mcap
from rollover_kinematics.io.outputs import imu_topic
from rollover_kinematics.io.params import default_config_path
from rollover_kinematics.report import read_quality
from rollover_kinematics.sim import DollyScenario, simulate_dolly

G = 9.80665
DOLLY = default_config_path('j2114_dolly.yaml')
RATE = 10_000


def _static(gyro_bias=(0.02, -0.01, 0.005), reading=(0.0, 0.0, G), seconds=1.0):
    n = int(seconds * RATE) + 1
    stamps = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 100_000
    return ImuSamples(stamps, np.tile(gyro_bias, (n, 1)), np.tile(reading, (n, 1)))


def test_gyro_offset_none_takes_the_window_rate_as_motion():
    samples = _static()
    window = ReconstructionParams(bias_window_s=(0.0, 0.2))
    assert np.degrees(reconstruct(samples, window).kinematics.rpy).max() < 1e-9
    kept = reconstruct(samples, ReconstructionParams(bias_window_s=(0.0, 0.2), gyro_offset='none'))
    assert np.all(kept.offsets.gyro_bias == 0.0)
    np.testing.assert_allclose(kept.offsets.gyro_window_mean, [0.02, -0.01, 0.005])
    turn = math.degrees(quat.angle_between(kept.kinematics.q_world_base[-1],
                                           kept.kinematics.q_world_base[0]))
    assert turn == pytest.approx(math.degrees(np.linalg.norm([0.02, -0.01, 0.005])), rel=1e-6)
    assert kept.offsets.findings == ()          # nothing removed, nothing implausible
    flagged = reconstruct(samples, window).offsets.findings
    assert [f.channel for f in flagged] == ['gyro_x']       # 1.15 deg/s removed: warned


def test_accel_offset_none_takes_the_accelerometer_as_it_reads():
    reading = (0.3, G * math.sin(math.radians(23.0)), G * math.cos(math.radians(23.0)))
    samples = _static(gyro_bias=(0.0, 0.0, 0.0), reading=reading)
    fixed = dict(initial_orientation_rpy_deg=(23.0, 0.0, 0.0), bias_window_s=(0.0, 0.2))
    removed = reconstruct(samples, ReconstructionParams(**fixed))
    np.testing.assert_allclose(removed.offsets.accel_bias, [0.3, 0, 0], atol=1e-12)
    np.testing.assert_allclose(removed.kinematics.accel_world, 0.0, atol=1e-9)
    kept = reconstruct(samples, ReconstructionParams(**fixed, accel_offset='none'))
    assert np.all(kept.offsets.accel_bias == 0.0)
    np.testing.assert_allclose(kept.conditioned.accel, np.tile(reading, (len(samples[0]), 1)),
                               atol=1e-9)
    # the 0.3 m/s^2 stays in the inertial acceleration (in world x: about 0.3)
    assert kept.kinematics.accel_world[len(samples[0]) // 2, 0] == pytest.approx(0.3, abs=1e-6)
    # level mode: roll and pitch from the window mean under either policy
    level = reconstruct(samples, ReconstructionParams(initial_orientation_mode='level',
                                                      bias_window_s=(0.0, 0.2),
                                                      accel_offset='none'))
    roll, pitch, _ = np.degrees(level.kinematics.rpy[0])
    assert roll == pytest.approx(23.0, abs=1e-9) and pitch == pytest.approx(
        -math.degrees(math.asin(0.3 / np.linalg.norm(reading))), abs=1e-9)


def test_with_accel_offset_none_the_at_rest_check_still_sees_wrong_axes():
    """J211 data (z reads -1 g at rest) taken as REP-103: nothing is removed, but the start
    check compares the raw window mean with the stated attitude: 180 deg."""
    samples = _static(gyro_bias=(0.0, 0.0, 0.0), reading=(0.0, 0.0, -G))
    result = reconstruct(samples, ReconstructionParams(accel_offset='none'))
    start = result.rest_attitude[0]
    assert start.window == 'start' and start.angle_deg == pytest.approx(180.0) and start.warning


# --------------------------------------------------------------------------- the commands
@pytest.fixture(scope='module')
def j211_csv(tmp_path_factory):
    root = tmp_path_factory.mktemp('offsets')
    return write_csv(root / 'dolly.csv', dolly_csv_columns(simulate_dolly(
        DollyScenario(duration_s=1.2))))


def _warnings(err: str) -> list[str]:
    return [line for line in err.splitlines()
            if line.startswith('rollover-kinematics reconstruct: warning: ')]


@pytest.mark.slow
def test_j211_data_imported_with_axes_rep103_warn(j211_csv, tmp_path, capsys):
    """The lab's J211 record imported with --axes rep103: 1.84 g of 'offset' on z."""
    imu, out = tmp_path / 'imu', tmp_path / 'out'
    assert main(['import', str(j211_csv), '-o', str(imu), '--axes', 'rep103', '--quiet',
                 '--accel-columns', 'ax,ay,az', '--gyro-columns', 'wx,wy,wz']) == 0
    capsys.readouterr()
    assert main(['reconstruct', str(imu), '-o', str(out), '--params', str(DOLLY),
                 '--quiet']) == 0
    err = capsys.readouterr().err
    lines = _warnings(err)
    assert [line.split(': ')[3].split()[0] for line in lines] == ['accel_y', 'accel_z']
    z = lines[1]
    assert 'accel_z offset -18.05 m/s^2 (-1.84 g) (bias window 0 to 0.3 s) is beyond +-1 ' \
           'm/s^2' in z
    assert 'the axis reads gravity with the wrong sign (expected 9.027 m/s^2): wrong --axes' in z
    offsets = next(s for s in read_quality(out) if s.name == OFFSETS_STATUS)
    assert offsets.level == 'WARN' and 'accel_z offset -18.05 m/s^2' in offsets.message
    assert dict(offsets.values)['warning_1'] == z.split(': warning: ')[1].split(': ', 1)[1]
    assert main(['report', str(out), '-o', str(tmp_path / 'report')]) == 0
    html = (tmp_path / 'report' / 'index.html').read_text()
    warnings = html[html.index('<ul id="warnings">'):html.index('<h2>Summary')]
    assert 'WARN: rollover_kinematics: offsets: accel_y offset' in warnings
    assert 'accel_z offset -18.05 m/s^2' in warnings


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory):
    bag = tmp_path_factory.mktemp('sim') / 'sim'
    simulate_bag(bag, 10000.0, 1.2, 'none', 0)
    return bag


def test_the_dolly_without_its_parameter_file_warns_and_names_the_defaults(sim_bag, tmp_path,
                                                                          capsys):
    assert main(['reconstruct', str(sim_bag), '-o', str(tmp_path / 'out'), '--quiet']) == 0
    err = capsys.readouterr().err
    notes = [line for line in err.splitlines() if line.startswith('note: no --params')]
    assert notes == ['note: no --params: the defaults are used: a level start at rest '
                     '(initial_orientation_mode fixed, initial_orientation_rpy_deg [0, 0, 0] '
                     'deg, initial_velocity_world [0, 0, 0] m/s), bias_window_s [0, 0.1] s, '
                     'accel_offset window, gyro_offset window, accel_cfc 60, gyro_cfc 1000, '
                     'gravity 9.80665 m/s^2; a tilted or moving start (the J2114 dolly: '
                     'config/j2114_dolly.yaml) needs its parameter file']
    (line,) = _warnings(err)
    assert 'accel_y offset 3.832 m/s^2 (0.391 g)' in line                # the 23 deg tilt
    assert 'a wrong initial attitude (initial_orientation_rpy_deg), a missing parameter file ' \
           '(defaults used)' in line
    offsets = next(s for s in read_quality(tmp_path / 'out') if s.name == OFFSETS_STATUS)
    assert offsets.level == 'WARN' and offsets.message.startswith('accel_y offset 3.832')


def test_a_noise_free_simulation_with_its_parameters_reconstructs_without_a_warning(
        sim_bag, tmp_path, capsys):
    """The demo's case: no stuck-channel or offset warning, plausibility OK."""
    assert main(['reconstruct', str(sim_bag), '-o', str(tmp_path / 'out'), '--params',
                 str(DOLLY), '--quiet']) == 0
    err = capsys.readouterr().err
    assert 'warning' not in err.lower() and 'note: no --params' not in err
    statuses = {s.name: s for s in read_quality(tmp_path / 'out')}
    assert statuses[PLAUSIBILITY_STATUS].level == 'OK'
    assert statuses[OFFSETS_STATUS].level == 'OK'


def _bag_with(tmp_path, change):
    sim = simulate_dolly(DollyScenario(duration_s=1.2))
    rng = np.random.default_rng(0)
    gyro = sim.gyro_body + rng.normal(0.0, 0.002, sim.gyro_body.shape)
    accel = sim.accel_body + rng.normal(0.0, 0.05, sim.accel_body.shape)
    change(gyro, accel)
    stamps = 1_767_225_600_000_000_000 + np.round(sim.t * 1e9).astype(np.int64)
    bag = tmp_path / 'in'
    write_rosbag2_mcap(bag, [imu_topic('/imu/data_raw', ImuSamples(stamps, gyro, accel))])
    return bag


def _dead(gyro, accel):
    gyro[:, 1] = 0.0


def _spike(gyro, accel):
    accel[6000, 0] = 3000 * G


@pytest.mark.parametrize('change, flag, channel', [(_dead, '--allow-stuck', 'gyro_y'),
                                                   (_spike, '--allow-out-of-range', 'accel_x')])
def test_impossible_data_are_an_error_unless_allowed(tmp_path, capsys, change, flag, channel):
    bag, out = _bag_with(tmp_path, change), tmp_path / 'out'
    assert main(['reconstruct', str(bag), '-o', str(out), '--params', str(DOLLY)]) == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith(f'rollover-kinematics reconstruct: error: {bag} /imu/data_raw: '
                           f'{channel} ')
    assert f'give {flag} (parameter {flag[2:].replace("-", "_")}: true)' in last
    assert sorted(p.name for p in tmp_path.iterdir()) == ['in']          # nothing written
    assert main(['reconstruct', str(bag), '-o', str(out), '--params', str(DOLLY), flag,
                 '--quiet']) == 0
    (line,) = [w for w in _warnings(capsys.readouterr().err) if channel in w.split(': ')[3]]
    assert line.endswith(f'(an error, allowed by {flag[2:].replace("-", "_")}: true)')
    status = next(s for s in read_quality(out) if s.name == PLAUSIBILITY_STATUS)
    assert status.level == 'WARN' and status.message.startswith(channel)
    params = tmp_path / 'allow.yaml'                 # the parameter does the same
    params.write_text(DOLLY.read_text() + f'    {flag[2:].replace("-", "_")}: true\n')
    assert main(['reconstruct', str(bag), '-o', str(tmp_path / 'out2'), '--params',
                 str(params), '--quiet']) == 0


@pytest.mark.parametrize('line, expected', [
    ('accel_offset: maybe', "accel_offset must be one of window, none, got 'maybe'"),
    ('gyro_offset: windows', "gyro_offset must be one of window, none, got 'windows'"),
    ('accel_offset_warn_m_s2: 0.0', 'accel_offset_warn_m_s2 must be a positive number, got 0.0'),
    ('gyro_offset_warn_deg_s: -1.0', 'gyro_offset_warn_deg_s must be a positive number, got -1.0'),
    ('gyro_offset_warn_deg_s: fast', "parameter 'gyro_offset_warn_deg_s' must be a number"),
    ('allow_stuck: 1', "parameter 'allow_stuck' must be true or false, got 1"),
    ("allow_out_of_range: 'yes'", "parameter 'allow_out_of_range' must be true or false, got "
                                  "'yes'"),
])
def test_bad_new_parameters_are_one_line_naming_them(sim_bag, tmp_path, capsys, line, expected):
    params = tmp_path / 'bad.yaml'
    params.write_text(f'/**:\n  ros__parameters:\n    {line}\n')
    out = tmp_path / 'out'
    assert main(['reconstruct', str(sim_bag), '-o', str(out), '--params', str(params)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('rollover-kinematics reconstruct: error: ')
    assert str(params) in err[0] and expected in err[0], err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ['bad.yaml']
