"""Faults of the streaming graph: signals to the recorder, kill -9, `recover`, dead nodes.

Real multi-process graphs (loopback-only Fast DDS profile, private ROS_DOMAIN_ID) on a
simulated 10 kHz bag played in real time (so that there is a "mid-run" to act in). No
fixed sleeps: every wait is on a condition with a timeout. Processes killed with SIGKILL
leave Fast DDS shared-memory segments behind: those are removed (graph/shm.remove_dead_shm:
only segments nobody holds any more).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip('rclpy')

from rollover_kinematics.graph.runner import Graph, RunError, child_env, graph_commands
from rollover_kinematics.graph.shm import fastdds_shm_names, remove_dead_shm
from rollover_kinematics.io import cdr
from rollover_kinematics.io.bag import list_topics, read_topic_raw

pytestmark = pytest.mark.ros       # ROS 2 nodes on DDS (or rclpy itself)

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / 'config' / 'j2114_dolly.yaml'
TIMEOUT_S = 180
OUTPUT_TOPICS = {
    '/rollover/imu_filtered': cdr.decode_imu,
    '/rollover/odometry': cdr.decode_odometry,
    '/rollover/accel': cdr.decode_accel_stamped,
    '/rollover/accel_body': cdr.decode_accel_stamped,
    '/rollover/euler': cdr.decode_vector3_stamped,
}


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')])
    return env


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'rollover_kinematics', *args], cwd=REPO,
                          env=_env(), capture_output=True, text=True, timeout=timeout)


POLL_S = 0.02   # how often wait_for checks its condition


def wait_for(condition, timeout: float, what: str, poll=None):
    """Wait until `condition()` is true (checked every POLL_S), failing after `timeout`."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        if poll is not None:
            poll()
        time.sleep(POLL_S)
    pytest.fail(f'timed out after {timeout} s waiting for {what}')


def _partials(out: Path) -> list[Path]:
    """The recorder's partial folders: beside `out`, or in run's staging folder."""
    return sorted(list(out.parent.glob(f'{out.name}.partial-*'))
                  + list(out.parent.glob(f'.{out.name}.run-*/{out.name}.partial-*')))


def _partial_size(out: Path) -> int:
    return sum(f.stat().st_size for p in _partials(out) for f in p.glob('*.mcap'))


def _alive(pid: int) -> bool:
    try:
        state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except OSError:
        return False
    return state != 'Z'


def _children(pid: int) -> dict[int, str]:
    """{pid: cmdline} of the live child processes of pid."""
    out = {}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / 'stat').read_text().rsplit(')', 1)[1].split()
            if int(stat[1]) == pid:
                out[int(entry.name)] = (entry / 'cmdline').read_bytes().replace(
                    b'\0', b' ').decode()
        except (OSError, ValueError, IndexError):
            continue
    return out


def kill9(pid: int) -> set[str]:
    """SIGKILL pid; returns the Fast DDS segments it used (to remove once it is gone)."""
    names = fastdds_shm_names(pid)
    os.kill(pid, signal.SIGKILL)
    return names


def dead_segments(names: set[str]) -> list[str]:
    """Segments of a killed process still there and held by nobody (not cleaned up)."""
    import fcntl
    out = []
    for base in sorted(names):
        try:
            fd = os.open(Path('/dev/shm') / f'{base}_el', os.O_RDWR)
        except OSError:
            continue                     # removed
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            out.append(base)
            fcntl.flock(fd, fcntl.LOCK_UN)
        except OSError:
            pass                         # held: in use by a live process
        finally:
            os.close(fd)
    return out


@pytest.fixture(scope='module')
def sim(sim_bag_3s):
    return sim_bag_3s                # conftest: 3 s at 10 kHz


def _graph(bag: Path, out: Path, layout: str = 'composed', rate: float = 1.0) -> Graph:
    commands = graph_commands(bag, out, PARAMS, rate, None, 0.0, layout)
    return Graph(commands, child_env(), echo=False, require_end=True)


