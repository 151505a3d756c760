"""The real MicroStrain drop test (../shared/data/real/airbrakesv2_imu_drop_test.csv): CSV
import of the interleaved raw rows, the axis rule, and a reconstruction checked against
physics and against the unit's own orientation estimate. Skipped when shared/ is absent.

Findings the tests pin down:
- axes and sign: at rest (2.0-2.9 s) scaledAccel reads (0.17, 0.01, -0.99) g, |f| = 1.00 g:
  specific force in forward-right-down (J211) axes; imported (y, z negated) z reads +0.99 g;
- the estimator quaternion: the columns labelled estOrientQuaternionX, Y, Z, W hold
  (w, x, y, z) of the NED <- sensor(FRD) rotation (the logger's labels are shifted): so read,
  it reproduces the estimator's own gravity vector (estCompensatedAccel - estLinearAccel)
  to 0.03 m/s^2 (the 9.78 vs 9.81 gravity models) and, differentiated, its estAngularRate to
  0.003 rad/s; read with W as the scalar it misses gravity by more than 5 m/s^2;
- one gap of 17 ms at 2.835 s: `reconstruct` bridges it (core/quality.py, <= 50 ms), and
  `import --resample-gaps` writes the same bridged samples into the bag;
- the unit is hand-held, never still: its bias window (2.27-2.47 s) holds (3.59, 0.99, 1.17)
  deg/s of real rotation. Removed as offset (gyro_offset window) every later attitude turns
  by about 2 deg per second; taken as motion (gyro_offset none, config/microstrain_drop.yaml)
  the tilt stays within 0.8 deg of the unit's own estimate while held and 1.1 deg on
  average through the drop (window: 2.9 and 4.1 deg).
"""
import csv
import dataclasses

import numpy as np
import pytest

from conftest import SHARED
from rollover_kinematics.commands.main import main
from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.params import ReconstructionParams
from rollover_kinematics.core.record import reconstruct
from rollover_kinematics.io.importer import CsvOptions, ImportOptions, import_imu
from rollover_kinematics.io.bag import read_imu

DROP = SHARED / 'data' / 'real' / 'airbrakesv2_imu_drop_test.csv'
pytestmark = pytest.mark.skipif(not DROP.exists(), reason=f'{DROP} not present')
G = 9.80665
CSV = CsvOptions(time_column='timestamp', time_unit='ns',
                 accel_columns='scaledAccelX,scaledAccelY,scaledAccelZ', accel_unit='g',
                 gyro_columns='scaledGyroX,scaledGyroY,scaledGyroZ', gyro_unit='rad/s')
BASE = ImportOptions(stamp_base_ns=0)
# ~1 kHz: CFC 1000 would need 10 kHz; CFC 60 (accel) and 100 (rates) are the highest allowed
PARAMS = dict(initial_orientation_mode='level', accel_cfc=60.0, gyro_cfc=100.0)
Q_NED_FROM_ENU = np.array([0.0, 1.0, 1.0, 0.0]) / np.sqrt(2.0)   # 180 deg about (1, 1, 0)
Q_FRD_FROM_FLU = np.array([0.0, 1.0, 0.0, 0.0])                  # 180 deg about x


@pytest.fixture(scope='module')
def rows():
    with open(DROP, newline='') as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope='module')
def raw_origin_ns(rows):
    return next(int(r['timestamp']) for r in rows if r['scaledAccelX'])


