"""examples/occupant_probe.py, a plain downstream node, beside the live graph: rate 1.0,
causal filter, publish_rate_hz 1000, composed (the live output paced, live_pace 1.5, as
`run` sets it). As written (the ros2/examples default QoS `10`: reliable, volatile, keep
last 10), with the graph started as its docstring says: waiting for its subscriptions
(wait_for_subscribers) and held by its stamped results (ack_topics: at most 10 outputs
past the last stamp it published; without, it got 2210-2381 of 2501 composed and
2359-2470 single here, bench/probe_live.py). And with the graph's own QoS (reliable,
transient-local, keep last 4000: bench/probe_live.py --as-probe tl4000), which needs
neither. And with `10` made to fall behind (it sleeps 30 ms after every 400 messages,
bench/probe_live.py --stall): held by its acknowledgements it still gets every message;
without (the control that shows the stalls bite) it loses hundreds.

It must receive every message the integrator publishes (its count equals the integrator's
end-of-stream count) and publish the head's acceleration by the rigid-body formula of
core/points.py. A listener (this file run as a script) records its output and the
end-of-stream messages. The stream must stay live beside it: no sample published more than
LIVE_LAG_S after the player sent it (the nodes' traces, ROLLOVER_KINEMATICS_TRACE_DIR);
a consumer that does not report progress held the pipeline for 5 s, a 3.5 s stall
mid-stream. No fixed sleeps: every wait is on a condition with a timeout.
"""
from __future__ import annotations

import re
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip('rclpy')

from test_stream_faults import wait_for  # conditions with a timeout, no fixed sleeps

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / 'config' / 'j2114_dolly.yaml'
PROBE = REPO / 'examples' / 'occupant_probe.py'
BENCH = REPO / 'bench' / 'probe_live.py'     # --as-probe QOS: the example with another QoS
HEAD = (0.0, 0.35, 0.6)
OUTPUT = '/occupant/head/accel'
TIMEOUT_S = 240
STALL = '30:400'     # the stalling probe: 30 ms asleep after every 400 messages
LIVE_LAG_S = 2.0     # normal: the bias window's 0.3 s, caught up at 1.5x; the stall was 3.5 s


