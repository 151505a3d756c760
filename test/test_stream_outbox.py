"""Flow control with a bounded history: input taken in the tick (PolledSubscription),
results published in slices that fit (Outbox), max_in_flight below the data depth.

The DDS cases run on a private ROS_DOMAIN_ID with the loopback-only Fast DDS profile.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rollover_kinematics.nodes.publishing import Outbox

REPO = Path(__file__).resolve().parents[1]


def test_outbox_publishes_at_most_the_room_in_order():
    got: list[list[bytes]] = [[], []]
    box = Outbox([got[0].append, got[1].append])
    rows = np.arange(40, dtype=np.uint8).reshape(10, 4)
    box.put([rows, rows + 100], np.arange(10))
    box.put([rows[:3], rows[:3] + 100], np.arange(10, 13))
    assert len(box) == 13
    assert box.send(4).tolist() == [0, 1, 2, 3]
    assert box.send(0).tolist() == [] and len(box) == 9
    times: list[int] = []
    assert box.send(8, times).tolist() == [4, 5, 6, 7, 8, 9, 10, 11]
    assert len(times) == 8 and len(box) == 1
    assert box.send(100).tolist() == [12] and not box
    assert got[0] == [bytes(r) for r in rows] + [bytes(r) for r in rows[:3]]
    assert got[1] == [bytes(r + 100) for r in rows] + [bytes(r + 100) for r in rows[:3]]


def test_a_paced_outbox_spreads_a_backlog_and_lets_the_live_edge_through():
    """live_pace: a backlog of 0.3 s of 1 kHz results (the bias window's) goes out at 1.5 s
    of stamps per s of wall time, not at once; once caught up, rows go as they come; no
    credit is saved up while nothing waits (a later backlog is spread too). A fake clock."""
    now = [0]
    got: list[bytes] = []
    box = Outbox([got.append], pace=1.5, clock=lambda: now[0])
    ms = 1_000_000
    stamps = np.arange(300) * ms                      # 0.3 s of results at 1 kHz
    box.put([np.zeros((300, 4), np.uint8)], stamps)
    assert box.send(10_000).tolist() == [0]           # the first at once
    sent = 1
    while box:
        now[0] += 2 * ms                              # a 2 ms tick
        out = box.send(10_000)
        assert len(out) <= 3, out                     # 1.5 x 2 ms of stamps per tick
        sent += len(out)
    assert sent == 300 and len(got) == 300
    assert now[0] == 200 * ms                         # 0.3 s of stamps / 1.5 (not 0)
    # caught up: the live edge (2 ms of stamps per 2 ms tick) goes out as it comes
    for k in range(5):
        now[0] += 2 * ms
        box.put([np.zeros((2, 4), np.uint8)], (300 + 2 * k + np.arange(2)) * ms)
        assert len(box.send(10_000)) == 2
    # idle for 1 s, then a stall's backlog of 0.1 s: spread again, not released at once
    now[0] += 1000 * ms
    box.put([np.zeros((100, 4), np.uint8)], (400 + np.arange(100)) * ms)
    assert len(box.send(10_000)) <= 2
    while box:
        now[0] += 2 * ms
        box.send(10_000)
    # the next stream (a node left running) starts at lower stamps: its bias-window
    # backlog is paced too (it went out at once: the edge was the last stream's)
    now[0] += 2 * ms
    box.put([np.zeros((300, 4), np.uint8)], np.arange(300) * ms)
    assert box.send(10_000).tolist() == [0]
    now[0] += 2 * ms
    assert len(box.send(10_000)) <= 3
    # unpaced (replay): everything the room allows
    plain = Outbox([got.append])
    plain.put([np.zeros((300, 4), np.uint8)], stamps)
    assert len(plain.send(10_000)) == 300


@pytest.fixture
def ros_context():
    pytest.importorskip('rclpy')
    import rclpy

    from rollover_kinematics.graph.ros_env import loopback_ros_env
    saved = dict(os.environ)
    os.environ.update(loopback_ros_env())
    context = rclpy.Context()
    rclpy.init(context=context, args=['--ros-args', '-r', '/remapped:=/imu/x'])
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)
        os.environ.clear()
        os.environ.update(saved)


@pytest.mark.ros
@pytest.mark.parametrize('private_api', [True, False])
def test_polled_subscription_takes_what_waits_and_no_executor_sees_it(ros_context,
                                                                      monkeypatch,
                                                                      private_api):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Imu

    from rollover_kinematics.nodes import publishing
    from rollover_kinematics.nodes.qos import data_qos
    if not private_api:      # rclpy without the private API: a helper node, never spun
        def missing(*_):
            raise AttributeError('no _rclpy.Subscription')
        monkeypatch.setattr(publishing, '_private_subscription', missing)
    node = rclpy.create_node('polled', context=ros_context)
    sub = publishing.PolledSubscription(node, Imu, '/remapped', data_qos())
    assert sub.topic_name == '/imu/x'                        # remapped the ROS way
    assert (sub.helper is None) == private_api
    pub = node.create_publisher(Imu, '/imu/x', data_qos())
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    for i in range(5):
        msg = Imu()
        msg.header.stamp.sec = i
        pub.publish(msg)
    executor.spin_once(timeout_sec=0.05)                    # no callback to run
    messages: list[bytes] = []
    times: list[int] = []
    deadline = time.monotonic() + 10
    while len(messages) < 5 and time.monotonic() < deadline:
        sub.take(3, messages, times)
    assert [int.from_bytes(m[4:8], 'little') for m in messages] == [0, 1, 2, 3, 4]
    assert all(abs(t - time.time_ns()) < 60e9 for t in times)       # DDS receive times
    assert sub.take(10, messages) == 0
    sub.destroy()
    executor.shutdown()
    node.destroy_node()


def _node(argv: list[str]) -> subprocess.CompletedProcess:
    from rollover_kinematics.graph.runner import child_env
    return subprocess.run([sys.executable, *argv], env=child_env(), cwd=REPO,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.ros
@pytest.mark.parametrize('module', ['bag_player', 'imu_conditioner', 'kinematics_integrator'])
def test_max_in_flight_must_be_below_the_history_depth(module):
    pytest.importorskip('rclpy')
    proc = _node(['-m', f'rollover_kinematics.nodes.{module}', '--ros-args',
                  '-p', 'max_in_flight:=4000', '-p', 'bag:=/no/such/bag'])
    assert proc.returncode == 2, proc.stderr[-3000:]
    last = proc.stderr.strip().splitlines()[-1]
    assert "'max_in_flight' must be below the data topics' history depth 4000" in last, last


@pytest.mark.ros
def test_small_windows_and_large_batches_stream_without_loss(tmp_path):
    """Batches far larger than what may be in flight: every node publishes them in
    slices over several ticks, ends its stream once all is out; nothing lost, nothing
    stuck, the result equals reconstruct."""
    pytest.importorskip('rclpy')
    from rollover_kinematics.commands.reconstruct import reconstruct_bag
    from rollover_kinematics.commands.simulate import simulate_bag
    from rollover_kinematics.graph.runner import run_graph
    from rollover_kinematics.io import cdr
    from rollover_kinematics.io.bag import list_topics, read_topic_raw
    sim = tmp_path / 'sim'
    simulate_bag(sim, 10000.0, 1.0, 'none', 0)
    params = tmp_path / 'params.yaml'
    params.write_text('/**:\n  ros__parameters:\n'
                      '    initial_orientation_rpy_deg: [23.0, 0.0, 0.0]\n'
                      '    initial_velocity_world: [0.0, -13.408, 0.0]\n'
                      '    max_in_flight: 300\n    batch_size: 5000\n')
    reconstruct_bag(sim, tmp_path / 'ref', params, '/imu/data_raw', quiet=True)
    out = run_graph(sim, tmp_path / 'out', params, layout='separate', echo=False,
                    timeout_s=300)
    once = ('/rollover/data_quality', '/tf_static', '/rollover/vehicle')
    assert all(count == (1 if topic in once else 10001)
               for topic, (_, count) in list_topics(out).items())
    a = cdr.decode_odometry(read_topic_raw(tmp_path / 'ref', '/rollover/odometry')[1])
    b = cdr.decode_odometry(read_topic_raw(out, '/rollover/odometry')[1])
    np.testing.assert_array_equal(a.stamps_ns, np.sort(b.stamps_ns))
    assert np.abs(a.position - b.position[np.argsort(b.stamps_ns)]).max() < 1e-6
