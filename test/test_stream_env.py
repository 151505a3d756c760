"""Issue 9, part 5: nodes started by hand, and joining a `run` graph.

`rollover-kinematics env` prints eval-able exports (loopback profile, a private
ROS_DOMAIN_ID, RMW, discovery range); `run` prints its ROS_DOMAIN_ID and takes
--domain-id to join a chosen one, so that a node started by hand with
`eval "$(rollover-kinematics env --domain-id N)"` sees the run's topics; the launch
file's defaults are the command's.
"""
from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rollover_kinematics.graph import ros_env

REPO = Path(__file__).resolve().parents[1]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')])
    return env


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'rollover_kinematics', *args], cwd=REPO,
                          env=_env(), capture_output=True, text=True, timeout=120)


def _evaluated(*args: str) -> dict[str, str]:
    """The environment of a shell after eval "$(rollover-kinematics env ARGS)"."""
    env = _env()
    env.update(ROS_LOCALHOST_ONLY='1', ROS_STATIC_PEERS='192.0.2.1')
    script = (f'eval "$({sys.executable} -m rollover_kinematics env {" ".join(args)})" '
              '&& env -0')
    out = subprocess.run(['bash', '-c', script], cwd=REPO, env=env, capture_output=True,
                         timeout=120, check=True).stdout.decode()
    return dict(item.split('=', 1) for item in out.split('\0') if '=' in item)


def test_env_exports_evaluate_to_the_loopback_environment():
    env = _evaluated()
    profile = str(ros_env.fastdds_profile_path())
    assert env['RMW_IMPLEMENTATION'] == 'rmw_fastrtps_cpp'
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == env['FASTDDS_DEFAULT_PROFILES_FILE'] \
        == profile
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SYSTEM_DEFAULT'
    assert ros_env.DOMAIN_ID_MIN <= int(env['ROS_DOMAIN_ID']) <= ros_env.DOMAIN_ID_MAX
    assert 'ROS_LOCALHOST_ONLY' not in env and 'ROS_STATIC_PEERS' not in env


def test_env_takes_a_domain_id_and_refuses_a_bad_one():
    assert _evaluated('--domain-id', '42')['ROS_DOMAIN_ID'] == '42'
    proc = _cli('env', '--domain-id', '300')
    assert proc.returncode == 2 and proc.stdout == ''
    assert proc.stderr == 'rollover-kinematics env: error: ROS_DOMAIN_ID must be in 0..232, ' \
                          'got 300\n'


def _launch_defaults() -> dict[str, str]:
    tree = ast.parse((REPO / 'launch' / 'rollover.launch.py').read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], 'id', '') == 'DEFAULTS':
            return ast.literal_eval(node.value)
    raise AssertionError('no DEFAULTS in the launch file')


@pytest.mark.ros     # imports the nodes (rclpy)
def test_the_launch_files_defaults_are_the_commands():
    from rollover_kinematics.commands.main import build_parser
    from rollover_kinematics.graph.runner import graph_commands
    from rollover_kinematics.nodes.imu_conditioner import PARAMS
    parser = build_parser()
    run = parser.parse_args(['run', 'in', '-o', 'out'])
    launch = _launch_defaults()
    assert launch['params_file'] == '' and run.params is None      # no parameter file
    assert float(launch['rate']) == run.rate
    assert launch['layout'] == run.layout
    assert float(launch['publish_rate_hz']) == run.publish_rate
    assert launch['imu_topic'] == run.imu_topic
    assert (launch['overwrite'] == 'true') == run.force
    node_default = next(p.default for p in PARAMS if p.name == 'filter_mode')
    assert launch['filter_mode'] == (run.filter_mode or node_default)
    player = graph_commands(Path('in'), Path('out'), None, 0.0, None, 0.0, 'composed')['bag_player']
    assert f"wait_for_subscribers_s:={float(launch['wait_for_subscribers_s'])}" in player


