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
from rollover_kinematics.core.pipeline import ImuSamples
from rollover_kinematics.core.record import reconstruct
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
@pytest.mark.parametrize('layout', ['separate', 'composed', 'single'])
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


def _rest_statuses(bag) -> dict[str, tuple[int, str]]:
    """{status name: (level, message)} of the at-rest statuses in the bag's data quality."""
    from rollover_kinematics.io import cdr
    from rollover_kinematics.io.bag import read_topic_raw
    (raw,) = read_topic_raw(bag, '/rollover/data_quality')[1]
    array = cdr.jazzy_typestore().deserialize_cdr(bytes(raw),
                                                  'diagnostic_msgs/msg/DiagnosticArray')
    return {s.name: (s.level, s.message) for s in array.status if 'at-rest' in s.name}


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('attitude, warns', [('right', False), ('wrong', True)])
def test_causal_run_reports_the_at_rest_attitude_check_live(sim_bag, tmp_path, attitude,
                                                            warns):
    """Issue 12: when the bias window closes the conditioner checks the attitude against
    the accelerometers (core/rest.py) and says so at once (its log, /diagnostics), WARN
    above rest_attitude_warn_deg; the check is in /rollover/data_quality too. A level start
    given for the dolly's 23 deg platform is 23 deg off."""
    base, _ = sim_bag
    params = PARAMS
    if attitude == 'wrong':
        params = tmp_path / 'level.yaml'
        params.write_text(PARAMS.read_text().replace(
            'initial_orientation_rpy_deg: [23.0, 0.0, 0.0]',
            'initial_orientation_rpy_deg: [0.0, 0.0, 0.0]'))
        assert params.read_text() != PARAMS.read_text()
    out = tmp_path / 'out'
    proc = _run(str(base / 'sim'), '-o', str(out), '--params', str(params),
                '--filter-mode', 'causal')
    assert proc.returncode == 0, proc.stderr[-4000:]
    lines = [x for x in proc.stderr.splitlines()
             if '[imu_conditioner]' in x and 'at-rest attitude check, bias window' in x]
    assert len(lines) == 1, proc.stderr[-4000:]
    assert ('WARNING: at-rest attitude check' in lines[0]) == warns, lines[0]
    assert ('[WARN]' in lines[0]) == warns, lines[0]
    # logged when the bias window closed, before the stream went on
    at = proc.stderr.index(lines[0])
    assert at < proc.stderr.index('[kinematics_integrator]: end of stream'), proc.stderr[-4000:]
    level, message = _rest_statuses(out)['rollover_kinematics: at-rest attitude (bias window)']
    assert level == (1 if warns else 0), message
    angle = float(message.split('differ by ')[1].split(' deg')[0])
    assert (angle > 20.0) if warns else (angle < 3.0), message


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('attitude, warns', [('right', False), ('wrong', True)])
def test_causal_run_checks_the_end_window_when_the_stream_ends_at_rest(tmp_path, attitude,
                                                                       warns):
    """Issue 12, the end window: a simulated ditch roll-over ends at rest; at the end of
    the stream the integrator checks the attitude there (core/rest.RestTail) and says so
    (its log, /diagnostics), WARN above rest_attitude_warn_deg; 10 deg of initial roll
    given wrong are still about that far off at the end."""
    from rollover_kinematics.commands.simulate import write_params_file
    simulate_bag(tmp_path / 'sim', 10000.0, None, 'none', 0, scenario_name='ditch')
    params = tmp_path / 'ditch.yaml'
    write_params_file(params, 'ditch', 10000.0, False)
    if attitude == 'wrong':
        text = params.read_text()
        head, _, rest = text.partition('initial_orientation_rpy_deg: [')
        roll, _, tail = rest.partition(',')
        params.write_text(f'{head}initial_orientation_rpy_deg: [{float(roll) + 10.0},{tail}')
    out = tmp_path / 'out'
    proc = _run(str(tmp_path / 'sim'), '-o', str(out), '--params', str(params),
                '--filter-mode', 'causal')
    assert proc.returncode == 0, proc.stderr[-4000:]
    lines = [x for x in proc.stderr.splitlines()
             if '[kinematics_integrator]' in x and 'at-rest attitude check, end window' in x]
    assert len(lines) == 1, proc.stderr[-4000:]
    assert ('WARNING: at-rest attitude check' in lines[0]) == warns, lines[0]
    angle = float(lines[0].split('differ by ')[1].split(' deg')[0])
    assert (angle > 5.0) if warns else (angle < 1.0), lines[0]
    level, message = _rest_statuses(out)['rollover_kinematics: at-rest attitude (end window)']
    assert level == 0 and 'checked by kinematics_integrator' in message, message
