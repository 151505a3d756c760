"""The provenance record (io/provenance.py): the parameters round trip through a parameter
file, the writer's Metadata API, appending a record to a finished bag (what `run` does),
third-party readers of such bags, and the records `import` and `reconstruct` write."""
from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from fixtures_import import dolly_csv_columns, write_csv
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from rollover_kinematics.commands.main import main
from rollover_kinematics.commands.simulate import simulate_bag
from rollover_kinematics.core.params import PARAM_NAMES, ReconstructionParams
from rollover_kinematics.errors import BagWriteError
from rollover_kinematics.io import cdr
from rollover_kinematics.io.mcap_metadata import append_metadata, read_metadata
from rollover_kinematics.io.mcap_writer import Rosbag2McapWriter, TopicArrays, write_rosbag2_mcap
from rollover_kinematics.io.params import default_config_path, load_params
from rollover_kinematics.io.provenance import METADATA_NAME, params_of, params_yaml, read_provenance

DOLLY = default_config_path('j2114_dolly.yaml')
T0_NS = 1_767_225_600_000_000_000          # 2026-01-01T00:00:00Z, the default --stamp-base

ODD = ReconstructionParams(
    gravity=9.81, initial_orientation_mode='level', initial_orientation_rpy_deg=(23.0, -1e-5, 0.5),
    initial_velocity_world=(0.0, -13.408, 0.0), bias_window_s=(0.05, 0.3), accel_cfc=180.0,
    gyro_cfc=600.0, integrator='exp', max_gap_s=0.0, imu_position_base=(0.1, 0.0, -0.2),
    point_names=('head', 'no'), point_positions_base=(1.0, 0.3, 0.5, 0.0, 0.0, 0.0),
    validation_accel_topic="/imu/it's", validation_accel_position_base=(1.2, 0.0, -0.1),
    end_condition='rest', end_window_s=(4.0, 5.5), final_position_world=(0.5, -9.0, 0.0),
    rest_attitude_warn_deg=2.5, accel_offset='none', gyro_offset='none',
    accel_offset_warn_m_s2=0.3, gyro_offset_warn_deg_s=2.0, allow_stuck=True,
    allow_out_of_range=True)


@pytest.mark.parametrize('params', [ReconstructionParams(), ODD,
                                    load_params(DOLLY)[0]], ids=['defaults', 'odd', 'dolly'])
def test_parameters_round_trip_through_a_parameter_file(params, tmp_path):
    """Every key in the text (empty lists as comments: ROS 2 reads [] as not set), read back
    by load_params (rcl's typing: quoted strings, floats with a point, true/false) equal."""
    text = params_yaml(params, ['a header line'])
    for name in PARAM_NAMES:
        assert f'    {name}: ' in text or f'    # {name}: []' in text, name
    path = tmp_path / 'p.yaml'
    path.write_text(text)
    assert load_params(path) == (params, {})
    assert params_of({'parameters': text, 'parameters_format': 'ros2_params'}) == params
    assert params_of({'parameters': 'x: 1', 'parameters_format': 'import_options'}) is None
    assert params_of(None) is None


def _topics(n=2000):
    stamps = T0_NS + np.arange(n, dtype=np.int64) * 1_000_000
    samples = cdr.encode_imu(stamps, 'base_link', angular_velocity=np.zeros((n, 3)),
                             linear_acceleration=np.tile([0.0, 0.0, 9.8], (n, 1)))
    vector = cdr.encode_vector3_stamped(stamps, 'world', vector=np.ones((n, 3)))
    return [TopicArrays('/imu/data_raw', cdr.IMU, stamps, samples),
            TopicArrays('/rollover/euler', cdr.VECTOR3_STAMPED, stamps, vector)]


