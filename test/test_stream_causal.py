"""Issue 9, part 4: the streaming graph in causal mode equals reconstruct(filter_mode='causal').

The integrator node learns filter_mode, causal_alignment and sample_rate_hz (in
imu_pipeline the conditioner hands it its sample rate); `run --filter-mode causal` sets
filter_mode on the integrator too. `end_condition: rest` is offline only: refused by the
nodes with causal, a note with zero_phase. Real graphs, private ROS_DOMAIN_ID, loopback.
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip('rclpy')

from test_stream_graph import PARAMS, REPO, _odometry, _run

from rollover_kinematics.commands.simulate import simulate_bag
from rollover_kinematics.core.pipeline import ImuSamples, reconstruct
from rollover_kinematics.io.bag import read_imu
from rollover_kinematics.io.params import load_params


pytestmark = pytest.mark.ros       # ROS 2 nodes on DDS (or rclpy itself)


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory):
    base = tmp_path_factory.mktemp('causal')
    simulate_bag(base / 'sim', 10000.0, 1.0, 'realistic', 0)
    series = read_imu(base / 'sim')
    samples = ImuSamples(series.stamps_ns, series.angular_velocity, series.linear_acceleration)
    return base, reconstruct(samples, load_params(PARAMS)[0], filter_mode='causal').kinematics


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('layout', ['separate', 'composed'])
def test_run_causal_equals_reconstruct_causal(sim_bag, layout):
    base, ref = sim_bag
    out = base / f'out_{layout}'
    proc = _run(str(base / 'sim'), '-o', str(out), '--params', str(PARAMS), '--layout', layout,
                '--filter-mode', 'causal', '--quiet')
    assert proc.returncode == 0, proc.stderr[-4000:]
    odom = _odometry(out)
    order = np.argsort(odom.stamps_ns, kind='stable')
    assert np.array_equal(odom.stamps_ns[order], ref.stamps_ns)
    assert np.abs(odom.position[order] - ref.position_world).max() <= 1e-6
    q = ref.q_world_base[:, [1, 2, 3, 0]]                 # message order x, y, z, w
    dot = np.abs(np.sum(odom.orientation[order] * q, axis=1)).clip(0.0, 1.0)
    assert (2.0 * np.arccos(dot)).max() <= 1e-6


def _node(module: str, *args: str) -> subprocess.Popen:
    from rollover_kinematics.graph.runner import child_env
    return subprocess.Popen([sys.executable, '-m', f'rollover_kinematics.nodes.{module}',
                             '--ros-args', *args], env=child_env(), cwd=REPO,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)


@pytest.mark.parametrize('module', ['imu_conditioner', 'kinematics_integrator', 'composed'])
def test_end_condition_rest_is_refused_with_causal(module):
    proc = _node(module, '-p', 'end_condition:=rest', '-p', 'filter_mode:=causal')
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 2, out[-3000:]
    assert 'Traceback' not in out
    last = out.strip().splitlines()[-1]
    assert 'end_condition rest needs the end of the record' in last, last


@pytest.mark.parametrize('module', ['imu_conditioner', 'kinematics_integrator'])
def test_end_condition_rest_is_a_note_with_zero_phase(module):
    """The node starts, logs the note, and stops on SIGINT."""
    import signal
    import time
    proc = _node(module, '-p', 'end_condition:=rest')
    lines = []
    try:
        deadline = time.monotonic() + 120
        for line in proc.stdout:
            lines.append(line)
            if 'offline only' in line or time.monotonic() > deadline:
                break
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert any('end_condition rest is offline only' in x for x in lines), ''.join(lines)
    assert proc.returncode == 0


def test_the_integrator_refuses_an_unknown_alignment():
    proc = _node('kinematics_integrator', '-p', 'causal_alignment:=sideways')
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 2
    assert "parameter 'causal_alignment' must be one of none, gravity, predict" in out
