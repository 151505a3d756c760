"""Issue 9, part 2: what the batch command refuses, the graph refuses cleanly.

Through `run`, bad input is one line naming the topic and the signal (or the sample
index), exit status 2, and no output at all: no OUT, no OUT.incomplete, no staging
folder. Bad arguments and unreadable inputs are refused before any node starts. A node
given a parameter file that rcl refuses says so in one line (not an RCLError traceback).
Real graphs on a private ROS_DOMAIN_ID, loopback only.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip('rclpy')

from rollover_kinematics.core.constants import DEFAULT_STAMP_BASE_NS
from rollover_kinematics.core.pipeline import ImuSamples
from rollover_kinematics.io import outputs
from rollover_kinematics.io.mcap_writer import write_rosbag2_mcap
from rollover_kinematics.sim import DollyScenario, simulate_dolly

pytestmark = pytest.mark.ros       # ROS 2 nodes on DDS (or rclpy itself)

REPO = Path(__file__).resolve().parents[1]
PARAMS = """/**:
  ros__parameters:
    initial_orientation_rpy_deg: [23.0, 0.0, 0.0]
    initial_velocity_world: [0.0, -13.408, 0.0]
    bias_window_s: [0.0, 0.3]
"""
BAD_SAMPLE = 4500


def _env() -> dict[str, str]:
    import os
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')])
    return env


def _write(bag: Path, stamps, gyro, accel, log=None, truncate: int | None = None) -> None:
    topic = outputs.imu_topic(outputs.IMU_RAW_TOPIC, ImuSamples(stamps, gyro, accel))
    if log is not None:
        topic = topic._replace(log_time_ns=log)
    if truncate is not None:
        payloads = list(topic.payloads.tolist())
        payloads[truncate] = payloads[truncate][:40]
        topic = topic._replace(payloads=payloads)
    write_rosbag2_mcap(bag, [topic])


@pytest.fixture(scope='module')
def bad(tmp_path_factory):
    """{kind: bag} of 0.6 s dolly records, each with one thing the batch command refuses."""
    base = tmp_path_factory.mktemp('refusals')
    sim = simulate_dolly(DollyScenario(duration_s=0.6))
    stamps = DEFAULT_STAMP_BASE_NS + np.round(sim.t * 1e9).astype(np.int64)
    gyro, accel = sim.gyro_body, sim.accel_body
    bags = {k: base / k for k in ('motion', 'one', 'nan', 'decreasing', 'malformed')}
    shaking = gyro + 3.0 * np.sin(np.arange(len(gyro)) / 50.0)[:, None]
    _write(bags['motion'], stamps, shaking, accel)
    _write(bags['one'], stamps[:1], gyro[:1], accel[:1])
    no_gyro_y = gyro.copy()
    no_gyro_y[:, 1] = np.nan
    _write(bags['nan'], stamps, no_gyro_y, accel)
    back = stamps.copy()
    back[3000:] -= 200_000_000                  # the stamps go back 0.2 s at sample 3000
    _write(bags['decreasing'], back, gyro, accel, log=stamps)
    _write(bags['malformed'], stamps, gyro, accel, truncate=BAD_SAMPLE)
    params = base / 'params.yaml'
    params.write_text(PARAMS)
    return bags, params


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'rollover_kinematics', 'run', *args],
                          cwd=REPO, env=_env(), capture_output=True, text=True, timeout=300)


def _nothing_left(out: Path) -> None:
    assert not out.exists()
    assert not out.with_name(out.name + '.incomplete').exists()
    assert not list(out.parent.glob(f'.{out.name}*')), list(out.parent.iterdir())


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('layout', ['composed', 'separate', 'single'])
@pytest.mark.parametrize('kind, reason', [
    ('motion', 'bias_window_s [0.0, 0.3] contains motion'),        # OffsetError
    ('one', '1 samples: at least 2 are needed'),                   # was ZeroDivisionError
    ('nan', 'channel gyro_y has fewer than 2 finite values'),      # was IndexError
    ('decreasing', 'stamp at sample '),
    ('malformed', f'message {BAD_SAMPLE} is not a valid sensor_msgs/Imu'),   # was a crash
])
def test_run_refuses_bad_input_in_one_line_with_exit_2(bad, tmp_path, layout, kind, reason):
    bags, params = bad
    out = tmp_path / 'out'
    proc = _run(str(bags[kind]), '-o', str(out), '--params', str(params), '--layout', layout,
                '--rate', '0')
    assert proc.returncode == 2, proc.stderr[-4000:]
    assert 'Traceback' not in proc.stderr, proc.stderr[-4000:]
    node = 'imu_conditioner' if layout == 'separate' else 'imu_pipeline'
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith(f'rollover-kinematics run: error: node {node} exited with status '
                           '2: /imu/data_raw: '), last
    assert reason in last, last
    _nothing_left(out)


@pytest.mark.parametrize('args, reason', [
    (['--rate', '-1'], '--rate must be a number >= 0'),
    (['--publish-rate', 'nan'], '--publish-rate must be a number >= 0'),
    (['--live-pace', '-1', '--rate', '1'], '--live-pace must be a number >= 0'),
    (['--imu-topic', '/no/such'], "no topic '/no/such'"),
    (['--domain-id', '300'], '--domain-id must be in 0..232'),
    (['--foxglove', 'localhost'], '--foxglove must be [HOST:]PORT'),
    (['--wait-for-subscribers', '/rollover/odometry=0'],
     "--wait-for-subscribers: '/rollover/odometry=0' is not TOPIC or TOPIC=N"),
    (['--wait-for-subscribers', '/rollover/odom'],
     '--wait-for-subscribers: /rollover/odom is not a topic the graph publishes'),
    (['--wait-for-subscribers', '/rollover/accel', '--wait-for-subscribers-timeout', '0'],
     '--wait-for-subscribers-timeout must be > 0 s'),
    (['--ack-topic', 'occupant/head'], "--ack-topic: 'occupant/head' is not an absolute topic"),
    (['--ack-topic', '/rollover/odometry'],
     '--ack-topic: /rollover/odometry is a topic of the graph itself'),
    (['--ack-topic', '/occupant/head', '--ack-window', '0'], '--ack-window must be >= 1'),
    (['--ack-topic', '/occupant/head', '--wait-for-subscribers-timeout', '-1'],
     '--wait-for-subscribers-timeout must be > 0 s'),
])
def test_run_refuses_bad_arguments_before_starting(bad, tmp_path, args, reason):
    bags, params = bad
    out = tmp_path / 'out'
    proc = _run(str(bags['motion']), '-o', str(out), '--params', str(params), *args)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count('\n') == 1 and reason in proc.stderr, proc.stderr
    _nothing_left(out)


def _never_starts(bad, tmp_path, layout: str, args: list[str]) -> str:
    """`run` with `args` and a 3 s timeout: exit 2, no traceback, the player never started,
    nothing left; its last line."""
    bags, params = bad
    out = tmp_path / 'out'
    proc = _run(str(bags['one']), '-o', str(out), '--params', str(params), '--layout', layout,
                *args, '--wait-for-subscribers-timeout', '3')
    assert proc.returncode == 2, proc.stderr[-4000:]
    assert 'Traceback' not in proc.stderr, proc.stderr[-4000:]
    assert 'playing' not in proc.stderr     # the player never started
    _nothing_left(out)
    return proc.stderr.strip().splitlines()[-1]


@pytest.mark.ros
@pytest.mark.parametrize('layout, node, matched, wanted', [
    ('composed', 'imu_pipeline', 0, 2), ('separate', 'kinematics_integrator', 1, 3)])
def test_run_waiting_for_subscribers_that_never_come_names_the_topic_with_exit_2(
        bad, tmp_path, layout, node, matched, wanted):
    """--wait-for-subscribers: /rollover/euler never gets 2 subscriptions besides the
    graph's own (the separate layout's recorder is 1 more, waited for too), so the stream
    never starts; after the timeout one line names the node and the topic, exit 2,
    nothing left."""
    last = _never_starts(bad, tmp_path, layout, ['--wait-for-subscribers', '/rollover/euler=2'])
    assert last == (f'rollover-kinematics run: error: node {node} exited with status 2: '
                    f'/rollover/euler: {matched} of {wanted} subscriptions matched after 3 s '
                    '(wait_for_subscribers)'), last


@pytest.mark.ros
@pytest.mark.parametrize('layout', ['composed', 'single'])
def test_run_waiting_for_an_ack_topic_nobody_publishes_names_it_with_exit_2(
        bad, tmp_path, layout):
    """--ack-topic: nobody publishes /occupant/head/accel, so the stream never starts
    (nodes/ack_window.py); after the timeout one line names the topic, exit 2."""
    last = _never_starts(bad, tmp_path, layout, ['--ack-topic', '/occupant/head/accel'])
    assert last == ('rollover-kinematics run: error: node imu_pipeline exited with status 2: '
                    '/occupant/head/accel: 0 of 1 publishers matched after 3 s (ack_topics, '
                    'waited for wait_for_subscribers_s)'), last


def test_run_refuses_an_unreadable_input_before_starting(tmp_path):
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not a bag at all')
    out = tmp_path / 'out'
    proc = _run(str(junk), '-o', str(out))
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count('\n') == 1 and str(junk) in proc.stderr, proc.stderr
    _nothing_left(out)


def _node(module: str, *ros_args: str) -> subprocess.CompletedProcess:
    from rollover_kinematics.graph.runner import child_env
    return subprocess.run([sys.executable, '-m', f'rollover_kinematics.nodes.{module}',
                           '--ros-args', *ros_args], env=child_env(), cwd=REPO,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize('text, reason', [
    ('/**:\n  ros__parameters:\n    rate: [0, 0.5]\n', 'rate'),        # rcl: mixed list
    ('/**:\n  ros__parameters:\n    rate: 1.0\n    rate: 2.0\n', 'rate'),   # twice
    ('/**:\n  ros__parameters:\n    rate: [1.0\n', 'not valid YAML'),
])
def test_a_node_given_a_parameter_file_rcl_refuses_says_so_in_one_line(tmp_path, text, reason):
    bad = tmp_path / 'bad.yaml'
    bad.write_text(text)
    proc = _node('imu_conditioner', '--params-file', str(bad))
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert 'Traceback' not in proc.stderr, proc.stderr[-3000:]
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith(f'imu_conditioner: error: {bad}') and reason in last, last


def test_a_missing_parameter_file_is_one_line(tmp_path):
    proc = _node('bag_player', '--params-file', str(tmp_path / 'nope.yaml'))
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert 'Traceback' not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == \
        f'bag_player: error: {tmp_path / "nope.yaml"}: parameter file does not exist'


NO_ORIENTATION = """
import numpy as np, rclpy
from rollover_kinematics.core.pipeline import ImuSamples
from rollover_kinematics.nodes.kinematics_integrator import KinematicsIntegratorNode
rclpy.init()
node = KinematicsIntegratorNode(direct=True)
stamps = 1_000_000_000 + np.arange(10, dtype=np.int64) * 100_000
node.accept(ImuSamples(stamps, np.zeros((10, 3)), np.zeros((10, 3))))
node.end(False)
print('problems:', node.problems)
print('exit code:', node.exit_code)
node.destroy_node()
rclpy.try_shutdown()
"""


def test_the_integrator_reports_a_stream_that_ends_without_an_initial_orientation():
    """Was: AttributeError 'tuple' object has no attribute 'stamps_ns'."""
    from rollover_kinematics.graph.runner import child_env
    proc = subprocess.run([sys.executable, '-c', NO_ORIENTATION], env=child_env(), cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert 'end of stream without an initial orientation on /rollover/initial_orientation: ' \
           '10 samples not integrated' in proc.stdout, proc.stdout
    assert 'exit code: 1' in proc.stdout


@pytest.mark.ros
@pytest.mark.slow
def test_run_names_a_damaged_chunk_met_mid_stream_in_one_line(tmp_path):
    """A bag whose second chunk is damaged passes the checks made before the graph starts;
    the player meets it while it plays (a BagError while spinning): one line naming the
    file, exit 2, no traceback (nodes/node_main.py)."""
    from mcap.reader import make_reader

    from rollover_kinematics.commands.simulate import simulate_bag
    bag = tmp_path / 'sim'
    simulate_bag(bag, 10000.0, 1.0, 'none', 0)
    (mcap,) = bag.glob('*.mcap')
    with mcap.open('rb') as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 3
    data = bytearray(mcap.read_bytes())
    at = chunks[1].chunk_start_offset + chunks[1].chunk_length // 2
    data[at:at + 8] = bytes(b ^ 0xFF for b in data[at:at + 8])   # inside its records
    mcap.write_bytes(bytes(data))
    out = tmp_path / 'out'
    proc = _run(str(bag), '-o', str(out), '--params', str(REPO / 'config' / 'j2114_dolly.yaml'),
                '--rate', '0')
    assert proc.returncode == 2, proc.stderr[-4000:]
    assert 'Traceback' not in proc.stderr, proc.stderr[-4000:]
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith('rollover-kinematics run: error: node bag_player exited with '
                           'status 2: '), last
    assert str(mcap) in last and 'chunk at offset' in last, last