def _read_all(bag: Path) -> dict:
    """Messages by topic through rosbags, and through the mcap library with mcap_ros2's
    decoder (independent readers of the file)."""
    mcap_ros2 = pytest.importorskip('mcap_ros2.decoder')
    out: dict = {}
    with AnyReader([bag]) as reader:
        for connection, stamp, raw in reader.messages():
            out.setdefault(('rosbags', connection.topic), []).append((stamp, bytes(raw)))
    with next(bag.glob('*.mcap')).open('rb') as file:
        reader = make_reader(file, decoder_factories=[mcap_ros2.DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(('mcap', channel.topic), []).append((message.log_time,
                                                                bytes(message.data)))
            assert decoded.header.stamp.sec > 0
    return out


def _metadata_index(bag: Path) -> list[str]:
    with next(bag.glob('*.mcap')).open('rb') as file:
        return [index.name for index in make_reader(file).get_summary().metadata_indexes]


def test_writer_metadata_api_and_readers(tmp_path):
    bag = tmp_path / 'bag'
    record = {'parameters': params_yaml(ReconstructionParams()), 'note': 'é ü \n two lines'}
    write_rosbag2_mcap(bag, _topics(), metadata={METADATA_NAME: record, 'other': {}})
    assert _metadata_index(bag) == [METADATA_NAME, 'other', 'rosbag2']
    assert read_metadata(bag)[METADATA_NAME] == record
    assert read_provenance(bag) == record
    assert read_provenance(bag / 'bag.mcap') == record
    messages = _read_all(bag)
    assert [len(v) for v in messages.values()] == [2000] * 4
    with Rosbag2McapWriter(tmp_path / 'b2') as writer:
        for name, values in (('rosbag2', {}), ('', {}), ('x', {'k': 1})):  # reserved, empty,
            # not strings
            with pytest.raises(BagWriteError, match='Metadata record'):
                writer.add_metadata(name, values)
        writer.add_metadata('x', {})
        with pytest.raises(BagWriteError, match='taken'):
            writer.add_metadata('x', {})


def test_append_a_record_to_a_finished_bag(tmp_path):
    """What run does with the recorder's bag: the messages, the other records and
    metadata.yaml stay; the metadata index lists the new record; third-party readers and
    the package's own reader (chunk and summary CRCs) still read the bag."""
    from rollover_kinematics.io.bag import read_topic_raw

    bag = tmp_path / 'rec'
    write_rosbag2_mcap(bag, _topics(), chunk_size=16 * 1024, metadata={'first': {'a': 'b'}})
    before = _read_all(bag)
    info = (bag / 'metadata.yaml').read_text()
    assert append_metadata(bag, METADATA_NAME, {'k': 'v'}) == bag
    assert sorted(p.name for p in tmp_path.iterdir()) == ['rec']
    assert sorted(p.name for p in bag.iterdir()) == ['metadata.yaml', 'rec.mcap']
    assert _metadata_index(bag) == ['first', METADATA_NAME, 'rosbag2']
    assert read_metadata(bag)['first'] == {'a': 'b'}
    assert read_provenance(bag) == {'k': 'v'}
    assert _read_all(bag) == before
    assert (bag / 'metadata.yaml').read_text() == info
    stamps, payloads, _ = read_topic_raw(bag, '/imu/data_raw')
    assert len(payloads) == 2000 and stamps[0] == T0_NS


def test_append_keeps_the_recorders_custom_data(tmp_path):
    """metadata.yaml's custom_data (the recorder's log_time) survives the record run adds
    (it was dropped: run's bags said nothing of their log time)."""
    bag = tmp_path / 'rec'
    stamps = T0_NS + np.arange(10, dtype=np.int64)
    with Rosbag2McapWriter(bag) as writer:
        writer.add_topic('/rollover/euler', cdr.VECTOR3_STAMPED)
        writer.custom_data['log_time'] = 'header'
        writer.write_batch('/rollover/euler', stamps,
                           cdr.encode_vector3_stamped(stamps, 'world', vector=np.ones((10, 3))))
    info = (bag / 'metadata.yaml').read_text()
    assert 'log_time: header' in info
    append_metadata(bag, METADATA_NAME, {'k': 'v'})
    assert (bag / 'metadata.yaml').read_text() == info


def test_append_refuses_a_record_that_is_there_and_leaves_the_bag_as_it_was(tmp_path,
                                                                           monkeypatch):
    bag = tmp_path / 'rec'
    write_rosbag2_mcap(bag, _topics(), metadata={METADATA_NAME: {'k': 'v'}})
    data = (bag / 'rec.mcap').read_bytes()
    with pytest.raises(BagWriteError, match="holds a Metadata record 'rollover_kinematics'"):
        append_metadata(bag, METADATA_NAME, {'k': 'w'})
    assert (bag / 'rec.mcap').read_bytes() == data

    def fail(self):
        raise OSError(28, 'No space left on device')
    monkeypatch.setattr(Rosbag2McapWriter, 'close', fail)
    with pytest.raises(OSError, match='No space'):
        append_metadata(bag, 'more', {})
    assert (bag / 'rec.mcap').read_bytes() == data
    assert sorted(p.name for p in tmp_path.iterdir()) == ['rec']
    with pytest.raises(BagWriteError, match='not a finished MCAP'):
        (tmp_path / 'cut').mkdir()
        (tmp_path / 'cut' / 'metadata.yaml').write_text((bag / 'metadata.yaml').read_text()
                                                        .replace('rec.mcap', 'cut.mcap'))
        (tmp_path / 'cut' / 'cut.mcap').write_bytes(data[:-100])
        append_metadata(tmp_path / 'cut', 'x', {})


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope='module')
def imported(tmp_path_factory):
    """A dolly test as a lab's CSV (J211, g, deg/s; 0.2 s before T0), imported."""
    from rollover_kinematics.sim import DollyScenario, simulate_dolly

    root = tmp_path_factory.mktemp('prov')
    sim = simulate_dolly(DollyScenario(duration_s=1.5))
    columns = dolly_csv_columns(sim)
    columns['time [s]'] = columns['time [s]'] - 0.2
    csv = write_csv(root / 'dolly.csv', columns)
    argv = ['import', str(csv), '-o', str(root / 'imu'), '--accel-columns', 'ax,ay,az',
            '--gyro-columns', 'wx,wy,wz', '--quiet']
    assert main(argv) == 0
    return root, csv, argv


def test_import_writes_its_record(imported):
    root, csv, argv = imported
    record = read_provenance(root / 'imu')
    assert set(record) == {'format', 'version', 'written_by', 'command', 'parameters',
                           'parameters_format', 'source', 'import', 't0_stamp_ns', 't0_stamp'}
    assert record['written_by'] == 'import' and record['parameters_format'] == 'import_options'
    assert json.loads(record['command']) == ['rollover-kinematics', *argv]
    source = json.loads(record['source'])
    assert source['files'] == [{'path': str(csv), 'sha256': _sha256(csv),
                                'bytes': csv.stat().st_size}]
    description = json.loads(record['import'])
    assert description['axes'] == 'j211' and description['channel.accel_x'] == 'ax [g]'
    assert description['input.1.first_s'] == pytest.approx(-0.2)
    assert record['t0_stamp_ns'] == str(T0_NS) and record['t0_stamp'] == '2026-01-01T00:00:00Z'
    assert "axes: j211" in record['parameters'] and 'CsvOptions:' in record['parameters']


def test_reconstruct_writes_its_record_and_carries_the_import_over(imported, tmp_path):
    root, _, _ = imported
    argv = ['reconstruct', str(root / 'imu'), '-o', str(tmp_path / 'out'), '--params',
            str(DOLLY), '--allow-stuck', '--quiet']
    assert main(argv) == 0
    record = read_provenance(tmp_path / 'out')
    assert record['written_by'] == 'reconstruct' and record['parameters_format'] == 'ros2_params'
    assert json.loads(record['command']) == ['rollover-kinematics', *argv]
    source = json.loads(record['source'])
    mcap = root / 'imu' / 'imu.mcap'
    assert source['path'] == str(root / 'imu')
    assert source['files'] == [{'path': str(mcap), 'sha256': _sha256(mcap),
                                'bytes': mcap.stat().st_size}]
    imported_record = read_provenance(root / 'imu')
    for key in ('import', 't0_stamp_ns', 't0_stamp'):
        assert record[key] == imported_record[key]
    # write -> read -> load_params: the parameters in force (the file and --allow-stuck)
    expected = dataclasses.replace(load_params(DOLLY)[0], allow_stuck=True)
    assert params_of(record) == expected
    (tmp_path / 'again.yaml').write_text(record['parameters'])
    assert load_params(tmp_path / 'again.yaml')[0] == expected


def test_a_bag_without_t0_gets_no_t0(tmp_path):
    simulate_bag(tmp_path / 'sim', 10000.0, 0.6, 'none', 0)
    assert main(['reconstruct', str(tmp_path / 'sim'), '-o', str(tmp_path / 'out'),
                 '--params', str(DOLLY), '--quiet']) == 0
    record = read_provenance(tmp_path / 'out')
    assert 't0_stamp_ns' not in record and 'import' not in record
    assert read_provenance(tmp_path / 'sim') is None       # simulate writes no record


def test_a_damaged_record_is_one_line_naming_the_bag(tmp_path, capsys):
    """export and report of a bag whose record holds a bad T0 or bad parameters."""
    from rollover_kinematics.commands.reconstruct import reconstruct_bag
    from rollover_kinematics.io.mcap_metadata import read_metadata as read

    simulate_bag(tmp_path / 'sim', 10000.0, 0.6, 'none', 0)
    reconstruct_bag(tmp_path / 'sim', tmp_path / 'rec', DOLLY, '/imu/data_raw', quiet=True)
    from rollover_kinematics.io.bag import list_topics, read_topic_raw

    good = read(tmp_path / 'rec')
    topics = []
    capsys.readouterr()
    for topic, (msgtype, _) in list_topics(tmp_path / 'rec').items():
        stamps, payloads, _ = read_topic_raw(tmp_path / 'rec', topic)
        topics.append(TopicArrays(topic, msgtype, stamps, cdr.CdrBlock.from_messages(payloads)))
    for name, change, expected in (
            ('t0', {'t0_stamp_ns': 'soon'}, "its provenance record: t0_stamp_ns 'soon' is not an "
                                            'integer number of ns'),
            ('params', {'parameters': '/**:\n  ros__parameters:\n    gravity: heavy\n'},
             "its provenance record: parameters [/**] line 3: parameter 'gravity' must be a "
             'number')):
        bag = tmp_path / name
        write_rosbag2_mcap(bag, topics, metadata={METADATA_NAME: {**good[METADATA_NAME],
                                                                  **change}})
        command = (['export', str(bag), '--format', 'csv', '-o', str(tmp_path / 'x.csv')]
                   if name == 't0' else ['report', str(bag), '-o', str(tmp_path / 'r')])
        assert main(command) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f'{bag}: {expected}' in err[0], err
        assert not (tmp_path / 'x.csv').exists() and not (tmp_path / 'r').exists()
