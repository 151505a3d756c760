"""Pre-serialised CDR on rclpy topics: message classes, publishing rows of messages
(`publish_rows`, the flow-controlled `Outbox`), taking raw messages in the node's tick
(`PolledSubscription`).

The data topics carry CDR encoded in numpy (io/cdr.py, io/outputs.py) and taken raw:
no per-message (de)serialisation in Python.
"""
from __future__ import annotations

import importlib
import time
from collections import deque
from collections.abc import Callable, Sequence

import numpy as np

from rollover_kinematics.nodes.node_params import TICK_PERIOD_S


def message_class(msgtype: str) -> type:
    """The rclpy message class of a ROS 2 type name such as 'nav_msgs/msg/Odometry'."""
    pkg, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


# Publishing pre-serialised bytes: rclpy's public `Publisher.publish(bytes)` does
# `with self.handle:` and two isinstance checks, then calls the C++ publisher's
# `publish_raw`; calling that one directly (private: `_Publisher__publisher`) saves those.
# Measured (bench/ros_passthrough.py --publish-api: 10 000 pre-serialised 324-byte
# sensor_msgs/Imu, data QoS with its history full, the two alternating in one process,
# median of 5 rounds; rclpy Jazzy, rmw_fastrtps_cpp, 2 shared cores under load, 3 runs):
#   no subscriber:   publish 4.37-4.77 us CPU/msg (53k-113k msgs/s),
#                    publish_raw 3.51-3.92 us CPU/msg (82k-140k msgs/s): 0.85 us (18 %) less
#   raw subscriber in another process (--subscriber, 3 runs): publish 14.6-17.1,
#                    publish_raw 12.0-19.7 us CPU/msg: DDS dominates, the difference is
#                    lost in the noise (either sign)
# The private call is measurably faster (about 50 ms CPU per second of a 10 kHz graph's
# six published streams), so it is used where it exists, the public API otherwise. It
# skips the handle's lock: safe here, as publishers are destroyed only after spinning.
def raw_publish_fn(publisher) -> Callable[[bytes], None]:
    """The fastest way to publish pre-serialised bytes on an rclpy publisher: its C++
    publisher's `publish_raw` (see above), else the public `publish`."""
    inner = getattr(publisher, '_Publisher__publisher', None)
    fn = getattr(inner, 'publish_raw', None)
    return fn if fn is not None else publisher.publish


def publish_rows(fn: Callable[[bytes], None], rows: np.ndarray,
                 times: list[int] | None = None) -> int:
    """Publish each row of a (count, size) uint8 array as one message; returns count.

    With `times`, the wall time (ns) of each publish is appended to it (tracing).
    """
    count = rows.shape[0]
    if count == 0:
        return 0
    data = rows.tobytes()
    size = rows.shape[1]
    if times is None:
        for i in range(0, count * size, size):
            fn(data[i:i + size])
    else:
        now = time.time_ns
        for i in range(0, count * size, size):
            fn(data[i:i + size])
            times.append(now())
    return count


PACE_CREDIT_TICKS = 2   # a paced Outbox resuming after idle: two ticks' worth of wall time


