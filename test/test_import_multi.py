"""Several sources and several rates (issue 8, parts 1 and 4): a two-file CSV record as an
enDAQ logger writes it (accelerometer in g at 20 kHz, gyro in deg/s at 3.2 kHz, each file
with its own jittering device time), simulated from the dolly's exact truth, imports onto
one grid and reconstructs like the same motion recorded at one rate; files sharing their
stamps are merged as they are; one jittering file, `--rate`, ISO-MME channels of
different sampling intervals; the summary (units, axes, T0, resampling) and the
description for the provenance record; the real enDAQ record in shared/.
"""
import gzip
import hashlib
import math

import numpy as np
import pytest

from conftest import SHARED
from fixtures_import import (CODES, G, J211, dolly_channels, endaq_instants_ns, write_iso_mme,
                             zip_directory)
from rollover_kinematics.commands.main import main
from rollover_kinematics.commands.reconstruct import reconstruct_bag
from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.constants import DEFAULT_STAMP_BASE_NS
from rollover_kinematics.core.record import reconstruct
from rollover_kinematics.core.quality import inspect_and_repair
from rollover_kinematics.io.bag import read_imu
from rollover_kinematics.io.importer import CsvOptions, ImportOptions, import_imu
from rollover_kinematics.io.params import default_config_path
from rollover_kinematics.sim import DollyScenario
from rollover_kinematics.sim.dolly import dolly_truth_at

SCENARIO = DollyScenario(duration_s=3.0)
DEVICE_T0_S = 0.25             # the logger's device time at the simulation's t = 0
ENDAQ = CsvOptions(time_column='t_s', time_unit='s', accel_columns='x_g,y_g,z_g',
                   accel_unit='g', gyro_columns='x_deg_s,y_deg_s,z_deg_s', gyro_unit='deg/s')
ENDAQ_ARGS = ['--time-column', 't_s', '--time-unit', 's', '--accel-columns', 'x_g,y_g,z_g',
              '--accel-unit', 'g', '--gyro-columns', 'x_deg_s,y_deg_s,z_deg_s',
              '--gyro-unit', 'deg/s']
AT_T0 = ImportOptions(t0=DEVICE_T0_S)


def write_logger_csv(path, instants_ns, columns, names):
    """A logger's CSV: device time in s printed to 1 us, values with 6 decimals."""
    stamps_us = np.round(np.asarray(instants_ns) / 1000).astype(np.int64) \
        + round(DEVICE_T0_S * 1e6)
    with open(path, 'w') as handle:
        handle.write(','.join(names) + '\n')
        for stamp, row in zip(stamps_us.tolist(), np.asarray(columns).tolist()):
            values = ','.join(f'{v:.6f}' for v in row)
            handle.write(f'{stamp // 1_000_000}.{stamp % 1_000_000:06d},{values}\n')
    return path


def accel_g(truth):
    return truth.accel_body * J211 / G


def gyro_deg_s(truth):
    return np.degrees(truth.gyro_body * J211)


@pytest.fixture(scope='module')
def record(tmp_path_factory):
    """acc.csv (20 kHz, enDAQ jitter: 1 us print, 25 ppm slow, 30/62 us steps), gyro.csv
    (3.2 kHz, its own clock 10 ppm fast, starting 0.3 ms later, jumps too) and one.csv (the
    same motion, all six channels at exactly 20 kHz), 3 s of the dolly rollover."""
    folder = tmp_path_factory.mktemp('endaq')
    accel_ns = endaq_instants_ns(20_000, 3.0, seed=3)
    gyro_ns = endaq_instants_ns(3_200, 3.0, seed=4, start_ns=300_000, clock_ppm=-10.0)
    accel_ns, gyro_ns = accel_ns[accel_ns <= 3e9], gyro_ns[gyro_ns <= 3e9]
    at_accel = dolly_truth_at(SCENARIO, accel_ns * 1e-9)
    at_gyro = dolly_truth_at(SCENARIO, gyro_ns * 1e-9)
    one_ns = np.arange(60_001) * 50_000.0
    at_one = dolly_truth_at(SCENARIO, one_ns * 1e-9)
    return {
        'acc': write_logger_csv(folder / 'acc.csv', accel_ns, accel_g(at_accel),
                                ['t_s', 'x_g', 'y_g', 'z_g']),
        'gyro': write_logger_csv(folder / 'gyro.csv', gyro_ns, gyro_deg_s(at_gyro),
                                 ['t_s', 'x_deg_s', 'y_deg_s', 'z_deg_s']),
        'one': write_logger_csv(folder / 'one.csv', one_ns,
                                np.hstack([accel_g(at_one), gyro_deg_s(at_one)]),
                                ['t_s', 'x_g', 'y_g', 'z_g', 'x_deg_s', 'y_deg_s', 'z_deg_s']),
        'folder': folder}


