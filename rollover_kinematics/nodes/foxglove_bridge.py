"""foxglove_bridge: the graph's output topics, live, on a Foxglove WebSocket server.

Raw subscriptions to the output topics the recorder records (io/outputs.OUTPUTS, with
those of point_names) forward the CDR bytes unchanged to foxglove-sdk channels (schema:
the ROS 2 definition from the rosbags Jazzy typestore; log time = the message's header
stamp, so that the viewer's clock, the /tf stamps and the plots agree). /tf is derived
from /rollover/odometry (io/visual.tf_from_odometry: tf2_msgs cannot be subscribed
without ROS); /tf_static and /rollover/vehicle are sent when a stream starts and again
to each client that subscribes to them (the server keeps no history). The server listens
on `address` (HOST:PORT, 127.0.0.1:8765; port 0 = any free port; the address is logged).
A client slower than the stream loses the oldest messages once its queue
(message_backlog_size; 0 = backlog_s of the stream at publish_rate_hz) is full. Like the
recorder it reports its progress, so the graph never overruns it; with wait_for_client_s
it holds its first report back until a viewer has subscribed, so that a player waiting for
it (`wait_for_nodes`) starts the stream only then.
"""
from __future__ import annotations

import math
import sys
import threading
import time
from typing import cast

from rollover_kinematics.errors import NodeError
from rollover_kinematics.io import outputs, visual
from rollover_kinematics.io.cdr import header_stamps, jazzy_typestore
from rollover_kinematics.nodes.bag_recorder import default_topics
from rollover_kinematics.nodes.node_main import run_main
from rollover_kinematics.nodes.node_params import Param, reconstruction_param_specs
from rollover_kinematics.nodes.publishing import message_class
from rollover_kinematics.nodes.qos import data_qos
from rollover_kinematics.nodes.stream_node import StreamNode

NAME = 'foxglove_bridge'
DEFAULT_ADDRESS = '127.0.0.1:8765'
FORWARD_PERIOD_S = 0.02
FULL_RATE_HZ = 20_000.0      # assumed stream rate when every sample is published
MIN_BACKLOG = 1024           # the SDK's default

PARAMS = reconstruction_param_specs() + [
    Param('address', DEFAULT_ADDRESS, 'HOST:PORT of the WebSocket server (loopback by '
                                      'default; port 0 = any free port)'),
    Param('publish_rate_hz', 0.0, "the integrator's publish_rate_hz (0 = every sample), to "
                                  'size the per-client queue'),
    Param('backlog_s', 2.0, 'seconds of stream a client may fall behind before it loses '
                            'the oldest messages (sizes message_backlog_size)'),
    Param('message_backlog_size', 0, 'messages queued per client (0 = from backlog_s)'),
    Param('linger_s', 1.0, 'with exit_at_end: keep serving this long after the end of the '
                           'stream, so that clients get what is queued'),
    Param('wait_for_client_s', 0.0, 'report progress (which a player waiting for this node '
                                    'needs to start) only once a client has subscribed, or '
                                    'after this many s (0 = at once)'),
]


def parse_address(text: str) -> tuple[str, int]:
    """'HOST:PORT' or 'PORT' -> (host, port); host defaults to 127.0.0.1."""
    host, sep, port = str(text).rpartition(':')
    if not sep:
        host = '127.0.0.1'
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not 0 <= number <= 65535:
        raise NodeError(f"parameter 'address' must be HOST:PORT or PORT, got {text!r}")
    return host or '127.0.0.1', number


def backlog_size(publish_rate_hz: float, channels: int, backlog_s: float) -> int:
    """Messages a client may have queued: backlog_s of all channels at the stream rate."""
    rate = publish_rate_hz if publish_rate_hz > 0 else FULL_RATE_HZ
    return max(MIN_BACKLOG, math.ceil(backlog_s * rate * channels))


