"""bag_player: publishes the sensor_msgs/Imu topics of a bag with their header stamps.

The CDR bytes of the bag are published as they are (no deserialisation), in header-stamp
order, paced by `rate` (1.0 = real time; 0 = as fast as the graph takes them: the
progress reports of the consumers bound what is in flight, see nodes/common.py). Waits for
its subscribers (and for `wait_for_nodes`) before it starts, then ends the stream with an
end-of-stream message on /rollover/end_of_stream carrying the number of samples sent.
"""
from __future__ import annotations

import sys
import time

import numpy as np
from rclpy.node import Node

from rollover_kinematics.io import cdr
from rollover_kinematics.io.outputs import IMU_RAW_TOPIC
from rollover_kinematics.nodes.common import (
    TICK_PERIOD_S, NodeError, Param, StreamNodeMixin, StreamStats, data_qos, header_stamps,
    raw_publish_fn, run_main)

NAME = 'bag_player'
DESCRIPTION = __doc__.strip().splitlines()[0]

PARAMS = [
    Param('bag', '', 'input bag: rosbag2 directory or .mcap file (required)'),
    Param('topics', [IMU_RAW_TOPIC], 'sensor_msgs/Imu topics of the bag to publish (each '
                                     'on its own name; remap the ROS way)', 'string_array'),
    Param('rate', 1.0, 'playback rate: 1.0 = real time, 0 = as fast as the graph takes '
                       'them without loss'),
    Param('start_offset_s', 0.0, 'skip this many seconds from the first sample'),
    Param('loop', False, 'play again and again (each pass shifted by the bag span so the '
                         'stamps keep increasing; no end of stream)'),
    Param('clock', False, 'publish rosgraph_msgs/Clock on /clock (the stamp of the latest '
                          'sample)'),
    Param('wait_for_subscribers_s', 10.0, 'wait at most this long for subscribers (and '
                                          'wait_for_nodes) before playing, s'),
    Param('wait_for_nodes', [], 'node names that must have reported progress before '
                                'playing starts', 'string_array'),
    Param('max_in_flight', 8000, 'at most this many samples sent but not yet taken by the '
                                 'slowest consumer'),
    Param('batch_size', 2000, 'at most this many samples per 2 ms tick'),
    Param('exit_at_end', True, 'exit once the stream has been played and acknowledged'),
]


