"""Issue 9, part 3: nothing is lost, and a loss is never exit status 0.

* A consumer that is paused (SIGSTOP) for longer than the old 5 s staleness limit is
  still waited for (flow control keeps it as long as its subscription is matched), is
  named in a warning, and once resumed the stream arrives complete.
* A consumer killed mid-stream: its publisher stops waiting for it once DDS drops its
  subscription (participant lease, 20 s with the Fast DDS defaults) and exits 1 naming it
  and how many messages it did not take.
* A publisher killed mid-stream: its consumer ends with a loss report (exit 1) once the
  publisher is gone, instead of waiting for an end of stream forever.

Real processes on a private ROS_DOMAIN_ID, loopback only; no fixed sleeps.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

pytest.importorskip('rclpy')

from test_stream_faults import (
    REPO,
    TIMEOUT_S,
    _check_bag,
    _graph,
    _partial_size,
    kill9,
    remove_dead_shm,
    wait_for,
)

from rollover_kinematics.graph.runner import _p, child_env

pytestmark = pytest.mark.ros       # ROS 2 nodes on DDS (or rclpy itself)

SAMPLES = 30001


@pytest.fixture(scope='module')
def sim(sim_bag_3s):
    return sim_bag_3s                # conftest: 3 s at 10 kHz


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('victim, consumer, layout', [
    ('bag_recorder', '/bag_recorder', 'separate'),      # composed records in process
    ('imu_pipeline', '/imu_conditioner', 'composed')])
def test_a_paused_consumer_is_waited_for_and_named(sim, tmp_path, victim, consumer, layout):
    out = tmp_path / 'out'
    graph = _graph(sim, out, layout, rate=0.0)
    graph.start()
    proc = graph.procs[victim]
    try:
        wait_for(lambda: _partial_size(out) > 2 ** 18, TIMEOUT_S, 'recording to start',
                 graph._note_shm)
        proc.send_signal(signal.SIGSTOP)
        try:
            warned = wait_for(
                lambda: [x for name in graph.tails for x in graph.tails[name]
                         if f'consumer {consumer} has taken nothing' in x],
                60, f'a warning naming {consumer}')
        finally:
            proc.send_signal(signal.SIGCONT)
        graph.wait(TIMEOUT_S)
    finally:
        graph.stop()
    assert 'waiting' in warned[0], warned
    counts = _check_bag(out, SAMPLES)
    assert set(counts.values()) == {SAMPLES}, counts     # nothing lost


def _start(module: str, params: dict, env: dict[str, str]) -> subprocess.Popen:
    args = []
    for name, value in params.items():
        args += _p(name, value)
    return subprocess.Popen([sys.executable, '-m', f'rollover_kinematics.nodes.{module}',
                             '--ros-args', *args], env=env, cwd=REPO,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)


class Lines:
    """The output lines of a process, read on a thread."""

    def __init__(self, proc: subprocess.Popen):
        self.lines: list[str] = []
        self.thread = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self.thread.start()

    def _read(self, proc):
        for line in proc.stdout:
            self.lines.append(line.rstrip())

    def has(self, text: str) -> list[str]:
        return [x for x in list(self.lines) if text in x]


def _pair(sim: Path):
    env = child_env()
    env['PYTHONPATH'] = os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')])
    conditioner = _start('imu_conditioner', {'exit_at_end': True}, env)
    player = _start('bag_player', {'bag': str(sim), 'rate': 1.0,
                                   'wait_for_nodes': ['imu_conditioner'],
                                   'wait_for_subscribers_s': 60.0}, env)
    return player, Lines(player), conditioner, Lines(conditioner)


def _end(*procs: subprocess.Popen) -> None:
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
        proc.wait()


def _kill_one(sim: Path, victim: str) -> tuple[subprocess.Popen, Lines]:
    """Player and conditioner started by hand; `victim` ('player' or 'conditioner')
    SIGKILLed once the stream flows; the survivor waited for (it must end by itself)."""
    player, plog, conditioner, clog = _pair(sim)
    killed, survivor, log = ((player, conditioner, clog) if victim == 'player'
                             else (conditioner, player, plog))
    names: set[str] = set()
    try:
        wait_for(lambda: clog.has('offsets estimated'), TIMEOUT_S, 'the stream to flow')
        names = kill9(killed.pid)
        killed.wait()
        survivor.wait(timeout=120)
        log.thread.join(timeout=10)
    finally:
        _end(player, conditioner)
        remove_dead_shm(names)
    return survivor, log


@pytest.mark.ros
@pytest.mark.slow
def test_a_killed_publisher_ends_its_consumers_stream_with_a_loss_report(sim):
    conditioner, clog = _kill_one(sim, 'player')   # was: waited for the end forever
    assert conditioner.returncode == 1, clog.lines[-20:]
    last = clog.lines[-1]
    assert last.startswith('imu_conditioner: error: the publisher of /imu/data_raw vanished '
                           'without an end of stream after '), last


@pytest.mark.ros
@pytest.mark.slow
def test_a_player_whose_consumer_was_killed_exits_1_naming_it(sim):
    player, plog = _kill_one(sim, 'conditioner')
    assert player.returncode == 1, plog.lines[-20:]      # was 0: the loss went unnoticed
    last = plog.lines[-1]
    assert last.startswith('bag_player: error: consumer /imu_conditioner went away after '
                           'taking '), last
    assert f'of {SAMPLES} messages on /imu/data_raw' in last, last
