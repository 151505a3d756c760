"""The live view: player + imu_pipeline + foxglove_bridge, watched by a client nobody here
wrote (@foxglove/ws-protocol's FoxgloveClient, decoding with @foxglove/rosmsg2-serialization).

A simulated 2 s, 10 kHz bag plays in real time (rate 1.0), the integrator publishes at
100 Hz; the client subscribes to /rollover/odometry and /tf before the bag plays and must
receive every odometry message the integrator announced at its end of stream, one /tf
transform per odometry message equal to its pose, stamped as it is, with the values of
the offline `reconstruct`. No fixed sleeps: every wait is on a condition with a timeout.
"""
from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip('rclpy')
pytest.importorskip('foxglove', reason='foxglove-sdk is not installed (setup.py installs it)')

from test_stream_faults import wait_for  # conditions with a timeout, no fixed sleeps

from rollover_kinematics.commands.reconstruct import reconstruct_bag
from rollover_kinematics.commands.simulate import simulate_bag
from rollover_kinematics.graph.runner import Graph, child_env, graph_commands
from rollover_kinematics.io import cdr, outputs, visual
from rollover_kinematics.io.bag import list_topics, read_topic_raw

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
JS = REPO / 'test' / 'js'
PARAMS = REPO / 'config' / 'j2114_dolly.yaml'
TIMEOUT_S = 240
PUBLISH_RATE_HZ = 100.0
BRIDGE = 'rollover_kinematics.nodes.foxglove_bridge'
STATIC = [visual.TF_STATIC_TOPIC, visual.VEHICLE_TOPIC]


def node_or_skip() -> str:
    """The node binary, or skip: node/npm absent or `make test` has not run `npm ci`."""
    node = shutil.which('node')
    if node is None:
        pytest.skip('node is not installed (the Foxglove TypeScript readers need Node.js >= 18)')
    if not (JS / 'node_modules' / '@foxglove' / 'ws-protocol').is_dir():
        pytest.skip(f'npm packages missing in {JS}: run `make test` (it runs `npm ci` there)')
    return node


class Client:
    """ws-client.mjs in the background, its JSON lines collected."""

    def __init__(self, node: str, url: str, topics: list[str]):
        self.proc = subprocess.Popen([node, str(JS / 'ws-client.mjs'), url, *topics,
                                      '--seconds', str(TIMEOUT_S)], cwd=JS,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.events: list[dict] = []
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.events.append(json.loads(line))

    def has(self, kind: str) -> dict | None:
        return next((e for e in self.events if e['event'] == kind), None)

    def messages(self, topic: str) -> list[dict]:
        return [e for e in self.events if e['event'] == 'message' and e['topic'] == topic]

    def stop(self) -> str:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=30)
        self.thread.join(timeout=10)
        return self.proc.stderr.read()


def _stamp(header: dict) -> int:
    return int(header['stamp']['sec']) * 10**9 + int(header['stamp']['nanosec'])


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    base = tmp_path_factory.mktemp('foxglove_live')
    simulate_bag(base / 'sim', 10000.0, 2.0, 'none', 0)
    reconstruct_bag(base / 'sim', base / 'ref', PARAMS, '/imu/data_raw', quiet=True)
    return base


def stamps_of(messages: list[dict]) -> np.ndarray:
    return np.array([_stamp(m['msg']['header']) for m in messages])


def first_output_stamp(bag: Path) -> int:
    return int(cdr.decode_odometry(read_topic_raw(bag, outputs.ODOMETRY_TOPIC)[1][:1])
               .stamps_ns[0])


def bridge_command(address: str = '127.0.0.1:0') -> list[str]:
    return [sys.executable, '-m', BRIDGE, '--ros-args', '--params-file', str(PARAMS),
            '-p', 'exit_at_end:=true', '-p', f'address:={address}',
            '-p', f'publish_rate_hz:={PUBLISH_RATE_HZ}']


