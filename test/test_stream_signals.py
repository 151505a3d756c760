"""Issue 9, part 1: every signal that ends `run` stops its nodes; nothing is left hidden.

SIGINT, SIGTERM (timeout, kill, systemd) and SIGHUP (a closed terminal) to `run` stop its
nodes as SIGINT does and leave OUT.incomplete (never a bag hidden in the staging folder);
a SIGKILLed `run` has its nodes notice (PR_SET_PDEATHSIG and a parent-pid check) and
stop, its recorder moving the bag to OUT.incomplete itself. (SIGKILL of a node: run names
it and stops the others, test_stream_faults.test_run_names_a_node_killed_mid_run.)
SIGTERM during `reconstruct` or `export` leaves no partial file. Real graphs on a private
ROS_DOMAIN_ID, loopback only; no fixed sleeps: every wait is on a condition with a
timeout.
"""
from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip('rclpy')

from test_stream_faults import (
    PARAMS,
    REPO,
    TIMEOUT_S,
    _alive,
    _children,
    _env,
    _partial_size,
    wait_for,
)

from rollover_kinematics.io.bag import list_topics


pytestmark = pytest.mark.ros       # ROS 2 nodes on DDS (or rclpy itself)


@pytest.fixture(scope='module')
def sim(sim_bag_3s):
    return sim_bag_3s                # conftest: 3 s at 10 kHz


def _start_run(sim: Path, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, '-m', 'rollover_kinematics', 'run', str(sim), '-o', str(out),
         '--params', str(PARAMS), '--rate', '1.0', '--quiet', *extra],
        cwd=REPO, env=_env(), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, start_new_session=True)


def _recording(run: subprocess.Popen, out: Path) -> dict[int, str]:
    """Wait until the recorder has written a chunk; the node processes of `run`."""
    wait_for(lambda: _partial_size(out) > 2 ** 20 or run.poll() is not None, TIMEOUT_S,
             'recording to start')
    assert run.poll() is None, run.communicate()
    nodes = _children(run.pid)
    assert len(nodes) == 2, nodes            # player, imu_pipeline (recording in process)
    return nodes


def _finish(run: subprocess.Popen) -> None:
    if run.poll() is None:
        run.kill()
        run.communicate()


def _nothing_hidden(out: Path) -> None:
    """OUT.incomplete is a readable bag; no staging folder, no OUT."""
    aside = out.with_name(out.name + '.incomplete')
    assert (aside / 'metadata.yaml').is_file()
    assert '/rollover/odometry' in list_topics(aside)
    assert not out.exists()
    assert not list(out.parent.glob(f'.{out.name}.run-*')), list(out.parent.iterdir())


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_signal_to_run_stops_its_nodes_and_leaves_out_incomplete(sim, tmp_path, sig):
    out = tmp_path / 'out'
    run = _start_run(sim, out)
    try:
        nodes = _recording(run, out)
        run.send_signal(sig)
        _, err = run.communicate(timeout=TIMEOUT_S)
    finally:
        _finish(run)
    assert run.returncode == 128 + sig, err[-3000:]
    assert 'Traceback' not in err, err[-3000:]
    last = err.strip().splitlines()[-1]
    assert last.startswith(f'rollover-kinematics run: interrupted by {sig.name} '
                           '(incomplete output moved to'), last
    assert not any(_alive(p) for p in nodes), 'node processes remain'
    _nothing_hidden(out)


@pytest.mark.ros
@pytest.mark.slow
def test_the_nodes_of_a_sigkilled_run_stop_and_leave_out_incomplete(sim, tmp_path):
    out = tmp_path / 'out'
    run = _start_run(sim, out)
    try:
        nodes = _recording(run, out)
        run.kill()
        run.communicate(timeout=60)
        wait_for(lambda: not any(_alive(p) for p in nodes), 60, 'the nodes to stop')
    finally:
        _finish(run)
        for pid in nodes if 'nodes' in locals() else ():
            if _alive(pid):
                import os
                os.kill(pid, signal.SIGKILL)
    _nothing_hidden(out)


SIGTERM_INSIDE = """
import os, signal, sys, time
{patch}
from rollover_kinematics.commands.main import main
sys.exit(main(sys.argv[1:]))
"""
# Deterministic: the process sends itself SIGTERM while its partial output exists (the
# sleep only bounds the wait for the handler, which interrupts it at once).
PATCH_RECONSTRUCT = """
from rollover_kinematics.io import mcap_writer
queue = mcap_writer.Rosbag2McapWriter._queue
def _queue(self, *args, **kwargs):
    print('scratch:', sorted(os.listdir(os.environ['TMPDIR'])), file=sys.stderr, flush=True)
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(5)
    return queue(self, *args, **kwargs)
mcap_writer.Rosbag2McapWriter._queue = _queue
"""
PATCH_EXPORT = """
chmod = os.chmod
def _chmod(path, *args, **kwargs):
    if str(path).endswith('.partial'):          # the written temporary file
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)
    return chmod(path, *args, **kwargs)
os.chmod = _chmod
"""


@pytest.mark.parametrize('command', ['reconstruct', 'export'])
def test_sigterm_during_a_batch_command_leaves_no_partial_output(sim, tmp_path, command):
    recon = tmp_path / 'recon'
    if command == 'reconstruct':
        args, patch, out = ['reconstruct', str(sim), '-o', str(recon), '--params',
                            str(PARAMS)], PATCH_RECONSTRUCT, recon
    else:
        done = subprocess.run([sys.executable, '-m', 'rollover_kinematics', 'reconstruct',
                               str(sim), '-o', str(recon), '--params', str(PARAMS)],
                              cwd=REPO, env=_env(), capture_output=True, text=True,
                              timeout=TIMEOUT_S)
        assert done.returncode == 0, done.stderr
        out = tmp_path / 'series.csv'
        args, patch = ['export', str(recon), '--format', 'csv', '-o', str(out)], PATCH_EXPORT
    scratch = tmp_path / 'scratch'          # reconstruct's scratch files (TMPDIR)
    scratch.mkdir()
    before = set(tmp_path.iterdir())
    proc = subprocess.run([sys.executable, '-c', SIGTERM_INSIDE.format(patch=patch), *args],
                          cwd=REPO, env=_env() | {'TMPDIR': str(scratch)},
                          capture_output=True, text=True, timeout=TIMEOUT_S)
    assert proc.returncode == 128 + signal.SIGTERM, proc.stderr[-3000:]
    assert proc.stderr.strip().splitlines()[-1] == \
        f'rollover-kinematics {command}: interrupted by SIGTERM', proc.stderr[-3000:]
    assert 'Traceback' not in proc.stderr
    assert not out.exists()
    assert set(tmp_path.iterdir()) == before, sorted(set(tmp_path.iterdir()) - before)
    if command == 'reconstruct':            # its scratch directory was there, and is gone
        assert "scratch: ['rollover-kinematics-" in proc.stderr, proc.stderr[-3000:]
        assert list(scratch.iterdir()) == []


def test_ctrl_c_while_parsing_is_one_line(tmp_path):
    """SIGINT before the command runs (here: while the parser is built): one line."""
    code = """
import os, signal, sys
from rollover_kinematics.commands import main as m
build = m.build_parser
def _build():
    os.kill(os.getpid(), signal.SIGINT)
    return build()
m.build_parser = _build
sys.exit(m.main(['simulate', '--help']))
"""
    proc = subprocess.run([sys.executable, '-c', code], cwd=REPO, env=_env(),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr.strip() == 'rollover-kinematics: interrupted by SIGINT', proc.stderr
