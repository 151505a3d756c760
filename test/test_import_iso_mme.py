"""ISO-MME import: reader details, channel choice, errors, and the simulate -> ISO-MME ->
import -> reconstruct round trip against the direct path.

Tolerances: the fixtures write 12 significant digits (relative rounding <= 5e-13); a
rounding that size, even if it were systematic, moves 1080 deg of roll by < 1e-9 deg and a
6 s double integral of ~20 m/s^2 by < 1e-9 m, so 1e-6 deg and 1e-6 m leave ample room.
"""
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from fixtures_import import CODES, G, channel_text, dolly_channels, write_iso_mme, zip_directory
from rollover_kinematics.commands.main import main
from rollover_kinematics.commands.reconstruct import reconstruct_bag
from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.record import reconstruct
from rollover_kinematics.io.importer import (ImportDataError, ImportOptions, MmeOptions,
                                             import_imu, import_to_bag)
from rollover_kinematics.io.bag import read_imu
from rollover_kinematics.io.iso_mme import decode_text, parse_channel_text, read_iso_mme
from rollover_kinematics.io.iso_mme_imu import choose_channels, read_mme_imu
from rollover_kinematics.io.params import default_config_path
from rollover_kinematics.sim import DollyScenario, simulate_dolly

ATTITUDE_TOL_DEG = 1e-6
POSITION_TOL_M = 1e-6


@pytest.fixture(scope='module')
def mme_dir(sim, tmp_path_factory):
    return write_iso_mme(tmp_path_factory.mktemp('mme') / 'T0001', 'T0001', dolly_channels(sim))


def assert_same_kinematics(a, b):
    angle = np.degrees(quat.angle_between(a.kinematics.q_world_base, b.kinematics.q_world_base))
    assert angle.max() < ATTITUDE_TOL_DEG
    assert np.abs(a.kinematics.position_world - b.kinematics.position_world).max() \
        < POSITION_TOL_M


