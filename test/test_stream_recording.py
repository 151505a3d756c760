"""What the graph records: what `ros2 bag record` would (every output topic and sample,
types, offered QoS, header log times), a downstream node still gets every published
message, a recorder left running records each stream to its own bag, a full disk says so.

Real graphs on a private ROS_DOMAIN_ID with the loopback-only Fast DDS profile; every wait
is on a condition with a timeout.
"""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip('rclpy')

from test_recording import OFFERED, metadata, offered_qos

from rollover_kinematics.errors import RunError
from rollover_kinematics.graph.runner import (
    Graph,
    child_env,
    graph_commands,
    run_graph,
)
from rollover_kinematics.io import cdr, outputs, visual
from rollover_kinematics.io.bag import list_topics, read_topic_raw
from rollover_kinematics.io.provenance import read_provenance

pytestmark = pytest.mark.ros       # ROS 2 nodes on DDS (or rclpy itself)

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / 'config' / 'j2114_dolly.yaml'
TIMEOUT_S = 240
FULL_RATE = ['/rollover/imu_filtered', '/rollover/odometry', '/rollover/accel',
             '/rollover/accel_body', '/rollover/euler']


@pytest.fixture(scope='module')
def sim(sim_bag):
    return sim_bag                   # conftest: 1 s at 10 kHz


@pytest.mark.parametrize('layout', ['composed', 'separate', 'single'])
def test_run_records_what_ros2_bag_record_would(sim, tmp_path, layout):
    out = run_graph(sim, tmp_path / 'out', PARAMS, layout=layout, echo=False,
                    timeout_s=TIMEOUT_S)
    topics = list_topics(out)
    once = [outputs.DATA_QUALITY_TOPIC, visual.TF_STATIC_TOPIC, visual.VEHICLE_TOPIC]
    expected = {t: outputs.msgtype_of(t) for t in FULL_RATE + [visual.TF_TOPIC] + once}
    assert {t: msgtype for t, (msgtype, _) in topics.items()} == expected
    assert all(topics[t][1] == 10001 for t in FULL_RATE + [visual.TF_TOPIC])
    assert all(topics[t][1] == 1 for t in once)
    # the QoS the publishers offered (discovery), in metadata.yaml and the MCAP channels
    assert all(profiles == [OFFERED] for profiles in offered_qos(out).values())
    # log time = header stamp (run replays), said in metadata.yaml
    assert metadata(out)['custom_data'] == {'log_time': 'header'}
    assert read_provenance(out)['log_time'] == 'header'         # and in its provenance
    log, payloads, _ = read_topic_raw(out, outputs.ODOMETRY_TOPIC)
    np.testing.assert_array_equal(log, cdr.decode_odometry(payloads).stamps_ns)


def test_ros2_bag_play_offers_what_the_nodes_subscribe_with():
    """rosbag2's player offers the recorded profile with its default history: the nodes'
    reliable transient-local subscriptions match it (an empty list would be volatile)."""
    from rclpy.qos import (
        DurabilityPolicy,
        HistoryPolicy,
        QoSCompatibility,
        QoSProfile,
        ReliabilityPolicy,
        qos_check_compatible,
    )

    from rollover_kinematics.nodes.qos import data_qos, latched_qos
    offer = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,   # Rosbag2QoS default
                       reliability=ReliabilityPolicy[OFFERED['reliability'].upper()],
                       durability=DurabilityPolicy[OFFERED['durability'].upper()])
    for subscriber in (data_qos(), latched_qos()):    # (WARNING: liveliness system default)
        assert qos_check_compatible(offer, subscriber)[0] != QoSCompatibility.ERROR
    volatile = QoSProfile(depth=10, durability=DurabilityPolicy.VOLATILE)
    assert qos_check_compatible(volatile, data_qos())[0] == QoSCompatibility.ERROR


def _wait(condition, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.05)
    pytest.fail(f'timed out after {timeout} s waiting for {what}')


