"""`AckWindow`: flow control by a consumer's stamped results (the integrator's `ack_topics`).

A plain downstream node (the ros2/examples default QoS `10`: reliable, volatile, keep
last 10) reports no progress on /rollover/progress, so the graph's flow control does not
count it. At 1 kHz its history holds 10 ms of a topic, and it loses the oldest messages
whenever it takes none for longer: after a long tick of the pipeline, or a late wake-up
on a loaded machine (docs/consuming.md, "Rates and bursts"). Such a node usually
publishes its results stamped with the stamp of the samples they come from (header.stamp,
as examples/occupant_probe.py does). Named in `ack_topics`, such a topic acknowledges:

    a message stamped s on it  =  its publisher has taken every message stamped <= s
                                  of every topic of this node it subscribes to.

The integrator then keeps at most `ack_window` output samples sent past the last stamp
acknowledged on each ack topic (the rest waits in its Outbox, and no input is taken
meanwhile): a consumer whose history is at least `ack_window` deep never has more waiting
than its history holds, however late it runs. The stream waits for it, as for a consumer
that reports progress, as long as the topic has a publisher (one silent for
SILENT_WARN_S while samples wait is named in a warning); the node takes no input until
each ack topic has one (SubscriberGate, at most `wait_for_subscribers_s`, then exit 2). A
topic that loses its publisher no longer holds the stream (a warning); back, it holds it
again for what is sent from then on.

The ack subscription is best effort (it matches reliable and best-effort publishers; a
lost acknowledgement is made good by the next), its type is the one the graph reports for
the topic (it must start with a std_msgs/Header), and its messages are taken raw in the
integrator's tick (publishing.PolledSubscription): only their stamps are read.
"""
from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from rollover_kinematics.errors import NodeError
from rollover_kinematics.io.cdr import header_stamp_ns
from rollover_kinematics.nodes.publishing import PolledSubscription, message_class

ACK_DEPTH = 100            # the ack subscription's history (only the latest stamp matters)
LOOKUP_S = 0.1             # how often a topic without subscription yet is looked up
PUBLISHERS_CHECK_S = 0.5   # how often the ack topics' publishers are counted
SILENT_WARN_S = 5.0        # nothing acknowledged this long while samples wait: a warning
NO_LIMIT = sys.maxsize     # room while no ack topic holds the stream


