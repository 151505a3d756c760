"""The rosbag2 MCAP writer against rosbags' Writer, and bag reading (read_imu & co)."""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
import textwrap
import zlib
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from ruamel.yaml import YAML

from rollover_kinematics.errors import OutputError, RolloverError
from rollover_kinematics.io import cdr
from rollover_kinematics.io.bag import BagError, ImuSeries, list_topics, read_imu, read_topic_raw
from rollover_kinematics.io.mcap_recover import recover
from rollover_kinematics.io.mcap_writer import (
    McapWriterError,
    Rosbag2McapWriter,
    TopicArrays,
    write_rosbag2_mcap,
)

TS = get_typestore(Stores.ROS2_JAZZY)
T0 = 1_700_000_000_000_000_000
REPO = Path(__file__).resolve().parents[1]


def _topics(n: int = 2000, seed: int = 0) -> list[TopicArrays]:
    """Five topics at different rates and phases, random values."""
    rng = np.random.default_rng(seed)
    t = T0 + np.arange(n, dtype=np.int64) * 125_000
    jitter = np.sort(T0 + rng.integers(0, n * 125_000, n // 2))
    third = t[::3] + 7
    return [
        TopicArrays(
            '/imu/data_raw',
            cdr.IMU,
            t,
            cdr.encode_imu(
                t,
                'imu_link',
                angular_velocity=rng.normal(size=(n, 3)),
                linear_acceleration=rng.normal(size=(n, 3)),
                orientation_covariance=[-1.0] + [0.0] * 8,
            ),
        ),
        TopicArrays(
            '/rollover/odometry',
            cdr.ODOMETRY,
            t,
            cdr.encode_odometry(
                t,
                'world',
                'base_link',
                position=rng.normal(size=(n, 3)),
                orientation=rng.normal(size=(n, 4)),
                twist_covariance=rng.normal(size=(n, 36)),
            ),
        ),
        TopicArrays(
            '/rollover/accel',
            cdr.ACCEL_STAMPED,
            t + 1,
            cdr.encode_accel_stamped(t + 1, 'base_link', linear=rng.normal(size=(n, 3))),
        ),
        TopicArrays(
            '/rollover/euler',
            cdr.VECTOR3_STAMPED,
            third,
            cdr.encode_vector3_stamped(third, 'base_link', vector=rng.normal(size=(third.size, 3))),
        ),
        TopicArrays(
            '/rollover/q',
            cdr.QUATERNION_STAMPED,
            jitter,
            cdr.encode_quaternion_stamped(
                jitter, 'world', quaternion=rng.normal(size=(jitter.size, 4))
            ),
        ),
    ]


def _write_rosbags(path: Path, topics: list[TopicArrays]) -> None:
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for item in topics:
            conn = writer.add_connection(item.topic, item.msgtype, typestore=TS)
            for stamp, data in zip(item.log_time_ns.tolist(), item.payloads.tolist()):
                writer.write(conn, stamp, data)


def _read_rosbags(path: Path) -> tuple[dict, dict]:
    """Return ({topic: (msgtype, count, digest, msgdef)}, {topic: [(time, bytes)]})."""
    with Reader(path) as reader:
        conns = {
            c.topic: (c.msgtype, c.msgcount, c.digest, c.msgdef.data) for c in reader.connections
        }
        msgs: dict[str, list] = {}
        for conn, stamp, data in reader.messages():
            msgs.setdefault(conn.topic, []).append((stamp, bytes(data)))
    return conns, msgs


def _read_mcap(path: Path) -> tuple[dict, dict, object]:
    with path.open('rb') as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        msgs: dict[str, list] = {}
        types = {}
        for schema, channel, message in reader.iter_messages():
            msgs.setdefault(channel.topic, []).append((message.log_time, message.data))
            types[channel.topic] = (
                schema.name,
                schema.encoding,
                schema.data,
                channel.message_encoding,
            )
        header = reader.get_header()
    return types, msgs, (summary, header)


@pytest.fixture(scope='module')
def bags(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, list[TopicArrays]]:
    topics = _topics()
    base = tmp_path_factory.mktemp('bags')
    ours = write_rosbag2_mcap(base / 'ours' / 'bag', topics, chunk_size=64 * 1024)
    theirs = base / 'rosbags' / 'bag'
    _write_rosbags(theirs, topics)
    return ours, theirs, topics


def test_rosbags_reader_sees_the_same(bags: tuple[Path, Path, list[TopicArrays]]) -> None:
    ours, theirs, topics = bags
    conns_ours, msgs_ours = _read_rosbags(ours)
    conns_theirs, msgs_theirs = _read_rosbags(theirs)
    assert conns_ours == conns_theirs
    assert msgs_ours == msgs_theirs
    for item in topics:
        assert [t for t, _ in msgs_ours[item.topic]] == item.log_time_ns.tolist()
        assert [d for _, d in msgs_ours[item.topic]] == item.payloads.tolist()
    # and through the bare .mcap file
    assert _read_rosbags(ours / 'bag.mcap') == _read_rosbags(theirs / 'bag.mcap')


def test_mcap_reader_sees_the_same(bags: tuple[Path, Path, list[TopicArrays]]) -> None:
    ours, theirs, topics = bags
    types_ours, msgs_ours, (summary, header) = _read_mcap(ours / 'bag.mcap')
    types_theirs, msgs_theirs, _ = _read_mcap(theirs / 'bag.mcap')
    assert types_ours == types_theirs
    assert msgs_ours == msgs_theirs
    assert header.profile == 'ros2'
    stats = summary.statistics
    total = sum(x.payloads.count for x in topics)
    assert stats.message_count == total
    assert stats.chunk_count == len(summary.chunk_indexes) > 5
    assert (stats.schema_count, stats.channel_count, stats.metadata_count) == (5, 5, 1)
    assert stats.message_start_time == min(int(x.log_time_ns[0]) for x in topics)
    assert stats.message_end_time == max(int(x.log_time_ns[-1]) for x in topics)
    by_topic = {c.topic: cid for cid, c in summary.channels.items()}
    assert {t.topic: stats.channel_message_counts[by_topic[t.topic]] for t in topics} == {
        t.topic: t.payloads.count for t in topics
    }
    for ci in summary.chunk_indexes:
        assert ci.compression == ''
        assert set(ci.message_index_offsets) <= set(summary.channels)


def test_file_order_crcs_and_indexes(bags: tuple[Path, Path, list[TopicArrays]]) -> None:
    ours, _, _ = bags
    data = (ours / 'bag.mcap').read_bytes()
    with (ours / 'bag.mcap').open('rb') as f:
        records = list(StreamReader(f, validate_crcs=True).records)
    times = [r.log_time for r in records if isinstance(r, Message)]
    assert times == sorted(times)  # interleaved by log time across topics
    # footer summary CRC: summary start .. footer's summary_offset_start field
    summary_start, _, crc = struct.unpack_from('<QQI', data, len(data) - 8 - 20)
    assert crc == zlib.crc32(data[summary_start : len(data) - 8 - 4])
    # message indexes point at Message records of their channel and time
    with (ours / 'bag.mcap').open('rb') as f:
        summary = make_reader(f).get_summary()
    for ci in summary.chunk_indexes[:3]:
        head = ci.chunk_start_offset + 9 + 40
        for channel_id, offset in ci.message_index_offsets.items():
            op, _, cid, nbytes = struct.unpack_from('<BQHI', data, offset)
            assert (op, cid) == (7, channel_id)
            pairs = np.frombuffer(data, '<u8', nbytes // 8, offset + 15).reshape(-1, 2)
            for log_time, rec in pairs[:5].tolist():
                op, _, cid2, _, log2 = struct.unpack_from('<BQHIQ', data, head + rec)
                assert (op, cid2, log2) == (5, channel_id, log_time)


def test_data_section_crc(tmp_path: Path) -> None:
    topics = _topics(300)
    out = tmp_path / 'bag'
    with Rosbag2McapWriter(out, data_crc=True) as writer:
        for item in topics:
            writer.add_topic(item.topic, item.msgtype)
            writer.write_batch(item.topic, item.log_time_ns, item.payloads)
    data = (out / 'bag.mcap').read_bytes()
    summary_start = struct.unpack_from('<Q', data, len(data) - 8 - 20)[0]
    data_end = summary_start - 13
    assert data[data_end] == 0x0F
    assert struct.unpack_from('<I', data, data_end + 9)[0] == zlib.crc32(data[:data_end])
    with (out / 'bag.mcap').open('rb') as f:
        assert sum(
            isinstance(r, Message) for r in StreamReader(f, validate_crcs=True).records
        ) == sum(x.payloads.count for x in topics)


def test_metadata_yaml_matches_rosbags(bags: tuple[Path, Path, list[TopicArrays]]) -> None:
    ours, theirs, _ = bags
    yaml = YAML(typ='safe')
    mine = yaml.load((ours / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    ref = yaml.load((theirs / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert mine.pop('ros_distro') == 'jazzy'
    ref.pop('ros_distro')
    assert mine == ref
    assert all(
        x['topic_metadata']['type_description_hash'].startswith('RIHS01_')
        for x in mine['topics_with_message_count']
    )


def test_mcap_ros2_decoder_and_anyreader(bags: tuple[Path, Path, list[TopicArrays]]) -> None:
    """Schema text parses with independent decoders (mcap_ros2, rosbags AnyReader)."""
    ours, _, topics = bags
    mcap_ros2 = pytest.importorskip('mcap_ros2.decoder')
    with (ours / 'bag.mcap').open('rb') as f:
        reader = make_reader(f, decoder_factories=[mcap_ros2.DecoderFactory()])
        decoded = {}
        for _, channel, _, msg in reader.iter_decoded_messages():
            decoded.setdefault(channel.topic, msg)
    odom = decoded['/rollover/odometry']
    ref = cdr.decode_odometry([topics[1].payloads.message(0)])
    assert odom.child_frame_id == 'base_link'
    assert odom.pose.pose.position.x == ref.position[0, 0]
    with AnyReader([ours]) as reader:
        conn = next(c for c in reader.connections if c.topic == '/imu/data_raw')
        _, _, raw = next(reader.messages(connections=[conn]))
        msg = reader.deserialize(raw, conn.msgtype)
    assert msg.header.frame_id == 'imu_link'


def test_streaming_batches_and_partial_dir(tmp_path: Path) -> None:
    topics = _topics(1000, seed=2)
    out = tmp_path / 'rec'
    writer = Rosbag2McapWriter(out, chunk_size=16 * 1024)
    writer.open()
    for item in topics:
        writer.add_topic(item.topic, item.msgtype)
    assert not out.exists()
    assert [p.name.startswith('rec.partial-') for p in tmp_path.iterdir()] == [True]
    for lo in range(0, 1000, 100):  # batches, topics interleaved as a recorder would
        for item in topics:
            sel = (item.log_time_ns >= T0 + lo * 125_000) & (
                item.log_time_ns < T0 + (lo + 100) * 125_000
            )
            rows = np.ascontiguousarray(item.payloads.rows[sel])
            writer.write_batch(item.topic, item.log_time_ns[sel], cdr.CdrBlock(rows))
    assert writer.close() == out
    assert [p.name for p in tmp_path.iterdir()] == ['rec']
    _, msgs = _read_rosbags(out)
    for item in topics:
        assert [t for t, _ in msgs[item.topic]] == item.log_time_ns.tolist()
        assert [d for _, d in msgs[item.topic]] == item.payloads.tolist()
    _, msgs_mcap, (summary, _) = _read_mcap(out / 'rec.mcap')
    assert summary.statistics.chunk_count > 10
    assert {k: len(v) for k, v in msgs_mcap.items()} == {t.topic: t.payloads.count for t in topics}


def test_write_batch_list_of_bytes_and_errors(tmp_path: Path) -> None:
    with Rosbag2McapWriter(tmp_path / 'b') as writer:
        writer.add_topic('/v', cdr.VECTOR3_STAMPED)
        # messages of different frame_id lengths: sizes differ inside one batch
        raw = [cdr.encode_vector3_stamped(np.array([i]), 'f' * i).message(0) for i in range(6)]
        writer.write_batch('/v', np.arange(6) * 10, raw)
        with pytest.raises(McapWriterError, match='non-decreasing'):
            writer.write_batch('/v', np.array([5]), raw[:1])
        with pytest.raises(McapWriterError, match=r"Topic '/x' was not added"):
            writer.write_batch('/x', np.array([5]), raw[:1])
        with pytest.raises(McapWriterError, match='2 payloads but 1 log times'):
            writer.write_batch('/v', np.array([100]), raw[:2])
        with pytest.raises(McapWriterError, match='>= 0'):
            writer.write_batch('/v', np.array([-1]), raw[:1])
        with pytest.raises(McapWriterError, match='already added'):
            writer.add_topic('/v', cdr.VECTOR3_STAMPED)
        with pytest.raises(McapWriterError, match='not in the rosbags'):
            writer.add_topic('/w', 'my_msgs/msg/Nope')
    _, msgs = _read_rosbags(tmp_path / 'b')
    assert [d for _, d in msgs['/v']] == raw


def test_refuses_existing_output(tmp_path: Path) -> None:
    topics = _topics(50)
    out = write_rosbag2_mcap(tmp_path / 'bag', topics)
    with pytest.raises(OutputError, match=r'bag exists already, not overwriting \(use --force'):
        write_rosbag2_mcap(out, topics)
    before = (out / 'bag.mcap').stat().st_ino
    write_rosbag2_mcap(out, topics[:2], overwrite=True)
    assert (out / 'bag.mcap').stat().st_ino != before
    assert set(list_topics(out)) == {'/imu/data_raw', '/rollover/odometry'}
    assert sorted(p.name for p in tmp_path.iterdir()) == ['bag']
    other = tmp_path / 'notabag'
    other.mkdir()
    (other / 'keep.txt').write_text('x')
    with pytest.raises(OutputError, match='not a rosbag2 directory'):
        write_rosbag2_mcap(other, topics, overwrite=True)
    assert (other / 'keep.txt').exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['bag', 'notabag']  # no partial left


def test_unwritable_destination(tmp_path: Path) -> None:
    blocker = tmp_path / 'file'
    blocker.write_text('x')
    with pytest.raises(RolloverError, match=rf'{blocker}/bag: cannot be created: {blocker} is '
                                            'not a directory'):
        write_rosbag2_mcap(blocker / 'bag', _topics(10))
    assert blocker.read_text() == 'x'


def test_error_inside_context_leaves_nothing(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError), Rosbag2McapWriter(tmp_path / 'bag') as writer:
        writer.add_topic('/v', cdr.VECTOR3_STAMPED)
        raise RuntimeError
    assert list(tmp_path.iterdir()) == []


KILLED_WRITER = """
import os, signal, sys
import numpy as np
from rollover_kinematics.io import cdr
from rollover_kinematics.io.mcap_writer import Rosbag2McapWriter
writer = Rosbag2McapWriter(sys.argv[1], chunk_size=8192)
writer.open()
writer.add_topic('/imu/data_raw', cdr.IMU)
writer.add_topic('/v', cdr.VECTOR3_STAMPED)
t = 10**18 + np.arange(1000, dtype=np.int64) * 1000
writer.write_batch('/imu/data_raw', t, cdr.encode_imu(t, 'imu', angular_velocity=np.ones(3)))
writer.write_batch('/v', t[:10], cdr.encode_vector3_stamped(t[:10], 'b'))
writer.flush()
writer.write_batch('/v', t[10:20], cdr.encode_vector3_stamped(t[10:20], 'b'))  # not flushed
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_sigkill_then_recover(tmp_path: Path) -> None:
    out = tmp_path / 'rec'
    env = {**os.environ, 'PYTHONPATH': f'{REPO}{os.pathsep}{os.environ.get("PYTHONPATH", "")}'}
    proc = subprocess.run(
        [sys.executable, '-c', textwrap.dedent(KILLED_WRITER), str(out)], env=env, check=False
    )
    assert proc.returncode == -signal.SIGKILL
    (partial,) = tmp_path.iterdir()
    assert partial.name.startswith('rec.partial-') and not out.exists()
    with pytest.raises(BagError, match=r'no metadata\.yaml|end magic'):
        read_imu(partial)

    # a second copy cut in the middle of its last chunk
    cut = tmp_path / 'cut.partial-x'
    cut.mkdir()
    data = (partial / 'rec.mcap').read_bytes()
    with (partial / 'rec.mcap').open('rb') as f:
        chunk_starts = []
        pos = 8
        while pos + 9 <= len(data):
            op, length = struct.unpack_from('<BQ', data, pos)
            if op == 6:
                chunk_starts.append(pos)
            pos += 9 + length
    assert f is not None and len(chunk_starts) > 3
    (cut / 'cut.mcap').write_bytes(data[: chunk_starts[-1] + 100])
    # and one cut inside the message indexes that follow its last complete chunk
    cut2 = tmp_path / 'cut2.partial-x'
    cut2.mkdir()
    chunk_end = chunk_starts[-2] + 9 + struct.unpack_from('<Q', data, chunk_starts[-2] + 1)[0]
    (cut2 / 'cut2.mcap').write_bytes(data[: chunk_end + 20])

    assert recover(partial) == (out, 1010, 42, ())
    imu = read_imu(out)
    np.testing.assert_array_equal(imu.stamps_ns, 10**18 + np.arange(1000) * 1000)
    assert list_topics(out) == {'/imu/data_raw': (cdr.IMU, 1000), '/v': (cdr.VECTOR3_STAMPED, 10)}
    with out.joinpath('rec.mcap').open('rb') as f:
        assert make_reader(f, validate_crcs=True).get_summary().statistics.message_count == 1010

    recovered, _, _, skipped = recover(cut)
    (cut_short,) = skipped                              # the chunk the kill interrupted
    assert cut_short.offset == chunk_starts[-1] and cut_short.reason == 'cut short'
    assert cut_short.text() == (f'skipped chunk at offset {chunk_starts[-1]} (cut short), '
                                'an unknown number of messages lost')
    topics = list_topics(recovered)
    assert 0 < topics['/imu/data_raw'][1] < 1000
    _, msgs, (summary, _) = _read_mcap(recovered / 'cut.mcap')
    assert summary.statistics.message_count == sum(len(v) for v in msgs.values())

    recovered2, _, _, skipped2 = recover(cut2)
    assert skipped2 == ()                                 # only its indexes were cut: rebuilt
    assert list_topics(recovered2) == list_topics(recovered)  # the same complete chunks
    _, msgs2, _ = _read_mcap(recovered2 / 'cut2.mcap')
    assert msgs2 == msgs
    with (recovered2 / 'cut2.mcap').open('rb') as f:
        assert sum(
            isinstance(r, Message) for r in StreamReader(f, validate_crcs=True).records
        ) == sum(len(v) for v in msgs.values())


# --------------------------------------------------------------------------- bag reading


def _imu_msg(stamp: int, frame_id: str, rng: np.random.Generator, *, orientation: bool) -> object:
    t = TS.types
    sec, nsec = divmod(stamp, 10**9)
    ocov = rng.normal(size=9)
    ocov[0] = abs(ocov[0]) if orientation else -1.0
    return t['sensor_msgs/msg/Imu'](
        t['std_msgs/msg/Header'](t['builtin_interfaces/msg/Time'](sec, nsec), frame_id),
        t['geometry_msgs/msg/Quaternion'](*rng.normal(size=4)),
        ocov,
        t['geometry_msgs/msg/Vector3'](*rng.normal(size=3)),
        rng.normal(size=9),
        t['geometry_msgs/msg/Vector3'](*rng.normal(size=3)),
        rng.normal(size=9),
    )


def _rosbags_imu_bag(path: Path, frames: list[str], *, orientation: bool = True) -> list[object]:
    rng = np.random.default_rng(1)
    msgs = [_imu_msg(T0 + i * 1000, f, rng, orientation=orientation) for i, f in enumerate(frames)]
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        imu = writer.add_connection('/imu/data_raw', cdr.IMU, typestore=TS)
        odom = writer.add_connection('/odom', cdr.ODOMETRY, typestore=TS)
        writer.add_connection('/empty', cdr.IMU, typestore=TS)
        for i, msg in enumerate(msgs):
            writer.write(imu, T0 + i * 1000 + 5, TS.serialize_cdr(msg, cdr.IMU))
        writer.write(odom, T0, cdr.encode_odometry(np.array([T0]), 'world', 'b').message(0))
    return msgs


def test_read_imu_equals_typestore(tmp_path: Path) -> None:
    msgs = _rosbags_imu_bag(tmp_path / 'bag', ['imu_link'] * 500)
    for path in [tmp_path / 'bag', tmp_path / 'bag' / 'bag.mcap']:
        imu = read_imu(path)
        assert imu.frame_id == 'imu_link'
        with Reader(path) as reader:
            conn = next(c for c in reader.connections if c.topic == '/imu/data_raw')
            ref = [
                TS.deserialize_cdr(d, conn.msgtype)
                for _, _, d in reader.messages(connections=[conn])
            ]
        np.testing.assert_array_equal(
            imu.stamps_ns, [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in ref]
        )
        np.testing.assert_array_equal(
            imu.angular_velocity,
            [[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for m in ref],
        )
        np.testing.assert_array_equal(
            imu.linear_acceleration,
            [
                [m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]
                for m in ref
            ],
        )
        np.testing.assert_array_equal(
            imu.orientation,
            [[m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w] for m in ref],
        )
        assert len(ref) == len(msgs)
    times, raw, msgtype = read_topic_raw(tmp_path / 'bag', '/imu/data_raw')
    assert msgtype == cdr.IMU
    np.testing.assert_array_equal(times, T0 + np.arange(500) * 1000 + 5)
    assert raw[0] == bytes(TS.serialize_cdr(msgs[0], cdr.IMU))


def test_read_imu_without_orientation(tmp_path: Path) -> None:
    _rosbags_imu_bag(tmp_path / 'bag', ['imu'] * 10, orientation=False)
    assert read_imu(tmp_path / 'bag').orientation is None


def test_read_imu_of_our_bag(bags: tuple[Path, Path, list[TopicArrays]]) -> None:
    ours, _, topics = bags
    imu = read_imu(ours)
    ref = cdr.decode_imu(topics[0].payloads)
    np.testing.assert_array_equal(imu.angular_velocity, ref.angular_velocity)
    np.testing.assert_array_equal(imu.stamps_ns, ref.stamps_ns)
    assert imu.orientation is None


def test_indexed_mcap_path_equals_rosbags_reader(
    bags: tuple[Path, Path, list[TopicArrays]], tmp_path: Path
) -> None:
    from rollover_kinematics.io import bag as bagmod
    from rollover_kinematics.io.bag_source import IndexedMcap, UseRosbags

    compressed = tmp_path / 'zstd'
    writer = Writer(compressed, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        conn = writer.add_connection('/imu/data_raw', cdr.IMU, typestore=TS)
        for k, data in enumerate(bags[2][0].payloads.tolist()):
            writer.write(conn, T0 + k, data)
    with pytest.raises(UseRosbags):
        IndexedMcap(compressed / 'zstd.mcap')
    np.testing.assert_array_equal(
        read_imu(compressed).angular_velocity, read_imu(bags[0]).angular_velocity
    )

    for path in bags[:2]:
        for item in bags[2]:
            fast = IndexedMcap(path / 'bag.mcap').read_topic(item.topic)
            slow = bagmod._read_topic_rosbags(path, item.topic)
            np.testing.assert_array_equal(fast[0], slow[0])
            assert fast[1:] == slow[1:]


def test_read_fields_equals_decoding_the_whole_topic(
    bags: tuple[Path, Path, list[TopicArrays]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The chunked reader of the batch commands: the fields asked for, exactly as decoding
    read_topic_raw's messages, through the MCAP indexes and through rosbags; chunks that
    overlap in log time still give log-time order; a count too low grows the arrays."""
    from rollover_kinematics.io import bag as bagmod
    from rollover_kinematics.core.store import ColumnStore
    from rollover_kinematics.io.bag import read_fields, read_imu_store, read_imu_values

    for path in bags[:2]:
        for item in bags[2]:
            kind = cdr.TYPES[item.msgtype]
            whole = kind.decode(read_topic_raw(path, item.topic)[1])
            names = [p.name for p in kind.fields][::-1]         # any order, any subset
            found = read_fields(path, item.topic, names, item.msgtype)
            np.testing.assert_array_equal(found.stamps_ns, whole.stamps_ns)
            for name in names:
                np.testing.assert_array_equal(found.field(name), getattr(whole, name))
            arrays = found.arrays()
            assert type(arrays) is type(whole) and arrays.frame_id == whole.frame_id
    values = read_imu_values(bags[0])
    ref = cdr.decode_imu(bags[2][0].payloads)
    np.testing.assert_array_equal(values.values, np.hstack([ref.angular_velocity,
                                                            ref.linear_acceleration]))
    assert values.frame_id == 'imu_link'
    np.testing.assert_array_equal(read_imu_values(bags[0], accel_only=True).values,
                                  ref.linear_acceleration)
    # a bag whose chunks overlap in log time (even samples, then odd ones)
    imu = bags[2][0]
    first, second = (TopicArrays(imu.topic, imu.msgtype, imu.log_time_ns[s],
                                 cdr.CdrBlock(np.ascontiguousarray(imu.payloads.rows[s])))
                     for s in (slice(0, None, 2), slice(1, None, 2)))
    with Rosbag2McapWriter(tmp_path / 'late', chunk_size=4096) as writer:
        writer.add_topic(first.topic, first.msgtype)
        writer.write_batch(first.topic, first.log_time_ns, first.payloads)
        writer.flush()
        writer.topics[first.topic].last_log_time = 0          # let the writer go back
        writer.write_batch(second.topic, second.log_time_ns, second.payloads)
    np.testing.assert_array_equal(read_imu_values(tmp_path / 'late').values, values.values)
    for directory in (None, tmp_path):      # into a store (the reconstruct command's reader)
        store = ColumnStore(6, directory)
        found = read_imu_store(tmp_path / 'late', imu.topic, store)
        np.testing.assert_array_equal(found.stamps_ns, values.stamps_ns)
        np.testing.assert_array_equal(np.column_stack(store.columns()), values.values)
    original = bagmod.topic_chunks
    monkeypatch.setattr(bagmod, 'topic_chunks',
                        lambda *a: original(*a)._replace(n_messages=7))
    np.testing.assert_array_equal(read_imu_values(bags[1]).values, values.values)


def test_corrupt_chunk_is_reported(
    bags: tuple[Path, Path, list[TopicArrays]], tmp_path: Path
) -> None:
    (tmp_path / 'bad').mkdir()
    data = bytearray((bags[0] / 'bag.mcap').read_bytes())
    with (bags[0] / 'bag.mcap').open('rb') as f:
        first = make_reader(f).get_summary().chunk_indexes[0].chunk_start_offset
    data[first + 49 + 100] ^= 0xFF  # inside the first chunk's messages
    (tmp_path / 'bad' / 'bad.mcap').write_bytes(bytes(data))
    with pytest.raises(BagError, match='fails its CRC'):
        read_imu(tmp_path / 'bad' / 'bad.mcap')


@pytest.mark.parametrize(
    ('field', 'byte', 'bit'),
    [('log time', 5, 0), ('log time', 0, 3), ('offset', 0, 4), ('offset', 1, 0), ('count', 0, 4)],
)
def test_a_bit_flip_in_a_message_index_still_reads_the_data(
    bags: tuple[Path, Path, list[TopicArrays]], tmp_path: Path, field: str, byte: int, bit: int
) -> None:
    """Issue 14: a message index has no CRC; one flipped bit in it (a log time, a record
    offset, the entry count) must not reorder, lose or invent samples: the chunk's records
    are read directly instead (for the batch reader and for the player's BagSource)."""
    from rollover_kinematics.io.bag_source import BagSource

    source = bags[0] / 'bag.mcap'
    data = bytearray(source.read_bytes())
    with source.open('rb') as f:
        summary = make_reader(f).get_summary()
    (cid,) = [c for c, ch in summary.channels.items() if ch.topic == '/imu/data_raw']
    where = summary.chunk_indexes[2].message_index_offsets[cid]
    assert data[where] == 0x07
    entries = 9 + 2 + 4
    position = {'log time': where + entries + 3 * 16, 'offset': where + entries + 5 * 16 + 8,
                'count': where + 9 + 2}[field] + byte
    data[position] ^= 1 << bit
    bad = tmp_path / 'flipped.mcap'
    bad.write_bytes(bytes(data))

    good = read_imu(source)
    flipped = read_imu(bad)
    for name in ImuSeries._fields:
        np.testing.assert_array_equal(getattr(flipped, name), getattr(good, name), err_msg=name)
    np.testing.assert_array_equal(read_topic_raw(bad, '/imu/data_raw')[0],
                                  read_topic_raw(source, '/imu/data_raw')[0])
    blocks = list(BagSource(bad, ['/imu/data_raw']).blocks())
    assert [p for b in blocks for p in b.payloads] == read_topic_raw(source, '/imu/data_raw')[1]
    np.testing.assert_array_equal(np.concatenate([b.stamps for b in blocks]), good.stamps_ns)


def test_list_topics(tmp_path: Path) -> None:
    _rosbags_imu_bag(tmp_path / 'bag', ['imu'] * 7)
    assert list_topics(tmp_path / 'bag') == {
        '/imu/data_raw': (cdr.IMU, 7),
        '/odom': (cdr.ODOMETRY, 1),
        '/empty': (cdr.IMU, 0),
    }


def test_bag_errors(tmp_path: Path) -> None:
    _rosbags_imu_bag(tmp_path / 'bag', ['imu', 'imu_link', 'imu'])
    bag = tmp_path / 'bag'
    with pytest.raises(BagError, match=rf'Bag {tmp_path}/missing does not exist'):
        read_imu(tmp_path / 'missing')
    (tmp_path / 'empty_dir').mkdir()
    with pytest.raises(BagError, match=r'empty_dir is not a rosbag2 bag: no metadata\.yaml'):
        read_imu(tmp_path / 'empty_dir')
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not an mcap file at all, really not' * 3)
    with pytest.raises(BagError, match=r'Cannot read bag .*junk.mcap: File magic is invalid'):
        list_topics(junk)
    (tmp_path / 'x.txt').write_text('hello')
    with pytest.raises(BagError, match=r'Cannot read bag .*x.txt: Unrecognized storage format'):
        read_imu(tmp_path / 'x.txt')
    with pytest.raises(
        BagError, match=r"no topic '/imu'; topics present: /empty, /imu/data_raw, /odom"
    ):
        read_imu(bag, '/imu')
    with pytest.raises(
        BagError, match=r"'/odom' .* has type nav_msgs/msg/Odometry, expected sensor_msgs/msg/Imu"
    ):
        read_imu(bag, '/odom')
    with pytest.raises(BagError, match=r"'/empty' .* has no messages"):
        read_imu(bag, '/empty')
    with pytest.raises(BagError, match=r"mixes frame_ids \['imu', 'imu_link'\]"):
        read_imu(bag)


def test_read_topics_fields_in_one_pass_equals_read_fields(
    bags: tuple[Path, Path, list[TopicArrays]], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Several topics in one pass over the MCAP chunks (and topic by topic through
    rosbags): each one's Fields as read_fields gives them."""
    from rollover_kinematics.io import bag as bagmod
    from rollover_kinematics.io.bag import read_fields, read_topics_fields

    for path in bags[:2]:
        wanted = {item.topic: tuple(p.name for p in cdr.TYPES[item.msgtype].fields)[:2]
                  for item in bags[2]}
        assert len(wanted) > 1
        with monkeypatch.context() as patch:
            if path == bags[0]:             # the indexed MCAP file: no topic by topic
                patch.setattr(bagmod, 'read_fields', None)
            found = read_topics_fields(path, wanted)
        assert list(found) == list(wanted)
        for topic, names in wanted.items():
            one = read_fields(path, topic, names)
            got = found[topic]
            assert (got.msgtype, got.strings, got.columns) == (one.msgtype, one.strings,
                                                              one.columns)
            np.testing.assert_array_equal(got.stamps_ns, one.stamps_ns)
            np.testing.assert_array_equal(got.values, one.values)