def _check_bag(out: Path, sent: int, complete_summary: bool = True) -> dict[str, int]:
    """Read `out` with rosbags and mcap: topics, counts <= sent, stamps, payloads."""
    from mcap.reader import make_reader
    topics = list_topics(out)                           # rosbags
    counts = {}
    for topic, decode in OUTPUT_TOPICS.items():
        assert topic in topics, (topic, topics)
        _, count = topics[topic]
        assert 0 < count <= sent, (topic, count)
        log, payloads, _ = read_topic_raw(out, topic)
        assert len(payloads) == count
        stamps = decode(payloads).stamps_ns                 # payloads decode
        assert np.all(np.diff(stamps) > 0), topic        # stamps increase
        assert np.all(np.diff(log) >= 0)
        counts[topic] = count
    # the mcap library: summary, and every message readable in order
    with next(out.glob('*.mcap')).open('rb') as file:
        reader = make_reader(file)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count >= sum(counts.values())
        per_topic: dict[str, int] = {}
        for _, channel, message in reader.iter_messages():
            per_topic[channel.topic] = per_topic.get(channel.topic, 0) + 1
            assert message.data[:4] == b'\x00\x01\x00\x00'     # CDR little endian
    for topic, count in counts.items():
        assert per_topic[topic] == count
    return counts


# The process that records: the recorder (separate layout), imu_pipeline's in-process
# recording (composed and single layouts).
RECORDERS = [('separate', 'bag_recorder'), ('composed', 'imu_pipeline'), ('single', 'imu_pipeline')]


# --------------------------------------------------------------------------- signals
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize('layout,recorder', RECORDERS)
def test_recorder_closes_a_complete_bag_on_signal_mid_run(sim, tmp_path, sig, layout,
                                                          recorder):
    """SIGINT/SIGTERM to the recording process while it writes: a complete, readable
    bag; run (require_end) reports the node that stopped before the end of the stream."""
    out = tmp_path / 'out'
    graph = _graph(sim, out, layout)
    graph.start()
    try:
        wait_for(lambda: _partial_size(out) > 3 * 2 ** 21, TIMEOUT_S,
                 'the recording to write 6 MB', graph._note_shm)
        graph.procs[recorder].send_signal(sig)
        with pytest.raises(RunError, match=rf'node {recorder} exited .status 0. before the '
                                           r'end of the stream'):
            graph.wait(TIMEOUT_S)
    finally:
        graph.stop()
    assert graph.procs[recorder].returncode == 0
    assert (out / 'metadata.yaml').is_file() and not _partials(out)
    counts = _check_bag(out, 30001)
    assert max(counts.values()) < 30001        # stopped mid-run
    assert all(p.poll() is not None for p in graph.procs.values())
    assert any('summary:' in line for line in graph.tails[recorder])


# --------------------------------------------------------------------------- kill -9
@pytest.mark.slow
@pytest.mark.parametrize('layout,recorder', RECORDERS)
def test_recorder_kill9_leaves_a_recoverable_partial(sim, tmp_path, layout, recorder):
    out = tmp_path / 'out'
    graph = _graph(sim, out, layout)
    graph.start()
    names: set[str] = set()
    try:
        wait_for(lambda: _partial_size(out) > 3 * 2 ** 21, TIMEOUT_S,
                 'the recording to write 6 MB', graph._note_shm)
        names = kill9(graph.procs[recorder].pid)
        with pytest.raises(RunError, match=f'node {recorder} was killed by SIGKILL'):
            graph.wait(TIMEOUT_S)
    finally:
        graph.stop()
        left = dead_segments(names)
        remove_dead_shm(names)
    assert names and not left, left          # Graph.stop removed them
    assert all(p.poll() is not None for p in graph.procs.values())
    assert not out.exists()
    partials = _partials(out)
    assert len(partials) == 1 and not (partials[0] / 'metadata.yaml').exists()
    partial = partials[0]

    # the unfinished file is not a readable bag as it is
    from rollover_kinematics.io.bag import BagError
    with pytest.raises(BagError):
        list_topics(partial)

    recovered = tmp_path / 'recovered'
    proc = _cli('recover', str(partial), '-o', str(recovered))
    assert proc.returncode == 0, proc.stderr
    assert str(recovered) in proc.stdout and '/rollover/odometry' in proc.stdout
    assert not partial.exists()
    counts = _check_bag(recovered, 30001)
    assert max(counts.values()) < 30001

    # an existing output is refused unless --force
    again = tmp_path / 'again.partial-x'
    again.mkdir()
    (again / 'again.mcap').write_bytes((next(recovered.glob('*.mcap'))).read_bytes()[:2 ** 20])
    proc = _cli('recover', str(again), '-o', str(recovered))
    assert proc.returncode == 2 and 'exists already, not overwriting (use --force' in proc.stderr, \
        proc.stderr
    proc = _cli('recover', str(again), '-o', str(recovered), '--force')
    assert proc.returncode == 0, proc.stderr
    assert (recovered / 'metadata.yaml').is_file() and not again.exists()


