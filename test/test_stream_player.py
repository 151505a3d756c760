"""bag_player options: rate, start_offset_s, loop, clock, waiting for subscribers.

The player runs as a child process (loopback-only Fast DDS profile, private
ROS_DOMAIN_ID) against a small test subscriber, the probe, in another child process
(this file run as a script: `python test_stream_player.py --ros-args -p out:=...`). The
probe is a stream node: it reports progress (so rate 0 is flow-controlled as in the
graph) and ends at the player's end of stream (or after `stop_after` samples); it
saves what it received (stamps, receive wall times, /clock values, sim time) to an npz.
Loop is also run through the real graph, to check that downstream accepts the shifted
passes. The bag reader (BagSource) is tested in this process (no ROS traffic).
No fixed sleeps: every wait is on a condition with a timeout.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip('rclpy')

from rollover_kinematics.commands.simulate import simulate_bag
from rollover_kinematics.io import cdr
from rollover_kinematics.io.bag import list_topics, read_topic_raw

pytestmark = pytest.mark.ros       # ROS 2 nodes on DDS (or rclpy itself)

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / 'config' / 'j2114_dolly.yaml'
TIMEOUT_S = 120
RATE_HZ = 10000.0


# --------------------------------------------------------------------------- the probe
def probe_main(argv=None) -> int:
    from rollover_kinematics.nodes.node_main import run_main
    from rollover_kinematics.nodes.node_params import Param
    from rollover_kinematics.nodes.qos import data_qos
    from rollover_kinematics.nodes.node_params import TICK_PERIOD_S
    from rollover_kinematics.nodes.stream_node import StreamNode
    from rollover_kinematics.nodes.stream_stats import header_stamps

    specs = [Param('out', '', 'npz to write'),
             Param('topics', ['/imu/data_raw'], 'topics (sensor_msgs/Imu)', 'string_array'),
             Param('clock', False, 'also record /clock'),
             Param('stop_after', 0, 'stop after this many samples (0: at the end of stream)'),
             Param('exit_at_end', True, 'exit at the end of stream')]

    class Probe(StreamNode):
        def __init__(self):
            super().__init__('probe', specs)
            from rclpy.qos import QoSProfile, ReliabilityPolicy
            from rosgraph_msgs.msg import Clock
            from sensor_msgs.msg import Imu
            self.rx: dict[str, list] = {}
            self.rx_t: dict[str, list] = {}
            self.stamps: dict[str, list] = {}
            self.walls: dict[str, list] = {}
            self.subs = []
            for topic in self.values['topics']:
                data, times = [], []

                def on_msg(msg, data=data, times=times):
                    data.append(msg)
                    times.append(time.time_ns())
                sub = self.create_subscription(Imu, topic, on_msg, data_qos(), raw=True)
                self.subs.append(sub)
                name = sub.topic_name
                self.rx[name], self.rx_t[name] = data, times
                self.stamps[name], self.walls[name] = [], []
                self.taken[name] = 0
            self.clock: list[tuple[int, int]] = []
            self.sim: list[tuple[int, int]] = []
            if self.values['clock']:
                self.create_subscription(
                    Clock, '/clock', lambda m: self.clock.append(
                        (m.clock.sec * 1_000_000_000 + m.clock.nanosec, time.time_ns())),
                    QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
            self.stop_after = int(self.values['stop_after'])
            self.start_timer(TICK_PERIOD_S, self._tick)
            self.get_logger().info('probe ready')

        def _tick(self):
            for name, data in self.rx.items():
                times = self.rx_t[name]
                n = len(data)
                if n:
                    msgs, t = data[:n], times[:n]
                    del data[:n]
                    del times[:n]
                    self.stamps[name].append(header_stamps(msgs))
                    self.walls[name].append(np.asarray(t, np.int64))
                    self.taken[name] += n
            if self.get_parameter('use_sim_time').value:
                self.sim.append((self.get_clock().now().nanoseconds, time.time_ns()))
            self.report_progress()
            total = sum(self.taken.values())
            if self.end_state() != 'running' or (self.stop_after and total >= self.stop_after):
                self.done = True

        def close(self):
            arrays = {}
            for k, name in enumerate(self.rx):
                arrays[f'stamps{k}'] = np.concatenate(self.stamps[name] or [np.empty(0, int)])
                arrays[f'wall{k}'] = np.concatenate(self.walls[name] or [np.empty(0, int)])
            arrays['clock'] = np.asarray(self.clock, np.int64).reshape(-1, 2)
            arrays['sim'] = np.asarray(self.sim, np.int64).reshape(-1, 2)
            arrays['eos'] = np.asarray([self.eos_expected.get(n, -1) for n in self.rx])
            np.savez(self.values['out'], **arrays)
            super().close()

    return run_main('probe', 'test subscriber', specs, lambda: [Probe()], argv)


# --------------------------------------------------------------------------- helpers
def _env(ros_env: dict[str, str] | None = None) -> dict[str, str]:
    env = dict(ros_env or os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')])
    return env


def _ros_args(params: dict) -> list[str]:
    from rollover_kinematics.graph.runner import _p
    out = ['--ros-args']
    for name, value in params.items():
        out += _p(name, value)
    return out


def _start(argv: list[str], env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen(argv, env=env, cwd=REPO, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def _stop(proc: subprocess.Popen) -> None:
    """SIGINT, then SIGTERM, then SIGKILL (each with a grace period)."""
    for sig, grace in ((signal.SIGINT, 10), (signal.SIGTERM, 5), (signal.SIGKILL, 5)):
        if proc.poll() is not None:
            return
        proc.send_signal(sig)
        try:
            proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            continue


def play(bag: Path, tmp: Path, player: dict, probe: dict | None = None,
         timeout: float = TIMEOUT_S) -> tuple[int, str, int | None, str, dict]:
    """Run player (+ probe unless probe is None); (player rc, log, probe rc, log, npz)."""
    from rollover_kinematics.graph.runner import child_env
    env = _env(child_env())        # one private domain for both processes
    procs = {}
    out = tmp / 'probe.npz'
    try:
        if probe is not None:
            procs['probe'] = _start([sys.executable, str(Path(__file__).resolve()),
                                     *_ros_args({'out': str(out), **probe})], env)
        params = {'bag': str(bag), 'wait_for_subscribers_s': 60.0, **player}
        if probe is not None:
            params.setdefault('wait_for_nodes', ['probe'])
        procs['player'] = _start([sys.executable, '-m', 'rollover_kinematics.nodes.bag_player',
                                  *_ros_args(params)], env)
        logs = {}
        deadline = time.monotonic() + timeout
        for name in ('player', 'probe'):
            proc = procs.get(name)
            if proc is None:
                continue
            if name == 'probe' and procs['player'].returncode != 0:
                _stop(proc)               # nothing was played: the probe waits in vain
            try:
                logs[name], _ = proc.communicate(timeout=max(1.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _stop(proc)
                logs[name], _ = proc.communicate()
                pytest.fail(f'{name} did not finish in {timeout} s:\n{logs[name][-3000:]}')
    finally:
        for proc in procs.values():
            _stop(proc)
    data = {}
    if out.exists():
        with np.load(out) as npz:
            data = {k: npz[k] for k in npz.files}
    probe_proc = procs.get('probe')
    return (procs['player'].returncode, logs['player'],
            probe_proc.returncode if probe_proc else None, logs.get('probe', ''), data)


def bag_stamps(bag: Path, topic: str = '/imu/data_raw') -> np.ndarray:
    return cdr.decode_imu(read_topic_raw(bag, topic)[1]).stamps_ns


@pytest.fixture(scope='module')
def bags(tmp_path_factory, sim_bag):
    base = tmp_path_factory.mktemp('player')
    short = sim_bag                  # conftest: 1 s at RATE_HZ (10 kHz)
    small = base / 'small'
    simulate_bag(small, 1000.0, 0.5, 'none', 0, validation_position=(0.5, 0.2, 0.1))
    return base, short, small


# --------------------------------------------------------------------------- BagSource
def _source_blocks(bag, topics):
    from rollover_kinematics.io.bag_source import BagSource
    source = BagSource(str(bag), topics)
    return source, list(source.blocks())


def test_source_reads_chunk_by_chunk_in_stamp_order(bags):
    _, short, _ = bags
    source, blocks = _source_blocks(short, ['/imu/data_raw'])
    assert source.fast and source.counts == [10001]
    assert len(blocks) > 1        # several chunks, not the whole bag at once
    assert max(len(b.payloads) for b in blocks) < 10001
    stamps = np.concatenate([b.stamps for b in blocks])
    assert np.array_equal(stamps, bag_stamps(short))
    payloads = [p for b in blocks for p in b.payloads]
    assert payloads == read_topic_raw(short, '/imu/data_raw')[1]


def test_source_merges_topics_by_stamp_and_falls_back_to_rosbags(bags, tmp_path):
    from rosbags.rosbag2 import Writer
    _, _, small = bags
    topics = ['/imu/data_raw', '/imu/validation']
    source, blocks = _source_blocks(small, topics)
    assert source.fast and source.counts == [501, 501]
    stamps = np.concatenate([b.stamps for b in blocks])
    which = np.concatenate([b.which for b in blocks])
    assert np.all(np.diff(stamps) >= 0)
    for k, topic in enumerate(topics):
        assert np.array_equal(stamps[which == k], bag_stamps(small, topic))
    # sqlite3 storage: read through the rosbags Reader
    db3 = tmp_path / 'db3'
    with Writer(db3, version=9) as writer:
        conns = {t: writer.add_connection(t, cdr.IMU, typestore=cdr.jazzy_typestore())
                 for t in topics}
        for topic in reversed(topics):
            log, payloads, _ = read_topic_raw(small, topic)
            for t, p in zip(log.tolist(), payloads):
                writer.write(conns[topic], t, p)
    slow, slow_blocks = _source_blocks(db3, topics)
    assert not slow.fast and slow.counts == [501, 501]
    assert np.array_equal(np.concatenate([b.stamps for b in slow_blocks]), stamps)


def test_source_errors(bags):
    from rollover_kinematics.errors import BagError
    from rollover_kinematics.io.bag_source import BagSource
    _, short, _ = bags
    with pytest.raises(BagError, match=r"no topic '/nope'.*topics present: .*/imu/data_raw"):
        BagSource(str(short), ['/nope'])
    with pytest.raises(BagError, match='type nav_msgs/msg/Odometry, expected sensor_msgs/msg/Imu'):
        BagSource(str(short), ['/truth/odometry'])


# --------------------------------------------------------------------------- player
def test_rate_1_plays_in_real_time(bags, tmp_path):
    _, short, _ = bags
    rc, log, prc, plog, data = play(short, tmp_path, {'rate': 1.0}, {})
    assert rc == 0 and prc == 0, log[-3000:] + plog[-3000:]
    expected = bag_stamps(short)
    assert np.array_equal(data['stamps0'], expected)
    assert data['eos'][0] == len(expected)
    # Real time, from the player's own account (no wall-clock bound on this loaded
    # machine): it cannot have finished before the last sample was due, span after it
    # started playing; being late (load) is allowed and reported.
    span = (expected[-1] - expected[0]) / 1e9
    played = re.search(r'summary: ended; .* in ([0-9.]+) s \(', log)
    assert played is not None, log[-3000:]
    assert float(played.group(1)) >= span - 1e-3, played.group(0)
    assert 'behind real time by up to' in log


def test_rate_0_is_lossless_and_in_order(bags, tmp_path):
    _, short, _ = bags
    # a small in-flight bound: the player waits for the probe's progress reports
    rc, log, prc, plog, data = play(short, tmp_path, {'rate': 0.0, 'max_in_flight': 500,
                                                      'batch_size': 400}, {})
    assert rc == 0 and prc == 0, log[-3000:] + plog[-3000:]
    assert np.array_equal(data['stamps0'], bag_stamps(short))
    assert 'waited for flow control' in log


def test_start_offset_skips_the_first_seconds(bags, tmp_path):
    _, short, _ = bags
    rc, log, prc, plog, data = play(short, tmp_path, {'rate': 0.0, 'start_offset_s': 0.25},
                                    {})
    assert rc == 0 and prc == 0, log[-3000:] + plog[-3000:]
    stamps = bag_stamps(short)
    first = stamps[np.searchsorted(stamps, stamps[0] + 250_000_000)]
    assert data['stamps0'][0] == first
    assert np.array_equal(data['stamps0'], stamps[stamps >= stamps[0] + 250_000_000])
    assert data['eos'][0] == len(data['stamps0'])


def test_loop_shifts_each_pass_by_the_span(bags, tmp_path):
    _, _, small = bags
    topics = ['/imu/data_raw', '/imu/validation']
    rc, log, prc, plog, data = play(small, tmp_path, {'rate': 0.0, 'loop': True, 'loops': 3,
                                                      'topics': topics}, {'topics': topics})
    assert rc == 0 and prc == 0, log[-3000:] + plog[-3000:]
    assert '3 passes' in log
    for k, topic in enumerate(topics):
        stamps = bag_stamps(small, topic)
        shift = stamps[-1] - stamps[0] + 1_000_000       # span + one step (1 kHz)
        expected = np.concatenate([stamps + i * shift for i in range(3)])
        assert np.array_equal(data[f'stamps{k}'], expected), topic
        assert data['eos'][k] == 3 * len(stamps)


def test_loop_forever_sigint(bags, tmp_path):
    """loop without loops: passes go on (stamps increasing) until SIGINT."""
    from rollover_kinematics.graph.runner import child_env
    _, short, _ = bags
    env = _env(child_env())
    out = tmp_path / 'probe.npz'
    probe = _start([sys.executable, str(Path(__file__).resolve()),
                    *_ros_args({'out': str(out), 'stop_after': 25000})], env)
    player = _start([sys.executable, '-m', 'rollover_kinematics.nodes.bag_player',
                     *_ros_args({'bag': str(short), 'rate': 0.0, 'loop': True,
                                 'wait_for_nodes': ['probe'],
                                 'wait_for_subscribers_s': 60.0})], env)
    try:
        plog, _ = probe.communicate(timeout=TIMEOUT_S)
        assert player.poll() is None         # still looping
        player.send_signal(signal.SIGINT)
        log, _ = player.communicate(timeout=30)
    finally:
        _stop(probe)
        _stop(player)
    assert probe.returncode == 0 and player.returncode == 0, plog[-2000:] + log[-2000:]
    with np.load(out) as npz:
        got = npz['stamps0']
    stamps = bag_stamps(short)
    shift = stamps[-1] - stamps[0] + 100_000
    assert len(got) >= 25000
    n = len(got)
    expected = np.concatenate([stamps + i * shift for i in range(n // len(stamps) + 1)])[:n]
    assert np.array_equal(got, expected)
    assert 'summary: playing' in log


def test_loop_through_the_graph(bags, tmp_path):
    """Downstream accepts the passes: output stamps increase, one sample step apart."""
    from rollover_kinematics.graph.runner import run_graph
    _, short, _ = bags
    out = tmp_path / 'out'
    run_graph(short, out, PARAMS, rate=0.0, layout='composed', echo=False, timeout_s=TIMEOUT_S,
              extra={'bag_player': ['-p', 'loop:=true', '-p', 'loops:=2']})
    stamps = bag_stamps(short)
    shift = stamps[-1] - stamps[0] + 100_000
    expected = np.concatenate([stamps, stamps + shift])
    counts = list_topics(out)
    for topic in ('/rollover/odometry', '/rollover/imu_filtered', '/rollover/euler'):
        assert counts[topic][1] == len(expected), topic
    odom = cdr.decode_odometry(read_topic_raw(out, '/rollover/odometry')[1])
    assert np.array_equal(np.sort(odom.stamps_ns), expected)
    assert np.all(np.isfinite(odom.position))


def test_clock_follows_the_stamps(bags, tmp_path):
    _, short, _ = bags
    # use_sim_time on the player too (as a `/**` parameter file sets it): its timer runs
    # on the steady clock, it does not wait for a /clock that only it publishes
    rc, log, prc, plog, data = play(short, tmp_path, {'rate': 1.0, 'clock': True,
                                                      'use_sim_time': True},
                                    {'clock': True, 'use_sim_time': True})
    assert rc == 0 and prc == 0, log[-3000:] + plog[-3000:]
    stamps = bag_stamps(short)
    clock = data['clock'][:, 0]
    assert len(clock) > 10
    assert np.all(np.diff(clock) >= 0)
    assert np.isin(clock, stamps).all()
    assert clock[-1] == stamps[-1]
    # a use_sim_time node's clock follows /clock: within the bag's stamps once started
    sim = data['sim'][:, 0]
    sim = sim[sim > 0]
    assert len(sim) > 0
    assert sim.min() >= stamps[0] and sim.max() <= stamps[-1]
    assert np.all(np.diff(sim) >= 0)


def test_no_subscriber_is_an_error(bags, tmp_path):
    _, short, _ = bags
    rc, log, _, _, _ = play(short, tmp_path, {'wait_for_subscribers_s': 1.0}, None)
    assert rc == 1, log
    last = log.strip().splitlines()[-1]
    assert last.startswith('bag_player: error: not played:'), last
    assert 'nobody subscribes to /imu/data_raw' in last
    assert 'summary: not played' in log


def test_missing_node_is_an_error(bags, tmp_path):
    """A subscriber but not the node the player waits for: the error names that node,
    whether or not the subscriber has matched by then (a loaded machine)."""
    _, short, _ = bags
    rc, log, _, _, _ = play(short, tmp_path, {'wait_for_subscribers_s': 2.0,
                                              'wait_for_nodes': ['no_such_node']}, {})
    assert rc == 1, log
    assert 'no progress report yet from no_such_node' in log.strip().splitlines()[-1]


def test_not_played_names_every_missing_thing(bags, tmp_path):
    """Neither a subscriber nor the awaited node: the error names both."""
    _, short, _ = bags
    rc, log, _, _, _ = play(short, tmp_path, {'wait_for_subscribers_s': 1.0,
                                              'wait_for_nodes': ['no_such_node']}, None)
    assert rc == 1, log
    last = log.strip().splitlines()[-1]
    assert last.startswith('bag_player: error: not played:'), last
    assert 'nobody subscribes to /imu/data_raw' in last
    assert 'no progress report yet from no_such_node' in last, last


if __name__ == '__main__':
    sys.exit(probe_main())
