"""`rollover-kinematics run`: stream a bag through the ROS 2 node graph (graph/runner.py)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rollover_kinematics.graph.downstream import WAIT_FOR_SUBSCRIBERS_S, Downstream
from rollover_kinematics.graph.runner import LAYOUTS
from rollover_kinematics.io.fsutil import check_output


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """The `run` subcommand."""
    parser = sub.add_parser('run', help='stream a bag through the ROS 2 node graph',
                         description='The streaming graph on this machine, from a bag to a bag. '
                         'Starts the nodes '
                         'on a private ROS_DOMAIN_ID, loopback only; exits 0 when the '
                         'output bag is complete, non-zero naming a node that died.')
    parser.add_argument('input', type=Path, help='rosbag2 directory or .mcap file')
    parser.add_argument('-o', '--output', type=Path, required=True, help='output bag directory')
    parser.add_argument('--params', type=Path, help='ROS 2 parameter YAML (ros__parameters)')
    parser.add_argument('--rate', type=float, default=0.0,
                     help='playback rate: 1.0 = real time, 0 = as fast as the graph takes '
                          'them (default 0)')
    parser.add_argument('--filter-mode', choices=('zero_phase', 'causal'),
                     help='zero_phase (default: equals reconstruct) or causal')
    parser.add_argument('--publish-rate', type=float, default=0.0, metavar='HZ',
                     help='publish every k-th result at about HZ (default 0: every sample)')
    parser.add_argument('--layout', choices=LAYOUTS, default='composed',
                     help='separate: one process per node; composed (default): conditioner '
                          '+ integrator in one process; single: that process also plays '
                          'the bag (no player process; the input is not on DDS)')
    parser.add_argument('--foxglove', metavar='[HOST:]PORT',
                        help='also serve the outputs live to Foxglove (foxglove_bridge, '
                             'Foxglove WebSocket protocol) on HOST:PORT (host 127.0.0.1 '
                             'unless given; port 0 = any free one, logged); the stream '
                             'starts when a viewer subscribes, or after 30 s')
    parser.add_argument('--wait-for-subscribers', action='append', default=[],
                        metavar='TOPIC[=N]',
                        help='start the stream only once this output topic has N (1) '
                             'matched subscriptions, e.g. a downstream node with volatile '
                             'QoS started before the graph (repeat for more topics)')
    parser.add_argument('--wait-for-subscribers-timeout', type=float,
                        default=WAIT_FOR_SUBSCRIBERS_S, metavar='S',
                        help='--wait-for-subscribers, --ack-topic: fail (exit 2, naming the '
                             f'topic) after this many s (default {WAIT_FOR_SUBSCRIBERS_S:g})')
    parser.add_argument('--ack-topic', action='append', default=[], metavar='TOPIC',
                        help='a topic on which a downstream node publishes its results '
                             "stamped with the outputs' stamps (header.stamp): each stamp "
                             'acknowledges every output up to it, and at most --ack-window '
                             'outputs are sent past the last acknowledged, so a consumer '
                             'with the ros2/examples QoS (10) loses none; the stream starts '
                             'once the topic has a publisher (repeat for more consumers)')
    parser.add_argument('--ack-window', type=int, metavar='N',
                        help="--ack-topic: at most N outputs sent past the last "
                             "acknowledged (default 10; at most the consumer's history "
                             'depth)')
    parser.add_argument('--live-pace', type=float, metavar='S',
                        help='live (--rate > 0): publish a backlog (the bias window\'s '
                             'results) at most S x real time, for shallow keep-last '
                             'consumers (default 1.5 x --rate; 0: at once, the lowest '
                             'latency after the bias window)')
    parser.add_argument('--imu-topic', default='/imu/data_raw', help='IMU topic (/imu/data_raw)')
    parser.add_argument('--timeout', type=float, default=3600.0, help='give up after this many s')
    parser.add_argument('--force', action='store_true', help='replace an existing output')
    parser.add_argument('--quiet', action='store_true', help="do not echo the nodes' logs")
    parser.add_argument('--domain-id', type=int, metavar='N',
                        help='run the graph on this ROS_DOMAIN_ID (0..232), e.g. to join '
                             'nodes started by hand (default: a private one; either way '
                             'run prints it)')
    parser.set_defaults(func=run)
    return parser


def announce(env: dict[str, str]) -> None:
    """The line that tells how to join the graph (stderr: stdout is the output path)."""
    domain = env['ROS_DOMAIN_ID']
    print(f'rollover-kinematics run: ROS_DOMAIN_ID={domain} (join it with: eval "$('
          f'rollover-kinematics env --domain-id {domain})")', file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    from rollover_kinematics.graph.runner import run_graph

    check_output(args.output, [args.input, args.params], args.force)
    out = run_graph(args.input, args.output, args.params, args.rate, args.filter_mode,
                    args.publish_rate, args.layout, args.imu_topic, args.force,
                    args.timeout, echo=not args.quiet, domain_id=args.domain_id,
                    on_start=announce, foxglove=args.foxglove,
                    downstream=Downstream(tuple(args.wait_for_subscribers),
                                          args.wait_for_subscribers_timeout,
                                          tuple(args.ack_topic), args.ack_window),
                    live_pace=args.live_pace)
    print(out)
    return 0