def test_bridge_streams_odometry_and_tf_to_a_foxglove_client(bags):
    """The player waits for the bridge, which waits for its first viewer (wait_for_client_s):
    the client sees the stream from its first message."""
    node = node_or_skip()
    env = child_env()
    commands = graph_commands(bags / 'sim', bags / 'unused', PARAMS, 1.0, None,
                              PUBLISH_RATE_HZ, 'composed')
    commands.pop('bag_recorder', None)   # composed: imu_pipeline records in process
    player = commands['bag_player']
    at = next(i for i, a in enumerate(player) if a.startswith('wait_for_nodes:='))
    player[at] = "wait_for_nodes:=['imu_conditioner', 'foxglove_bridge']"
    graph = Graph({'foxglove_bridge': bridge_command() + ['-p', 'wait_for_client_s:=60.0'],
                   **commands}, env, echo=False, require_end=True)
    client = late = None
    t0 = time.monotonic()
    graph.start()
    try:
        line = wait_for(lambda: graph.procs['foxglove_bridge'].poll() is not None or next(
            (x for x in graph.tails['foxglove_bridge'] if 'WebSocket server on ws://' in x),
            None), 120, 'the bridge to serve')
        assert line is not True, '\n'.join(graph.tails['foxglove_bridge'])
        url = re.search(r'(ws://127\.0\.0\.1:\d+)', line).group(1)
        client = Client(node, url, [outputs.ODOMETRY_TOPIC, visual.TF_TOPIC, *STATIC])
        wait_for(lambda: client.has('subscribed') or client.proc.poll() is not None, 60,
                 'the client to subscribe')
        assert client.has('subscribed'), client.stop()
        t_play = time.monotonic()
        wait_for(lambda: client.messages(outputs.ODOMETRY_TOPIC), 120, 'the first odometry')
        late = Client(node, url, STATIC)     # joins mid-stream: gets them on subscribing
        graph.wait(TIMEOUT_S)
        end = wait_for(lambda: client.has('end'), 60, 'the server to close the connection')
        t_end = time.monotonic()
    finally:
        graph.stop()
        errors = client.stop() if client else ''
        errors += late.stop() if late else ''
    assert end['reason'] == 'closed' and end['errors'] == 0, errors
    assert late.has('end')['reason'] == 'closed', errors
    for listener in (client, late):
        (tf_static, *_), (vehicle, *_) = (listener.messages(t) for t in STATIC)
        assert [(t['header']['frame_id'], t['child_frame_id'])
                for t in tf_static['msg']['transforms']] == [('base_link', 'imu_link')]
        assert len(vehicle['msg']['markers']) == len(visual.vehicle_parts((4.8, 1.85, 1.45)))
        assert {m['header']['frame_id'] for m in vehicle['msg']['markers']} == {'base_link'}
    assert [len(late.messages(t)) for t in STATIC] == [1, 1]

    log = '\n'.join(graph.tails['foxglove_bridge'])
    announced = int(re.search(r'end of stream from \S+: /rollover/odometry (\d+) messages',
                              log).group(1))
    odometry = client.messages(outputs.ODOMETRY_TOPIC)
    tf = client.messages(visual.TF_TOPIC)
    print(f'\nbridge: {len(odometry)} odometry and {len(tf)} /tf messages of {announced} '
          f'announced; start to subscribed {t_play - t0:.1f} s, then to close '
          f'{t_end - t_play:.1f} s')
    assert stamps_of(odometry)[0] == first_output_stamp(bags / 'ref')   # none missed
    assert announced == len(odometry) == len(tf)
    assert 150 <= announced <= 2 * 10000 / (10000 / PUBLISH_RATE_HZ) + 1    # 2 s at 100 Hz

    stamps = stamps_of(odometry)
    assert np.all(np.diff(stamps) > 0)
    np.testing.assert_allclose(np.diff(stamps), 1e9 / PUBLISH_RATE_HZ, rtol=1e-3)
    for o, t in zip(odometry, tf):
        (transform,) = t['msg']['transforms']
        pose = o['msg']['pose']['pose']
        assert int(o['logTime']) == _stamp(o['msg']['header']) == _stamp(transform['header'])
        assert int(t['logTime']) == _stamp(transform['header'])
        assert (transform['header']['frame_id'], transform['child_frame_id']) == \
            (o['msg']['header']['frame_id'], o['msg']['child_frame_id']) == ('world', 'base_link')
        assert [transform['transform']['translation'][k] for k in 'xyz'] == \
            [pose['position'][k] for k in 'xyz']
        assert [transform['transform']['rotation'][k] for k in 'xyzw'] == \
            [pose['orientation'][k] for k in 'xyzw']

    ref = cdr.decode_odometry(read_topic_raw(bags / 'ref', outputs.ODOMETRY_TOPIC)[1])
    index = np.searchsorted(ref.stamps_ns, stamps)
    assert np.array_equal(ref.stamps_ns[index], stamps)
    position = np.array([[m['msg']['pose']['pose']['position'][k] for k in 'xyz']
                         for m in odometry])
    assert np.abs(position - ref.position[index]).max() <= 1e-6