@pytest.fixture(scope='module')
def estimate(rows, raw_origin_ns):
    """(t_s from the first raw row, q_enu_flu, q_ned_frd, gravity_frd, rate_frd, t_s)."""
    est = [r for r in rows if r['estOrientQuaternionW']]
    t = np.array([(int(r['timestamp']) - raw_origin_ns) * 1e-9 for r in est])
    q_ned_frd = np.array([[float(r[f'estOrientQuaternion{c}']) for c in 'XYZW'] for r in est])
    gravity = np.array([[float(r[f'estCompensatedAccel{c}']) - float(r[f'estLinearAccel{c}'])
                         for c in 'XYZ'] for r in est])
    rate = np.array([[float(r[f'estAngularRate{c}']) for c in 'XYZ'] for r in est])
    n = len(t)
    q_enu_flu = quat.multiply(quat.multiply(np.tile(Q_NED_FROM_ENU, (n, 1)), q_ned_frd),
                              np.tile(Q_FRD_FROM_FLU, (n, 1)))
    return t, q_enu_flu, q_ned_frd, gravity, rate


def test_import_counts_rows_gap_and_time_zero():
    result = import_imu(DROP, BASE, CSV)
    assert len(result.samples.stamps_ns) == 3706
    assert result.skipped_rows == 1852                     # the estimator rows
    assert result.samples.stamps_ns[0] == 0                # first raw row is T0 (epoch column)
    assert result.rate_hz == pytest.approx(1003, abs=2)
    assert result.resampling is None                 # one time axis, 5 % jitter: as recorded
    assert result.t0.startswith('the first kept sample, at 2024-09-19T22:39:')
    assert len(result.gaps) == 1
    assert result.gaps[0].start_s == pytest.approx(2.8346, abs=1e-3)
    assert result.gaps[0].length_s == pytest.approx(0.017, abs=1e-3)
    bridged = import_imu(DROP, ImportOptions(stamp_base_ns=0, resample_gaps=True), CSV)
    assert bridged.gaps[0].bridged_samples == 16 and len(bridged.samples.stamps_ns) == 3706 + 16


def test_axis_and_sign_rule_from_the_still_period(rows):
    result = import_imu(DROP, BASE, CSV)
    t = result.samples.stamps_ns * 1e-9
    still = (t >= 2.0) & (t <= 2.9)
    raw = [r for r in rows if r['scaledAccelX']]
    raw_z = np.array([float(r['scaledAccelZ']) for r in raw])[still]
    assert raw_z.mean() == pytest.approx(-0.99, abs=0.03)          # FRD: -1 g on z down at rest
    f = result.samples.accel[still] / G
    assert np.linalg.norm(f, axis=1).mean() == pytest.approx(1.0, abs=0.02)
    assert f[:, 2].mean() == pytest.approx(0.99, abs=0.03)          # REP-103/REP-145: +1 g up
    assert f[:, 0].mean() == pytest.approx(0.17, abs=0.03)          # pitched about 10 deg


def test_estimator_quaternion_convention(estimate):
    t, _, q_ned_frd, gravity, rate = estimate
    predicted = quat.rotate_inverse(q_ned_frd, np.array([0.0, 0.0, -G]))
    assert np.median(np.linalg.norm(predicted - gravity, axis=1)) < 0.05
    naive = q_ned_frd[:, [3, 0, 1, 2]]          # W column taken as the scalar
    for rotate in (quat.rotate, quat.rotate_inverse):
        assert np.median(np.linalg.norm(rotate(naive, np.array([0.0, 0.0, -G])) - gravity,
                                        axis=1)) > 5.0
    q = q_ned_frd * np.sign(np.sum(q_ned_frd * np.roll(q_ned_frd, 1, axis=0), axis=1))[:, None]
    body_rate = 2.0 * quat.multiply(quat.conjugate(q), np.gradient(q, t, axis=0))[:, 1:]
    window = (t > 2.0) & (t < 3.6)
    assert np.median(np.linalg.norm(body_rate[window] - rate[window], axis=1)) < 0.01


def _reconstruct(start_s, window_s, resample_gaps=True):
    imported = import_imu(DROP, ImportOptions(stamp_base_ns=0, start_s=start_s,
                                              resample_gaps=resample_gaps), CSV)
    return reconstruct(imported.samples, ReconstructionParams(bias_window_s=window_s, **PARAMS))