def errors_against_truth(result, base_ns=DEFAULT_STAMP_BASE_NS):
    """(largest attitude error deg, largest CG position error m) over the record."""
    kin = result.kinematics
    truth = dolly_truth_at(SCENARIO, (kin.stamps_ns - base_ns) * 1e-9)
    angle = np.degrees(quat.angle_between(kin.q_world_base, truth.q_world_base))
    position = kin.position_world - (truth.position_world - truth.position_world[0])
    return float(angle.max()), float(np.linalg.norm(position, axis=1).max())


def test_two_file_record_reconstructs_like_one_rate(record, params):
    """20 kHz accelerometer + 3.2 kHz gyro, each with its own jittering stamps, against the
    same motion at one rate: both within 1e-4 deg and 0.2 mm of the truth over 3 s
    (measured: two files 6.3e-6 deg, 0.043 mm; one rate 7.2e-7 deg, 0.003 mm)."""
    two = import_imu([record['acc'], record['gyro']], AT_T0, ENDAQ)
    one = import_imu(record['one'], AT_T0, ENDAQ)
    assert one.resampling is None and two.resampling.rate_hz == 20_000
    acc, gyro = two.resampling.inputs
    assert acc.max_jitter_us == 20.0 and not acc.uniform_enough and acc.resampled
    assert gyro.nominal_rate_hz == pytest.approx(3205.13, abs=0.01)
    assert gyro.method.startswith('interpolated (natural spline of degree 9) from 3205.13 Hz')
    assert two.first_time_s == pytest.approx(0.0003, abs=1e-6)   # the gyro starts later
    assert np.all(np.diff(two.samples.stamps_ns) == 50_000)
    two_deg, two_m = errors_against_truth(reconstruct(two.samples, params))
    one_deg, one_m = errors_against_truth(reconstruct(one.samples, params))
    print(f'\ntwo files: {two_deg:.3g} deg, {two_m * 1e3:.3g} mm; one rate: {one_deg:.3g} deg, '
          f'{one_m * 1e3:.3g} mm (largest over 3 s)')
    assert two_deg < 1e-4 and two_m < 2e-4 and one_deg < 1e-4 and one_m < 2e-4


def test_cli_two_files_then_reconstruct(record, tmp_path, capsys):
    out = tmp_path / 'imu'
    assert main(['import', str(record['acc']), str(record['gyro']), '-o', str(out), '--t0',
                 str(DEVICE_T0_S), *ENDAQ_ARGS]) == 0
    err = capsys.readouterr().err
    assert 'resampled onto one uniform grid (the channels come on 2 time axes (20000 Hz, ' \
           '3205.13 Hz)):' in err
    assert 'acc.csv (accel_x, accel_y, accel_z): 60001 samples, 0.000000 to 2.999991 s, ' \
           'nominal 20000 Hz (median step 50.000 us), largest jitter 20.000 us (40.0%): ' \
           'snapped onto the grid at the same rate' in err
    series = read_imu(out)
    assert np.all(np.diff(series.stamps_ns) == 50_000)
    result = reconstruct_bag(out, tmp_path / 'out', default_config_path('j2114_dolly.yaml'),
                             '/imu/data_raw', quiet=True)
    degrees, metres = errors_against_truth(result)
    assert degrees < 1e-4 and metres < 2e-4


def test_start_and_end_trim_every_source_from_t0(record):
    result = import_imu([record['acc'], record['gyro']],
                        ImportOptions(t0=DEVICE_T0_S, start_s=0.5, end_s=2.5), ENDAQ)
    d = result.description
    for k in (1, 2):
        assert 0.5 <= d[f'input.{k}.first_s'] < 0.5 + 320e-6
        assert 2.5 - 320e-6 < d[f'input.{k}.last_s'] <= 2.5
    assert result.first_time_s == pytest.approx(0.5, abs=320e-6)     # the gyro's first
    assert result.description['output.last_s'] == pytest.approx(2.5, abs=350e-6)
    assert (result.description['start_s'], result.description['end_s']) == (0.5, 2.5)


