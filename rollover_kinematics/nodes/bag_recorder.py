"""bag_recorder: writes topics (raw CDR, in batches) to a rosbag2 MCAP directory.

Default topics: the graph's recorded outputs (io/outputs.OUTPUTS: /rollover/{imu_filtered,
odometry,accel,accel_body,euler,data_quality} and the topics of `point_names`). Each topic
is stored with the QoS its publishers offer (discovery, as `ros2 bag record` does) and
taken from the DDS reader every WRITE_PERIOD_S (no callback per message). With
/rollover/odometry recorded, /tf, /tf_static and /rollover/vehicle are derived from it
(io/recording.py; the reconstruction parameters give the IMU position, the body points
and the vehicle). Log time
(`log_time`): the header stamp, the receive time or `auto` (header for a replay: stamps
more than 10 s off the wall clock; io/recording.py), noted in metadata.yaml custom_data.
The bag is written under a partial name and renamed into place when it is complete: at
the end of the stream (every recorded topic's end-of-stream count received) and on
SIGINT/SIGTERM (with what was received). With exit_at_end false, every further stream
goes to its own bag: OUTPUT-0002, OUTPUT-0003, ... A write error (a full disk) is
reported as such and ends the recorder with exit status 1, leaving the partial bag.
"""
from __future__ import annotations

import sys

from rollover_kinematics.errors import BagWriteError, NodeError
from rollover_kinematics.io import outputs
from rollover_kinematics.io.recording import CHUNK_SIZE, LOG_TIME_MODES, Recording, recorded_topics
from rollover_kinematics.nodes.node_main import run_main
from rollover_kinematics.nodes.node_params import Param, reconstruction_param_specs
from rollover_kinematics.nodes.publishing import PolledSubscription, message_class
from rollover_kinematics.nodes.qos import data_qos, offered_profiles
from rollover_kinematics.nodes.stream_node import StreamNode
from rollover_kinematics.nodes.stream_stats import Inbox, StreamStats, header_stamps

NAME = 'bag_recorder'
WRITE_PERIOD_S = 0.01
TAKE_LIMIT = 20_000          # messages taken per topic and tick at most

PARAMS = [
    Param('output', '', 'output bag directory (required); a second stream goes to '
                        'OUTPUT-0002 and so on'),
    Param('topics', [], "topics to record: 'NAME' for the package's topics, or "
                        "'NAME:pkg/msg/Type' ([] = the outputs of the graph, see "
                        'io/outputs.OUTPUTS, with those of point_names)', 'string_array'),
    Param('point_names', [], 'body points whose topics are recorded by default (the '
                             'reconstruction parameter of the same name)', 'string_array'),
    Param('overwrite', False, 'replace an existing bag'),
    Param('log_time', 'auto', f"{', '.join(LOG_TIME_MODES)}: log time = header stamp, "
                              'receive time, or header when the stamps are more than 10 s '
                              'off the wall clock (a replay), else receive'),
    Param('chunk_size', CHUNK_SIZE, 'MCAP chunk size, bytes (writing a chunk holds up the '
                                    'receipt of samples for about 2 ms per 100 kB; a killed '
                                    'recorder loses at most the chunk being filled)'),
    Param('gap_limit_s', 0.0, 'report stamp steps longer than this as gaps (0 = 1.5 x the '
                              'median step)'),
]
# imu_position_base and the body points, for /tf_static (io/recording.py: the viewer topics)
PARAMS += [p for p in reconstruction_param_specs() if p.name not in {q.name for q in PARAMS}]


def default_topics(point_names: list[str] | tuple[str, ...] = ()) -> list[str]:
    """The output topics recorded by default (io/outputs.OUTPUTS, `recorded` rows of the
    graph's nodes), those of the body points in `point_names` too."""
    return list(recorded_topics(point_names))