def _errors_against_estimate(result, estimate, window_s):
    """Tilt error (deg, yaw-free) and yaw-aligned full attitude error at the estimate rows."""
    t_est, q_est, *_ = estimate
    kin = result.kinematics
    t = kin.stamps_ns * 1e-9
    inside = (t_est >= t[0]) & (t_est <= t[-1])
    t_est, q_est = t_est[inside], q_est[inside]
    q_rec = kin.q_world_base[np.clip(np.searchsorted(t, t_est), 0, len(t) - 1)]
    up = np.array([0.0, 0.0, 1.0])
    cos_tilt = np.sum(quat.rotate_inverse(q_rec, up) * quat.rotate_inverse(q_est, up), axis=1)
    tilt = np.degrees(np.arccos(np.clip(cos_tilt, -1.0, 1.0)))
    centre = np.searchsorted(t_est, t[0] + 0.5 * (window_s[0] + window_s[1]))
    yaw = quat.to_rpy(q_rec[centre])[2] - quat.to_rpy(q_est[centre])[2]
    aligned = quat.multiply(np.tile(quat.from_rpy(0.0, 0.0, yaw), (len(q_est), 1)), q_est)
    full = np.degrees(quat.angle_between(q_rec, aligned))
    return t_est, tilt, full


def test_reconstruction_from_the_still_period(estimate):
    """Import from 2.27 s, bias window its first 0.2 s (the quietest 0.2 s of the hand-held
    'still' period; longer windows fail the core's motion check, and a window after the
    first sample fails the check that the attitude holds until then), level mode."""
    window = (0.0, 0.2)
    result = _reconstruct(2.27, window)
    t_est, tilt, full = _errors_against_estimate(result, estimate, window)
    still = (t_est >= 2.27) & (t_est < 2.9)
    drop = (t_est >= 3.07) & (t_est < 3.42)
    print(f'\nstill: tilt error max {tilt[still].max():.2f} deg, yaw-aligned '
          f'{full[still].max():.2f} deg; drop: tilt max {tilt[drop].max():.2f}, mean '
          f'{tilt[drop].mean():.2f} deg')
    assert tilt[still].max() < 4.0 and full[still].max() < 4.5
    assert tilt[drop].max() < 7.0 and full[drop].max() < 8.0
    # the gap: the core's own bridging gives the same kinematics as the import's
    unbridged = _reconstruct(2.27, window, resample_gaps=False)
    assert len(unbridged.quality.gaps) == 1
    stamps = result.kinematics.stamps_ns
    keep = np.isin(stamps, unbridged.kinematics.stamps_ns)
    np.testing.assert_allclose(unbridged.kinematics.position_world,
                               result.kinematics.position_world[keep], atol=1e-9)


def test_gyro_offset_none_on_the_drop_test_follows_the_units_own_estimate(estimate, capsys):
    """config/microstrain_drop.yaml (gyro_offset none) against the same with the window
    mean removed: the unit's estimate is the reference."""
    from rollover_kinematics.io.params import default_config_path, load_params

    params = load_params(default_config_path('microstrain_drop.yaml'))[0]
    assert params.gyro_offset == 'none' and params.bias_window_s == (0.0, 0.2)
    imported = import_imu(DROP, ImportOptions(stamp_base_ns=0, start_s=2.27,
                                              resample_gaps=True), CSV)
    figures = {}
    for policy in ('none', 'window'):
        result = reconstruct(imported.samples, dataclasses.replace(params, gyro_offset=policy))
        t_est, tilt, full = _errors_against_estimate(result, estimate, params.bias_window_s)
        still = (t_est >= 2.27) & (t_est < 2.9)
        drop = (t_est >= 3.07) & (t_est < 3.42)
        figures[policy] = (tilt[still].max(), full[still].max(), tilt[drop].mean(),
                           tilt[drop].max(), [f.channel for f in result.findings])
        print(f'\ngyro_offset {policy}: still tilt max {figures[policy][0]:.2f} deg, yaw-aligned '
              f'{figures[policy][1]:.2f} deg; drop tilt mean {figures[policy][2]:.2f}, max '
              f'{figures[policy][3]:.2f} deg; warnings {figures[policy][4]}')
    np.testing.assert_allclose(np.degrees(result.offsets.gyro_window_mean), [3.59, 0.99, 1.17],
                               atol=0.01)
    none, window = figures['none'], figures['window']
    assert none[0] < 1.0 and none[1] < 1.0 and none[2] < 1.5 and none[3] < 5.0
    assert window[0] > 2.5 and window[2] > 3.5                   # the offset removed: worse
    assert none[4] == [] and window[4] == ['gyro_x', 'gyro_z']   # 3.6 and 1.2 deg/s: warned