class Outbox:
    """Rows waiting to be published on one or more topics in lockstep (row i of every
    topic belongs to the same sample), sent in slices that flow control allows.

    A keep-last history of depth DATA_DEPTH loses the oldest samples a reader has not
    taken yet once more are in flight; so a node never publishes more than its room
    (`max_in_flight` less what its slowest consumer has not taken): the rest waits here
    for the next tick, and the node takes no input while anything waits (no deadlock:
    publishing a whole processed batch at once could overflow the history, after which
    the consumer's progress never reaches what the node waits for).

    `pace` > 0 (live streams, `live_pace`): rows are released no faster than `pace`
    seconds of their stamps per second of wall time, counted from the last row sent (no
    credit is saved up while nothing waits). A backlog (the bias window's results, which
    come all at once when it closes; what piled up in a stall) then reaches consumers
    spread over time at a multiple of the stream's own pace instead of in one burst that
    overflows a shallow keep-last reader; the live edge, which comes at the stream's pace,
    goes out as it comes.
    """

    def __init__(self, fns: Sequence[Callable[[bytes], None]], pace: float = 0.0,
                 clock: Callable[[], int] = time.monotonic_ns, tick_s: float = TICK_PERIOD_S):
        self.fns = list(fns)
        self.credit_ns = int(PACE_CREDIT_TICKS * tick_s * 1e9)   # after idle: 2 ticks
        self.queue: deque[tuple[list[np.ndarray], np.ndarray]] = deque()
        self.pos = 0            # rows of the queue's head already sent
        self.waiting = 0
        self.pace = float(pace)
        self.clock = clock
        self.edge: float | None = None    # stamps up to here may go (pace > 0)
        self.t_edge = 0
        self.caught_up = False            # the last send emptied the queue

    def __len__(self) -> int:
        return self.waiting

    def put(self, blocks: Sequence[np.ndarray], stamps: np.ndarray) -> None:
        """Queue (n, size) uint8 rows per topic (in `fns` order) and their n stamps."""
        if len(stamps):
            self.queue.append(([np.asarray(b) for b in blocks], np.asarray(stamps)))
            self.waiting += len(stamps)

    def send(self, room: int, times: list[int] | None = None) -> np.ndarray:
        """Publish at most `room` rows of every topic (and, paced, only those due); the
        stamps of the rows sent. With `times`, the wall time of each publish on the first
        topic (tracing)."""
        sent = []
        edge = self._edge()
        while room > 0 and self.queue:
            blocks, stamps = self.queue[0]
            a = self.pos
            b = min(len(stamps), a + room)
            if edge is not None:
                b = a + int(np.searchsorted(stamps[a:b], edge, side='right'))
                if b == a:
                    break
            for k, (fn, rows) in enumerate(zip(self.fns, blocks)):
                publish_rows(fn, rows[a:b], times if k == 0 else None)
            sent.append(stamps[a:b])
            room -= b - a
            self.waiting -= b - a
            self.pos = b
            if b == len(stamps):
                self.queue.popleft()
                self.pos = 0
        if edge is not None and sent and not self.queue:
            self.edge = float(sent[-1][-1])       # caught up: no credit saved up
            self.caught_up = True
        return np.concatenate(sent) if sent else np.empty(0, np.int64)

    def _edge(self) -> float | None:
        """The latest stamp that may go now (None: not paced)."""
        if self.pace <= 0 or not self.queue:
            return None
        now = self.clock()
        head = float(self.queue[0][1][self.pos])
        if self.edge is None or (self.caught_up and head < self.edge):
            self.edge = head    # the first row, or a new stream whose stamps start lower
        else:    # after an idle spell at most credit_ns of wall time counts
            elapsed = now - self.t_edge
            self.edge += (min(elapsed, self.credit_ns) if self.caught_up else elapsed) * self.pace
        self.t_edge = now
        self.caught_up = False
        self.edge = max(self.edge, head)     # the next row is always due (a gap in stamps)
        return self.edge


# Taking raw messages from the tick instead of per-message executor callbacks: the
# EventsExecutor's dispatch (the rmw listener's unread count, one wake-up per message,
# the pybind call into Python) costs 7-11 us per message; taking from a subscription the
# executor does not know costs 5 us (research/profile.md (b): 16 -> 5 us per message).
def _private_subscription(node, msg_type, topic: str, qos):
    """An rcl subscription on `node` that no executor sees (rclpy's private API)."""
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.type_support import check_is_valid_msg_type
    check_is_valid_msg_type(msg_type)
    with node.handle:
        return _rclpy.Subscription(node.handle, msg_type, topic, qos.get_c_qos_profile())


class PolledSubscription:
    """A raw subscription whose messages wait in the DDS reader's history until the
    node's tick takes them (`take`): no executor callback per message.

    It is an rcl subscription of `node` itself (same name in the graph, remapped like
    any of the node's topics), created through rclpy's private `_rclpy.Subscription` so
    that the node's executor does not dispatch it; where that API is missing, a
    subscription of a helper node `<name>_input` that is never spun.
    """

    def __init__(self, node, msg_type, topic: str, qos):
        self.msg_type = msg_type
        self.helper = None
        try:
            self.handle = _private_subscription(node, msg_type, topic, qos)
            self.topic_name = self.handle.get_topic_name()
        except (ImportError, AttributeError, TypeError):
            import rclpy
            self.helper = rclpy.create_node(f'{node.get_name()}_input',
                                            namespace=node.get_namespace(),
                                            context=node.context,
                                            start_parameter_services=False)
            sub = self.helper.create_subscription(msg_type, topic, lambda _: None, qos,
                                                  raw=True)
            self.handle, self.topic_name = sub.handle, sub.topic_name

    def take(self, limit: int, messages: list[bytes], times: list[int] | None = None) -> int:
        """Move up to `limit` waiting messages (CDR bytes) to `messages` and, with
        `times`, their DDS receive times (ns since the epoch); returns how many."""
        take, msg_type = self.handle.take_message, self.msg_type
        n = 0
        while n < limit:
            got = take(msg_type, True)
            if got is None:
                break
            messages.append(got[0])
            if times is not None:
                times.append(got[1]['received_timestamp'])
            n += 1
        return n

    def destroy(self) -> None:
        if self.helper is not None:
            self.helper.destroy_node()
        else:
            self.handle.destroy_when_not_in_use()