def test_round_trip_matches_direct_reconstruction(sim, params, direct, mme_dir):
    result = import_imu(mme_dir)
    assert result.format == 'iso-mme'
    assert result.channels == CODES
    assert result.skipped_rows == 0 and result.gaps == []
    np.testing.assert_array_equal(result.samples.stamps_ns, direct.kinematics.stamps_ns)
    np.testing.assert_allclose(result.samples.accel, sim.accel_body, rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(result.samples.gyro, sim.gyro_body, rtol=1e-11, atol=1e-12)
    assert_same_kinematics(reconstruct(result.samples, params), direct)


def test_rest_reads_plus_g_on_rep103_z(sim, mme_dir):
    """J211 z (down) reads -g cos 23 deg on the dolly; REP-103 z must read +g cos 23 deg."""
    imu = read_mme_imu(mme_dir)
    assert imu.accel[0, 2] == pytest.approx(-G * np.cos(np.radians(23.0)), rel=1e-9)
    assert import_imu(mme_dir).samples.accel[0, 2] == pytest.approx(
        G * np.cos(np.radians(23.0)), rel=1e-9)


def test_cli_import_then_reconstruct(direct, mme_dir, tmp_path, capsys):
    assert main(['import', str(mme_dir), '-o', str(tmp_path / 'imu')]) == 0
    captured = capsys.readouterr()
    assert str(tmp_path / 'imu') in captured.out and '10VEHCCG0000AVX0' in captured.err
    series = read_imu(tmp_path / 'imu', '/imu/data_raw')
    assert series.frame_id == 'base_link' and series.orientation is None
    result = reconstruct_bag(tmp_path / 'imu', tmp_path / 'out',
                             default_config_path('j2114_dolly.yaml'), '/imu/data_raw',
                             quiet=True)
    assert_same_kinematics(result, direct)
    assert main(['import', str(mme_dir), '-o', str(tmp_path / 'imu')]) == 2   # exists


def test_zip_and_mme_file_and_channel_file_paths(sim, mme_dir, tmp_path):
    reference = import_imu(mme_dir).samples
    archive = zip_directory(mme_dir, tmp_path / 'T0001.zip')
    for source in (archive, mme_dir / 'T0001.mme', mme_dir / 'Channel' / 'T0001.chn',
                   mme_dir / 'Channel' / 'T0001.003'):
        samples = import_imu(source).samples
        np.testing.assert_array_equal(samples.stamps_ns, reference.stamps_ns)
        np.testing.assert_array_equal(samples.accel, reference.accel)


def test_pre_trigger_time_of_first_sample_kept(sim, params, direct, tmp_path):
    source = write_iso_mme(tmp_path / 'T2', 'T2', dolly_channels(sim, first_time_s=-0.05))
    result = import_imu(source, ImportOptions(stamp_base_ns=1_000_000_000))
    assert result.first_time_s == pytest.approx(-0.05)
    assert result.samples.stamps_ns[0] == 1_000_000_000 - 50_000_000
    assert result.samples.stamps_ns[500] == 1_000_000_000   # T0
    assert_same_kinematics(reconstruct(result.samples, params), direct)
    first = import_imu(source, ImportOptions(t0='first', stamp_base_ns=0)).samples.stamps_ns
    assert first[0] == 0 and first[1] == 100_000


@pytest.mark.parametrize('encoding', ['latin-1', 'cp1252', 'utf-8'])
def test_encodings(sim, params, direct, tmp_path, encoding):
    comment = 'Prüfstand Süd, Fahrzeug 23° geneigt' + (' … “dolly”' if encoding != 'latin-1'
                                                         else ' ±0,5 µs')
    channels = dolly_channels(sim)
    for spec in channels.values():
        spec['name'] = spec['name'] + ' (Schwerpunkt, °)'
    source = write_iso_mme(tmp_path / 'T3', 'T3', channels, comment=comment, encoding=encoding)
    test = read_iso_mme(source)
    assert test.info.get('Comments') == comment
    assert test.channel(CODES['accel_x']).name.endswith('(Schwerpunkt, °)')
    assert_same_kinematics(reconstruct(import_imu(source).samples, params), direct)


def test_decode_text_rules():
    assert decode_text('µ°'.encode()) == ('µ°', 'utf-8')
    assert decode_text('µ° …'.encode('cp1252')) == ('µ° …', 'cp1252')
    assert decode_text(b'\x81\xb0') == ('\x81°', 'iso-8859-1')   # 0x81 undefined in cp1252
    assert decode_text('\ufeffa'.encode('utf-8'))[0] == 'a'


def test_units_m_s2_and_rad_s(sim, params, direct, tmp_path):
    channels = dolly_channels(sim, accel_unit='m/s**2', gyro_unit='rad/s')
    source = write_iso_mme(tmp_path / 'T4', 'T4', channels)
    result = import_imu(source)
    np.testing.assert_allclose(result.samples.accel, sim.accel_body, rtol=1e-11, atol=1e-11)
    assert_same_kinematics(reconstruct(result.samples, params), direct)


def test_rep103_axes_taken_as_they_are(sim, tmp_path):
    channels = dolly_channels(sim)
    source = write_iso_mme(tmp_path / 'T5', 'T5', channels)
    j211 = import_imu(source).samples
    rep = import_imu(source, ImportOptions(axes='rep103')).samples
    np.testing.assert_array_equal(rep.accel * [1, -1, -1], j211.accel)
    np.testing.assert_array_equal(rep.gyro * [1, -1, -1], j211.gyro)


def test_novalue_samples_dropped_and_counted(sim, tmp_path):
    channels = dolly_channels(sim)
    values = channels[CODES['gyro_y']]['values'].copy()
    values[[1000, 1001, 1002]] = np.nan
    channels[CODES['gyro_y']]['values'] = values
    source = write_iso_mme(tmp_path / 'T6', 'T6', channels)
    result = import_imu(source)
    assert result.skipped_rows == 3
    assert len(result.samples.stamps_ns) == len(sim.t) - 3
    assert len(result.gaps) == 1 and result.gaps[0].length_s == pytest.approx(4e-4)
    assert any('NOVALUE' in note for note in result.notes)
    bridged = import_imu(source, ImportOptions(resample_gaps=True))
    assert len(bridged.samples.stamps_ns) == len(sim.t) and bridged.gaps[0].bridged_samples == 3


def test_explicit_channel_mapping(sim, tmp_path):
    channels = dolly_channels(sim)
    renamed = {code.replace('CG', 'RS'): spec for code, spec in channels.items()}
    source = write_iso_mme(tmp_path / 'T7', 'T7', renamed)
    with pytest.raises(ImportDataError, match='no complete X/Y/Z set of vehicle CG AC'):
        import_imu(source)
    mapping = [f'{role}={code.replace("CG", "RS")}' for role, code in CODES.items()]
    result = import_imu(source, MmeOptions(mapping))
    assert result.channels['accel_x'] == '10VEHCRS0000ACX0'
    with pytest.raises(ImportDataError, match='unknown role'):
        MmeOptions(['accel_q=10VEHCRS0000ACX0'])
    with pytest.raises(ImportDataError, match="no channel '10VEHCXX0000ACX0'"):
        import_imu(source, MmeOptions({**dict(m.split('=') for m in mapping),
                                       'accel_x': '10VEHCXX0000ACX0'}))


def test_channel_choice_prefers_unfiltered_and_reports_ambiguity():
    codes = ['10VEHCCG0000ACXD', '10VEHCCG0000ACYD', '10VEHCCG0000ACZD',
             '10VEHCCG0000ACX0', '10VEHCCG0000ACY0', '10VEHCCG0000ACZ0',
             '10VEHC000000AVX0', '10VEHC000000AVY0', '10VEHC000000AVZ0',
             '11HEAD0000H3ACXA', '10VEHCCG0000ACX0'[:-1]]
    chosen = choose_channels(codes)
    assert chosen['accel_x'] == '10VEHCCG0000ACX0' and chosen['gyro_z'] == '10VEHC000000AVZ0'
    two_objects = codes + ['20VEHCCG0000ACX0', '20VEHCCG0000ACY0', '20VEHCCG0000ACZ0']
    with pytest.raises(ImportDataError, match='several AC channel sets fit'):
        choose_channels(two_objects)


def _rewrite(path, old, new):
    text = path.read_text(encoding='ascii')
    assert old in text
    path.write_text(text.replace(old, new, 1), encoding='ascii')


def test_unequal_length_or_start_at_one_rate_are_errors_naming_channels(sim, tmp_path):
    """Channels of one sampling interval must share length and start (those of different
    intervals are resampled: test_import_multi.py)."""
    short = dolly_channels(sim)
    short[CODES['gyro_z']]['values'] = short[CODES['gyro_z']]['values'][:-5]
    source = write_iso_mme(tmp_path / 'T8', 'T8', short)
    with pytest.raises(ImportDataError, match=r'unequal length.*10VEHCCG0000AVZ0'):
        import_imu(source)
    late = dolly_channels(sim)
    late[CODES['accel_y']]['first_time_s'] = 0.01
    source = write_iso_mme(tmp_path / 'T9', 'T9', late)
    with pytest.raises(ImportDataError, match=r'not aligned.*10VEHCCG0000ACY0 \(\S*T9\.002\) '
                                              r'at 0.01 s \(both sampled every 0.0001 s\)'):
        import_imu(source)


def test_header_errors_name_file_line_and_field(sim, tmp_path):
    source = write_iso_mme(tmp_path / 'T10', 'T10', dolly_channels(sim))
    _rewrite(source / 'Channel' / 'T10.004', 'Sampling interval           :0.0001',
             'Sampling interval           :1O-4')
    with pytest.raises(ImportDataError,
                       match=r"T10\.004 line 14: 'Sampling interval': not a number: '1O-4'"):
        import_imu(source)


def test_sample_count_and_bad_sample_errors(sim, tmp_path):
    text = channel_text('10VEHCCG0000ACX0', 'x', 'g', np.zeros(4), 1e-4, count=5)
    with pytest.raises(ImportDataError, match=r"f\.001 line 17: 'Number of samples'.*says 5.*4"):
        parse_channel_text(text, 'f.001')
    text = channel_text('10VEHCCG0000ACX0', 'x', 'g', np.zeros(4), 1e-4).replace(
        '\n0\n0\n0\n', '\n0\n0,x\n0\n')
    with pytest.raises(ImportDataError, match=r'f\.001 line 22: channel 10VEHCCG0000ACX0: not a '
                                              r"sample value: '0,x'"):
        parse_channel_text(text, 'f.001')
    text = channel_text('10VEHCCG0000ACX0', 'x', 'furlongs', np.zeros(4), 1e-4)
    channel = parse_channel_text(text, 'f.001')
    from rollover_kinematics.io.axes import accel_factor
    with pytest.raises(ImportDataError, match=r"f\.001 line 9: 'Unit'.*unknown acceleration "
                                              r"unit 'furlongs'"):
        accel_factor(channel.unit, channel.header.where('Unit'))


def test_missing_files_are_errors(sim, tmp_path):
    source = write_iso_mme(tmp_path / 'T11', 'T11', dolly_channels(sim))
    (source / 'Channel' / 'T11.005').unlink()
    with pytest.raises(ImportDataError, match=r'10VEHCCG0000AVY0 \(number 005\).*not found'):
        import_imu(source)
    (tmp_path / 'empty').mkdir()
    with pytest.raises(ImportDataError, match=r'no \.mme file'):
        import_imu(tmp_path / 'empty', ImportOptions(format='iso-mme'))
    with pytest.raises(ImportDataError, match='no such file'):
        import_imu(tmp_path / 'absent')


def test_without_chn_codes_come_from_channel_headers(sim, tmp_path):
    source = write_iso_mme(tmp_path / 'T12', 'T12', dolly_channels(sim), chn=False)
    assert import_imu(source).channels == CODES


def test_zeroed_accelerometers_are_imported_as_they_are_and_noted(sim, tmp_path):
    channels = dolly_channels(sim)
    for code in (CODES['accel_x'], CODES['accel_y'], CODES['accel_z']):
        channels[code]['values'] = channels[code]['values'] - channels[code]['values'][0]
    result = import_imu(write_iso_mme(tmp_path / 'T13', 'T13', channels))
    assert np.abs(result.samples.accel[0]).max() < 1e-9
    assert any('initial_orientation_mode fixed' in note for note in result.notes)


def test_zeroed_record_reconstructs_with_fixed_mode(sim, params, direct, tmp_path):
    """The offset step of fixed mode restores gravity that the lab removed."""
    channels = dolly_channels(sim)
    for code in (CODES['accel_x'], CODES['accel_y'], CODES['accel_z']):
        channels[code]['values'] = channels[code]['values'] - channels[code]['values'][0]
    result = import_imu(write_iso_mme(tmp_path / 'T14', 'T14', channels))
    assert_same_kinematics(reconstruct(result.samples, params), direct)


def test_import_to_bag_topic(mme_dir, tmp_path):
    import_to_bag(mme_dir, tmp_path / 'b', imu_topic='/imu/crash')
    assert len(read_imu(tmp_path / 'b', '/imu/crash').stamps_ns) == 30001


# --------------------------------------------------------------------------- pyisomme
PYISOMME_SCRIPT = r'''
import json, sys
import numpy as np
from pyisomme import Isomme
test = Isomme().read(sys.argv[1])
out = {}
for channel in test.channels:
    data = channel.data
    out[str(channel.code)] = {'unit': str(channel.info.get('Unit')),
                              't': data.index.to_numpy(dtype=float).tolist(),
                              'v': data.iloc[:, 0].to_numpy(dtype=float).tolist()}
json.dump(out, open(sys.argv[2], 'w'))
'''


def _pyisomme_python():
    """An interpreter with pyisomme: $ROLLOVER_PYISOMME_PYTHON, or this one if it has it.

    pyisomme 1.1.0 pins numpy ~= 1.26, so it usually lives in a venv of its own.
    """
    candidate = os.environ.get('ROLLOVER_PYISOMME_PYTHON')
    if candidate and (shutil.which(candidate) or os.path.exists(candidate)):
        return candidate
    try:
        import pyisomme  # noqa: F401
        return sys.executable
    except Exception:  # noqa: BLE001 - any failure to import it: not usable here, skip
        return None


@pytest.mark.parametrize('encoding', ['ascii', 'latin-1'])
def test_reader_agrees_with_pyisomme(sim, tmp_path, encoding):
    python = _pyisomme_python()
    if python is None:
        pytest.skip('pyisomme not available (set ROLLOVER_PYISOMME_PYTHON to a python with it)')
    short = simulate_dolly(DollyScenario(duration_s=0.2, rate_hz=10_000.0))
    channels = dolly_channels(short, first_time_s=-0.01)
    values = channels[CODES['accel_z']]['values'].copy()
    values[7] = np.nan
    channels[CODES['accel_z']]['values'] = values
    source = write_iso_mme(tmp_path / 'P1', 'P1', channels, encoding=encoding,
                           comment='Prüfung bei 23° (Süd)' if encoding != 'ascii' else 'test')
    out = tmp_path / 'pyisomme.json'
    subprocess.run([python, '-c', PYISOMME_SCRIPT, str(source), str(out)], check=True,
                   capture_output=True, timeout=300)
    theirs = json.loads(out.read_text())
    test = read_iso_mme(source)
    assert sorted(theirs) == sorted(test.codes)
    for code in test.codes:
        ours = test.channel(code)
        t = ours.first_time_s + np.arange(len(ours.values)) * ours.interval_s
        np.testing.assert_allclose(np.asarray(theirs[code]['t']), t, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(np.asarray(theirs[code]['v']), ours.values)
        assert theirs[code]['unit'] == ours.unit
