"""`Sender`: the data topics a stream node publishes in lockstep, sent as flow control allows.

The conditioner (/rollover/imu_filtered) and the integrator (odometry, accel, ...) queue
their encoded rows here (`put`); each tick (and after each put) `send` publishes what
the Outbox releases (paced by `live_pace`, publishing.Outbox) within the room left:

    room = max_in_flight - (sent - taken by the slowest reporting consumer)   per topic
           (and at most the ack window's room, nodes/ack_window.py, with ack_topics)

counts what went out in the node's `sent` (its end-of-stream counts) and `stats`, and
traces the publish times of the first topic (ROLLOVER_KINEMATICS_TRACE_DIR). `held()`
tells the node to take no input: rows wait, or more than half `max_in_flight` is in
flight (stream_node.py, flow control).
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rollover_kinematics.nodes.ack_window import AckWindow
from rollover_kinematics.nodes.publishing import Outbox, raw_publish_fn
from rollover_kinematics.nodes.qos import max_in_flight
from rollover_kinematics.nodes.stream_stats import StreamStats


class Sender:
    """`node`'s data `publishers` (rows of one sample in lockstep), its flow control and
    counts; `acks` (optional) holds it to what its ack topics acknowledged."""

    def __init__(self, node, publishers: Sequence, tick_s: float,
                 acks: AckWindow | None = None) -> None:
        self.node = node
        self.names = [p.topic_name for p in publishers]
        self.max_in_flight = max_in_flight(node)
        self.outbox = Outbox([raw_publish_fn(p) for p in publishers],
                             pace=node.number('live_pace', 0.0), tick_s=tick_s)
        self.acks = acks if acks else None
        self.stats = StreamStats('sent')
        for name in self.names:
            node.sent[name] = 0

    def __bool__(self) -> bool:
        """Rows wait to be sent."""
        return bool(self.outbox)

    def held(self) -> bool:
        """Rows wait, or more than half `max_in_flight` samples are not yet taken
        downstream: the node takes no input."""
        return bool(self.outbox) or \
            self.node.max_in_flight_of(self.names) > self.max_in_flight // 2

    def put(self, blocks: Sequence[np.ndarray], stamps: np.ndarray) -> None:
        """Queue (n, size) uint8 rows per topic (publishers' order) and their n stamps
        (ns), and send what may go."""
        self.outbox.put(blocks, stamps)
        self.send()

    def send(self) -> None:
        """Publish what waits, as far as flow control allows."""
        if not self.outbox:
            return
        room = self.max_in_flight - self.node.max_in_flight_of(self.names)
        if self.acks is not None:
            room = min(room, self.acks.room())
        times: list[int] | None = [] if self.node.tracing else None
        stamps = self.outbox.send(room, times)
        if self.acks is not None:
            self.acks.sent(stamps)
        for name in self.names:
            self.node.sent[name] += len(stamps)
        self.stats.update(stamps)
        if times is not None:
            self.node.trace.add('published', stamps, np.asarray(times, np.int64))

    def new_stream(self) -> None:
        """Counts and acknowledgements start again (the node resets `sent` itself)."""
        self.stats = StreamStats('sent')
        if self.acks is not None:
            self.acks.new_stream()
