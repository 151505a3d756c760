"""Bags record the QoS each topic was offered with (as rosbag2 Jazzy does), and the
recording component the recorder and imu_pipeline share (io/recording.py): log time,
one bag per stream, a full disk. No ROS here."""
from __future__ import annotations

import errno

import numpy as np
import pytest
from fixtures_import import dolly_channels, write_iso_mme
from mcap.reader import make_reader
from ruamel.yaml import YAML

from rollover_kinematics.commands.main import main
from rollover_kinematics.commands.simulate import simulate_bag
from rollover_kinematics.errors import BagWriteError
from rollover_kinematics.io import cdr, outputs, qos, visual
from rollover_kinematics.io.bag import list_topics, read_topic_raw
from rollover_kinematics.io.mcap_recover import recover
from rollover_kinematics.io.recording import (
    PAST_S,
    Recording,
    choose_log_time,
    recorded_topics,
    stream_path,
)
from rollover_kinematics.sim import DollyScenario, simulate_dolly

INFINITE = {'sec': 9223372036, 'nsec': 854775807}
# rosbag2 Jazzy (rosbag2_storage/src/rosbag2_storage/qos.cpp, metadata version 9): what
# `ros2 bag record` stores for a Fast DDS publisher of the package's topics (discovery
# reports no history: unknown, depth 0)
OFFERED = {'history': 'unknown', 'depth': 0, 'reliability': 'reliable',
           'durability': 'transient_local', 'deadline': INFINITE, 'lifespan': INFINITE,
           'liveliness': 'automatic', 'liveliness_lease_duration': INFINITE,
           'avoid_ros_namespace_conventions': False}


def metadata(bag) -> dict:
    return YAML(typ='safe').load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def offered_qos(bag) -> dict[str, list]:
    """{topic: offered_qos_profiles} from metadata.yaml, checked against the MCAP channels."""
    topics = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
              for t in metadata(bag)['topics_with_message_count']}
    with next(bag.glob('*.mcap')).open('rb') as file:
        for channel in make_reader(file).get_summary().channels.values():
            in_channel = YAML(typ='safe').load(channel.metadata['offered_qos_profiles'])
            assert in_channel == topics[channel.topic], channel.topic
    return topics


def test_batch_bags_record_the_qos_the_nodes_offer(tmp_path):
    """simulate, import and reconstruct: every topic with the profile its publisher in
    the graph offers (the player for the inputs), as rosbag2 records it."""
    sim = tmp_path / 'sim'
    simulate_bag(sim, 10000.0, 0.5, 'none', 0)
    params = tmp_path / 'params.yaml'
    params.write_text('/**:\n  ros__parameters:\n    bias_window_s: [0.0, 0.2]\n')
    assert main(['reconstruct', str(sim), '-o', str(tmp_path / 'rec'), '--params', str(params),
                 '--quiet']) == 0
    record = simulate_dolly(DollyScenario(rate_hz=1000.0, duration_s=0.5))
    mme = write_iso_mme(tmp_path / 'T1', 'T1', dolly_channels(record))
    assert main(['import', str(mme), '-o', str(tmp_path / 'imp'), '--quiet']) == 0
    for bag in ('sim', 'rec', 'imp'):
        topics = offered_qos(tmp_path / bag)
        assert topics, bag
        for topic, profiles in topics.items():
            assert profiles == [OFFERED], (bag, topic, profiles)
    assert '/rollover/data_quality' in offered_qos(tmp_path / 'rec')
    assert list_topics(tmp_path / 'rec')['/rollover/odometry'][1] == 5001   # rosbags reads it


def test_the_qos_home():
    assert qos.QosSpec('reliable', 'transient_local', qos.DATA_DEPTH) == qos.DATA
    assert outputs.topic_qos(outputs.DATA_QUALITY_TOPIC) == qos.latched(1)
    assert outputs.topic_qos('/my_imu/data') == qos.DATA
    recorded = qos.recorded(qos.DATA)
    assert (recorded.history.name, recorded.depth) == ('UNKNOWN', 0)
    assert recorded.deadline == (INFINITE['sec'], INFINITE['nsec'])


# --------------------------------------------------------------------------- Recording
def imu(n: int, t0_ns: int) -> tuple[cdr.CdrBlock, np.ndarray]:
    stamps = t0_ns + np.arange(n, dtype=np.int64) * 100_000
    block = cdr.encode_imu(stamps, 'base_link', orientation=np.array([0, 0, 0, 1.0]),
                           angular_velocity=np.zeros((n, 3)),
                           linear_acceleration=np.zeros((n, 3)))
    return block, stamps


TOPICS = {'/rollover/imu_filtered': cdr.IMU, '/rollover/odometry': cdr.ODOMETRY}


