"""`SubscriberGate`: a node's stream waits until named output topics have their subscribers.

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

import time
from collections.abc import Iterable

from rollover_kinematics.errors import NodeError
from rollover_kinematics.io.outputs import subscriber_counts


class SubscriberGate:
    """The topics of `wait_for_subscribers` among a node's publishers, and whether they
    all have their matched subscriptions yet (`closed`)."""

    def __init__(self, node, publishers: Iterable, values) -> None:
        wanted = subscriber_counts(values.get('wait_for_subscribers') or [])
        resolved = {node.resolve_topic_name(topic): n for topic, n in wanted.items()}
        self.waits = [(pub.topic_name, pub, resolved[pub.topic_name])
                      for pub in publishers if pub.topic_name in resolved]
        self.timeout_s = float(values.get('wait_for_subscribers_s', 60.0))
        self.node = node
        self.t0 = time.monotonic()
        self.open = not self.waits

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
        missing = [(topic, pub.get_subscription_count(), n) for topic, pub, n in self.waits]
        missing = [m for m in missing if m[1] < m[2]]
        waited = time.monotonic() - self.t0
        if not missing:
            self.open = True
            wanted = ', '.join(f'{topic} {n}' for topic, _, n in self.waits)
            self.node.get_logger().info(f'subscribers matched after {waited:.2f} s: {wanted}')
            return False
        if waited >= self.timeout_s:
            topic, have, n = missing[0]
            raise NodeError(f'{topic}: {have} of {n} subscriptions matched after '
                            f'{self.timeout_s:g} s (wait_for_subscribers)')
        return True
