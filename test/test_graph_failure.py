"""graph/runner.Graph names the node that failed first and why, without ROS: stand-in
node processes that print what the real nodes print and exit as they do."""
from __future__ import annotations

import os
import sys

import pytest

from rollover_kinematics.errors import RunError
from rollover_kinematics.graph.runner import Graph

KILLED = ("import os, signal, time; print('[INFO] [1.0] [imu_conditioner]: offsets estimated', "
          "flush=True); time.sleep(0.3); os.kill(os.getpid(), signal.SIGKILL)")
LOST = ("import sys, time; time.sleep(1.0); print('bag_player: error: consumer /imu_conditioner "
        "went away after taking 3538 of 10001 messages on /imu/data_raw: 6463 lost there', "
        "flush=True); sys.exit(1)")
FULL = ("import sys, time; time.sleep(0.3); print('imu_pipeline: error: out: the disk is full "
        "(ENOSPC)', flush=True); sys.exit(1)")


def _graph(**nodes: str) -> Graph:
    return Graph({name: [sys.executable, '-c', code] for name, code in nodes.items()},
                 env=dict(os.environ), echo=False)


def _failure(graph: Graph) -> str:
    graph.start()
    try:
        with pytest.raises(RunError) as info:
            graph.wait(60.0)
    finally:
        graph.stop()
    return str(info.value)


def test_a_killed_node_is_named_without_quoting_its_last_info_line():
    text = _failure(_graph(imu_pipeline=KILLED))
    assert text == 'node imu_pipeline was killed by SIGKILL (exit status -9)'


def test_the_cause_is_named_and_not_the_publisher_that_lost_its_consumer():
    """The player exits first (it sees its consumer go), the pipeline's full disk is why."""
    slow_full = FULL.replace('time.sleep(0.3)', 'time.sleep(1.5)')
    fast_lost = LOST.replace('time.sleep(1.0)', 'time.sleep(0.2)')
    text = _failure(_graph(imu_pipeline=slow_full, bag_player=fast_lost))
    assert text.startswith('node imu_pipeline exited with status 1: out: the disk is full'), text