def test_recover_errors(sim, tmp_path):
    proc = _cli('recover', str(tmp_path / 'nope.partial-1'))
    assert proc.returncode == 2 and 'does not exist' in proc.stderr
    proc = _cli('recover', str(sim))
    assert proc.returncode == 2 and 'complete bag, nothing to recover' in proc.stderr
    empty = tmp_path / 'x.partial-1'
    empty.mkdir()
    proc = _cli('recover', str(empty))
    assert proc.returncode == 2 and 'exactly one .mcap file' in proc.stderr
    (empty / 'x.mcap').write_bytes(b'not an mcap file')
    proc = _cli('recover', str(empty))
    assert proc.returncode == 2 and 'not an MCAP file' in proc.stderr, proc.stderr
    odd = tmp_path / 'odd'
    odd.mkdir()
    (odd / 'odd.mcap').write_bytes(b'')
    proc = _cli('recover', str(odd))
    assert proc.returncode == 2 and 'give the output with -o' in proc.stderr
    assert proc.stderr.count('\n') == 1      # one line, no traceback


@pytest.mark.slow
@pytest.mark.parametrize('layout,victim', [('composed', 'imu_pipeline'),
                                           ('separate', 'kinematics_integrator')])
def test_run_names_a_node_killed_mid_run(sim, tmp_path, layout, victim):
    """kill -9 of a node mid-run: run exits 1 naming it, the others are stopped."""
    module = {'imu_pipeline': 'nodes.composed',
              'kinematics_integrator': 'nodes.kinematics_integrator'}[victim]
    out = tmp_path / 'out'
    run = subprocess.Popen(
        [sys.executable, '-m', 'rollover_kinematics', 'run', str(sim), '-o', str(out),
         '--params', str(PARAMS), '--layout', layout, '--rate', '1.0'],
        cwd=REPO, env=_env(), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, start_new_session=True)
    names: set[str] = set()
    nodes: dict[int, str] = {}
    try:
        wait_for(lambda: _partial_size(out) > 2 ** 21, TIMEOUT_S, 'recording to start')
        nodes = _children(run.pid)
        assert len(nodes) == (2 if layout == 'composed' else 4), nodes   # player + graph
        pid = next(p for p, cmd in nodes.items() if f'rollover_kinematics.{module} ' in cmd)
        names = kill9(pid)
        _, err = run.communicate(timeout=TIMEOUT_S)
    finally:
        if run.poll() is None:
            run.send_signal(signal.SIGINT)
            try:
                run.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                run.kill()
                run.communicate()
        left = dead_segments(names)
        remove_dead_shm(names)
    assert run.returncode == 1, err[-3000:]
    last = err.strip().splitlines()[-1]
    assert last.startswith(f'rollover-kinematics run: error: node {victim} was killed by '
                           'SIGKILL'), last
    assert not any(_alive(p) for p in nodes), 'node processes remain'
    assert not out.exists()
    assert names and not left, left          # run removed them itself