class BagPlayer(StreamNodeMixin, Node):
    def __init__(self, **kwargs) -> None:
        super().__init__(NAME, **kwargs)
        self._stream_init(PARAMS)
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Imu
        from rollover_kinematics.io.bag import read_topic_raw

        v = self.values
        bag = v['bag']
        if not bag:
            raise NodeError("parameter 'bag' is required (-p bag:=PATH)")
        topics = list(v['topics']) or [IMU_RAW_TOPIC]
        self.rate = self.number('rate', 0.0)
        self.max_in_flight = int(self.number('max_in_flight', 1))
        self.batch_size = int(self.number('batch_size', 1))
        self.wait_s = self.number('wait_for_subscribers_s', 0.0)
        self.wait_for_nodes = [n.lstrip('/') for n in v['wait_for_nodes']]
        self.loop = bool(v['loop'])
        offset_ns = int(self.number('start_offset_s', 0.0) * 1e9)

        payloads, stamps, which = [], [], []
        for k, topic in enumerate(topics):
            _, data, msgtype = read_topic_raw(bag, topic)
            if msgtype != cdr.IMU:
                raise NodeError(f'{bag} {topic}: {msgtype}, not {cdr.IMU}')
            payloads.extend(data)
            stamps.append(header_stamps(data))
            which.append(np.full(len(data), k, np.int32))
        stamps_all = np.concatenate(stamps)
        which_all = np.concatenate(which)
        order = np.argsort(stamps_all, kind='stable')
        keep = order[stamps_all[order] >= stamps_all.min() + offset_ns]
        if keep.size == 0:
            raise NodeError(f'{bag}: no samples after start_offset_s')
        self.payloads = [payloads[i] for i in keep]
        self.stamps = stamps_all[keep]
        self.which = which_all[keep]
        self.span_ns = int(self.stamps[-1] - self.stamps[0])
        steps = np.diff(self.stamps)
        self.step_ns = int(np.median(steps)) if steps.size else 1
        self.pubs = [self.create_publisher(Imu, t, data_qos()) for t in topics]
        self.topic_names = [p.topic_name for p in self.pubs]
        self.fns = [raw_publish_fn(p) for p in self.pubs]
        for name in self.topic_names:
            self.sent[name] = 0
        self.single = len(self.pubs) == 1
        self.clock_pub = self.create_publisher(Clock, '/clock', 10) if v['clock'] else None
        self._clock_msg = Clock() if v['clock'] else None
        self.stats = StreamStats('sent')
        self.index = 0
        self.passes = 0
        self.state = 'waiting'
        self.t_wait = time.monotonic()
        self.t_play = 0.0
        self.t_end = 0.0
        self.behind_ns_max = 0
        self.waited_for_flow = 0
        self.get_logger().info(
            f'{bag}: {len(self.payloads)} samples on {", ".join(self.topic_names)}, '
            f'{self.span_ns / 1e9:.3f} s, rate {self.rate:g}; waiting for subscribers')
        self.timer = self.create_timer(TICK_PERIOD_S, self._tick)

    # ------------------------------------------------------------------ waiting
    def _ready(self) -> tuple[bool, str]:
        for pub, name in zip(self.pubs, self.topic_names):
            matched = pub.get_subscription_count()
            known = self.count_subscribers(name)
            if matched < 1 or matched < known:
                return False, f'{name}: {matched} of {max(known, 1)} subscribers matched'
        heard = {r.lstrip('/') for r in self.reporters}
        missing = [n for n in self.wait_for_nodes if n not in heard]
        if missing:
            return False, f'no progress report yet from {", ".join(missing)}'
        return True, ''

    def _tick(self) -> None:
        if self.state == 'waiting':
            ready, why = self._ready()
            if not ready:
                if time.monotonic() - self.t_wait < self.wait_s:
                    return
                self.get_logger().warning(f'starting anyway after {self.wait_s:g} s: {why}')
            self.state = 'playing'
            self.t_play = time.monotonic()
            self.get_logger().info('playing')
        if self.state == 'playing':
            self._play()
        elif self.state == 'draining':
            self._finish()

    # ------------------------------------------------------------------ playing
    def _play(self) -> None:
        total = len(self.payloads)
        stop = total
        if self.rate > 0:
            elapsed_ns = (time.monotonic() - self.t_play) * 1e9 * self.rate
            shift = self.passes * (self.span_ns + self.step_ns)
            due = int(np.searchsorted(self.stamps - self.stamps[0] + shift, elapsed_ns,
                                      side='right'))
            stop = min(total, due)
        stop = min(stop, self.index + self.batch_size)
        room = self.max_in_flight - self.max_in_flight_of(self.topic_names)
        if room < stop - self.index:
            self.waited_for_flow += 1
            stop = self.index + max(0, room)
        if stop > self.index:
            self._publish(self.index, stop)
        if self.rate > 0 and self.index < total:
            shift = self.passes * (self.span_ns + self.step_ns)
            behind = (time.monotonic() - self.t_play) * 1e9 * self.rate \
                - (self.stamps[self.index] - self.stamps[0] + shift)
            self.behind_ns_max = max(self.behind_ns_max, int(behind / self.rate))
        if self.index >= total:
            if self.loop:
                self.passes += 1
                self.index = 0
                self._shift_pass()
                return
            self.state = 'draining'
            self.t_end = time.monotonic()
            self.publish_eos(dict(self.sent))
            self.get_logger().info(f'end of stream: {self.sent}')
            self._finish()

    def _shift_pass(self) -> None:
        """Next loop pass: the same samples, stamps shifted by (span + one step)."""
        shift = self.span_ns + self.step_ns
        sizes = {len(p) for p in self.payloads}
        if len(sizes) != 1:
            raise NodeError('loop needs messages of one size (to shift their stamps)')
        rows = np.frombuffer(b''.join(self.payloads), np.uint8).reshape(len(self.payloads), -1)
        rows = rows.copy()
        stamps = header_stamps(self.payloads) + shift
        sec, nsec = cdr.split_stamps(stamps)
        rows[:, 4:8] = sec.astype('<i4').view(np.uint8).reshape(-1, 4)
        rows[:, 8:12] = nsec.astype('<u4').view(np.uint8).reshape(-1, 4)
        size = rows.shape[1]
        data = rows.tobytes()
        self.payloads = [data[i:i + size] for i in range(0, len(data), size)]

    def _publish(self, start: int, stop: int) -> None:
        now = time.time_ns()
        chunk = self.payloads[start:stop]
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
            for data, k in zip(chunk, self.which[start:stop].tolist()):
                self.fns[k](data)
                self.sent[self.topic_names[k]] += 1
        shift = self.passes * (self.span_ns + self.step_ns)
        stamps = self.stamps[start:stop] + shift
        self.stats.update(stamps)
        self.trace.add('sent', stamps, now)
        self.index = stop
        if self.clock_pub is not None:
            self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(
                int(stamps[-1]), 1_000_000_000)
            self.clock_pub.publish(self._clock_msg)

    def _finish(self) -> None:
        """After the end of stream: wait until everything is acknowledged, then stop."""
        self.wait_acked(self.pubs, timeout_s=self.end_timeout_s)
        self.wait_acked([self._eos_pub], timeout_s=2.0)   # readers of exited nodes never ack
        self.state = 'ended'
        if self.exit_at_end:
            self.done = True
            self.timer.cancel()

    def close(self) -> None:
        seconds = (self.t_end or time.monotonic()) - (self.t_play or time.monotonic())
        rate = self.stats.count / seconds if seconds > 0 else 0.0
        extra = f', behind real time by up to {self.behind_ns_max / 1e6:.1f} ms' \
            if self.rate > 0 else ''
        self.say(
            f'summary: {self.state}; {self.stats.text()} in {seconds:.3f} s '
            f'({rate:.0f} samples/s){extra}, {self.passes} loop passes, '
            f'cpu {self.cpu_s():.2f} s')
        super().close()


def main(argv=None) -> int:
    return run_main(NAME, __doc__.strip(), PARAMS, lambda: [BagPlayer()], argv)


if __name__ == '__main__':
    sys.exit(main())