@pytest.mark.parametrize('mode', ['header', 'receive'])
def test_log_time_is_the_header_stamp_or_the_receive_time(tmp_path, mode):
    rec = Recording(tmp_path / 'out', TOPICS, log_time=mode)
    block, stamps = imu(100, 1_000_000_000)
    received = stamps + 5_000_000_000_000
    rec.write('/rollover/imu_filtered', block, stamps, received)
    path = rec.close()
    log, payloads, _ = read_topic_raw(path, '/rollover/imu_filtered')
    np.testing.assert_array_equal(log, stamps if mode == 'header' else received)
    assert cdr.decode_imu(payloads).stamps_ns.tolist() == stamps.tolist()
    assert metadata(path)['custom_data'] == {'log_time': mode}
    assert rec.log_time == mode
    # a topic without messages is listed too, with its QoS
    assert list_topics(path)['/rollover/odometry'] == (cdr.ODOMETRY, 0)
    assert offered_qos(path)['/rollover/odometry'] == [OFFERED]


def test_auto_log_time_is_header_for_stamps_far_from_the_wall_clock():
    now = 1_800_000_000 * 10 ** 9
    assert choose_log_time('auto', now - int(PAST_S * 2e9), now) == 'header'    # a replay
    assert choose_log_time('auto', now + int(PAST_S * 2e9), now) == 'header'
    assert choose_log_time('auto', now - 5_000_000, now) == 'receive'           # live
    assert choose_log_time('receive', 0, now) == 'receive'