class AckTopic:
    """One ack topic: its raw subscription (once its type is known) and what it has
    acknowledged."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.sub: PolledSubscription | None = None
        self.live = False                 # has a matched publisher (holds the stream)
        self.acked: int | None = None     # latest stamp acknowledged in this stream, ns
        self.floor: int | None = None     # stamps <= this were sent while it was away
        self.t_ack = time.monotonic()     # when it last acknowledged (or joined)
        self.t_warned = 0.0
        self.t_lookup = 0.0
        self.left = False                 # lost its publisher (a warning said so)

    def covers(self) -> int | None:
        """Every stamp <= this needs no acknowledgement from it (None: none yet)."""
        if self.acked is None:
            return self.floor
        return self.acked if self.floor is None else max(self.acked, self.floor)


class AckWindow:
    """The `ack_topics` of a node that publishes stamped samples in lockstep on its data
    topics: `room()` is how many more it may send now, `sent(stamps)` records what it
    sent, `publisher_count(topic)` is what SubscriberGate waits for."""

    def __init__(self, node, topics: Sequence[str], window: int,
                 subscription: Callable[..., Any] = PolledSubscription) -> None:
        if window < 1:
            raise NodeError(f"parameter 'ack_window' must be >= 1, got {window}")
        self.node = node
        self.window = int(window)
        self.topics = [AckTopic(node.resolve_topic_name(t)) for t in dict.fromkeys(topics)]
        self.pending = np.empty(0, np.int64)     # stamps sent, not covered by every live topic
        self.last_sent: int | None = None        # the last stamp sent in this stream, ns
        self.t_checked = 0.0
        self.messages: list[bytes] = []
        self.subscription = subscription     # (node, msg_type, topic, qos): tests pass a fake

    def __bool__(self) -> bool:
        return bool(self.topics)

    # ------------------------------------------------------------------ the gate
    def publisher_count(self, name: str) -> int:
        """Matched publishers of ack topic `name` (0 while its type is not known yet)."""
        topic = next(t for t in self.topics if t.name == name)
        return self._count(topic, time.monotonic())

    def _count(self, topic: AckTopic, now: float) -> int:
        """Matched publishers of `topic`; it joins the stream (holds it) when it has one
        (what was sent before is not its to acknowledge) and leaves when it has none."""
        self._subscribe(topic, now)
        count = 0 if topic.sub is None else topic.sub.handle.get_publisher_count()
        if count and not topic.live:
            topic.live, topic.t_ack, topic.floor = True, now, self.last_sent
            if topic.left:
                topic.left = False
                self.node.get_logger().warning(f'ack topic {topic.name} has a publisher '
                                               'again: the stream waits for it')
        elif not count and topic.live:
            topic.live, topic.left = False, True
            self.node.get_logger().warning(
                f'ack topic {topic.name} has no publisher any more: the stream no longer '
                'waits for it (what its consumer missed is not counted here)')
        return count

    def _subscribe(self, topic: AckTopic, now: float) -> None:
        """Subscribe to `topic` once the graph knows its type (NodeError, exit status 2, for
        a type that is not stamped or not installed)."""
        if topic.sub is not None or now - topic.t_lookup < LOOKUP_S:
            return
        topic.t_lookup = now
        types = dict(self.node.get_topic_names_and_types()).get(topic.name)
        if not types:
            return
        if len(types) > 1:
            raise NodeError(f'ack_topics: {topic.name} has more than one type '
                            f'({", ".join(types)})')
        try:
            cls: Any = message_class(types[0])
        except (ImportError, AttributeError, ValueError):
            raise NodeError(f'ack_topics: {topic.name} carries {types[0]}, which is not '
                            'installed here') from None
        fields = list(cls.get_fields_and_field_types().items())
        if not fields or fields[0] != ('header', 'std_msgs/Header'):
            raise NodeError(f'ack_topics: {topic.name} carries {types[0]}, which does not '
                            'start with a std_msgs/Header (its stamps acknowledge samples)')
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        topic.sub = self.subscription(self.node, cls, topic.name, QoSProfile(
            depth=ACK_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT))
        topic.t_ack = now

    # ------------------------------------------------------------------ flow control
    def sent(self, stamps: np.ndarray) -> None:
        """Stamps (ns, increasing) just sent on the node's data topics."""
        if not len(stamps):
            return
        self.last_sent = int(stamps[-1])
        if any(t.live for t in self.topics):
            if not len(self.pending):      # nothing waited: silence is counted from now
                now = time.monotonic()
                for topic in self.topics:
                    topic.t_ack = now
            self.pending = np.concatenate([self.pending, np.asarray(stamps, np.int64)])

    def room(self) -> int:
        """How many more samples may be sent now: `window` less the most any live ack
        topic has not acknowledged (NO_LIMIT while none is live)."""
        now = time.monotonic()
        if now - self.t_checked >= PUBLISHERS_CHECK_S:
            self.t_checked = now
            for topic in self.topics:
                self._count(topic, now)
        held = 0
        for topic in self.topics:
            if topic.sub is None or not topic.live:
                continue
            self.messages.clear()
            if topic.sub.take(ACK_DEPTH, self.messages):
                # a stamp past the last one sent is not of this stream (a late
                # acknowledgement of the previous one, whose stamps may run higher)
                stamps = [t for t in map(header_stamp_ns, self.messages)
                          if t is not None and self.last_sent is not None
                          and t <= self.last_sent]
                stamp = max(stamps) if stamps else None
                if stamp is not None and (topic.acked is None or stamp > topic.acked):
                    topic.acked, topic.t_ack = stamp, now
            covers = topic.covers()
            waiting = len(self.pending) if covers is None else \
                len(self.pending) - int(np.searchsorted(self.pending, covers, side='right'))
            if waiting >= self.window:
                self._warn_silent(topic, now)
            held = max(held, waiting)
        self._prune()
        if not any(t.live for t in self.topics):
            return NO_LIMIT
        return max(0, self.window - held)

    def _prune(self) -> None:
        """Forget the stamps every live topic has acknowledged."""
        covers = [t.covers() for t in self.topics if t.live]
        if not covers:
            self.pending = self.pending[:0]
        elif all(c is not None for c in covers):
            low = min(c for c in covers if c is not None)
            self.pending = self.pending[int(np.searchsorted(self.pending, low, 'right')):]

    def _warn_silent(self, topic: AckTopic, now: float) -> None:
        if now - topic.t_ack >= SILENT_WARN_S and now - topic.t_warned >= 10.0:
            topic.t_warned = now
            self.node.get_logger().warning(
                f'nothing acknowledged on {topic.name} for {now - topic.t_ack:.0f} s: '
                f'{self.window} samples wait for it (ack_window; a volatile consumer that '
                'matched after they were sent never got them: start the graph with '
                'wait_for_subscribers on the topics it reads)')

    def new_stream(self) -> None:
        """A new stream: nothing of it sent or acknowledged yet."""
        self.pending = self.pending[:0]
        self.last_sent = None
        now = time.monotonic()
        for topic in self.topics:
            topic.acked = topic.floor = None
            topic.t_ack = now
            if topic.sub is not None:      # what the previous stream's consumer still said
                self.messages.clear()
                while topic.sub.take(ACK_DEPTH, self.messages):
                    self.messages.clear()

    def destroy(self) -> None:
        for topic in self.topics:
            if topic.sub is not None:
                topic.sub.destroy()
                topic.sub = None