def _last(lines, pattern: str):
    found = [m for m in (re.search(pattern, x) for x in lines) if m]
    return found[-1] if found else None


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('qos', ['default', 'data', 'stalling', 'stalling, no ack'])
def test_occupant_probe_gets_every_message_and_the_rigid_body_acceleration(tmp_path, qos):
    """qos 'default': the example as it is (`10`), the graph started with
    --wait-for-subscribers on its two topics and --ack-topic on its output. 'data': its
    subscriptions given the graph's QoS (bench/probe_live.py --as-probe tl4000), the graph
    waiting for nothing. 'stalling': `10` with a 30 ms sleep after every 400 messages,
    as 'default'; 'stalling, no ack': the same without --ack-topic, which must lose."""
    from rollover_kinematics.commands.simulate import simulate_bag
    from rollover_kinematics.core import quaternion as quat
    from rollover_kinematics.core.points import relative_acceleration_base
    from rollover_kinematics.graph.downstream import Downstream
    from rollover_kinematics.graph.runner import Graph, child_env, graph_commands
    from rollover_kinematics.io import cdr, outputs
    from rollover_kinematics.io.bag import read_topic_raw
    from rollover_kinematics.nodes.stream_stats import TRACE_ENV

    simulate_bag(tmp_path / 'sim', 10000.0, 2.5, 'none', 0)
    env = child_env()
    heard = tmp_path / 'heard.npz'
    probe = {'default': [str(PROBE)], 'data': [str(BENCH), '--as-probe', 'tl4000']}.get(
        qos, [str(BENCH), '--as-probe', '10', '--stall', STALL])
    side = Graph({
        'occupant_probe': [sys.executable, *probe, '--ros-args', '-p',
                           f'head_position_base:={list(HEAD)}'],
        'listener': [sys.executable, __file__, str(heard)]}, env, echo=False)
    trace = tmp_path / 'trace'
    wait = (outputs.ODOMETRY_TOPIC, outputs.ACCEL_TOPIC) if qos != 'data' else ()
    downstream = Downstream(wait, ack_topics=(OUTPUT,) if qos in ('default', 'stalling')
                            else ())
    graph = Graph(graph_commands(tmp_path / 'sim', tmp_path / 'rec', PARAMS, 1.0, 'causal',
                                 1000.0, 'composed', downstream=downstream),
                  {**env, TRACE_ENV: str(trace)},
                  echo=False, require_end=True)
    side.start()
    try:
        wait_for(lambda: all(any(word in x for x in side.tails[name]) for name, word in
                             (('occupant_probe', 'head at'), ('listener', 'listening')))
                 or any(p.poll() is not None for p in side.procs.values()), 120,
                 'the probe and the listener to start')
        t0 = time.monotonic()
        graph.start()
        graph.wait(TIMEOUT_S)
        t_graph = time.monotonic() - t0
        try:
            wait_for(lambda: side.procs['listener'].poll() is not None, 120, 'the listener')
        except pytest.fail.Exception:     # say what each had heard (a rare CI failure)
            pytest.fail('the listener did not finish in 120 s; the last lines of ' + '\n'.join(
                f'{name}:\n' + '\n'.join(list(tails[name])[-12:])
                for tails in (side.tails, graph.tails) for name in tails))
        side.procs['occupant_probe'].send_signal(signal.SIGINT)
        side.procs['occupant_probe'].wait(timeout=60)
        side.pumps['occupant_probe'].join(timeout=10)
    finally:
        graph.stop()
        side.stop()
    assert side.procs['listener'].returncode == 0, '\n'.join(side.tails['listener'])
    summary = _last(side.tails['occupant_probe'], r'occupant_probe: received (\d+) odometry, '
                                                  r'(\d+) accel; published (\d+)')
    assert summary, '\n'.join(side.tails['occupant_probe'])
    odometry_n, accel_n, published = (int(v) for v in summary.groups())

    data = np.load(heard)
    announced = dict(zip(data['eos_topics'].tolist(), data['eos_counts'].tolist()))
    print(f'\nprobe: received {odometry_n} odometry, {accel_n} accel, published {published}; '
          f'integrator announced {announced}; listener heard {len(data["rows"])}; graph '
          f'{t_graph:.1f} s')
    if qos == 'stalling, no ack':      # keep last 10 overrun at each stall
        assert odometry_n < announced[outputs.ODOMETRY_TOPIC] - 100
        return
    assert odometry_n == announced[outputs.ODOMETRY_TOPIC] > 2000      # 2.5 s at 1 kHz
    assert accel_n == announced[outputs.ACCEL_TOPIC] == odometry_n
    assert published == odometry_n == len(data['rows'])

    # live: each sample published within LIVE_LAG_S of the player's sending it
    sent_stamps, sent_t = np.load(trace / 'bag_player.npz')['sent']
    out_stamps, out_t = np.load(trace / 'kinematics_integrator.npz')['published']
    lag_s = (out_t - sent_t[np.searchsorted(sent_stamps, out_stamps)]) / 1e9
    print(f'player -> published lag: median {np.median(lag_s):.3f} s, max {lag_s.max():.3f} s')
    assert len(out_stamps) == odometry_n and lag_s.max() < LIVE_LAG_S, lag_s.max()

    # the rigid-body formula of core/points.py on what was recorded (imu_pipeline records
    # every result; the probe got the published ones, every k-th: the same messages)
    out = cdr.decode_accel_stamped(cdr.CdrBlock(data['rows']))
    odometry = cdr.decode_odometry(read_topic_raw(tmp_path / 'rec', outputs.ODOMETRY_TOPIC)[1])
    accel = cdr.decode_accel_stamped(read_topic_raw(tmp_path / 'rec', outputs.ACCEL_TOPIC)[1])
    assert np.array_equal(accel.stamps_ns, odometry.stamps_ns)
    at = np.searchsorted(odometry.stamps_ns, np.sort(out.stamps_ns))
    assert np.array_equal(odometry.stamps_ns[at], np.sort(out.stamps_ns))
    odometry = cdr.OdometryArrays(*(v[at] if isinstance(v, np.ndarray) and len(v) ==
                                    len(accel.stamps_ns) else v for v in odometry))
    accel = cdr.AccelStampedArrays(*(v[at] if isinstance(v, np.ndarray) and len(v) ==
                                     len(accel.stamps_ns) else v for v in accel))
    order = np.argsort(out.stamps_ns)
    q = outputs.wxyz(odometry.orientation)
    alpha_base = quat.rotate_inverse(q, accel.angular)
    expected = accel.linear + quat.rotate(
        q, relative_acceleration_base(odometry.angular, alpha_base, np.array(HEAD)))
    assert out.frame_id == 'world'
    np.testing.assert_allclose(out.linear[order], expected, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(out.angular[order], accel.angular)
    assert np.abs(expected - accel.linear).max() > 1.0    # the head is not the CG


def listen(path: str) -> int:
    """Record /occupant/head/accel (raw CDR; volatile, as the probe publishes: 'listening'
    once matched with it) and the end-of-stream messages into `path`; stop once every
    output the integrator announced has come, or when after its end of stream nothing has
    come for 10 s."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import AccelStamped
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    rclpy.init()
    node = rclpy.create_node('occupant_listener')
    rows: list[bytes] = []
    announced: dict[str, int] = {}
    output = node.create_subscription(AccelStamped, OUTPUT, rows.append, QoSProfile(
        depth=20000, reliability=ReliabilityPolicy.RELIABLE), raw=True)

    def on_eos(msg) -> None:
        if msg.name.endswith('kinematics_integrator'):
            announced.update({kv.key: int(kv.value) for kv in msg.values})
    node.create_subscription(DiagnosticStatus, '/rollover/end_of_stream', on_eos, QoSProfile(
        depth=100, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    while rclpy.ok() and not output.get_publisher_count():
        rclpy.spin_once(node, timeout_sec=0.05)
    print('listening', flush=True)
    heard, last_new = 0, time.monotonic()
    said = time.monotonic()
    try:
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.05)
            if time.monotonic() - said > 5.0:
                said = time.monotonic()
                print(f'listener: heard {len(rows)}, announced {announced}', flush=True)
            if len(rows) != heard:
                heard, last_new = len(rows), time.monotonic()
            if announced and len(rows) >= announced.get('/rollover/odometry', 0):
                reason = 'all announced'
                break
            if announced and time.monotonic() - last_new > 10.0:
                reason = 'nothing new for 10 s'
                break
        else:
            reason = 'shut down'
        print(f'listener: {reason}: heard {len(rows)}, announced {announced}', flush=True)
    finally:
        np.savez(path, rows=np.frombuffer(b''.join(rows), np.uint8).reshape(len(rows), -1)
                 if rows else np.zeros((0, 0), np.uint8),
                 eos_topics=np.array(list(announced), dtype=str),
                 eos_counts=np.array(list(announced.values()), dtype=np.int64))
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(listen(sys.argv[1]))