class BagRecorder(StreamNode):
    """Takes each recorded topic raw from the DDS reader, writes every WRITE_PERIOD_S."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NAME, PARAMS, **kwargs)
        v = self.values
        if not v['output']:
            raise NodeError("parameter 'output' is required (-p output:=DIR)")
        specs = []
        for item in v['topics'] or default_topics(v['point_names']):
            topic, _, msgtype = item.partition(':')
            msgtype = msgtype or outputs.msgtype_of(topic)
            if not msgtype:
                raise NodeError(f"topic {topic!r}: unknown type, give it as '{topic}:pkg/msg/Type'")
            try:
                cls = message_class(msgtype)
            except (ImportError, AttributeError, ValueError):
                raise NodeError(f'topic {topic!r}: cannot import message type '
                                f'{msgtype!r}') from None
            specs.append((topic, msgtype, cls))
        self.gap_limit_s = self.number('gap_limit_s', 0.0)
        self.subs: dict[str, PolledSubscription] = {}
        self.types: dict[str, str] = {}
        for topic, msgtype, cls in specs:
            sub = PolledSubscription(self, cls, topic, data_qos())
            self.subs[sub.topic_name] = sub
            self.types[sub.topic_name] = msgtype
        self.recording = Recording(v['output'], self.types, qos=self._offered,
                                   log_time=str(v['log_time']),
                                   overwrite=bool(v['overwrite']),
                                   chunk_size=int(self.number('chunk_size', 1024)),
                                   viewer=self.reconstruction_params())
        self.recording.open()
        self.error: str | None = None
        self.buffers = {name: Inbox(timed=True) for name in self.subs}   # receive times
        self._new_stats()
        for name in self.subs:
            self.taken[name] = 0
        self.ended = False
        self.start_timer(WRITE_PERIOD_S, self._tick)
        self.get_logger().info(f'recording {", ".join(self.subs)} -> {v["output"]}')

    def _offered(self, topic: str) -> list:
        """The QoS the topic's publishers offer (the package's own when none is known)."""
        return offered_profiles(self, topic) or (
            outputs.offered_qos(topic) if outputs.msgtype_of(topic) else [])

    def _write(self) -> None:
        for name, inbox in self.buffers.items():
            inbox.fill(self.subs[name], TAKE_LIMIT)
            if not inbox:
                continue
            msgs, received = inbox.take()
            stamps = header_stamps(msgs)
            if self.ended:                    # the next stream starts: its own bag
                self.ended = False
                self._new_stats()
                self.get_logger().info(f'a new stream: recording to {self.recording.path}')
            try:
                self.recording.write(name, msgs, stamps, received)
            except BagWriteError as error:
                self._failed(str(error))
                return
            _, bad = self.stats[name].update(stamps)
            if bad:
                self.get_logger().warning(f'{name}: {bad} messages out of order')
            self.trace.add(f'received:{name}', stamps, received)
            self.taken[name] += len(msgs)
        self.report_progress()

    def _failed(self, text: str) -> None:
        """The bag cannot be written (e.g. the disk is full): exit status 1."""
        self.error = text
        self.problem(text)
        self.exit_code = 1
        self.ended = True
        self.stop()

    def _tick(self) -> None:
        self._write()
        if self.ended:
            return
        state = self.end_state()
        if state == 'running':
            return
        lost = self.lost_input('messages')
        if lost:
            self.exit_code = 1
        self._close_bag()
        # its own end of stream: the publishers stop waiting for it (stream_node.drain)
        # before its counts are reset for the next stream
        self.publish_eos({}, lost or self.error is not None)
        self.report_progress(force=True)
        self.get_logger().info(f'end of stream ({state}): {self.summary()}')
        self.ended = True
        if self.exit_at_end:
            self.stop()
        else:       # what comes next (an end of stream too) is the next stream's
            self.reset_stream()
            self.recording.next_stream()

    def _new_stats(self) -> None:
        self.stats = {name: StreamStats(name, gap_limit_s=self.gap_limit_s)
                      for name in self.subs}

    def _close_bag(self) -> None:
        if self.error is not None or not self.recording.is_open:
            return
        self._write()
        try:
            self.recording.close()
        except BagWriteError as error:
            self._failed(str(error))

    def summary(self) -> str:
        parts = []
        for name, stats in self.stats.items():
            parts.append(stats.text() + self.of_expected(name))
        lost = sum(max(0, v) for v in self.input_losses().values())
        where = self.recording.closed[-1] if self.recording.closed else '(not written)'
        return (f'received {", ".join(parts)}; lost {lost}; cpu {self.cpu_s():.2f} s; '
                f'bag {where}')

    def close(self) -> None:
        try:
            self._close_bag()
        finally:
            super().close()   # the summary line
            if self.error:
                print(f'{NAME}: error: {self.error}', file=sys.stderr, flush=True)

    def destroy_node(self) -> None:
        for sub in self.subs.values():
            sub.destroy()
        super().destroy_node()


def main(argv=None) -> int:
    return run_main(NAME, __doc__.strip(), PARAMS, lambda: [BagRecorder()], argv)


if __name__ == '__main__':
    sys.exit(main())
