"""`Downstream`: what a graph's stream waits for downstream (run's --wait-for-subscribers,
--ack-topic, --ack-window), checked before anything starts and turned into the nodes'
parameters (nodes/subscriber_gate.py, nodes/ack_window.py)."""
from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from rollover_kinematics.errors import ParamError, RunError
from rollover_kinematics.io import outputs

WAIT_FOR_SUBSCRIBERS_S = 60.0   # how long the pipeline waits for them, s
TOPIC_NAME = re.compile(r'^/[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$')


@dataclass(frozen=True)
class Downstream:
    """The stream starts only once each of `wait_for_subscribers` ('TOPIC' or 'TOPIC=N':
    output topics on DDS) has 1 (N) matched subscriptions and each of `ack_topics` a
    publisher, at most `wait_s` (then the node exits 2 naming the topic); a stamp on an
    ack topic acknowledges every output up to it, and at most `ack_window` (None: the
    integrator's default) are sent past the last acknowledged."""

    wait_for_subscribers: tuple[str, ...] = ()
    wait_s: float = WAIT_FOR_SUBSCRIBERS_S
    ack_topics: tuple[str, ...] = ()
    ack_window: int | None = None

    @property
    def waits(self) -> bool:
        return bool(self.wait_for_subscribers or self.ack_topics)

    def check(self, point_names=()) -> None:
        """RunError (status 2, the option named as on the command line) for an entry that
        is not TOPIC[=N], a topic the graph does not publish (--wait-for-subscribers) or
        does publish (--ack-topic), a timeout that is not > 0, a window below 1."""
        try:
            wanted = outputs.subscriber_counts(self.wait_for_subscribers)
        except ParamError as error:
            raise RunError(f'--{error}'.replace('wait_for_subscribers', 'wait-for-subscribers'),
                           2) from None
        live = [outputs.IMU_FILTERED_TOPIC] + [t.topic for t in outputs.output_topics(
            outputs.INTEGRATOR, tuple(point_names))]
        for topic in wanted:
            if topic not in live:
                raise RunError(f'--wait-for-subscribers: {topic} is not a topic the graph '
                               f'publishes (those are {", ".join(live)})', 2)
        for topic in self.ack_topics:
            if not TOPIC_NAME.match(topic):
                raise RunError(f'--ack-topic: {topic!r} is not an absolute topic name '
                               '(/name/of/topic)', 2)
            if topic in live or topic.startswith('/rollover/'):
                raise RunError(f'--ack-topic: {topic} is a topic of the graph itself (name '
                               "the topic a downstream node publishes its results on)", 2)
        if self.waits and not self.wait_s > 0:
            raise RunError(f'--wait-for-subscribers-timeout must be > 0 s, got {self.wait_s:g}',
                           2)
        if self.ack_window is not None and not self.ack_window >= 1:
            raise RunError(f'--ack-window must be >= 1, got {self.ack_window}', 2)

    def gate_params(self, own: Mapping[str, int] | None = None) -> list[tuple[str, Any]]:
        """The conditioner's and the integrator's SubscriberGate parameters; `own`: the
        graph's own subscriptions per topic (the separate layout's integrator and
        recorder), added to what `wait_for_subscribers` asks of a topic it names (else
        the recorder's subscription would count as the downstream node's)."""
        own = own or {}
        wanted = {topic: n + own.get(topic, 0) for topic, n in
                  outputs.subscriber_counts(self.wait_for_subscribers).items()}
        if not (wanted or self.ack_topics):
            return []
        gate: list[tuple[str, Any]] = [('wait_for_subscribers_s', float(self.wait_s))]
        if wanted:
            gate.append(('wait_for_subscribers', [f'{t}={n}' for t, n in wanted.items()]))
        return gate

    def ack_params(self) -> list[tuple[str, Any]]:
        """The integrator's AckWindow parameters."""
        if not self.ack_topics:
            return []
        params: list[tuple[str, Any]] = [('ack_topics', list(self.ack_topics))]
        if self.ack_window is not None:
            params.append(('ack_window', int(self.ack_window)))
        return params


NO_DOWNSTREAM = Downstream()     # the stream waits for nothing downstream