def test_bridge_help_and_bad_address():
    proc = subprocess.run([sys.executable, '-m', BRIDGE, '--help'], cwd=REPO, env=child_env(),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and 'address' in proc.stdout, proc.stderr
    proc = subprocess.run(bridge_command('127.0.0.1:nope'), cwd=REPO, env=child_env(),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "'address' must be HOST:PORT" in proc.stderr, proc.stderr


def test_run_foxglove_address():
    from rollover_kinematics.errors import RunError
    from rollover_kinematics.graph.runner import foxglove_address
    assert foxglove_address('8765') == '127.0.0.1:8765'         # loopback by default
    assert foxglove_address('0.0.0.0:0') == '0.0.0.0:0'
    for bad in ('', 'host', ':8765', '127.0.0.1:99999', '127.0.0.1:x'):
        with pytest.raises(RunError, match=r'--foxglove must be \[HOST:\]PORT'):
            foxglove_address(bad)


def test_run_foxglove_serves_the_run_and_records_the_viewer_topics(bags, tmp_path):
    """`run --rate 1.0 --foxglove 127.0.0.1:0` (any free port, logged): the stream waits
    for the viewer (Foxglove's own client), which gets every odometry message the bridge
    was announced, and its /tf, while the bag plays; the bag has the viewer topics."""
    node = node_or_skip()
    out = tmp_path / 'out'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'rollover_kinematics', 'run', str(bags / 'sim'), '-o', str(out),
         '--params', str(PARAMS), '--rate', '1.0', '--publish-rate', str(PUBLISH_RATE_HZ),
         '--foxglove', '127.0.0.1:0'], cwd=REPO, env=child_env(), stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    client = None
    try:
        line = wait_for(lambda: proc.poll() is not None or next(
            (x for x in lines if 'WebSocket server on ws://' in x), None), 120, 'the server')
        assert line is not True, ''.join(lines)
        url = re.search(r'(ws://127\.0\.0\.1:\d+)', line).group(1)
        client = Client(node, url, [outputs.ODOMETRY_TOPIC, visual.TF_TOPIC])
        # while the bag plays: the first odometry and /tf arrive before `run` is done
        wait_for(lambda: proc.poll() is not None or (
            client.messages(outputs.ODOMETRY_TOPIC) and client.messages(visual.TF_TOPIC)),
            120, 'the first odometry and /tf')
        assert proc.poll() is None, ''.join(lines[-50:])
        assert proc.wait(timeout=TIMEOUT_S) == 0, ''.join(lines[-50:])
        wait_for(lambda: client.has('end'), 60, 'the server to close the connection')
    finally:
        if proc.poll() is None:
            proc.kill()
        errors = client.stop() if client else ''
    reader.join(timeout=10)
    log = ''.join(lines)
    announced = int(re.search(r'end of stream from \S+: /rollover/odometry (\d+) messages',
                              log).group(1))
    odometry = client.messages(outputs.ODOMETRY_TOPIC)
    tf = client.messages(visual.TF_TOPIC)
    print(f'\nrun --foxglove: the viewer got {len(odometry)} odometry and {len(tf)} /tf '
          f'messages of {announced} announced')
    assert len(odometry) == len(tf) == announced >= 150, errors
    counts = {t: n for t, (_, n) in list_topics(out).items()}
    assert counts[visual.TF_TOPIC] == counts[outputs.ODOMETRY_TOPIC] > announced
    assert counts[visual.TF_STATIC_TOPIC] == counts[visual.VEHICLE_TOPIC] == 1
    recorded = cdr.decode_odometry(read_topic_raw(out, outputs.ODOMETRY_TOPIC)[1])
    stamps = stamps_of(odometry)
    index = np.searchsorted(recorded.stamps_ns, stamps)
    assert np.array_equal(recorded.stamps_ns[index], stamps)      # the thinned stream
    for o, t in zip(odometry, tf):
        (transform,) = t['msg']['transforms']
        assert _stamp(transform['header']) == _stamp(o['msg']['header'])
        assert transform['transform']['translation'] == o['msg']['pose']['pose']['position']


def test_summary_at_exit_names_the_stream_that_ended():
    """A bridge left running (no exit_at_end) resets its counts when a stream ends; stopped
    after it, its summary gives that stream's counts, not the zeros of the next one."""
    from rollover_kinematics.nodes.foxglove_bridge import FoxgloveBridge
    bridge = FoxgloveBridge.__new__(FoxgloveBridge)     # the counting alone, no node
    bridge.channels, bridge.eos_expected, bridge.url = {outputs.ODOMETRY_TOPIC: None}, {}, 'ws:'
    bridge.cpu_s = lambda: 0.0
    bridge.new_stream()
    assert bridge.summary().startswith(f'received {outputs.ODOMETRY_TOPIC} 0, /tf 0;')
    bridge.received[outputs.ODOMETRY_TOPIC] = bridge.received[visual.TF_TOPIC] = 2501
    bridge.new_stream()                                 # the stream ended, the next not begun
    assert bridge.summary().startswith(
        f'received {outputs.ODOMETRY_TOPIC} 2501, /tf 2501 (the last stream);')
    bridge.received[outputs.ODOMETRY_TOPIC] = 7         # the next stream under way
    assert bridge.summary().startswith(f'received {outputs.ODOMETRY_TOPIC} 7, /tf 0;')