def test_log_times_never_go_backwards_within_a_topic(tmp_path):
    rec = Recording(tmp_path / 'out', TOPICS, log_time='receive')
    block, stamps = imu(4, 0)
    rec.write('/rollover/imu_filtered', block, stamps, np.array([5, 3, 7, 6]) * 10 ** 9)
    log, _, _ = read_topic_raw(rec.close(), '/rollover/imu_filtered')
    assert (log // 10 ** 9).tolist() == [5, 5, 7, 7]


def test_each_stream_gets_its_own_bag(tmp_path):
    out = tmp_path / 'out'
    (tmp_path / 'out-0003').mkdir()                 # taken: stream 3 goes to 0004
    rec = Recording(out, TOPICS, log_time='auto')
    rec.open()
    for stream, t0 in ((1, 10 ** 9), (2, 2 * 10 ** 9), (3, 3 * 10 ** 9)):
        block, stamps = imu(10 * stream, t0)
        rec.write('/rollover/imu_filtered', block, stamps)
        assert rec.log_time == 'header'            # 1970 stamps: a replay
        rec.close()
        rec.next_stream()
    assert rec.closed == [out, stream_path(out, 2), tmp_path / 'out-0004']
    assert [list_topics(p)['/rollover/imu_filtered'][1] for p in rec.closed] == [10, 20, 30]
    assert not rec.is_open and not (tmp_path / 'out-0005').exists()   # opened on a write


def test_a_full_disk_says_so_and_keeps_the_partial(tmp_path, monkeypatch):
    rec = Recording(tmp_path / 'out', TOPICS, log_time='header', chunk_size=2 ** 14,
                    flush_rows=1)
    block, stamps = imu(200, 10 ** 9)
    rec.write('/rollover/imu_filtered', block, stamps)          # chunks on disk
    partial = rec.partial
    file = rec.writer.file

    def full(*_):
        raise OSError(errno.ENOSPC, 'No space left on device')
    monkeypatch.setattr(rec.writer, '_write', full)
    block, stamps = imu(200, 2 * 10 ** 9)
    with pytest.raises(BagWriteError, match=r'the disk is full \(ENOSPC') as info:
        rec.write('/rollover/imu_filtered', block, stamps)
    assert str(partial) in str(info.value) and file.closed
    with pytest.raises(BagWriteError, match='disk is full'):
        rec.write('/rollover/imu_filtered', block, stamps)     # no second attempt
    assert rec.close() is None and partial.is_dir()
    recovered = recover(partial, tmp_path / 'recovered').path
    assert 0 < list_topics(recovered)['/rollover/imu_filtered'][1] < 400


def test_small_batches_reach_the_writer_gathered(tmp_path):
    """A live stream's batches of a few dozen are handed to the writer flush_rows at a
    time (its cost is per batch); close writes the rest; the bag is the same."""
    rec = Recording(tmp_path / 'out', TOPICS, log_time='header', flush_rows=100)
    calls = []
    rec.open()
    write_batch = rec.writer.write_batch
    rec.writer.write_batch = lambda *a, **k: (calls.append(len(a[1])), write_batch(*a, **k))
    for k in range(25):
        block, stamps = imu(10, 10 ** 9 + k * 10 ** 6)
        rec.write('/rollover/imu_filtered', block, stamps)
    assert calls == [100, 100]
    path = rec.close()
    assert calls == [100, 100, 50]
    log, payloads, _ = read_topic_raw(path, '/rollover/imu_filtered')
    assert len(payloads) == 250 and np.all(np.diff(log) > 0)


def test_recorded_topics_come_from_the_outputs_table():
    topics = recorded_topics(['head'])
    assert list(topics)[:5] == ['/rollover/imu_filtered', '/rollover/odometry',
                                '/rollover/accel', '/rollover/accel_body', '/rollover/euler']
    assert topics['/rollover/points/head/odometry'] == cdr.ODOMETRY
    assert topics['/rollover/data_quality'] == outputs.DIAGNOSTIC_ARRAY
    assert not any('validation' in t for t in topics)           # reconstruct's own


def _odometry_like(stamps: np.ndarray) -> cdr.CdrBlock:
    """Messages of another size (the writer does not decode them)."""
    rows = np.zeros((stamps.size, 700), np.uint8)
    rows[:, :8] = stamps.astype('<i8').view(np.uint8).reshape(-1, 8)
    return cdr.CdrBlock(rows)


def _write_ticks(rec: Recording, ticks: int, per_tick: int, pieces: list[int]) -> None:
    """A live stream: `per_tick` samples of both topics each tick (10 kHz stamps, on
    from the last written), then the pump."""
    for _ in range(ticks):
        first = rec.last_log['/rollover/odometry'] + 100_000 if rec.counts[
            '/rollover/odometry'] else 10 ** 9
        block, stamps = imu(per_tick, first)
        rec.write('/rollover/imu_filtered', block, stamps)
        rec.write('/rollover/odometry', _odometry_like(stamps), stamps)
        if rec.paced:
            pieces.append(rec.pump())


def _same_bag(a, b) -> None:
    assert list_topics(a) == list_topics(b)
    for topic in TOPICS:
        log_a, payloads_a, _ = read_topic_raw(a, topic)
        log_b, payloads_b, _ = read_topic_raw(b, topic)
        np.testing.assert_array_equal(log_a, log_b)
        assert list(payloads_a) == list(payloads_b), topic
    meta_a, meta_b = metadata(a), metadata(b)
    assert meta_a['custom_data'] == meta_b['custom_data'] == {'log_time': 'header'}
    assert meta_a['topics_with_message_count'] == meta_b['topics_with_message_count']
    assert meta_a['message_count'] == meta_b['message_count']


def test_paced_recording_gathers_and_hands_over_pieces(tmp_path):
    """Paced (imu_pipeline): write only gathers; each pump hands the writer at most
    pieces_per_pump pieces of about chunk_size bytes, each of both topics up to one log
    time, written as one chunk; close writes the rest; the bag holds what an unpaced
    recording of the same writes holds."""
    chunk = 2 ** 14
    rec = Recording(tmp_path / 'paced', TOPICS, log_time='header', chunk_size=chunk,
                    paced=True)
    rec.open()
    calls: list[tuple[str, int]] = []
    write_batch = rec.writer.write_batch
    rec.writer.write_batch = lambda *a, **k: (calls.append((a[0], len(a[1]))),
                                              write_batch(*a, **k))
    block, stamps = imu(10, 10 ** 8)
    rec.write('/rollover/imu_filtered', block, stamps)
    rec.write('/rollover/odometry', _odometry_like(stamps), stamps)
    assert calls == [] and rec.pump() == 0           # less than a piece: it waits
    pieces: list[int] = []
    _write_ticks(rec, 60, 10, pieces)                 # 10 samples of 1.1 kB per tick
    assert max(pieces) == 1 and sum(pieces) == len(rec.writer.chunks) > 20
    # every piece: both topics, up to one log time, one chunk of about chunk_size
    assert all(c.counts.keys() == {1, 2} for c in rec.writer.chunks)
    assert {n for _, n in calls} == {16}           # 16 samples of 1 086 B of records
    starts = [c.start for c in rec.writer.chunks]
    assert starts == sorted(starts) and all(
        a.end < b.start for a, b in zip(rec.writer.chunks, rec.writer.chunks[1:]))
    handed = len(calls)
    paced = rec.close()
    assert len(calls) == handed + 2                   # the rest, at the end
    plain = Recording(tmp_path / 'plain', TOPICS, log_time='header', chunk_size=chunk)
    block, stamps = imu(10, 10 ** 8)
    plain.write('/rollover/imu_filtered', block, stamps)
    plain.write('/rollover/odometry', _odometry_like(stamps), stamps)
    _write_ticks(plain, 60, 10, [])
    _same_bag(paced, plain.close())


def test_paced_recording_drains_a_backlog_and_keeps_up(tmp_path):
    """A burst (the bias window closing: thousands of rows at once) is handed over
    pieces_per_pump pieces a pump; beyond backlog_rows a pump hands over everything (a
    replay at rate 0 keeps up, memory bounded). Same bag as unpaced."""
    kw = dict(log_time='header', chunk_size=2 ** 14, backlog_rows=300)
    rec = Recording(tmp_path / 'paced', TOPICS, paced=True, pieces_per_pump=2, **kw)
    pieces: list[int] = []
    _write_ticks(rec, 1, 250, pieces)                 # a burst below backlog_rows
    assert pieces == [2] and rec.gathered_rows['/rollover/odometry'] == 250 - 2 * 16
    _write_ticks(rec, 3, 20, pieces)                  # then a live stream: it drains
    assert pieces[1:] == [2, 2, 2] and rec.gathered_rows['/rollover/odometry'] == 218 - 3 * 12
    _write_ticks(rec, 1, 2000, pieces)                # a replay's block
    assert not rec.gathered_bytes and rec.counts['/rollover/odometry'] == 2310
    assert rec.writer.topics['/rollover/odometry'].count == 2310
    paced = rec.close()
    plain = Recording(tmp_path / 'plain', TOPICS, **kw)
    _write_ticks(plain, 1, 250, [])
    _write_ticks(plain, 3, 20, [])
    _write_ticks(plain, 1, 2000, [])
    _same_bag(paced, plain.close())


def test_a_full_disk_stops_a_paced_recording(tmp_path, monkeypatch):
    rec = Recording(tmp_path / 'out', TOPICS, log_time='header', chunk_size=2 ** 14,
                    paced=True)
    _write_ticks(rec, 10, 10, [])
    partial = rec.partial

    def full(*_):
        raise OSError(errno.ENOSPC, 'No space left on device')
    monkeypatch.setattr(rec.writer, '_write', full)
    block, stamps = imu(20, 2 * 10 ** 9)
    rec.write('/rollover/imu_filtered', block, stamps)       # gathered: nothing written
    rec.write('/rollover/odometry', _odometry_like(stamps), stamps)
    assert rec.gathered_bytes > 2 ** 14
    with pytest.raises(BagWriteError, match=r'the disk is full \(ENOSPC'):
        rec.pump()
    block, stamps = imu(10, 10 ** 10)
    with pytest.raises(BagWriteError, match='disk is full'):
        rec.write('/rollover/imu_filtered', block, stamps)
    assert rec.close() is None and partial.is_dir() and not rec.gathered_bytes


def test_paced_recording_derives_the_viewer_topics_with_each_piece(tmp_path):
    """With the viewer topics, paced: /tf comes from the odometry of each piece (not at
    write), with its log times; /tf_static and /rollover/vehicle once; the same bag as
    unpaced, /tf included."""
    from rollover_kinematics.core.params import ReconstructionParams

    def odometry(n: int, t0_ns: int):
        stamps = t0_ns + np.arange(n, dtype=np.int64) * 100_000
        pose = np.linspace(0.0, 1.0, 3 * n).reshape(n, 3)
        return outputs.odometry_topic(outputs.ODOMETRY_TOPIC, stamps, pose,
                                      np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), pose, pose)

    def record(out, paced: bool):
        rec = Recording(out, TOPICS, log_time='header', chunk_size=2 ** 14, paced=paced,
                        viewer=ReconstructionParams())
        for k in range(40):
            item = odometry(10, 10 ** 9 + k * 10 ** 6)
            rec.write(outputs.ODOMETRY_TOPIC, item.payloads, item.log_time_ns)
            if paced:
                assert rec.writer is None or visual.TF_TOPIC not in rec.writer.topics or \
                    rec.writer.topics[visual.TF_TOPIC].count == \
                    rec.writer.topics[outputs.ODOMETRY_TOPIC].count   # with its odometry
                rec.pump()
        return rec, rec.close()
    rec, paced = record(tmp_path / 'paced', True)
    assert rec.counts[visual.TF_TOPIC] == 400
    _, plain = record(tmp_path / 'plain', False)
    topics = list_topics(paced)
    assert topics == list_topics(plain)
    assert topics[visual.TF_TOPIC] == (visual.TF_MESSAGE, 400)
    assert topics[visual.TF_STATIC_TOPIC][1] == topics[visual.VEHICLE_TOPIC][1] == 1
    for topic in (t for t, (_, count) in topics.items() if count):
        log_a, payloads_a, _ = read_topic_raw(paced, topic)
        log_b, payloads_b, _ = read_topic_raw(plain, topic)
        np.testing.assert_array_equal(log_a, log_b)
        assert list(payloads_a) == list(payloads_b), topic
    assert offered_qos(paced) == offered_qos(plain)