def test_summary_names_units_axes_and_t0_and_quiet_hides_it(record, tmp_path, capsys):
    args = ['import', str(record['acc']), str(record['gyro']), '--t0', str(DEVICE_T0_S),
            *ENDAQ_ARGS]
    assert main([*args, '-o', str(tmp_path / 'a')]) == 0
    err = capsys.readouterr().err.splitlines()
    for line in ("  accel_x: 'x_g', g (--accel-unit), file x -> +x",
                 "  accel_y: 'y_g', g (--accel-unit), file y -> -y",
                 "  gyro_z: 'z_deg_s', deg/s (--gyro-unit), file z -> -z",
                 "  time: 't_s', s (--time-unit)",
                 'axes: SAE J211 (x forward, y right, z down) -> REP-103 base_link: x -> +x, '
                 'y -> -y, z -> -z (--axes j211)',
                 "T0: 0.25 s of the time column 't_s' (--t0); its header stamp "
                 '2026-01-01T00:00:00Z (--stamp-base)',
                 'output: 59993 samples, t = 0.0003 to 2.9999 s from T0, 20000 Hz'):
        assert line in err, '\n'.join(err)
    assert err[0].endswith('acc.csv (csv): accel_x, accel_y, accel_z; 60001 rows kept, t = 0 '
                           'to 2.99999 s from T0, 20000 Hz (median step 50.000 us, largest '
                           'jitter 20.000 us = 40.0%)')
    assert main([*args, '-o', str(tmp_path / 'b'), '--quiet']) == 0
    assert capsys.readouterr().err == ''


def test_description_is_a_flat_provenance_record(record):
    result = import_imu([record['acc'], record['gyro']], AT_T0, ENDAQ)
    d = result.description
    assert all(isinstance(k, str) and isinstance(v, (str, int, float)) for k, v in d.items())
    for k, name in ((1, 'acc'), (2, 'gyro')):
        assert d[f'source.{k}.path'] == str(record[name])
        assert d[f'source.{k}.sha256'] == hashlib.sha256(record[name].read_bytes()).hexdigest()
    assert result.t0_stamp_ns == DEFAULT_STAMP_BASE_NS == d['t0_stamp_ns']
    assert d['t0'] == '0.25' and d['t0.record_time_ns'] == 250_000_000
    assert d['t0.from'] == result.t0 == "0.25 s of the time column 't_s' (--t0)"
    assert (d['channel.accel_y'], d['channel.accel_y.input'], d['channel.accel_y.unit'],
            d['channel.accel_y.unit_from'], d['channel.accel_y.axis']) == (
                'y_g', 1, 'g', '--accel-unit', 'y -> -y')
    assert (d['channel.gyro_x'], d['channel.gyro_x.input'], d['channel.gyro_x.unit']) == (
        'x_deg_s', 2, 'deg/s')
    assert d['input.1.time'] == 't_s' and d['input.2.time_unit'] == 's'
    assert d['input.1.max_jitter_us'] == 20.0 and d['input.2.nominal_rate_hz'] == \
        pytest.approx(3205.13, abs=0.01)
    assert d['input.1.resampled'] == 1 and d['input.2.method'].startswith('interpolated')
    assert d['axes'] == 'j211' and d['axes.mapping'] == 'x -> +x, y -> -y, z -> -z'
    assert d['resample.rate_hz'] == 20_000 and d['output.samples'] == 59_993
    assert d['resample.reason'] == 'the channels come on 2 time axes (20000 Hz, 3205.13 Hz)'
    assert d['resample.grid_first_s'] == pytest.approx(0.0003)
    assert result.sources == (str(record['acc']), str(record['gyro']))


def test_files_sharing_their_stamps_are_merged_as_recorded(record, tmp_path):
    table = np.loadtxt(record['one'], delimiter=',', skiprows=1, dtype=str)
    for name, columns in (('a.csv', 't_s,x_g,y_g,z_g'), ('w.csv', 't_s,x_deg_s,y_deg_s,z_deg_s')):
        keep = [0, 1, 2, 3] if name == 'a.csv' else [0, 4, 5, 6]
        (tmp_path / name).write_text(columns + '\n' + '\n'.join(','.join(row[keep])
                                                               for row in table) + '\n')
    merged = import_imu([tmp_path / 'a.csv', tmp_path / 'w.csv'], AT_T0, ENDAQ)
    one = import_imu(record['one'], AT_T0, ENDAQ)
    assert merged.resampling is None
    assert any('have the very same stamps: merged as they are' in note for note in merged.notes)
    np.testing.assert_array_equal(merged.samples.stamps_ns, one.samples.stamps_ns)
    np.testing.assert_array_equal(merged.samples.accel, one.samples.accel)
    np.testing.assert_array_equal(merged.samples.gyro, one.samples.gyro)