class FoxgloveBridge(StreamNode):
    """DDS (raw CDR) -> foxglove-sdk channels."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NAME, PARAMS, **kwargs)
        import foxglove
        from foxglove import Channel, Schema

        self.params = self.reconstruction_params()
        host, port = parse_address(self.values['address'])
        topics = default_topics(self.params.point_names)
        store = jazzy_typestore()
        self.sdk_context = foxglove.Context()

        def channel(topic: str, msgtype: str):
            text = store.generate_msgdef(msgtype, ros_version=2)[0]
            return Channel(topic, message_encoding='cdr', context=self.sdk_context,
                           schema=Schema(name=msgtype, encoding='ros2msg', data=text.encode()))

        self.buffers: dict[str, list[bytes]] = {}
        self.channels = {}
        self.subs = []
        for topic in topics:
            msgtype = outputs.msgtype_of(topic)
            assert msgtype is not None        # default_topics: the package's own
            buf: list[bytes] = []
            sub = self.create_subscription(message_class(msgtype), topic, buf.append,
                                           data_qos(), raw=True)
            self.subs.append(sub)
            self.buffers[sub.topic_name] = buf
            self.channels[sub.topic_name] = channel(sub.topic_name, msgtype)
            self.taken[sub.topic_name] = 0
        self.tf = channel(visual.TF_TOPIC, visual.TF_MESSAGE)
        self.static = {visual.TF_STATIC_TOPIC: channel(visual.TF_STATIC_TOPIC, visual.TF_MESSAGE),
                       visual.VEHICLE_TOPIC: channel(visual.VEHICLE_TOPIC, visual.MARKER_ARRAY)}
        size = int(self.number('message_backlog_size', 0)) or backlog_size(
            self.number('publish_rate_hz', 0.0), len(self.channels) + 1 + len(self.static),
            self.number('backlog_s', 0.0))
        self.linger_s = self.number('linger_s', 0.0)
        self.wait_for_client_s = self.number('wait_for_client_s', 0.0)
        self.client_seen = False
        self._lock = threading.Lock()
        self._resend: set[str] = set()
        bridge = self

        class Listener:
            def on_subscribe(self, client, channel) -> None:   # a server thread
                with bridge._lock:
                    bridge._resend.add(channel.topic)
                    bridge.client_seen = True

        try:
            self.server = foxglove.start_server(
                name=NAME, host=host, port=port, context=self.sdk_context,
                server_listener=cast(foxglove.ServerListener, Listener()),
                message_backlog_size=size)
        except Exception as error:   # noqa: BLE001 - the SDK raises its own types
            raise NodeError(f'cannot serve on {host}:{port}: {error}') from None
        self.url = f'ws://{host}:{self.server.port}'
        self.new_stream()
        self.start_timer(FORWARD_PERIOD_S, self._tick)
        self.get_logger().info(f'Foxglove WebSocket server on {self.url} (queue {size} '
                               f'messages per client): {", ".join(self.channels)}, '
                               f'{visual.TF_TOPIC} (from {outputs.ODOMETRY_TOPIC}), '
                               f'{", ".join(self.static)}')

    def new_stream(self) -> None:
        received = getattr(self, 'received', {})
        if any(received.values()):    # the stream that ended, for the summary at exit
            self.last_received: dict[str, int] | None = dict(received)
        elif not hasattr(self, 'last_received'):
            self.last_received = None
        self.statics: dict[str, bytes] | None = None   # their messages, once the stream started
        self.latest_ns = 0
        self.ending_at: float | None = None
        self.end_state_seen = 'running'
        self.received = dict.fromkeys([*self.channels, visual.TF_TOPIC], 0)

    # ------------------------------------------------------------------ forwarding
    def _tick(self) -> None:
        for name, buf in self.buffers.items():
            if buf:
                n = len(buf)
                msgs = buf[:n]
                del buf[:n]
                self._forward(name, msgs)
                self.taken[name] += n
        self._send_statics()
        if self.client_seen or time.monotonic() - self.t_start >= self.wait_for_client_s:
            self.report_progress()
        if self.ending_at is None:
            state = self.end_state()
            if state == 'running':
                return
            self.end_state_seen = state
            self.ending_at = time.monotonic() + (self.linger_s if self.exit_at_end else 0.0)
        if time.monotonic() >= self.ending_at:
            self.end_stream({}, bool(self.lost_input()), self.end_state_seen, [])

    def _forward(self, name: str, msgs: list[bytes]) -> None:
        stamps = header_stamps(msgs)
        self.latest_ns = max(self.latest_ns, int(stamps.max()))
        if self.statics is None:
            self.statics = {t.topic: t.payloads.message(0) for t in visual.static_topics(
                self.params, int(stamps[0]), outputs.WORLD_FRAME, outputs.BASE_FRAME)}
            with self._lock:
                self._resend.update(self.statics)
        channel = self.channels[name]
        if channel.has_sinks():
            for msg, stamp in zip(msgs, stamps.tolist()):
                channel.log(msg, log_time=stamp)
        if name == outputs.ODOMETRY_TOPIC and self.tf.has_sinks():
            rows = visual.tf_from_odometry(msgs).rows
            for row, stamp in zip(rows, stamps.tolist()):
                self.tf.log(row.tobytes(), log_time=stamp)
            self.received[visual.TF_TOPIC] += len(rows)
        self.received[name] += len(msgs)

    def _send_statics(self) -> None:
        if self.statics is None:
            return
        with self._lock:
            topics = self._resend & set(self.statics)
            self._resend -= topics
        for topic in sorted(topics):
            self.static[topic].log(self.statics[topic], log_time=self.latest_ns)

    # ------------------------------------------------------------------ end
    def summary(self) -> str:
        """The counts of the stream under way, or, when none has started since one ended
        (a bridge left running, stopped after a stream), of the stream that ended."""
        received, which = self.received, ''
        if not any(received.values()) and self.last_received is not None:
            received, which = self.last_received, ' (the last stream)'
        counts = ', '.join(f'{n} {c}' for n, c in received.items())
        expected = ', '.join(f'{t} {n}' for t, n in self.eos_expected.items())
        return (f'received {counts}{which}' + (f' (announced {expected})' if expected else '')
                + f'; cpu {self.cpu_s():.2f} s; {self.url}')

    def close(self) -> None:
        try:
            self.server.stop()
        finally:
            super().close()


def main(argv=None) -> int:
    return run_main(NAME, __doc__.strip(), PARAMS, lambda: [FoxgloveBridge()], argv)


if __name__ == '__main__':
    sys.exit(main())
