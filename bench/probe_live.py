#!/usr/bin/env python3
"""Does a plain downstream node get every message live? examples/occupant_probe.py beside
the live graph (rate 1.0, causal, --publish-rate 1000, composed), as test/test_occupant_probe.py
runs it: received / published (the integrator's end-of-stream count) per run.

    python bench/probe_live.py [--runs 5] [--qos 10|be10|tl4000|v4000] [--pace 1.5]
                               [--seconds 2.5] [--layout composed|single|separate]
                               [--consumer probe|counter] [--executor default|events]
                               [--no-wait] [--ack] [--stall MS:EVERY]

--qos: the probe's subscriptions: `10` (the examples' default: reliable, volatile, keep
last 10), `be10` (best effort, keep last 10), `tl4000` (reliable, transient-local, keep
last 4000: the data QoS, the example as written), `v4000` (reliable, volatile, keep last
4000); the example's code is not changed, its create_subscription is given the other
profile. The graph waits for the probe's two subscriptions (`run --wait-for-subscribers
/rollover/odometry --wait-for-subscribers /rollover/accel`) unless --no-wait. --pace:
the pipeline's live_pace (0 = off; `run` sets 1.5 at rate 1.0). --consumer counter: a
node that only counts (raw subscriptions, no work). --executor events: the probe spun by
rclpy's EventsExecutor instead of rclpy.spin. --ack: the graph is held by the probe's
stamped output (`run --ack-topic /occupant/head/accel`). --stall MS:EVERY: the probe
sleeps MS ms after every EVERY messages. With PROBE_TRACE=FILE the consumer writes
each message's topic, stamp, callback wall time and process CPU time to FILE (to set
beside the nodes' traces, ROLLOVER_KINEMATICS_TRACE_DIR). Figures, never assertions; the
machine's load is printed with them. Private ROS_DOMAIN_ID, loopback-only Fast DDS
profile.
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import struct
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
PROBE = REPO / 'examples' / 'occupant_probe.py'
PARAMS = REPO / 'config' / 'j2114_dolly.yaml'
CONSUMER = 'probe'
ACK = False
STALL: str | None = None
ACK_TOPIC = '/occupant/head/accel'
EXECUTOR = 'default'


def qos_profile(name: str):
    from rclpy.qos import DurabilityPolicy, QoSProfile
    if name == '10':
        return 10
    if name == 'be10':       # best effort, keep last 10 (matches the reliable writers)
        from rclpy.qos import ReliabilityPolicy
        return QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    durability = DurabilityPolicy.TRANSIENT_LOCAL if name.startswith('tl') else \
        DurabilityPolicy.VOLATILE
    return QoSProfile(depth=int(name.lstrip('tlv')), durability=durability)


def as_probe(qos: str, executor: str = 'default', stall: str | None = None) -> None:
    """Run the example with its subscriptions' QoS replaced by `qos` (and, with executor
    'events', rclpy.spin replaced by a spin in rclpy's EventsExecutor; with `stall`
    'MS:EVERY', a callback that sleeps MS ms after every EVERY messages received)."""
    import rclpy.node
    if executor == 'events':
        from rclpy.experimental import EventsExecutor

        def spin(node):
            ex = EventsExecutor()
            ex.add_node(node)
            while rclpy.ok():
                ex.spin_once(timeout_sec=0.1)
        rclpy.spin = spin
    sys.path.insert(0, str(PROBE.parent))
    original = rclpy.node.Node.create_subscription
    profile = qos_profile(qos)

    trace = os.environ.get('PROBE_TRACE')
    arrivals: list = []
    if stall:
        stall_s, every = float(stall.split(':')[0]) / 1000, int(stall.split(':')[1])
        received = [0]

    def create_subscription(self, msg_type, topic, callback, _qos, **kwargs):
        if stall:
            def stalling(msg, callback=callback):
                received[0] += 1
                if received[0] % every == 0:
                    time.sleep(stall_s)
                callback(msg)
            callback = stalling
        if trace:       # outermost: the time a message was taken, before any stall
            key = topic.rsplit('/', 1)[-1]

            def traced(msg, callback=callback, key=key):
                stamp = msg.header.stamp
                arrivals.append((key, stamp.sec * 1_000_000_000 + stamp.nanosec,
                                 time.time_ns(), time.process_time_ns()))
                callback(msg)
            callback = traced
        return original(self, msg_type, topic, callback, profile, **kwargs)
    if trace:
        import atexit
        atexit.register(lambda: Path(trace).write_text(
            ''.join(f'{k} {s} {t} {c}\n' for k, s, t, c in arrivals)))
    rclpy.node.Node.create_subscription = create_subscription
    import occupant_probe
    occupant_probe.main(sys.argv[:1] + [a for a in sys.argv if a.startswith(('--ros-args', '-p'))
                                        or ':=' in a])


def as_counter(qos: str) -> None:
    """A consumer that only counts (raw subscriptions: no deserialisation, no work), so
    that it keeps up whatever the load: what is lost to it is lost to bursts and DDS."""
    import rclpy
    from geometry_msgs.msg import AccelStamped
    from nav_msgs.msg import Odometry
    rclpy.init()
    node = rclpy.create_node('occupant_probe')
    counts = {'odometry': 0, 'accel': 0}
    trace = os.environ.get('PROBE_TRACE')
    arrivals: list = []

    def counter(key):
        def on_msg(msg):
            counts[key] += 1
            if trace:
                sec, nsec = struct.unpack_from('<iI', msg, 4)
                arrivals.append((key, sec * 1_000_000_000 + nsec, time.time_ns(),
                                 time.process_time_ns()))
        return on_msg
    node.create_subscription(Odometry, '/rollover/odometry', counter('odometry'),
                             qos_profile(qos), raw=True)
    node.create_subscription(AccelStamped, '/rollover/accel', counter('accel'),
                             qos_profile(qos), raw=True)
    last = [None]

    def report():
        if counts != last[0]:
            last[0] = dict(counts)
            node.get_logger().info(f'received {counts}')
    node.create_timer(1.0, report)
    node.get_logger().info('head at: counting only')
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    if trace:
        Path(trace).write_text(''.join(f'{k} {s} {t} {c}\n' for k, s, t, c in arrivals))
    print(f'occupant_probe: received {counts["odometry"]} odometry, {counts["accel"]} accel',
          flush=True)


WAIT_FOR = ['/rollover/odometry', '/rollover/accel']


def one_run(bag: Path, work: Path, qos: str, pace: float,
            wait: bool = True, layout: str = 'composed') -> tuple[int, int, int, float]:
    """(odometry received, accel received, odometry published, graph s) of one live run."""
    from rollover_kinematics.graph.downstream import Downstream
    from rollover_kinematics.graph.runner import Graph, child_env, graph_commands
    env = child_env()
    extra = {'imu_pipeline': ['-p', f'live_pace:={pace}']}
    consumer = [sys.executable, __file__, f'--as-{CONSUMER}', qos, '--executor', EXECUTOR,
                *(['--stall', STALL] if STALL else [])]
    side = Graph({'occupant_probe': consumer}, env, echo=False)
    graph = Graph(graph_commands(bag, work / 'rec', PARAMS, 1.0, 'causal', 1000.0, layout,
                                 extra=extra, downstream=Downstream(
                                     tuple(WAIT_FOR) if wait else (),
                                     ack_topics=(ACK_TOPIC,) if ACK else ())),
                  env, echo=False, require_end=True)
    side.start()
    try:
        deadline = time.monotonic() + 120
        while not any('head at' in x for x in side.tails['occupant_probe']):
            if time.monotonic() > deadline or side.procs['occupant_probe'].poll() is not None:
                raise SystemExit('\n'.join(side.tails['occupant_probe']))
            time.sleep(0.05)
        t0 = time.monotonic()
        graph.start()
        graph.wait(300)
        seconds = time.monotonic() - t0
        log = '\n'.join(graph.tails.get('imu_pipeline') or graph.tails['kinematics_integrator'])
        published = int(re.search(r'\[kinematics_integrator\]: end of stream .*? sent (\d+) on '
                                  r'each of', log).group(1))
        # the probe takes what is still queued: until its once-a-second report stays put
        quiet_since, lines = time.monotonic(), len(side.tails['occupant_probe'])
        while time.monotonic() - quiet_since < 2.5:
            if len(side.tails['occupant_probe']) != lines:
                quiet_since, lines = time.monotonic(), len(side.tails['occupant_probe'])
            time.sleep(0.1)
        side.procs['occupant_probe'].send_signal(signal.SIGINT)
        side.procs['occupant_probe'].wait(timeout=60)
        side.pumps['occupant_probe'].join(timeout=10)
    finally:
        graph.stop()
        side.stop()
    found = [re.search(r'occupant_probe: received (\d+) odometry, (\d+) accel', x)
             for x in side.tails['occupant_probe']]
    odometry, accel = (int(v) for v in [m for m in found if m][-1].groups())
    return odometry, accel, published, seconds


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=5)
    parser.add_argument('--qos', default='10')
    parser.add_argument('--pace', type=float, default=1.5)
    parser.add_argument('--layout', default='composed', help="run's --layout")
    parser.add_argument('--seconds', type=float, default=2.5)
    parser.add_argument('--no-wait', action='store_true',
                        help='start the stream without waiting for the probe to match')
    parser.add_argument('--consumer', choices=('probe', 'counter'), default='probe',
                        help='the example, or a node that only counts (raw, no work)')
    parser.add_argument('--executor', choices=('default', 'events'), default='default',
                        help="the probe's rclpy.spin as written, or in rclpy's EventsExecutor")
    parser.add_argument('--ack', action='store_true',
                        help='run --ack-topic /occupant/head/accel: the graph sends at most '
                             '10 outputs past the last stamp the probe published')
    parser.add_argument('--stall', metavar='MS:EVERY',
                        help='the probe sleeps MS ms after every EVERY messages it receives '
                             '(a consumer that falls behind now and then)')
    parser.add_argument('--as-probe', help=argparse.SUPPRESS)
    parser.add_argument('--as-counter', help=argparse.SUPPRESS)
    args, _ = parser.parse_known_args()
    if args.as_probe:
        as_probe(args.as_probe, args.executor, args.stall)
        return 0
    if args.as_counter:
        as_counter(args.as_counter)
        return 0
    global CONSUMER, EXECUTOR, ACK, STALL
    CONSUMER, EXECUTOR, ACK, STALL = args.consumer, args.executor, args.ack, args.stall
    if ACK and CONSUMER != 'probe':
        parser.error('--ack needs --consumer probe (the counter publishes nothing)')
    from rollover_kinematics.commands.simulate import simulate_bag
    with tempfile.TemporaryDirectory(prefix='probe_live_') as tmp:
        tmp = Path(tmp)
        simulate_bag(tmp / 'sim', 10000.0, args.seconds, 'none', 0)
        rows = []
        for run in range(args.runs):
            work = tmp / f'run{run}'
            work.mkdir()
            odometry, accel, published, seconds = one_run(tmp / 'sim', work, args.qos,
                                                          args.pace, not args.no_wait,
                                                          args.layout)
            rows.append((odometry, accel, published))
            print(f'run {run + 1}: {args.layout}, {args.consumer}, qos {args.qos}, '
                  f'{"ack, " if ACK else ""}'
                  f'{"no wait" if args.no_wait else "waited for"}, live_pace '
                  f'{args.pace:g}: received {odometry}/{published} odometry, '
                  f'{accel}/{published} accel '
                  f'(graph {seconds:.1f} s, load {os.getloadavg()[0]:.1f})', flush=True)
        complete = sum(o == a == p for o, a, p in rows)
        print(f'{args.consumer}, qos {args.qos}, live_pace {args.pace:g}: every message in '
              f'{complete} of {len(rows)} runs; odometry received/published '
              f'{", ".join(f"{o}/{p}" for o, _, p in rows)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
