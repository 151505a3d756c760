#!/usr/bin/env python3
"""Streaming graph benchmark: throughput, latency and CPU of `rollover-kinematics run`.

Cases, each for the layouts of --layouts (separate: player, conditioner, integrator,
recorder; composed: player and imu_pipeline, which records every sample itself; single:
imu_pipeline alone, which also plays the bag):

(a) live: a 10 kHz bag at rate 1.0, causal filter, --publish-rate 1000: latency p50/p99
    per stage and end to end, from the player's publish to a recorder's DDS receipt of
    the sample's odometry (separate: run's recorder; composed: a bag_recorder on the live
    1 kHz topics, i.e. a downstream node);
(b) full-rate replay: rate 0 (as fast as the graph takes them), every sample on every
    output topic, recorded, of a 6 s 10 kHz bag (60 001 samples), `--repeat` runs per
    layout interleaved with runs of `reconstruct` on the same bag: wall, samples/s over
    the wall time (start of the processes to the last exit), whole-graph CPU-s and us
    per sample, per process CPU-s and peak RSS, zero loss and the result against
    reconstruct's (position, orientation); medians, and ratios against reconstruct.
With --plain, the same graph written the plain way (SingleThreadedExecutor,
deserialised messages, one core call and one publish per sample and topic).

Latencies come from the nodes' traces (ROLLOVER_KINEMATICS_TRACE_DIR: wall time of each
sample stamp where it is published / received; one host, one clock); replay runs are not
traced. With them, the share of the streaming each process's main thread spent running
and waiting on a run queue (/proc schedstat): a pipeline that is never idle and waits a
large share is starved by the machine's other load, whatever its own stalls. CPU and RSS
per process: bench/graphrun.py (os.wait4, /proc VmHWM). Every graph
uses the loopback-only Fast DDS profile and a private ROS_DOMAIN_ID; everything is
bounded in time and child processes are stopped (SIGINT, SIGTERM, SIGKILL). Figures,
never assertions; the machine's load is printed with them.

    python bench/stream.py [--live-s 5] [--replay-s 6] [--repeat 3] [--only live|replay]
                           [--layouts single,composed,separate] [--live-pace S]
                           [--plain] [--json out.json]

In the single layout a live latency counts from when the sample was due (its stamp in
real time from the first take), not from a player's publish.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import graphrun  # noqa: E402 - bench/graphrun.py, beside this file

CLK_TCK = os.sysconf('SC_CLK_TCK')
PLAIN_TOPICS = ('/rollover/imu_filtered', '/rollover/odometry', '/rollover/accel',
                '/rollover/accel_body', '/rollover/euler')


# --------------------------------------------------------------------------- helpers
def cpu_seconds(pid: int) -> float | None:
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / CLK_TCK   # utime, stime (fields 14, 15)


class CpuWatch:
    def __init__(self, pids: dict[str, int]):
        self.pids = pids
        self.last: dict[str, float] = {}

    def __call__(self) -> None:
        for name, pid in self.pids.items():
            value = cpu_seconds(pid)
            if value is not None:
                self.last[name] = value


def pct(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else float('nan')


def latency(a: np.ndarray | None, b: np.ndarray | None) -> np.ndarray:
    """ms from trace a to trace b (rows: stamps, wall ns) over their common stamps."""
    if a is None or b is None:
        return np.empty(0)
    _, ia, ib = np.intersect1d(a[0], b[0], assume_unique=False, return_indices=True)
    return (b[1][ib] - a[1][ia]) / 1e6


def load_traces(directory: Path) -> dict[str, dict[str, np.ndarray]]:
    out = {}
    for path in directory.glob('*.npz'):
        with np.load(path) as data:
            out[path.stem] = {k: data[k] for k in data.files}
    return out


def make_bag(path: Path, seconds: float) -> Path:
    from rollover_kinematics.commands.simulate import simulate_bag
    if not (path / 'metadata.yaml').exists():
        simulate_bag(path, 10000.0, seconds, 'none', 0)
    return path


# --------------------------------------------------------------------------- lean graph
LIVE_TOPICS = ['/rollover/imu_filtered', '/rollover/odometry', '/rollover/accel',
               '/rollover/accel_body', '/rollover/euler', '/rollover/data_quality']


def downstream_recorder(out: Path) -> dict[str, list[str]]:
    """A bag_recorder on the live topics: the consumer of the composed live case (the
    pipeline records every sample itself; this is what a downstream node receives)."""
    return {'bag_recorder': [sys.executable, '-m', 'rollover_kinematics.nodes.bag_recorder',
                             '--ros-args', '-p', 'exit_at_end:=true', '-p', f'output:={out}',
                             '-p', 'log_time:=receive', '-p', 'overwrite:=true']}


class SchedWatch:
    """Samples each process's main thread's /proc schedstat (CPU time, time waiting on a
    run queue) while the graph runs: how much of the streaming its main threads spent
    waiting for a CPU (contention with the machine's other load)."""

    def __init__(self) -> None:
        self.samples: dict[str, list[tuple[int, int, int]]] = {}

    def __call__(self, procs) -> None:
        for name, proc in procs.items():
            if proc.returncode is None:
                try:
                    cpu, wait = Path(f'/proc/{proc.pid}/task/{proc.pid}/schedstat'
                                     ).read_text().split()[:2]
                except (OSError, ValueError):
                    continue
                self.samples.setdefault(name, []).append((time.time_ns(), int(cpu),
                                                          int(wait)))

    def shares(self, start_ns: int, end_ns: int) -> dict[str, dict[str, float]]:
        """{process: {cpu, wait}} as fractions of the wall time between start and end."""
        out = {}
        for name, samples in self.samples.items():
            x = np.array([s for s in samples if start_ns <= s[0] <= end_ns], np.int64)
            if len(x) >= 2 and x[-1, 0] > x[0, 0]:
                wall = x[-1, 0] - x[0, 0]
                out[name] = {'cpu': (x[-1, 1] - x[0, 1]) / wall,
                             'wait': (x[-1, 2] - x[0, 2]) / wall}
        return out


LIVE_EDGE_S = 1.5     # s of stamps: the bias window (0.3 s) and its paced backlog are out


def run_live(bag: Path, work: Path, layout: str, seconds: float,
             live_pace: float | None = None) -> dict:
    """(a): rate 1.0, causal, 1 kHz live topics; latency from the nodes' traces.
    `live_pace`: the conditioner's and integrator's (None: as `run` sets it)."""
    from rollover_kinematics.graph.runner import child_env
    from rollover_kinematics.nodes.stream_stats import TRACE_ENV
    tag = f'live_{layout}'
    out, traces = work / f'out_{tag}', work / f'trace_{tag}'
    traces.mkdir(parents=True, exist_ok=True)
    env = child_env()
    env[TRACE_ENV] = str(traces)
    extra = downstream_recorder(work / f'downstream_{tag}') if layout != 'separate' else None
    sched = SchedWatch()
    r = graphrun.run_graph_measured(bag, out, layout, rate=1.0, filter_mode='causal',
                                    publish_rate=1000.0, timeout_s=seconds * 4 + 120, env=env,
                                    log_dir=traces, extra_nodes=extra, on_poll=sched,
                                    extra=None if live_pace is None else {
                                        name: ['-p', f'live_pace:={live_pace:g}'] for name in
                                        ('imu_pipeline', 'imu_conditioner',
                                         'kinematics_integrator')})
    if r['error']:
        return r
    tr = load_traces(traces)
    # from the player's publish; single (no player): from when the sample was due
    sent = tr['bag_player']['sent'] if 'bag_player' in tr else tr['imu_conditioner']['due']
    # from 0.5 s after the first sample to the last: the streaming, start-up excluded
    r['main_thread_share'] = sched.shares(int(sent[1].min()) + 500_000_000,
                                          int(sent[1].max()))
    odom = tr['bag_recorder'].get('received:/rollover/odometry')
    lat = {'end_to_end': latency(sent, odom)}
    # Steady state: after the bias window (its samples wait for the window to close) and
    # before the end-of-stream flush (the last, held-back sample waits for the end).
    rel = (odom[0] - sent[0].min()) / 1e9
    steady = odom[:, (rel >= 0.4) & (odom[0] < odom[0].max())]
    lat['end_to_end (steady)'] = latency(sent, steady)
    # Live edge: once the bias window's backlog is out (paced at live_pace x the rate, it
    # delays the samples of the next 2 x 0.3 s at 1.5), the graph's own latency
    drained = odom[:, (rel >= LIVE_EDGE_S) & (odom[0] < odom[0].max())]
    lat[f'end_to_end (from {LIVE_EDGE_S:g} s)'] = latency(sent, drained)
    cond = tr.get('imu_conditioner', {})
    integ = tr.get('kinematics_integrator', {})
    lat['player->conditioner'] = latency(sent, cond.get('received'))
    if layout == 'separate':
        lat['conditioner (in->out)'] = latency(cond.get('received'), cond.get('published'))
        lat['conditioner->integrator'] = latency(cond.get('published'), integ.get('received'))
        lat['integrator (in->out)'] = latency(integ.get('received'), integ.get('published'))
    else:
        lat['pipeline (in->out)'] = latency(cond.get('received'), integ.get('published'))
    lat['integrator->recorder'] = latency(integ.get('published'), odom)
    r['latency_ms'] = {k: {'p50': pct(v, 50), 'p99': pct(v, 99), 'max': pct(v, 100),
                           'n': int(len(v))} for k, v in lat.items()}
    r['samples'] = int(sent.shape[1])
    r['odometry_received'] = int(odom.shape[1])
    return r


def run_replay(bag: Path, ref: Path, work: Path, layout: str, samples: int, k: int) -> dict:
    """(b): rate 0, every sample on every output topic, recorded; checked against ref."""
    out = work / f'out_replay_{layout}_{k}'
    logs = work / f'logs_replay_{layout}_{k}'
    logs.mkdir(parents=True, exist_ok=True)
    r = graphrun.run_graph_measured(bag, out, layout, log_dir=logs)
    r['load'] = graphrun.load_text()
    r.update(graphrun.check_output(out, ref, samples))
    r.update(graphrun.per_sample(r, samples))
    text = (logs / 'bag_player.log').read_text() if (logs / 'bag_player.log').exists() else ''
    found = re.findall(r'in ([0-9.]+) s \((\d+) samples/s\)', text)
    if found:
        r['play_s'], r['play_samples_per_s'] = float(found[-1][0]), int(found[-1][1])
    shutil.rmtree(out, ignore_errors=True)
    return r


# --------------------------------------------------------------------------- plain graph
def _plain_qos(depth: int):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def _emit(obj: dict) -> None:
    print('RESULT ' + json.dumps(obj), flush=True)


def plain_player(args) -> int:
    import rclpy
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Imu

    from rollover_kinematics.io.bag import read_topic_raw
    rclpy.init()
    node = rclpy.create_node('plain_player')
    _, payloads, _ = read_topic_raw(args.bag, '/imu/data_raw')
    msgs = [deserialize_message(p, Imu) for p in payloads]
    pub = node.create_publisher(Imu, '/imu/data_raw', _plain_qos(len(msgs)))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (
            pub.get_subscription_count() >= 1
            and node.count_subscribers('/rollover/odometry') >= 1
            and node.count_publishers('/rollover/odometry') >= 1):
        time.sleep(0.01)
    time.sleep(0.5)   # the plain way: give matching a moment
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs])
    t_start = time.monotonic()
    walls = np.empty(len(msgs), np.int64)
    for i, msg in enumerate(msgs):
        if args.rate > 0:
            due = t_start + (stamps[i] - stamps[0]) / 1e9 / args.rate
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        pub.publish(msg)
        walls[i] = time.time_ns()
    np.save(Path(args.trace) / 'plain_player.npy', np.stack([stamps, walls]))
    _emit({'sent': len(msgs)})
    from rclpy.duration import Duration
    pub.wait_for_all_acked(Duration(seconds=args.timeout))   # reliable: keep it alive
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def plain_pipeline(args) -> int:
    import rclpy
    from geometry_msgs.msg import AccelStamped, Vector3Stamped
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Imu

    from rollover_kinematics.core import quaternion as quat
    from rollover_kinematics.core.pipeline import Conditioner, ImuSamples, KinematicsIntegrator
    from rollover_kinematics.io.params import load_params
    params, _ = load_params(REPO / 'config' / 'j2114_dolly.yaml')
    rclpy.init()
    node = rclpy.create_node('plain_pipeline')
    qos = _plain_qos(args.count)
    pubs = {t: node.create_publisher(c, t, qos) for t, c in zip(
        PLAIN_TOPICS, (Imu, Odometry, AccelStamped, AccelStamped, Vector3Stamped))}
    cond = Conditioner(params, 10000.0, args.filter_mode)
    state = {'integ': None, 'n': 0, 'k': 0, 'prev_w': None, 'prev_t': None}

    def publish(samples: ImuSamples) -> None:
        for i in range(len(samples.stamps_ns)):
            one = ImuSamples(samples.stamps_ns[i:i + 1], samples.gyro[i:i + 1],
                             samples.accel[i:i + 1])
            if state['integ'] is None:
                state['integ'] = KinematicsIntegrator(params, cond.offsets.q_world_base0,
                                                      int(one.stamps_ns[0]))
            kin = state['integ'].push(one)
            w, t = kin.gyro_base[0], int(kin.stamps_ns[0])
            alpha = np.zeros(3) if state['prev_w'] is None else \
                (w - state['prev_w']) / ((t - state['prev_t']) * 1e-9)
            state['prev_w'], state['prev_t'] = w, t
            state['k'] += 1
            if args.every > 1 and (state['k'] - 1) % args.every:
                continue
            sec, nsec = divmod(t, 10**9)
            imu = Imu()
            imu.header.stamp.sec, imu.header.stamp.nanosec = sec, nsec
            imu.header.frame_id = 'base_link'
            imu.orientation_covariance[0] = -1.0
            (imu.angular_velocity.x, imu.angular_velocity.y,
             imu.angular_velocity.z) = (float(x) for x in one.gyro[0])
            (imu.linear_acceleration.x, imu.linear_acceleration.y,
             imu.linear_acceleration.z) = (float(x) for x in one.accel[0])
            odom = Odometry()
            odom.header.stamp = imu.header.stamp
            odom.header.frame_id, odom.child_frame_id = 'world', 'base_link'
            p, q = kin.position_world[0], kin.q_world_base[0]
            odom.pose.pose.position.x, odom.pose.pose.position.y, \
                odom.pose.pose.position.z = (float(x) for x in p)
            o = odom.pose.pose.orientation
            o.w, o.x, o.y, o.z = (float(x) for x in q)
            v = kin.velocity_base[0]
            odom.twist.twist.linear.x, odom.twist.twist.linear.y, \
                odom.twist.twist.linear.z = (float(x) for x in v)
            odom.twist.twist.angular.x, odom.twist.twist.angular.y, \
                odom.twist.twist.angular.z = (float(x) for x in w)
            accel = AccelStamped()
            accel.header.stamp, accel.header.frame_id = imu.header.stamp, 'world'
            accel.accel.linear.x, accel.accel.linear.y, accel.accel.linear.z = (
                float(x) for x in kin.accel_world[0])
            aw = quat.rotate(kin.q_world_base, alpha[None, :])[0]
            accel.accel.angular.x, accel.accel.angular.y, accel.accel.angular.z = (
                float(x) for x in aw)
            body = AccelStamped()
            body.header.stamp, body.header.frame_id = imu.header.stamp, 'base_link'
            body.accel.linear.x, body.accel.linear.y, body.accel.linear.z = (
                float(x) for x in kin.accel_base[0])
            body.accel.angular.x, body.accel.angular.y, body.accel.angular.z = (
                float(x) for x in alpha)
            euler = Vector3Stamped()
            euler.header.stamp, euler.header.frame_id = imu.header.stamp, 'world'
            euler.vector.x, euler.vector.y, euler.vector.z = (float(x) for x in kin.rpy[0])
            for topic, msg in zip(PLAIN_TOPICS, (imu, odom, accel, body, euler)):
                pubs[topic].publish(msg)

    def on_imu(msg) -> None:
        one = ImuSamples(
            np.array([msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec]),
            np.array([[msg.angular_velocity.x, msg.angular_velocity.y,
                       msg.angular_velocity.z]]),
            np.array([[msg.linear_acceleration.x, msg.linear_acceleration.y,
                       msg.linear_acceleration.z]]))
        publish(cond.push(one))
        state['n'] += 1
        if state['n'] == args.count:
            publish(cond.finish())
            _emit({'processed': state['n']})

    node.create_subscription(Imu, '/imu/data_raw', on_imu, qos)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    deadline = time.monotonic() + args.timeout
    while time.monotonic() < deadline and state['n'] < args.count:
        executor.spin_once(timeout_sec=0.1)
    from rclpy.duration import Duration
    for pub in pubs.values():
        pub.wait_for_all_acked(Duration(seconds=args.timeout))
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def plain_recorder(args) -> int:
    import rclpy
    from geometry_msgs.msg import AccelStamped, Vector3Stamped
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu

    from rollover_kinematics.io.mcap_writer import Rosbag2McapWriter
    rclpy.init()
    node = rclpy.create_node('plain_recorder')
    qos = _plain_qos(args.count)
    got: dict[str, list] = {t: [] for t in PLAIN_TOPICS}
    types = dict(zip(PLAIN_TOPICS, (Imu, Odometry, AccelStamped, AccelStamped,
                                    Vector3Stamped)))
    names = dict(zip(PLAIN_TOPICS, ('sensor_msgs/msg/Imu', 'nav_msgs/msg/Odometry',
                                    'geometry_msgs/msg/AccelStamped',
                                    'geometry_msgs/msg/AccelStamped',
                                    'geometry_msgs/msg/Vector3Stamped')))
    odom_rx: list[tuple[int, int]] = []

    def cb(topic):
        def on_msg(msg) -> None:
            now = time.time_ns()
            got[topic].append((now, serialize_message(msg)))
            if topic == '/rollover/odometry':
                odom_rx.append((msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec, now))
        return on_msg

    for topic in PLAIN_TOPICS:
        node.create_subscription(types[topic], topic, cb(topic), qos)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    expected = args.expected
    deadline = time.monotonic() + args.timeout
    while time.monotonic() < deadline and min(len(v) for v in got.values()) < expected:
        executor.spin_once(timeout_sec=0.1)
    with Rosbag2McapWriter(args.out, overwrite=True) as writer:
        for topic in PLAIN_TOPICS:
            writer.add_topic(topic, names[topic])
            if got[topic]:
                writer.write_batch(topic, np.array([t for t, _ in got[topic]], np.int64),
                                   [d for _, d in got[topic]])
    np.save(Path(args.trace) / 'plain_recorder.npy', np.array(odom_rx, np.int64).T)
    _emit({'received': {t: len(v) for t, v in got.items()}})
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def run_plain(bag: Path, work: Path, rate: float, filter_mode: str, every: int,
              timeout_s: float) -> dict:
    from rollover_kinematics.graph.runner import Graph, child_env
    from rollover_kinematics.io.bag import list_topics
    count = list_topics(bag)['/imu/data_raw'][1]
    expected = -(-count // every)
    tag = f'plain_{rate:g}_{filter_mode}_{every}'
    out, trace = work / f'out_{tag}', work / f'trace_{tag}'
    trace.mkdir(parents=True, exist_ok=True)
    me = [sys.executable, str(Path(__file__).resolve())]
    common = ['--count', str(count), '--trace', str(trace), '--timeout', str(timeout_s),
              '--filter-mode', filter_mode, '--every', str(every), '--rate', str(rate)]
    commands = {
        'plain_recorder': me + ['--role', 'recorder', '--out', str(out),
                                '--expected', str(expected)] + common,
        'plain_pipeline': me + ['--role', 'pipeline', '--linger', '5'] + common,
        'plain_player': me + ['--role', 'player', '--bag', str(bag), '--linger', '5'] + common,
    }
    graph = Graph(commands, child_env(), echo=False, log_dir=trace)
    graph.start()
    watch = CpuWatch(graph.pids())
    error = None
    try:
        graph.wait(timeout_s + 30, poll=watch)
    except Exception as exc:  # noqa: BLE001
        error = str(exc)
    finally:
        graph.stop()
    result = {'layout': 'plain', 'rate': rate, 'filter_mode': filter_mode,
              'every': every, 'error': error, 'cpu_s': watch.last, 'samples': count}
    try:
        sent = np.load(trace / 'plain_player.npy')
        odom = np.load(trace / 'plain_recorder.npy')
        counts = {t: c for t, (_, c) in list_topics(out).items()}
    except (OSError, ValueError) as exc:
        result['error'] = error or f'no results: {exc}'
        return result
    e2e = latency(sent, odom)
    result.update({'recorded': counts,
                   'samples_per_s': count / ((odom[1].max() - sent[1].min()) / 1e9)
                   if odom.size else 0.0,
                   'latency_ms': {'end_to_end': {'p50': pct(e2e, 50), 'p99': pct(e2e, 99),
                                                 'max': pct(e2e, 100), 'n': int(len(e2e))}}})
    return result


# --------------------------------------------------------------------------- plain report
def loss_text(result: dict, expected: int) -> str:
    if 'recorder_lost' in result:       # the recorder's own check against end of stream
        lost = result['recorder_lost']
        return 'zero loss' if lost == 0 else f'LOSS {lost}'
    rec = result.get('recorded') or {}
    lost = {t: expected - c for t, c in rec.items() if c != expected}
    return 'zero loss' if rec and not lost else f'LOSS {lost}'


def print_result(title: str, r: dict, expected_per_topic: int | None = None) -> None:
    print(f'\n== {title}')
    if r.get('error'):
        print(f'   error: {r["error"]}')
    if 'samples_per_s' in r:
        exp = expected_per_topic if expected_per_topic is not None else r['samples']
        print(f'   {r["samples"]} samples, {r["samples_per_s"]:.0f} samples/s sustained '
              f'(first publish -> last odometry recorded), {loss_text(r, exp)}; '
              f'recorded {r.get("recorded")}')
    for stage, s in (r.get('latency_ms') or {}).items():
        print(f'   latency {stage:26s} p50 {s["p50"]:8.2f} ms  p99 {s["p99"]:8.2f} ms  '
              f'max {s["max"]:8.2f} ms  (n={s["n"]})')
    cpu = r.get('cpu_s') or {}
    if cpu:
        print('   cpu s: ' + ', '.join(f'{k} {v:.2f}' for k, v in cpu.items()))


# --------------------------------------------------------------------------- report
def print_live(title: str, r: dict) -> None:
    print(f'\n== {title}  (load {graphrun.load_text()})')
    if r.get('error'):
        print(f'   error: {r["error"]}')
        return
    print(f'   {r["samples"]} samples played in real time, {r["odometry_received"]} odometry '
          f'messages received downstream; wall {r["wall_s"]:.1f} s; cpu: '
          f'{graphrun.proc_text(r)}')
    for stage, s in (r.get('latency_ms') or {}).items():
        print(f'   latency {stage:26s} p50 {s["p50"]:8.2f} ms  p99 {s["p99"]:8.2f} ms  '
              f'max {s["max"]:8.2f} ms  (n={s["n"]})')
    shares = r.get('main_thread_share') or {}
    if shares:
        print('   main threads while streaming, of the wall time (running / waiting for a '
              'CPU): ' + ', '.join(f'{name} {v["cpu"]:.0%} / {v["wait"]:.0%}'
                                   for name, v in shares.items()))


def print_replay(r: dict, samples: int) -> None:
    if r.get('error'):
        print(f'   {r["layout"]:9s} error: {r["error"]}')
        return
    print(f'   {r["layout"]:9s} wall {r["wall_s"]:6.2f} s  {r["samples_per_s"]:7.0f} samples/s '
          f'(play {r.get("play_samples_per_s", 0):6.0f}/s)  graph cpu {r["graph_cpu_s"]:6.2f} s '
          f'= {r["us_per_sample"]:5.1f} us/sample  {r["loss"]}, max |dp| '
          f'{r.get("max_position_m", float("nan")):.1e} m  [{graphrun.proc_text(r)}]  '
          f'load {r["load"]}')


def summary_table(replays: dict[str, list[dict]], recon: list[dict], samples: int) -> dict:
    """Medians per layout, and ratios against reconstruct (medians of the same run)."""
    rc_cpu = graphrun.median([r['cpu_s'] for r in recon])
    rc_wall = graphrun.median([r['wall_s'] for r in recon])
    print(f'\n== full-rate replay, {samples} samples, medians of {len(recon)} runs '
          f'(reconstruct: {rc_wall:.2f} s wall, {rc_cpu:.2f} CPU-s = '
          f'{rc_cpu / samples * 1e6:.1f} us/sample, {samples / rc_wall:.0f} samples/s)')
    print(f'   {"layout":9s} {"wall s":>7s} {"samples/s":>10s} {"CPU-s":>7s} {"us/sample":>10s} '
          f'{"x reconstruct CPU":>18s} {"x reconstruct wall":>19s}   per process CPU-s (peak MB)')
    out = {'reconstruct': {'wall_s': rc_wall, 'cpu_s': rc_cpu}}
    for layout, runs in replays.items():
        ok = [r for r in runs if not r.get('error')]
        if not ok:
            continue
        med = {k: graphrun.median([r[k] for r in ok])
               for k in ('wall_s', 'samples_per_s', 'graph_cpu_s', 'us_per_sample')}
        procs = {name: (graphrun.median([r['procs'][name]['cpu_s'] for r in ok]),
                        graphrun.median([r['procs'][name]['peak_rss_mb'] for r in ok]))
                 for name in ok[0]['procs']}
        losses = sorted({r['loss'] for r in runs})
        print(f'   {layout:9s} {med["wall_s"]:7.2f} {med["samples_per_s"]:10.0f} '
              f'{med["graph_cpu_s"]:7.2f} {med["us_per_sample"]:10.1f} '
              f'{med["graph_cpu_s"] / rc_cpu:18.1f} {med["wall_s"] / rc_wall:19.1f}   '
              + ', '.join(f'{n} {c:.2f} ({m:.0f})' for n, (c, m) in procs.items())
              + f'; {", ".join(losses)}')
        out[layout] = {**med, 'procs': procs, 'loss': losses}
    goal = out.get('composed')
    if goal:
        print(f'   goal (composed): <= 100 us/sample: {goal["us_per_sample"]:.0f}; >= 10 000 '
              f'samples/s wall (stretch 20 000): {goal["samples_per_s"]:.0f}')
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--role', choices=('player', 'pipeline', 'recorder'))
    parser.add_argument('--bag', type=Path)
    parser.add_argument('--out', type=Path)
    parser.add_argument('--trace')
    parser.add_argument('--count', type=int, default=0)
    parser.add_argument('--expected', type=int, default=0)
    parser.add_argument('--every', type=int, default=1)
    parser.add_argument('--rate', type=float, default=0.0)
    parser.add_argument('--filter-mode', default='zero_phase')
    parser.add_argument('--linger', type=float, default=5.0)
    parser.add_argument('--timeout', type=float, default=300.0)
    parser.add_argument('--live-s', type=float, default=5.0, help='live bag length, s')
    parser.add_argument('--replay-s', type=float, default=6.0, help='replay bag length, s')
    parser.add_argument('--repeat', type=int, default=3, help='replay runs per layout')
    parser.add_argument('--plain', action='store_true', help='also the plain-way graph')
    parser.add_argument('--plain-s', type=float, default=1.0, help='plain-graph bag, s')
    parser.add_argument('--only', choices=('live', 'replay'))
    parser.add_argument('--live-pace', type=float, help="live: the pipeline's live_pace "
                        "(default: run's, 1.5 x the rate; 0 = not paced)")
    parser.add_argument('--layouts', default='composed,separate')
    parser.add_argument('--json', type=Path)
    parser.add_argument('--keep', type=Path, help='keep the work directory (bags, traces) '
                        'here; else it is removed at the end')
    args = parser.parse_args()
    if args.role:
        return {'player': plain_player, 'pipeline': plain_pipeline,
                'recorder': plain_recorder}[args.role](args)

    work = args.keep or Path(tempfile.mkdtemp(prefix='rk_bench_stream_'))
    work.mkdir(parents=True, exist_ok=True)
    try:
        return run_cases(args, work)
    finally:
        if args.keep is None:           # 0.7 GB of bags and recordings a run
            shutil.rmtree(work, ignore_errors=True)


def run_cases(args: argparse.Namespace, work: Path) -> int:
    """The cases asked for, in `work`."""
    layouts = args.layouts.split(',')
    results: dict = {}
    print(f'streaming benchmark, {os.cpu_count()} cores, load {graphrun.load_text()}, '
          f'work dir {work}', flush=True)
    if args.only in (None, 'live'):
        live_bag = make_bag(work / f'bag_{args.live_s:g}s', args.live_s)
        for layout in layouts:
            r = run_live(live_bag, work, layout, args.live_s, args.live_pace)
            results[f'live_{layout}'] = r
            print_live(f'(a) live, {layout}: 10 kHz at rate 1.0, causal, publish-rate 1000 '
                       f'(player publish -> a recorder\'s DDS receipt)', r)
        if args.plain:
            r = run_plain(live_bag, work, 1.0, 'causal', 10, args.live_s * 6 + 120)
            results['live_plain'] = r
            print_result('(a) live, plain way (separate player / pipeline / recorder)', r,
                         -(-(int(round(args.live_s * 10000)) + 1) // 10))
    if args.only in (None, 'replay'):
        bag = make_bag(work / f'bag_{args.replay_s:g}s', args.replay_s)
        samples = list_count(bag)
        ref = work / 'reconstruct'
        print(f'\n== (b) full-rate replay: rate 0, every sample on every output topic, '
              f'recorded; {samples} samples; each run checked against reconstruct', flush=True)
        replays: dict[str, list[dict]] = {layout: [] for layout in layouts}
        recon: list[dict] = []
        for k in range(args.repeat):
            rc = graphrun.reconstruct_measured(bag, ref)
            recon.append(rc)
            print(f'   reconstruct wall {rc["wall_s"]:6.2f} s  cpu {rc["cpu_s"]:5.2f} s '
                  f'({rc["peak_rss_mb"]:.0f} MB)  load {graphrun.load_text()}', flush=True)
            for layout in layouts:
                r = run_replay(bag, ref, work, layout, samples, k)
                replays[layout].append(r)
                print_replay(r, samples)
                sys.stdout.flush()
        results['replay'] = {'runs': replays, 'reconstruct': recon,
                             'summary': summary_table(replays, recon, samples)}
        if args.plain:
            plain_bag = make_bag(work / f'bag_{args.plain_s:g}s', args.plain_s)
            r = run_plain(plain_bag, work, 0.0, 'zero_phase', 1, 600)
            results['replay_plain'] = r
            print_result('(b) full-rate replay, plain way', r)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1, default=str))
    return 0


def list_count(bag: Path) -> int:
    from rollover_kinematics.io.bag import list_topics
    return list_topics(bag)['/imu/data_raw'][1]


if __name__ == '__main__':
    sys.exit(main())