@pytest.mark.ros
@pytest.mark.slow
def test_a_node_started_by_hand_joins_a_run_graph(tmp_path, sim_bag_3s):
    """`run --domain-id N` prints N; a subscriber started with `env --domain-id N` gets
    the run's odometry."""
    pytest.importorskip('rclpy')
    bag = sim_bag_3s
    domain = ros_env.private_domain_id()
    listener = tmp_path / 'listen.py'
    listener.write_text(LISTENER)
    script = (f'eval "$({sys.executable} -m rollover_kinematics env --domain-id {domain})" && '
              f'exec {sys.executable} {listener}')
    sub = subprocess.Popen(['bash', '-c', script], cwd=REPO, env=_env(), text=True,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           start_new_session=True)
    try:
        assert 'listening' in sub.stdout.readline()
        run = subprocess.run([sys.executable, '-m', 'rollover_kinematics', 'run', str(bag),
                              '-o', str(tmp_path / 'out'), '--rate', '1.0', '--quiet',
                              '--domain-id', str(domain)],
                             cwd=REPO, env=_env(), capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stderr[-3000:]
        assert re.search(rf'ROS_DOMAIN_ID={domain}\b', run.stderr), run.stderr[-2000:]
        out, _ = sub.communicate(timeout=60)
    finally:
        if sub.poll() is None:
            sub.kill()
            sub.communicate()
    counts = [int(m) for m in re.findall(r'odometry messages: (\d+)', out)]
    assert counts and counts[-1] > 1000, out[-2000:]


LISTENER = """
import time
import rclpy
from nav_msgs.msg import Odometry
from rollover_kinematics.nodes.qos import data_qos
rclpy.init()
node = rclpy.create_node('listener_by_hand')
got = []
node.create_subscription(Odometry, '/rollover/odometry', lambda m: got.append(1), data_qos(),
                         raw=True)
print('listening', flush=True)
last = time.monotonic()
seen = 0
deadline = time.monotonic() + 240
while time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.1)
    if len(got) != seen:
        seen, last = len(got), time.monotonic()
    elif seen and time.monotonic() - last > 3.0:      # the run is over
        break
print(f'odometry messages: {len(got)}', flush=True)
"""


def test_single_layout_commands():
    """--layout single: imu_pipeline alone plays the bag (play_bag:=, play_rate:=, waiting for
    the Foxglove bridge if any), with a 5 ms tick live; --live-pace 0 leaves it unpaced."""
    from rollover_kinematics.graph.runner import LIVE_PACE, SINGLE_LIVE_TICK_S, graph_commands
    live = graph_commands(Path('in'), Path('out'), None, 1.0, 'causal', 1000.0, 'single',
                          foxglove='8765')
    assert set(live) == {'imu_pipeline', 'foxglove_bridge'}
    args = live['imu_pipeline']
    for expected in ('play_bag:=in', 'play_rate:=1.0', f'tick_s:={SINGLE_LIVE_TICK_S}',
                     f'live_pace:={LIVE_PACE}', "wait_for_nodes:=['foxglove_bridge']",
                     'record:=out'):
        assert expected in args, (expected, args)
    replay = graph_commands(Path('in'), Path('out'), None, 0.0, None, 0.0, 'single')
    assert not [a for a in replay['imu_pipeline'] if a.startswith(('tick_s', 'live_pace'))]
    unpaced = graph_commands(Path('in'), Path('out'), None, 1.0, 'causal', 1000.0, 'composed',
                             live_pace=0.0)
    assert not [a for a in unpaced['imu_pipeline'] if a.startswith('live_pace')]
    assert 'bag_player' in unpaced and not [a for a in unpaced['imu_pipeline']
                                            if a.startswith('play_bag:=')]


@pytest.mark.parametrize('value, ok', [(0.002, True), (0.1, True), (0.0005, False),
                                       (0.2, False), ('fast', False)])
def test_tick_s_is_checked(value, ok):
    from rollover_kinematics.errors import NodeError
    from rollover_kinematics.nodes.node_params import tick_period
    if ok:
        assert tick_period({'tick_s': value}) == value
    else:
        with pytest.raises(NodeError, match="parameter 'tick_s' must be"):
            tick_period({'tick_s': value})