def test_one_file_jittering_beyond_reconstructs_limit_is_snapped_onto_its_grid(tmp_path,
                                                                              params):
    """One file, all six channels, enDAQ stamps (30 us steps at 50 us: 40 % off, more than
    the 25 % `reconstruct` accepts): resampled at its own rate; without the resampling the
    core refuses the stamps with the message naming --rate."""
    instants = endaq_instants_ns(20_000, 3.0, seed=9)
    instants = instants[instants <= 3e9]
    truth = dolly_truth_at(SCENARIO, instants * 1e-9)
    path = write_logger_csv(tmp_path / 'imu.csv', instants,
                            np.hstack([accel_g(truth), gyro_deg_s(truth)]),
                            ['t_s', 'x_g', 'y_g', 'z_g', 'x_deg_s', 'y_deg_s', 'z_deg_s'])
    result = import_imu(path, AT_T0, ENDAQ)
    assert result.resampling.rate_hz == 20_000
    assert result.resampling.inputs[0].method.startswith('snapped onto the grid at the same rate')
    assert 'more than reconstruct accepts (25%)' in result.description['resample.reason']
    degrees, metres = errors_against_truth(reconstruct(result.samples, params))
    assert degrees < 1e-4 and metres < 2e-4
    stamps = DEFAULT_STAMP_BASE_NS + np.round(instants / 1000).astype(np.int64) * 1000
    with pytest.raises(Exception, match=r'non-uniform sample rate.*--rate HZ'):
        inspect_and_repair(stamps, np.zeros((stamps.size, 6)))


def test_rate_option_downsamples_with_the_anti_alias_filter(record, params):
    result = import_imu(record['one'], ImportOptions(t0=DEVICE_T0_S, rate_hz=10_000.0), ENDAQ)
    (only,) = result.resampling.inputs
    assert result.rate_hz == pytest.approx(10_000) and 'anti-alias low-pass FIR' in only.method
    assert result.description['resample.reason'] == '--rate 10000'
    degrees, metres = errors_against_truth(reconstruct(result.samples, params))
    assert degrees < 1e-3 and metres < 1e-3


def test_iso_mme_channels_of_different_sampling_intervals(sim, params, direct, tmp_path):
    """The rate channels at half the accelerometers' rate (every other sample of the 10 kHz
    simulation): the accelerometers are taken as they are, the rates interpolated."""
    channels = dolly_channels(sim)
    for role in ('gyro_x', 'gyro_y', 'gyro_z'):
        spec = channels[CODES[role]]
        spec.update(values=spec['values'][::2], interval_s=2e-4)
    result = import_imu(write_iso_mme(tmp_path / 'T20', 'T20', channels))
    accel, gyro = result.resampling.inputs
    assert accel.method.startswith('on the grid') and not accel.resampled
    assert gyro.nominal_rate_hz == pytest.approx(5000) and gyro.resampled
    assert '10VEHCCG0000AVX0, 10VEHCCG0000AVY0, 10VEHCCG0000AVZ0]' in gyro.name
    np.testing.assert_array_equal(result.samples.stamps_ns, direct.kinematics.stamps_ns)
    np.testing.assert_allclose(result.samples.accel, sim.accel_body, rtol=1e-11, atol=1e-11)
    rebuilt = reconstruct(result.samples, params).kinematics
    angle = np.degrees(quat.angle_between(rebuilt.q_world_base, direct.kinematics.q_world_base))
    assert angle.max() < 1e-4
    assert np.abs(rebuilt.position_world - direct.kinematics.position_world).max() < 1e-4
    assert result.description['channel.gyro_y.unit'] == 'deg/s'
    assert "T20.005 line 9: 'Unit'" in result.description['channel.gyro_y.unit_from']


def test_gzip_csv_reads_as_its_text(record, tmp_path):
    packed = tmp_path / 'gyro.csv.gz'
    packed.write_bytes(gzip.compress(record['gyro'].read_bytes()))
    plain = import_imu([record['acc'], record['gyro']], AT_T0, ENDAQ)
    zipped = import_imu([record['acc'], packed], AT_T0, ENDAQ)
    np.testing.assert_array_equal(plain.samples.gyro, zipped.samples.gyro)