def test_drop_physics_and_attitude_through_the_drop(estimate):
    """Import from 2.9 s, bias window the first 0.15 s (just before release), level mode."""
    window = (0.0, 0.15)
    result = _reconstruct(2.9, window)
    kin = result.kinematics
    t = kin.stamps_ns * 1e-9
    f = np.linalg.norm(result.conditioned.accel, axis=1) / G
    before = (t >= 2.9) & (t < 3.05)
    assert f[before].mean() == pytest.approx(0.98, abs=0.03)
    # free fall: the specific force drops to ~0.1-0.2 g where the spin is slow (3.1-3.22 s);
    # later the sensor spins at 5-7 rad/s off the body's mass centre (w^2 r ~ 0.4 g)
    fall = (t >= 3.1) & (t < 3.22)
    assert f[fall].mean() < 0.25
    assert 0.3 < f[(t >= 3.1) & (t < 3.35)].mean() < 0.6
    impact = int(np.argmax(f))
    assert t[impact] == pytest.approx(3.42, abs=0.01) and f[impact] > 15.0
    height = -kin.position_world[impact, 2]
    print(f'\nfall height to impact {height:.3f} m, speed {-kin.velocity_world[impact - 5, 2]:.2f}'
          f' m/s; free fall |f| {f[fall].mean():.3f} g')
    assert 0.45 < height < 0.65
    assert np.abs(kin.position_world[before]).max() < 0.01
    t_est, tilt, full = _errors_against_estimate(result, estimate, window)
    held = (t_est >= 2.9) & (t_est < 3.07)
    drop = (t_est >= 3.07) & (t_est < 3.42)
    print(f'before release tilt error max {tilt[held].max():.2f} deg; drop max '
          f'{tilt[drop].max():.2f}, mean {tilt[drop].mean():.2f} deg')
    assert tilt[held].max() < 1.5 and full[held].max() < 1.5
    assert tilt[drop].mean() < 4.0 and tilt[drop].max() < 9.0


def test_cli_import_then_reconstruct(tmp_path, capsys):
    params = tmp_path / 'drop.yaml'
    params.write_text('/**:\n  ros__parameters:\n    initial_orientation_mode: level\n'
                      '    bias_window_s: [0.0, 0.15]\n    accel_cfc: 60.0\n'
                      '    gyro_cfc: 100.0\n    gyro_offset: none\n')
    assert main(['import', str(DROP), '-o', str(tmp_path / 'imu'), '--quiet', '--start', '2.9',
                 '--time-column', 'timestamp', '--time-unit', 'ns', '--accel-columns',
                 'scaledAccelX,scaledAccelY,scaledAccelZ', '--accel-unit', 'g',
                 '--gyro-columns', 'scaledGyroX,scaledGyroY,scaledGyroZ',
                 '--gyro-unit', 'rad/s']) == 0
    series = read_imu(tmp_path / 'imu')
    assert 2.9 <= (series.stamps_ns[0] - 1_767_225_600_000_000_000) * 1e-9 < 2.902
    capsys.readouterr()
    assert main(['reconstruct', str(tmp_path / 'imu'), '-o', str(tmp_path / 'out'),
                 '--params', str(params), '--quiet']) == 0
    assert 'warning' not in capsys.readouterr().err          # nothing implausible removed
