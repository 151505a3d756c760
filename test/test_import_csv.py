"""CSV import: round trip of the simulated rollover in J211 axes, layouts met in labs
(`;` with `,` decimals, units rows, ms time), skipped rows, and errors."""
import numpy as np
import pytest

from fixtures_import import G, dolly_csv_columns, write_csv
from rollover_kinematics.core.constants import DEFAULT_STAMP_BASE_NS
from rollover_kinematics.commands.main import main
from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.pipeline import ImuSamples
from rollover_kinematics.core.record import reconstruct
from rollover_kinematics.io.importer import (DEFAULT_STAMP_BASE_NS as IMPORT_BASE, ImportDataError,
                                          CsvOptions, Gap, ImportOptions, bridge_gaps,
                                          import_imu, parse_stamp_base)
from rollover_kinematics.io.axes import normalise_unit, rate_factor, accel_factor
from rollover_kinematics.io.bag import read_imu

COLUMNS = dict(accel_columns='ax,ay,az', gyro_columns='wx,wy,wz')
CSV = CsvOptions(**COLUMNS)


def assert_same(a, b):
    angle = np.degrees(quat.angle_between(a.kinematics.q_world_base, b.kinematics.q_world_base))
    assert angle.max() < 1e-6       # 12 significant digits written: see test_import_iso_mme
    assert np.abs(a.kinematics.position_world - b.kinematics.position_world).max() < 1e-6


def test_stamp_base_matches_simulate():
    assert IMPORT_BASE == DEFAULT_STAMP_BASE_NS
    assert parse_stamp_base('2026-01-01T00:00:00Z') == DEFAULT_STAMP_BASE_NS
    assert parse_stamp_base('1767225600') == DEFAULT_STAMP_BASE_NS
    assert parse_stamp_base('2026-01-01T01:00:00+01:00') == DEFAULT_STAMP_BASE_NS
    with pytest.raises(ImportDataError, match='stamp-base'):
        parse_stamp_base('yesterday')


def test_round_trip_j211_csv(sim, params, direct, tmp_path):
    path = write_csv(tmp_path / 'rec.csv', dolly_csv_columns(sim))
    result = import_imu(path, CSV)
    assert result.format == 'csv' and result.skipped_rows == 0
    assert result.channels['time'] == 'time [s]'
    np.testing.assert_array_equal(result.samples.stamps_ns, direct.kinematics.stamps_ns)
    assert_same(reconstruct(result.samples, params), direct)


def test_european_layout_units_row_and_ms(sim, params, direct, tmp_path):
    columns = dolly_csv_columns(sim, time_unit='ms')
    plain = {name.split(' [')[0]: values for name, values in columns.items()}
    path = write_csv(tmp_path / 'eu.csv', plain, delimiter=';', decimal=',',
                     units_row=['ms', 'g', 'g', 'g', 'deg/s', 'deg/s', 'deg/s'],
                     encoding='cp1252')
    result = import_imu(path, CSV)
    assert_same(reconstruct(result.samples, params), direct)
    # the same with everything given as options
    path = write_csv(tmp_path / 'eu2.csv', plain, delimiter=';', decimal=',')
    result = import_imu(path, CsvOptions(time_unit='ms', accel_unit='g', gyro_unit='deg/s',
                                         delimiter=';', decimal=',', **COLUMNS))
    assert_same(reconstruct(result.samples, params), direct)


def test_rows_lacking_columns_are_skipped_and_counted(sim, tmp_path):
    columns = dolly_csv_columns(sim)
    columns['ax [g]'] = columns['ax [g]'].copy()
    columns['ax [g]'][[10, 11, 500]] = np.nan
    columns['note'] = ['x'] * len(sim.t)
    path = write_csv(tmp_path / 'holes.csv', columns)
    result = import_imu(path, CSV)
    assert result.skipped_rows == 3
    assert len(result.samples.stamps_ns) == len(sim.t) - 3
    assert any('3 rows lack a chosen column' in note and 'lines 12, 13, 502' in note
               for note in result.notes)


def test_rep103_csv_and_negative_times(sim, tmp_path):
    columns = {'t (s)': sim.t - 0.1, 'fx (m/s^2)': sim.accel_body[:, 0],
               'fy (m/s^2)': sim.accel_body[:, 1], 'fz (m/s^2)': sim.accel_body[:, 2],
               'p (rad/s)': sim.gyro_body[:, 0], 'q (rad/s)': sim.gyro_body[:, 1],
               'r (rad/s)': sim.gyro_body[:, 2]}
    path = write_csv(tmp_path / 'rep.csv', columns, delimiter='\t')
    result = import_imu(path, ImportOptions(axes='rep103', stamp_base_ns=10**9),
                        CsvOptions(time_column='t', accel_columns='fx,fy,fz',
                                   gyro_columns='p,q,r'))
    assert result.samples.stamps_ns[0] == 900_000_000
    np.testing.assert_allclose(result.samples.accel, sim.accel_body, rtol=1e-11, atol=1e-11)
    assert result.samples.accel[0, 2] > 0.9 * G * np.cos(np.radians(23))