# --------------------------------------------------------------------------- real records
IMPACK = SHARED / 'data' / 'real' / 'impack_4mps_sphere_2'


@pytest.mark.slow
@pytest.mark.skipif(not IMPACK.is_dir(), reason=f'{IMPACK} not present')
def test_real_endaq_record_imports(tmp_path, capsys):
    """The enDAQ S4 water-entry record: the 100 g accelerometer (20 kHz, 30/62 us steps) and
    the gyro (3.2 kHz, 47 gaps of 2 missing samples) onto one 20 kHz grid; or the 40 g DC
    accelerometer (2 kHz) and the gyro, downsampled onto its grid; the three files with
    unqualified column names are ambiguous, and a file left unused is an error."""
    fast, dc, gyro = (IMPACK / name for name in
                      ('accel_100g_pr.csv.gz', 'accel_40g_dc.csv.gz', 'gyro.csv.gz'))
    out = tmp_path / 'impack'
    assert main(['import', str(fast), str(gyro), '-o', str(out), *ENDAQ_ARGS]) == 0
    err = capsys.readouterr().err
    print('\n' + err)
    assert 'grid: 198603 samples at 20000 Hz over the common time of the inputs, 9.930114 s, ' \
           '0.377777 to 10.307877 s from T0' in err
    assert 'largest jitter 20.000 us (40.0%): snapped onto the grid at the same rate' in err
    assert '47 gaps bridged linearly (longest 0.916 ms): interpolated (natural spline of ' \
           'degree 9) from 3215.43 Hz' in err
    series = read_imu(out)
    repaired = inspect_and_repair(series.stamps_ns, np.hstack([series.angular_velocity,
                                                               series.linear_acceleration]))
    assert repaired.report.max_jitter == 0.0 and not repaired.report.gaps
    # the DC accelerometer instead, at its 2 kHz: the gyro is low-passed before downsampling
    result = import_imu([dc, gyro], ENDAQ)
    assert result.rate_hz == pytest.approx(2008.03, abs=0.01)
    assert 'anti-alias low-pass FIR' in result.resampling.inputs[1].method
    # at rest (0.5 to 1 s from T0), x up: the DC one reads +1 g on x (J211 x is kept), the
    # 100 g one the same plus its zero offset of (0.56, -0.48, -0.19) g (y, z negated)
    t_dc = (result.samples.stamps_ns - DEFAULT_STAMP_BASE_NS) * 1e-9
    t_fast = (series.stamps_ns - DEFAULT_STAMP_BASE_NS) * 1e-9
    dc_g = result.samples.accel[(t_dc > 0.5) & (t_dc < 1.0)].mean(axis=0) / G
    fast_g = series.linear_acceleration[(t_fast > 0.5) & (t_fast < 1.0)].mean(axis=0) / G
    np.testing.assert_allclose(dc_g, [1.0, -0.002, -0.017], atol=0.005)
    np.testing.assert_allclose(fast_g - dc_g, [0.566, 0.476, 0.194], atol=0.01)
    assert main(['import', str(fast), str(dc), str(gyro), '-o', str(tmp_path / 'x'),
                 *ENDAQ_ARGS]) == 2
    assert f"column 'x_g' (--accel-columns, accel_x) is in several sources: {fast}, {dc}; " \
           f'name its file: --accel-columns FILE=X,Y,Z' in capsys.readouterr().err
    qualified = [*ENDAQ_ARGS]
    qualified[qualified.index('x_g,y_g,z_g')] = 'accel_100g_pr.csv.gz=x_g,y_g,z_g'
    assert main(['import', str(fast), str(dc), str(gyro), '-o', str(tmp_path / 'x'),
                 *qualified]) == 2
    assert f'{dc}: holds none of the chosen columns (accel_x from {fast}' \
           in capsys.readouterr().err
    assert not (tmp_path / 'x').exists()


def test_sha256_of_a_zip_source_is_the_archive(sim, tmp_path):
    directory = write_iso_mme(tmp_path / 'T21', 'T21', dolly_channels(sim))
    archive = zip_directory(directory, tmp_path / 'T21.zip')
    result = import_imu(archive)
    assert result.description['sources'] == 1
    assert result.description['source.1.sha256'] == hashlib.sha256(
        archive.read_bytes()).hexdigest()
    files = import_imu(directory).description
    assert files['sources'] == 8                      # .mme, .chn, six channel files
    assert files['source.2.path'].endswith('T21.chn')
    assert math.isclose(files['output.rate_hz'], 10_000)
