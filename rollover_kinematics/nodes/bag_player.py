"""bag_player: publishes the sensor_msgs/Imu topics of a bag with their header stamps.

The CDR bytes of the bag are published as they are (no deserialisation), in header-stamp
order, paced by `rate` (1.0 = real time; 0 = as fast as the graph takes them: the
progress reports of the consumers bound what is in flight, see nodes/stream_node.py). The bag
is read chunk by chunk while it plays (memory does not grow with the bag's length).
Waits for its subscribers (and for `wait_for_nodes`) before it starts, at most
`wait_for_subscribers_s` (then it exits with an error), then ends the stream with an
end-of-stream message on /rollover/end_of_stream carrying the number of samples sent.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from rollover_kinematics.errors import NodeError
from rollover_kinematics.io.bag_source import Block
from rollover_kinematics.io.outputs import IMU_RAW_TOPIC
from rollover_kinematics.nodes.bag_feed import open_playback
from rollover_kinematics.nodes.node_main import run_main
from rollover_kinematics.nodes.node_params import TICK_PERIOD_S, Param
from rollover_kinematics.nodes.publishing import raw_publish_fn
from rollover_kinematics.nodes.qos import data_qos, max_in_flight
from rollover_kinematics.nodes.stream_node import StreamNode
from rollover_kinematics.nodes.stream_stats import StreamStats

NAME = 'bag_player'
DESCRIPTION = __doc__.strip().splitlines()[0]
CLOCK_TOPIC = '/clock'

PARAMS = [
    Param('bag', '', 'input bag: rosbag2 directory or .mcap file (required)'),
    Param('topics', [IMU_RAW_TOPIC], 'sensor_msgs/Imu topics of the bag to publish (each '
                                     'on its own name; remap the ROS way)', 'string_array'),
    Param('rate', 1.0, 'playback rate: 1.0 = real time, 0 = as fast as the graph takes '
                       'them without loss'),
    Param('start_offset_s', 0.0, 'skip this many seconds from the first sample'),
    Param('loop', False, 'play again and again (each pass shifted by the bag span + one '
                         'sample step so the stamps keep increasing)'),
    Param('loops', 0, 'with loop: number of passes, then the end of the stream (0 = '
                      'forever, no end of stream)'),
    Param('clock', False, 'publish rosgraph_msgs/Clock on /clock (the stamp of the latest '
                          'sample published) for use_sim_time nodes'),
    Param('wait_for_subscribers_s', 10.0, 'wait at most this long for subscribers (and '
                                          'wait_for_nodes) before playing, s; then exit '
                                          'with an error'),
    Param('require_subscribers', True, 'false: after wait_for_subscribers_s play anyway '
                                       '(transient-local keeps the last 4000 samples)'),
    Param('wait_for_nodes', [], 'node names that must have reported progress before '
                                'playing starts', 'string_array'),
    Param('max_in_flight', 3000, 'at most this many samples sent but not yet taken by the '
                                 'slowest consumer (< the data depth, 4000)'),
    Param('batch_size', 2000, 'at most this many samples per 2 ms tick'),
    Param('exit_at_end', True, 'exit once the stream has been played and acknowledged'),
]


# --------------------------------------------------------------------------- node
class BagPlayer(StreamNode):
    """Plays a BagSource: waits for its subscribers, publishes, ends the stream."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NAME, PARAMS, **kwargs)
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Imu

        v = self.values
        bag = v['bag']
        if not bag:
            raise NodeError("parameter 'bag' is required (-p bag:=PATH)")
        topics = list(v['topics']) or [IMU_RAW_TOPIC]
        self.rate = self.number('rate', 0.0)
        self.max_in_flight = max_in_flight(self)
        self.batch_size = int(self.number('batch_size', 1))
        self.wait_s = self.number('wait_for_subscribers_s', 0.0)
        self.require_subscribers = bool(v['require_subscribers'])
        self.wait_for_nodes = [n.lstrip('/') for n in v['wait_for_nodes']]
        self.loop = bool(v['loop'])
        loops = int(self.number('loops', 0))           # Playback: 1 pass without loop
        offset_ns = int(round(self.number('start_offset_s', 0.0) * 1e9))

        self.playback = open_playback(bag, topics, offset_ns, self.loop, loops)
        self.source = self.playback.source

        self.pubs = [self.create_publisher(Imu, t, data_qos()) for t in topics]
        self.topic_names = [p.topic_name for p in self.pubs]
        self.fns = [raw_publish_fn(p) for p in self.pubs]
        for name in self.topic_names:
            self.sent[name] = 0
        self.single = len(self.pubs) == 1
        self.clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, 10) if v['clock'] else None
        self._clock_msg = Clock() if v['clock'] else None
        self.stats = StreamStats('sent')
        self.state = 'waiting'
        self.error: str | None = None
        self.t_wait = time.monotonic()
        self.t_play = 0.0
        self.t_end = 0.0
        self.behind_ns_max = 0
        self.waited_for_flow = 0
        counts = ', '.join(f'{n} on {t}' for n, t in zip(self.source.counts, self.topic_names))
        self.get_logger().info(
            f'{bag}: {counts}, {self.source.span_ns / 1e9:.3f} s, rate {self.rate:g}'
            + (f', from +{offset_ns / 1e9:g} s' if offset_ns else '')
            + (f', loop ({loops or "forever"} passes)' if self.loop else '')
            + '; waiting for subscribers')
        self.start_timer(TICK_PERIOD_S, self._tick)

    # ------------------------------------------------------------------ waiting
    def _ready(self) -> tuple[bool, str]:
        """(ready, what is missing): every missing thing, subscribers and the nodes of
        wait_for_nodes not heard from yet alike, so that the error names them all."""
        missing = []
        for pub, name in zip(self.pubs, self.topic_names):
            matched = pub.get_subscription_count()
            known = self.count_subscribers(name)
            if matched < 1:
                missing.append(f'nobody subscribes to {name}')
            elif matched < known:
                missing.append(f'{name}: {matched} of {known} subscribers matched')
        heard = {r.lstrip('/') for r in self.reporters}
        nodes = [n for n in self.wait_for_nodes if n not in heard]
        if nodes:
            missing.append(f'no progress report yet from {", ".join(nodes)}')
        return not missing, '; '.join(missing)

    def _tick(self) -> None:
        if self.state == 'waiting':
            ready, why = self._ready()
            if not ready:
                if time.monotonic() - self.t_wait < self.wait_s:
                    return
                if self.require_subscribers:
                    self._give_up(why)
                    return
                self.get_logger().warning(f'starting anyway after {self.wait_s:g} s: {why}')
            self.state = 'playing'
            self.t_play = time.monotonic()
            self.get_logger().info('playing')
        if self.state == 'playing':
            self._play()
        elif self.state == 'draining':
            self._finish()

    def _give_up(self, why: str) -> None:
        self.error = (f'not played: after waiting {self.wait_s:g} s (wait_for_subscribers_s) '
                      f'{why} (are the consumers running, on the same ROS_DOMAIN_ID and '
                      'RMW_IMPLEMENTATION?)')
        self.problem(self.error)
        self.state = 'not played'
        self.exit_code = 1
        self.stop()

    # ------------------------------------------------------------------ playing
    def _play(self) -> None:
        budget = self.batch_size
        room = self.max_in_flight - self.max_in_flight_of(self.topic_names)
        if room < budget:
            self.waited_for_flow += 1
            budget = max(0, room)
        due = (time.monotonic() - self.t_play) * 1e9 * self.rate if self.rate > 0 else None
        for block, start, stop in self.playback.slices(budget, due):
            self._publish(block, start, stop)
        if self.playback.ended:
            self._end()
            return
        if due is not None:        # after publishing, as the next sample waits now
            behind = self.playback.behind_ns((time.monotonic() - self.t_play) * 1e9 * self.rate)
            if behind is not None:
                self.behind_ns_max = max(self.behind_ns_max, int(behind / self.rate))

    def _end(self) -> None:
        self.state = 'draining'
        self.t_end = time.monotonic()
        self.publish_eos(dict(self.sent))
        self.get_logger().info(f'end of stream: {self.sent}')
        self._finish()

    def _publish(self, block: Block, start: int, stop: int) -> None:
        now: int | np.ndarray = time.time_ns()     # ns: one for all, or each message's
        chunk = block.payloads[start:stop]
        if self.single and self.trace.path is not None:
            fn, times = self.fns[0], []
            for data in chunk:
                fn(data)
                times.append(time.time_ns())
            now = np.asarray(times, np.int64)
            self.sent[self.topic_names[0]] += len(chunk)
        elif self.single:
            fn = self.fns[0]
            for data in chunk:
                fn(data)
            self.sent[self.topic_names[0]] += len(chunk)
        else:
            for data, k in zip(chunk, block.which[start:stop].tolist()):
                self.fns[k](data)
                self.sent[self.topic_names[k]] += 1
        stamps = block.stamps[start:stop]
        self.stats.update(stamps)
        self.trace.add('sent', stamps, now)
        if self.clock_pub is not None and self._clock_msg is not None:
            self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(
                int(stamps[-1]), 1_000_000_000)
            self.clock_pub.publish(self._clock_msg)

    def _finish(self) -> None:
        """After the end of stream: (exit_at_end) wait until every consumer has ended its
        stream or is gone (StreamNode.drained: a loss downstream is exit status 1), and
        until everything is acknowledged, then stop."""
        if self.exit_at_end and not self.drained():
            return
        self.wait_acked(self.pubs, timeout_s=self.end_timeout_s)
        self.wait_acked([self._eos_pub], timeout_s=2.0)   # readers of exited nodes never ack
        self.state = 'ended'
        if self.exit_at_end:
            self.stop()

    def close(self) -> None:
        seconds = (self.t_end or time.monotonic()) - (self.t_play or time.monotonic())
        rate = self.stats.count / seconds if seconds > 0 else 0.0
        extra = f', behind real time by up to {self.behind_ns_max / 1e6:.1f} ms' \
            if self.rate > 0 else ''
        passes = self.playback.passes + 1 if self.t_play else 0
        self.say(
            f'summary: {self.state}; {self.stats.text()} in {seconds:.3f} s '
            f'({rate:.0f} samples/s){extra}, {passes} passes, '
            f'waited for flow control {self.waited_for_flow} times, cpu {self.cpu_s():.2f} s')
        super().close()     # run_main prints the reason (`self.error`) last


def main(argv=None) -> int:
    return run_main(NAME, __doc__.strip(), PARAMS, lambda: [BagPlayer()], argv)


if __name__ == '__main__':
    sys.exit(main())
