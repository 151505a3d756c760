"""`SubscriberGate`: a node's stream waits until named output topics have their subscribers
(and the integrator's ack topics their publishers, nodes/ack_window.py);
`SubscriberSeen`: which subscribers of a node's topics may still report progress.

DDS delivers to a volatile reader (the ros2/examples default `10`: reliable, volatile,
keep last 10) only what is published after its writer has matched it; discovery between
two processes takes from a few tenths of a second to over 3 s on a loaded machine (a lost
discovery message waits for the next periodic announcement). A consumer started before
the graph therefore missed the first seconds of a live stream: 2110 and 2388 of 2501
messages in 2 of 3 runs measured (docs/consuming.md, "Rates and bursts"). With
`wait_for_subscribers` the conditioner and the integrator take no input, and report no
progress (so a player that waits for them, `wait_for_nodes`, does not start), until each
named topic they publish has that many matched subscriptions (`Publisher.
get_subscription_count`: the writer's own view, not the graph's); after
`wait_for_subscribers_s` the node gives up with one line naming the topic (exit status
2). Once open the gate stays open (later streams of a node left running do not wait).
"""
from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterable

from rollover_kinematics.errors import NodeError
from rollover_kinematics.io.outputs import subscriber_counts

UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'   # what the graph says before a node's name is known
NON_REPORTER_S = 0.5         # a subscriber without a progress publisher this long does not report


def full_name(info) -> str:
    """The fully qualified node name of a TopicEndpointInfo."""
    return info.node_namespace.rstrip('/') + '/' + info.node_name


class SubscriberSeen:
    """When each subscriber node of a node's topics was first seen, and whether one may
    still send a first progress report on `progress_topic` (StreamNode's flow control: a
    plain consumer, whose node has no progress publisher NON_REPORTER_S after it was
    first seen, does not hold the stream)."""

    def __init__(self, progress_topic: str) -> None:
        self.progress_topic = progress_topic
        self.first_seen: dict[str, float] = {}     # node -> monotonic s

    def may_report(self, node, topic: str, now: float) -> bool:
        """Whether a subscriber of `topic` may still send a first progress report: its
        node publishes progress, is not known by name yet, or was first seen less than
        NON_REPORTER_S ago (its progress publisher may be discovered later)."""
        try:
            subscribers = node.get_subscriptions_info_by_topic(topic)
            reporters = {full_name(i)
                         for i in node.get_publishers_info_by_topic(self.progress_topic)}
        except Exception:  # noqa: BLE001 - the context may be shutting down
            return False
        for info in subscribers:
            name = full_name(info)
            first = self.first_seen.setdefault(name, now)
            if info.node_name == UNKNOWN_NODE or name in reporters or now - first < NON_REPORTER_S:
                return True
        return False

    def note(self, node, topics: Iterable[str], now: float) -> None:
        """When each subscriber node of `topics` was first seen."""
        for topic in topics:
            try:
                infos = node.get_subscriptions_info_by_topic(topic)
            except Exception:  # noqa: BLE001 - the context may be shutting down
                return
            for info in infos:
                if info.node_name != UNKNOWN_NODE:
                    self.first_seen.setdefault(full_name(info), now)


class SubscriberGate:
    """The topics of `wait_for_subscribers` among a node's publishers, and whether they
    all have their matched subscriptions yet (`closed`)."""

    def __init__(self, node, publishers: Iterable, values) -> None:
        wanted = subscriber_counts(values.get('wait_for_subscribers') or [])
        resolved = {node.resolve_topic_name(topic): n for topic, n in wanted.items()}
        # (topic, count of matched endpoints, wanted, what is counted)
        self.waits: list[tuple[str, Callable[[], int], int, str]] = [
            (pub.topic_name, pub.get_subscription_count, resolved[pub.topic_name],
             'subscriptions') for pub in publishers if pub.topic_name in resolved]
        self.timeout_s = float(values.get('wait_for_subscribers_s', 60.0))
        self.node = node
        self.t0 = time.monotonic()
        self.open = not self.waits

    def wait_for_publishers(self, topics: Iterable[str], count: Callable[[str], int]) -> None:
        """Wait also until each of `topics` has a matched publisher, `count(topic)` (the
        integrator's ack topics, nodes/ack_window.py)."""
        for topic in topics:
            self.waits.append((topic, functools.partial(count, topic), 1, 'publishers'))
            self.open = False

    def add(self, other: SubscriberGate) -> None:
        """Wait for `other`'s topics too (imu_pipeline: the conditioner takes the input
        of both nodes)."""
        self.waits += other.waits
        self.open = self.open and other.open
        other.waits, other.open = [], True

    def closed(self) -> bool:
        """True while a topic lacks its subscriptions; NodeError (exit status 2) naming
        it once `wait_for_subscribers_s` have passed."""
        if self.open:
            return False
        missing = [(topic, count(), n, what) for topic, count, n, what in self.waits]
        missing = [m for m in missing if m[1] < m[2]]
        waited = time.monotonic() - self.t0
        if not missing:
            self.open = True
            wanted = ', '.join(f'{topic} {n} {what}' for topic, _, n, what in self.waits)
            self.node.get_logger().info(f'matched after {waited:.2f} s: {wanted}')
            return False
        if waited >= self.timeout_s:
            topic, have, n, what = missing[0]
            why = 'wait_for_subscribers' if what == 'subscriptions' else \
                'ack_topics, waited for wait_for_subscribers_s'
            raise NodeError(f'{topic}: {have} of {n} {what} matched after '
                            f'{self.timeout_s:g} s ({why})')
        return True