def test_cli_csv(sim, tmp_path, capsys):
    path = write_csv(tmp_path / 'rec.csv', dolly_csv_columns(sim))
    code = main(['import', str(path), '-o', str(tmp_path / 'bag'), '--accel-columns',
                 'ax,ay,az', '--gyro-columns', 'wx,wy,wz', '--stamp-base', '0'])
    assert code == 0
    series = read_imu(tmp_path / 'bag')
    assert series.stamps_ns[0] == 0 and series.stamps_ns[-1] == 3_000_000_000
    code = main(['import', str(path), '-o', str(tmp_path / 'bag2'), '--accel-columns', 'ax,ay'])
    assert code == 2
    assert "three column names" in capsys.readouterr().err


def test_csv_errors(sim, tmp_path):
    path = write_csv(tmp_path / 'rec.csv', dolly_csv_columns(sim))
    with pytest.raises(ImportDataError, match=r"rec\.csv line 1: no column 'az2'.*columns: "
                                              r"time \[s\], ax \[g\]"):
        import_imu(path, CsvOptions(accel_columns='ax,ay,az2', gyro_columns='wx,wy,wz'))
    with pytest.raises(ImportDataError, match='--accel-columns'):
        import_imu(path, CsvOptions(gyro_columns='wx,wy,wz'))
    bare = write_csv(tmp_path / 'bare.csv', {k.split(' [')[0]: v for k, v in
                                             dolly_csv_columns(sim).items()})
    with pytest.raises(ImportDataError, match=r'no unit for the time columns.*--time-unit'):
        import_imu(bare, CSV)
    with pytest.raises(ImportDataError, match=r"--gyro-unit: unknown angular rate unit 'rpm'"):
        CsvOptions(time_unit='s', accel_unit='g', gyro_unit='rpm', **COLUMNS)
    columns = dolly_csv_columns(sim)
    columns['time [s]'] = columns['time [s]'].copy()
    columns['time [s]'][100] = columns['time [s]'][99]
    dup = write_csv(tmp_path / 'dup.csv', columns)
    with pytest.raises(ImportDataError, match=r'dup\.csv: time does not increase at kept row '
                                              r'101'):
        import_imu(dup, CSV)


def test_long_gap_bridging_refused(sim, tmp_path):
    keep = np.ones(len(sim.t), bool)
    keep[1000:1800] = False                      # 80 ms
    columns = {k: np.asarray(v)[keep] for k, v in dolly_csv_columns(sim).items()}
    path = write_csv(tmp_path / 'gap.csv', columns)
    result = import_imu(path, CSV)
    assert len(result.gaps) == 1 and result.gaps[0].length_s == pytest.approx(0.0801)
    with pytest.raises(ImportDataError, match=r'gap of 80\.100 ms.*50 ms'):
        import_imu(path, ImportOptions(resample_gaps=True), CSV)
    bridged = import_imu(path, ImportOptions(resample_gaps=True, max_gap_s=0.1), CSV)
    np.testing.assert_array_equal(bridged.samples.stamps_ns,
                                  DEFAULT_STAMP_BASE_NS + np.round(sim.t * 1e9).astype(np.int64))


def test_bridge_gaps_is_linear_on_nominal_grid():
    stamps = np.array([0, 10, 20, 50, 60], dtype=np.int64)
    values = np.arange(5, dtype=float)[:, None] * np.ones(3)
    out, gaps = bridge_gaps(ImuSamples(stamps, values, 2 * values), 1.0)
    np.testing.assert_array_equal(out.stamps_ns, [0, 10, 20, 30, 40, 50, 60])
    np.testing.assert_allclose(out.gyro[:, 0], [0, 1, 2, 2 + 1 / 3, 2 + 2 / 3, 3, 4])
    (gap,) = gaps
    assert isinstance(gap, Gap) and gap.bridged_samples == 2
    assert (gap.start_s, gap.length_s) == pytest.approx((20e-9, 30e-9))


def test_unit_spellings():
    assert normalise_unit('m/s**2') == normalise_unit('m/s²') == normalise_unit('M/S^2') \
        == 'm/s^2'
    assert accel_factor('m/sec^2') == 1.0 and accel_factor('G') == G
    assert rate_factor('deg/sec') == rate_factor('°/s') == np.pi / 180
    assert rate_factor('rad/s') == 1.0
