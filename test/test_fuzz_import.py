"""Fuzzed import: damaged ISO-MME and CSV files give ImportDataError, never a traceback."""
import pytest
from fixtures_import import dolly_channels, dolly_csv_columns, write_csv, write_iso_mme
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rollover_kinematics.io.importer import (CsvOptions, ImportDataError, ImportOptions,
                                             ImportResult, import_imu)
from rollover_kinematics.sim import DollyScenario, simulate_dolly

FUZZ = settings(max_examples=120, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope='module')
def small_sim():
    return simulate_dolly(DollyScenario(rate_hz=1000.0, duration_s=0.3))


def mutate(data, text: bytes) -> bytes:
    blob = bytearray(text)
    for _ in range(data.draw(st.integers(1, 6))):
        kind = data.draw(st.sampled_from(['replace', 'delete', 'insert']))
        position = data.draw(st.integers(0, max(len(blob) - 1, 0)))
        byte = data.draw(st.sampled_from(list(b'0123456789.-+eE,;:\n \tNOVALUE\xe9\xff')))
        if kind == 'replace' and blob:
            blob[position] = byte
        elif kind == 'delete' and blob:
            del blob[position]
        else:
            blob.insert(position, byte)
    cut = data.draw(st.one_of(st.none(), st.integers(0, len(blob))))
    return bytes(blob[:cut])


def import_or_error(path, *records):
    try:
        return import_imu(path, *records)
    except ImportDataError as error:
        assert str(error)
        return error


@FUZZ
@given(data=st.data())
def test_mutated_iso_mme_channel_or_header(tmp_path_factory, small_sim, data):
    directory = write_iso_mme(tmp_path_factory.mktemp('mme') / 'T1', 'T1',
                              dolly_channels(small_sim))
    files = sorted(p for p in directory.rglob('*') if p.is_file())
    target = data.draw(st.sampled_from(files))
    target.write_bytes(mutate(data, target.read_bytes()))
    result = import_or_error(directory)
    assert isinstance(result, (ImportResult, ImportDataError))


@FUZZ
@given(data=st.data())
def test_mutated_csv(tmp_path_factory, small_sim, data):
    path = write_csv(tmp_path_factory.mktemp('csv') / 'imu.csv', dolly_csv_columns(small_sim))
    path.write_bytes(mutate(data, path.read_bytes()))
    header = path.read_bytes().split(b'\n', 1)[0].decode('utf-8', 'replace')
    columns = header.split(',')
    try:
        options = CsvOptions(time_column=columns[0], accel_columns=columns[1:4],
                             gyro_columns=columns[4:7]) if len(columns) >= 7 else CsvOptions()
    except ImportDataError as error:    # a header mutated into an empty column name
        assert str(error)
        return
    result = import_or_error(path, ImportOptions(format='csv'), options)
    assert isinstance(result, (ImportResult, ImportDataError))


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(blob=st.binary(max_size=3000))
def test_random_bytes_as_csv_and_mme(tmp_path_factory, blob):
    folder = tmp_path_factory.mktemp('random')
    for name, fmt in (('x.csv', 'csv'), ('x.mme', 'iso-mme')):
        path = folder / name
        path.write_bytes(blob)
        assert isinstance(import_or_error(path, ImportOptions(format=fmt)), ImportDataError)