def test_a_downstream_node_receives_every_published_message(sim, tmp_path):
    """Composed, every sample published (publish_rate 0) and recorded in process: a
    recorder on the same domain gets every message the pipeline publishes."""
    out, seen = tmp_path / 'out', tmp_path / 'downstream'
    commands = graph_commands(sim, out, PARAMS, 0.0, None, 0.0, 'composed')
    commands = {'downstream': [sys.executable, '-m', 'rollover_kinematics.nodes.bag_recorder',
                               '--ros-args', '-p', 'exit_at_end:=true',
                               '-p', f'output:={seen}'], **commands}
    player = commands['bag_player']
    at = player.index("wait_for_nodes:=['imu_conditioner']")
    player[at] = "wait_for_nodes:=['imu_conditioner', 'bag_recorder']"
    graph = Graph(commands, child_env(), echo=False, require_end=True)
    graph.start()
    try:
        graph.wait(TIMEOUT_S)
    finally:
        graph.stop()
    recorded, received = list_topics(out), list_topics(seen)
    assert recorded == received
    assert all(received[t][1] == 10001 for t in FULL_RATE)
    assert any('lost 0;' in line for line in graph.tails['downstream'])


@pytest.mark.parametrize('node', ['bag_recorder', 'imu_pipeline'])
def test_a_recorder_left_running_records_each_stream_to_its_own_bag(sim, tmp_path, node):
    """exit_at_end false: stream 1 -> OUT, stream 2 -> OUT-0002 (nothing lost, no
    'Writer is not open'); log time auto is header for a replay's stamps. The recorder
    records the player's topic, imu_pipeline (record:=) its outputs."""
    env = child_env()
    out = tmp_path / 'rec'
    if node == 'bag_recorder':
        args = ['rollover_kinematics.nodes.bag_recorder', '--ros-args', '-p', f'output:={out}',
                '-p', "topics:=['/imu/data_raw']"]
        topic, wait = '/imu/data_raw', []
    else:
        args = ['rollover_kinematics.nodes.composed', '--ros-args', '--params-file',
                str(PARAMS), '-p', f'record:={out}']
        topic, wait = outputs.ODOMETRY_TOPIC, ['-p', "wait_for_nodes:=['imu_conditioner']"]
    recorder = subprocess.Popen([sys.executable, '-m', *args], env=env, cwd=REPO,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                start_new_session=True)
    try:
        for _ in range(2):
            player = subprocess.run(
                [sys.executable, '-m', 'rollover_kinematics.nodes.bag_player', '--ros-args',
                 '-p', f'bag:={sim}', '-p', 'rate:=0.0', '-p', 'wait_for_subscribers_s:=60.0',
                 *wait], env=env, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S)
            assert player.returncode == 0, player.stderr[-3000:]
        _wait(lambda: (tmp_path / 'rec-0002' / 'metadata.yaml').is_file() or
              recorder.poll() is not None, TIMEOUT_S, 'the second bag')
        recorder.send_signal(signal.SIGINT)
        rest, _ = recorder.communicate(timeout=60)
    finally:
        if recorder.poll() is None:
            recorder.kill()
            recorder.communicate()
    assert recorder.returncode == 0, rest[-3000:]
    assert 'not open' not in rest
    for bag in (out, tmp_path / 'rec-0002'):
        assert list_topics(bag)[topic][1] == 10001, bag
        assert metadata(bag)['custom_data'] == {'log_time': 'header'}
        log, payloads, _ = read_topic_raw(bag, topic)
        stamps = cdr.decode_imu(payloads).stamps_ns if node == 'bag_recorder' else \
            cdr.decode_odometry(payloads).stamps_ns
        np.testing.assert_array_equal(log, stamps)
    assert not (tmp_path / 'rec-0003').exists()


@pytest.fixture
def small_disk(tmp_path):
    """A 3 MB tmpfs (root only; else the test is skipped)."""
    disk = tmp_path / 'disk'
    disk.mkdir()
    mounted = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=3m', 'tmpfs', str(disk)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f'cannot mount a small tmpfs: {mounted.stderr.strip()}')
    try:
        yield disk
    finally:
        subprocess.run(['umount', '-l', str(disk)], check=False)


@pytest.mark.parametrize('layout,node', [('composed', 'imu_pipeline'),
                                         ('separate', 'bag_recorder')])
def test_a_full_disk_is_reported_as_such(sim, small_disk, layout, node):
    out = small_disk / 'out'
    with pytest.raises(RunError) as info:
        run_graph(sim, out, PARAMS, layout=layout, echo=False, timeout_s=TIMEOUT_S)
    text = str(info.value)
    assert f'node {node} exited with status 1' in text and 'the disk is full' in text, text
    assert 'killed' not in text, text
    partials = sorted(small_disk.glob('out.partial-*'))      # out of the staging folder
    assert len(partials) == 1 and f'the unfinished recording is in {partials[0]}' in text
    assert not out.exists() and not list(small_disk.glob('.out.run-*'))
