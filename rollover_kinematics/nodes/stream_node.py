"""`StreamNode`: the rclpy Node base of the streaming graph's nodes.

It declares the node's parameters (with `COMMON_PARAMS`), keeps the counts of the topics
it takes and sends, and speaks the graph's end-of-stream and flow-control protocol
(standard message types only):

* Data topics: see qos.py (reliable, keep-last 20 000, transient-local), pre-serialised
  CDR out, raw bytes in (publishing.py).
* `/rollover/end_of_stream` (diagnostic_msgs/DiagnosticStatus, reliable,
  transient-local): when a node has sent the last sample of a stream it publishes
  name = its node name, message = 'end of stream', values = one KeyValue per topic it
  published: key = the resolved topic name, value = the number of messages sent on it.
  A node that consumes a topic waits for that topic's entry, then until it has received
  that many messages (or `end_timeout_s`, then it reports the loss), finishes its own
  stream (flushes the core) and publishes its own end-of-stream.
* `/rollover/progress` (diagnostic_msgs/DiagnosticStatus, reliable, transient-local):
  every consumer reports, about every 20 ms, name = its node name, values =
  (topic, number of messages taken from it so far). A publisher bounds, per topic, the
  messages sent but not yet taken by the slowest consumer that reported to
  `max_in_flight`: the player waits, the conditioner/integrator stop taking input (and
  so stop reporting progress upstream). Backpressure therefore runs hop by hop up to
  the player and nothing overflows a history (max_in_flight < DATA_DEPTH). (A consumer
  can also be counted by its stamped results: the integrator's ack_topics, ack_window.py.)
  A consumer is waited for as long as it is alive, however slow: alive = its node still
  has a subscription matched on the topic (graph information; DDS drops a participant
  that misses its lease: 20 s with the Fast DDS defaults, for a stopped process as for a
  killed one). One silent for SILENT_WARN_S is named in a warning. One that vanishes
  before it has taken everything, or whose own end of stream reports a problem, is a
  loss downstream (`downstream_problems`): the node exits 1.
* The end, robustly: a node that exits at the end (exit_at_end) stays after its own
  end-of-stream message until every consumer of its data topics has published its own
  end of stream (proof that it received this one; reliable delivery repairs a lost
  message while the writer lives) or is gone. A consumer whose input publisher vanishes
  without an end of stream (after PUBLISHER_GONE_S) ends its stream with a loss report
  instead of waiting for it forever.
  While a topic has a matched subscriber that may still report but no consumer has
  reported on it yet (a node just started: its progress topic may match after its data
  topic), everything sent counts as in flight, for at most FIRST_REPORT_S from the first
  send: a history of DATA_DEPTH (4000) would else overflow before the first report. A
  subscriber whose node has no publisher on /rollover/progress NON_REPORTER_S after it
  was first seen is not one (a plain consumer): it does not hold the stream (it held a
  live stream for 5 s, then released the backlog at once: docs/consuming.md).
* `/rollover/initial_orientation` (geometry_msgs/QuaternionStamped, transient-local):
  q_world_base at the first sample (stamp = the first sample's stamp, i.e. the
  integrator's time origin), from the conditioner's bias window.
"""
from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from rclpy.node import Node

from rollover_kinematics.core.params import ReconstructionParams
from rollover_kinematics.nodes import node_params
from rollover_kinematics.nodes.node_params import Param
from rollover_kinematics.nodes.qos import latched_qos
from rollover_kinematics.nodes.ticking import TickWatch, steady_timer
from rollover_kinematics.nodes.stream_stats import StreamStats, Trace, decode_valid
from rollover_kinematics.nodes.subscriber_gate import (
    UNKNOWN_NODE,
    SubscriberGate,
    SubscriberSeen,
    full_name,
)

EOS_TOPIC = '/rollover/end_of_stream'
PROGRESS_TOPIC = '/rollover/progress'
PROGRESS_PERIOD_S = 0.02
FIRST_REPORT_S = 5.0         # a matched subscriber's first progress report is waited for this long
SILENT_WARN_S = 5.0          # warn of a consumer that has taken nothing for this long
CONSUMER_CHECK_S = 0.5       # how often the consumers' subscriptions are looked up
END_GRACE_S = 5.0            # a consumer that took everything: its end of stream awaited
PUBLISHER_GONE_S = 1.0       # an input without publishers this long (no end of stream)


class StreamNode(Node):
    """An rclpy Node of the streaming graph (see the module docstring for the protocol).

    `StreamNode(node_name, params, **kwargs)` creates the Node (`kwargs` go to rclpy's
    Node: context, parameter_overrides, ...), declares `params` and `COMMON_PARAMS`
    (values in `values`; an unknown parameter is a NodeError), and sets up the
    end-of-stream and progress topics. A subclass registers the topics it consumes in
    `taken` and those it publishes in `sent` (resolved name -> count), starts its tick
    with `start_timer`, and may override `new_stream` (get ready for the next stream),
    `summary` (its one-line summary) and `close`. `run_main` spins it until `done`.
    """

    def __init__(self, node_name: str, params: Sequence[Param], **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        from diagnostic_msgs.msg import DiagnosticStatus
        self.param_specs = node_params.with_common(params)
        self.values: dict[str, Any] = {s.name: node_params.declare(self, s)
                                       for s in self.param_specs}
        node_params.check_overrides(getattr(self, '_parameter_overrides', {}) or {},
                                    self.param_specs)
        self.exit_at_end = bool(self.values['exit_at_end'])
        self.end_timeout_s = float(self.values['end_timeout_s'])
        self.done = False            # run_main stops spinning once every node is done
        self.exit_code = 0
        self.problems: list[str] = []
        self.t_start = time.monotonic()
        self.trace = Trace(self.get_name())
        self.tracing = self.trace.path is not None
        self.timer = None
        self.tick_watch: TickWatch | None = None
        # end of stream
        self._eos_pub = self.create_publisher(DiagnosticStatus, EOS_TOPIC, latched_qos())
        self.eos_expected: dict[str, int] = {}
        self.eos_time: float | None = None
        self._eos_sub = self.create_subscription(DiagnosticStatus, EOS_TOPIC, self._on_eos,
                                                 latched_qos(100))
        # progress (flow control)
        self._progress_pub = self.create_publisher(DiagnosticStatus, PROGRESS_TOPIC,
                                                   latched_qos())
        self._progress_sub = self.create_subscription(DiagnosticStatus, PROGRESS_TOPIC,
                                                      self._on_progress, latched_qos(100))
        self.taken: dict[str, int] = {}        # topics consumed: messages taken
        self.sent: dict[str, int] = {}         # topics published: messages sent
        self.consumers: dict[str, dict[str, tuple[int, float]]] = {}  # topic -> node -> (n, t)
        self._sending_since: dict[str, float] = {}   # topic -> when in_flight first saw it sent
        self._matched: dict[str, tuple[float, bool]] = {}   # topic -> (checked at, any sub)
        self.seen = SubscriberSeen(PROGRESS_TOPIC)  # subscriber nodes: when first seen
        self.gate: SubscriberGate | None = None     # wait_for_subscribers (subscriber_gate.py)
        self.reporters: set[str] = set()
        self.gone: dict[str, dict[str, int]] = {}   # topic -> consumer -> taken when it went
        self.consumer_ends: dict[str, int] = {}     # consumer -> level of its end of stream
        self._consumers_t = 0.0
        self._silent_warned: dict[str, float] = {}
        self._eos_sent_t: float | None = None       # when this node sent its end of stream
        self._no_publisher_t: dict[str, float] = {}
        self.vanished: dict[str, int] = {}          # input topic -> taken when it vanished
        self.local_inputs: set[str] = set()   # inputs read in process (no DDS)
        self._reason: str | None = None
        self._drain_timer = None
        self._drain_t = self._drain_warned = 0.0
        self._all_taken_t: dict[str, float] = {}
        self._last_progress: dict[str, int] | None = None
        self._last_progress_t = 0.0

    # ------------------------------------------------------------------ parameters
    def reconstruction_params(self) -> ReconstructionParams:
        """The reconstruction parameters among `values`, checked (NodeError)."""
        return node_params.reconstruction_params(self.values, f'node {self.get_name()}')

    def check_end_condition(self, params: ReconstructionParams, filter_mode: str) -> None:
        """`end_condition: rest` is offline only (core/drift.streaming_end_condition):
        NodeError with causal filters, a logged note with zero-phase ones."""
        from rollover_kinematics.core.drift import streaming_end_condition
        from rollover_kinematics.errors import NodeError, ParamError
        try:
            note = streaming_end_condition(params.end_condition, filter_mode)
        except ParamError as error:
            raise NodeError(f'node {self.get_name()}: {error}') from None
        if note:
            self.get_logger().info(note)

    def number(self, name: str, minimum: float | None = None) -> float:
        """Parameter `name` as a float (NodeError unless a number >= `minimum`)."""
        return node_params.number(self.values, name, minimum)

    # ------------------------------------------------------------------ ticking
    def start_timer(self, period_s: float, callback: Callable[[], None]) -> None:
        """Call `callback` every `period_s` on the steady clock (`steady_timer`), watched
        by `watchdog`."""
        self.tick_watch = TickWatch(callback, period_s)
        self.timer = steady_timer(self, period_s, self.tick_watch.tick)

    def watchdog(self) -> None:
        """Called by the spin loop (node_main) between executor rounds: a tick timer that
        has stalled is run from here, with a warning (ticking.TickWatch)."""
        if self.tick_watch is not None and self.timer is not None and not self.done \
                and not self.timer.is_canceled():
            self.tick_watch.check(self.get_logger().warning)

    def stop(self) -> None:
        """This node is done: `run_main` stops spinning it (once every node is done).
        Its final counts go out first (and are waited for, 2 s at most), so that the
        publishers upstream see that it took everything before it vanishes."""
        self.done = True
        if self.timer is not None:
            self.timer.cancel()
        if self._drain_timer is not None:
            self._drain_timer.cancel()
        self.final_progress()

    def final_progress(self) -> None:
        """This node's final counts, waited for (2 s at most): the publishers upstream see
        that it took everything before it vanishes (else they count a loss there)."""
        import rclpy
        if self.taken and rclpy.ok(context=self.context):
            self.report_progress(force=True)
            self.wait_acked([self._progress_pub], 2.0)

    # ------------------------------------------------------------------ exit status
    def refuse(self, text: str) -> None:
        """Bad input (what the batch command refuses): logged, exit status 2, and `text`
        is the process's one-line reason (the first refusal wins)."""
        self.problems.append(text)
        self.get_logger().error(text)
        if self.exit_code != 2:
            self._reason = text
        self.exit_code = 2

    def reason(self) -> str | None:
        """The one-line reason of a non-zero exit status: the first refusal, else the
        first problem (run_main prints it last, `run` reports it)."""
        if self._reason:
            return self._reason
        return self.problems[0] if self.problems else None

    # ------------------------------------------------------------------ end of stream
    def _on_eos(self, msg) -> None:
        if self._eos_sent_t is not None and any(msg.name in c for c in self.consumers.values()):
            self.consumer_ends[msg.name] = int.from_bytes(msg.level, 'little') \
                if isinstance(msg.level, bytes) else int(msg.level)
        mine = set(self.taken) - self.local_inputs
        for kv in msg.values:
            if kv.key in mine:
                try:
                    self.eos_expected[kv.key] = int(kv.value)
                except ValueError:
                    self.get_logger().warning(f'bad end-of-stream count {kv.value!r} for '
                                              f'{kv.key} from {msg.name}')
                    continue
                if self.eos_time is None:
                    self.eos_time = time.monotonic()
                self.get_logger().info(f'end of stream from {msg.name}: {kv.key} '
                                       f'{kv.value} messages')

    def publish_eos(self, counts: dict[str, int], problem: bool = False) -> None:
        """Announce the end of this node's stream: messages sent per resolved topic."""
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
        msg = DiagnosticStatus()
        msg.level = DiagnosticStatus.WARN if problem else DiagnosticStatus.OK
        msg.name = self.get_fully_qualified_name()
        msg.message = 'end of stream'
        msg.values = [KeyValue(key=k, value=str(int(v))) for k, v in counts.items()]
        self.consumer_ends = {}
        self._all_taken_t = {}
        self._eos_sent_t = time.monotonic()
        self._eos_pub.publish(msg)

    def end_state(self) -> str:
        """'running', 'complete' (all expected inputs received), 'timeout' or 'vanished'
        (an input's publishers are gone without an end of stream: see `lost_input`)."""
        if not self.taken:
            return 'running'
        if len(self.eos_expected) < len(self.taken):
            return 'vanished' if self._publishers_vanished() else 'running'
        if all(self.taken[t] >= n for t, n in self.eos_expected.items()):
            return 'complete'
        if self.eos_time is not None and time.monotonic() - self.eos_time > self.end_timeout_s:
            return 'timeout'
        return 'running'

    def _publishers_vanished(self) -> bool:
        """True once an input that has delivered messages has had no publisher for
        PUBLISHER_GONE_S without announcing its end (noted in `vanished`)."""
        now = time.monotonic()
        for topic, count in self.taken.items():
            if topic in self.eos_expected or count == 0 or topic in self.local_inputs:
                self._no_publisher_t.pop(topic, None)
                continue
            try:
                publishers = self.count_publishers(topic)
            except Exception:  # noqa: BLE001 - the context may be shutting down
                return False
            if publishers:
                self._no_publisher_t.pop(topic, None)
                continue
            since = self._no_publisher_t.setdefault(topic, now)
            if now - since >= PUBLISHER_GONE_S:
                self.vanished[topic] = count
        return bool(self.vanished)

    def input_losses(self) -> dict[str, int]:
        """Per input topic: messages announced upstream less those taken (if not 0)."""
        return {t: n - self.taken.get(t, 0) for t, n in self.eos_expected.items()
                if self.taken.get(t, 0) != n}

    def lost_input(self, what: str = 'input samples') -> bool:
        """Report messages announced upstream but not received, and inputs whose publisher
        vanished without an end of stream; True if there are any."""
        losses = self.input_losses()
        if losses:
            lost = sum(max(0, n) for n in losses.values())
            expected = sum(self.eos_expected.get(t, 0) for t in losses)
            self.problem(f'lost {lost} of {expected} {what} on {", ".join(losses)} '
                         f'(expected {self.eos_expected}, received {self.taken})')
        for topic, count in self.vanished.items():
            self.problem(f'the publisher of {topic} vanished without an end of stream after '
                         f'{count} {what}: the rest of its stream is lost')
        return bool(losses) or bool(self.vanished)

    def end_stream(self, counts: dict[str, int], problem: bool, state: str,
                   publishers: Iterable) -> None:
        """Announce the end of this node's stream with its counts, wait until `publishers`
        are acknowledged, log the summary; then exit (exit_at_end) or get ready for the
        next stream (`new_stream`)."""
        self.publish_eos(counts, problem)
        self.wait_acked(publishers, self.end_timeout_s)
        if self.exit_at_end:
            self.wait_acked([self._eos_pub], 2.0)   # readers of exited nodes never ack
        self.report_progress(force=True)
        self.get_logger().info(f'end of stream ({state}): {self.summary()}')
        if problem:
            self.exit_code = max(self.exit_code, 1)
        if self.exit_at_end:
            self.drain()
        else:
            self.reset_stream()
            self.new_stream()

    def drain(self) -> None:
        """After this node's end of stream: stop its tick and stay until every consumer
        has ended its stream too or is gone (`consumers_pending`), then check what they
        reported (`downstream_problems`) and stop."""
        if self.timer is not None:
            self.timer.cancel()
        self._drain_t = 0.0
        self._drain_timer = steady_timer(self, 0.02, self._drain_tick)

    def _drain_tick(self) -> None:
        if self.drained():
            self.stop()

    def drained(self) -> bool:
        """After the end of stream: False while consumers are pending (warned of every
        10 s); then True, with their problems (`downstream_problems`) made this node's
        (exit status 1)."""
        pending = self.consumers_pending()
        if pending:
            now = time.monotonic()
            if not self._drain_t:
                self._drain_t = self._drain_warned = now
            if now - self._drain_warned >= 10.0:
                self._drain_warned = now
                self.get_logger().warning(
                    f'end of stream sent {now - self._drain_t:.0f} s ago; waiting for '
                    f'{", ".join(sorted(pending))} to end its stream')
            return False
        for text in self.downstream_problems():
            self.problem(text)
            self.exit_code = max(self.exit_code, 1)
        return True

    def consumers_pending(self) -> set[str]:
        """Consumers (nodes that reported progress on a topic this node sends) that have
        neither published their end of stream since this node's nor gone away, nor taken
        everything END_GRACE_S ago (a sink that publishes no end of stream, such as the
        recorder, and does not exit)."""
        self._refresh_consumers()
        now = time.monotonic()
        pending = set()
        for name in {n for nodes in self.consumers.values() for n in nodes}:
            if name in self.consumer_ends:
                continue
            topics = [t for t, nodes in self.consumers.items()
                      if name in nodes and name not in self.gone.get(t, {})]
            if not topics:
                continue
            if all(self.consumers[t][name][0] >= self.sent.get(t, 0) for t in topics):
                since = self._all_taken_t.setdefault(name, now)
                if now - since >= END_GRACE_S:
                    continue
            else:
                self._all_taken_t.pop(name, None)
            pending.add(name)
        return pending

    def downstream_problems(self) -> list[str]:
        """Losses downstream, as far as this node can see: a consumer whose end of stream
        reports a problem, or that went away before it had taken everything sent."""
        from diagnostic_msgs.msg import DiagnosticStatus
        out = []
        warn = int.from_bytes(DiagnosticStatus.WARN, 'little') \
            if isinstance(DiagnosticStatus.WARN, bytes) else int(DiagnosticStatus.WARN)
        for name, level in sorted(self.consumer_ends.items()):
            if level >= warn:
                out.append(f'consumer {name} reported a problem at the end of its stream '
                           '(see its log)')
        for topic, nodes in self.gone.items():
            for name, taken in sorted(nodes.items()):
                if name not in self.consumer_ends and taken < self.sent.get(topic, 0):
                    out.append(f'consumer {name} went away after taking {taken} of '
                               f'{self.sent[topic]} messages on {topic}: '
                               f'{self.sent[topic] - taken} lost there')
        return out

    def reset_stream(self) -> None:
        """Forget the counts of the stream that ended."""
        self.eos_expected = {}
        self.eos_time = None
        self.vanished = {}
        self._no_publisher_t = {}
        for t in self.taken:
            self.taken[t] = 0
        for t in self.sent:
            self.sent[t] = 0
        self._sending_since = {}

    def new_stream(self) -> None:
        """Get ready for the next stream (a subclass resets its own state here)."""

    # ------------------------------------------------------------------ flow control
    def report_progress(self, force: bool = False) -> None:
        """Publish the counts taken so far (at most every PROGRESS_PERIOD_S / 4, and
        unchanged counts at most once a second, unless `force`)."""
        import rclpy
        if not self.taken or not rclpy.ok(context=self.context) or \
                (self.gate is not None and not self.gate.open):
            return
        now = time.monotonic()
        state = dict(self.taken)
        if not force and state == self._last_progress and now - self._last_progress_t < 1.0:
            return
        if not force and now - self._last_progress_t < PROGRESS_PERIOD_S / 4:
            return
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
        msg = DiagnosticStatus()
        msg.name = self.get_fully_qualified_name()
        msg.message = 'progress'
        msg.values = [KeyValue(key=k, value=str(v)) for k, v in state.items()]
        try:
            self._progress_pub.publish(msg)
        except Exception:   # SIGINT/SIGTERM may shut the context down meanwhile
            if rclpy.ok(context=self.context):
                raise
            return
        self._last_progress, self._last_progress_t = state, now

    def _on_progress(self, msg) -> None:
        self.reporters.add(msg.name)
        now = time.monotonic()
        for kv in msg.values:
            if kv.key in self.sent:
                try:
                    self.consumers.setdefault(kv.key, {})[msg.name] = (int(kv.value), now)
                except ValueError:
                    continue
                gone = self.gone.get(kv.key, {})
                if msg.name in gone:          # back (a process paused past its lease)
                    del gone[msg.name]
                    self.get_logger().warning(f'consumer {msg.name} is back on {kv.key}')

    def in_flight(self, topic: str) -> int:
        """Messages sent on topic not yet taken by its slowest live consumer (however
        long it has been silent: see `_refresh_consumers`); all sent while no consumer
        has reported yet (module docstring)."""
        gone = self.gone.get(topic, {})
        reports = self.consumers.get(topic, {})
        taken = [n for name, (n, _) in reports.items() if name not in gone]
        sent = self.sent.get(topic, 0)
        if taken:
            return max(0, sent - min(taken))
        if not reports and sent and self._unreported(topic, time.monotonic()):
            return sent
        return 0

    def _unreported(self, topic: str, now: float) -> bool:
        """A subscriber is matched but no consumer has reported on `topic`, for less than
        FIRST_REPORT_S since this node began to send on it."""
        since = self._sending_since.setdefault(topic, now)
        if now - since >= FIRST_REPORT_S:
            return False
        checked, matched = self._matched.get(topic, (-1.0, False))
        if now - checked > PROGRESS_PERIOD_S:      # a graph query: not on every call
            matched = self.seen.may_report(self, topic, now)
            self._matched[topic] = (now, matched)
        return matched

    def waiting_for_subscribers(self) -> bool:
        """True while an output topic of wait_for_subscribers lacks its matched
        subscriptions (no input is taken, no progress reported); NodeError (exit
        status 2) after wait_for_subscribers_s (subscriber_gate.py)."""
        return self.gate is not None and self.gate.closed()

    def max_in_flight_of(self, topics: Iterable[str]) -> int:
        """The largest `in_flight` of `topics`."""
        topics = list(topics)
        self._refresh_consumers()
        return max((self.in_flight(t) for t in topics), default=0)

    def _refresh_consumers(self, force: bool = False) -> None:
        """Every CONSUMER_CHECK_S: a consumer whose node no longer subscribes to the topic
        is gone (its count then is final); a live one silent for SILENT_WARN_S while
        messages wait for it is named in a warning (every 10 s)."""
        now = time.monotonic()
        if not force and now - self._consumers_t < CONSUMER_CHECK_S:
            return
        self._consumers_t = now
        if not any(self.sent.values()) or any(now - t < FIRST_REPORT_S
                                              for t in self._sending_since.values()):
            self.seen.note(self, self.sent, now)   # before the stream and while first reports count
        for topic, nodes in self.consumers.items():
            gone = self.gone.setdefault(topic, {})
            live = [name for name in nodes if name not in gone]
            if not live:
                continue
            try:
                infos = self.get_subscriptions_info_by_topic(topic)
            except Exception:  # noqa: BLE001 - the context may be shutting down
                return
            names = {full_name(i) for i in infos}
            unknown = sum(1 for i in infos if i.node_name == UNKNOWN_NODE)
            for name in live:
                taken, t = nodes[name]
                if name not in names:
                    if unknown > 0:          # discovered, name not known yet
                        unknown -= 1
                        continue
                    gone[name] = taken
                    if taken < self.sent.get(topic, 0) and name not in self.consumer_ends:
                        self.get_logger().warning(
                            f'consumer {name} no longer subscribes to {topic} after taking '
                            f'{taken} of {self.sent.get(topic, 0)} messages: not waited for '
                            'any more')
                    continue
                waiting = self.sent.get(topic, 0) - taken
                if waiting > 0 and now - t >= SILENT_WARN_S \
                        and now - self._silent_warned.get(name, 0.0) >= 10.0:
                    self._silent_warned[name] = now
                    self.get_logger().warning(
                        f'consumer {name} has taken nothing from {topic} for {now - t:.0f} s '
                        f'({waiting} messages waiting for it): waiting (a paused or '
                        'overloaded process)')

    def wait_acked(self, publishers: Iterable, timeout_s: float = 5.0) -> None:
        """Wait (at most `timeout_s` each) until the subscribers of `publishers` have
        acknowledged every message (reliable QoS)."""
        from rclpy.duration import Duration
        for pub in publishers:
            try:
                if pub.get_subscription_count() > 0:
                    pub.wait_for_all_acked(Duration(seconds=timeout_s))
            except Exception:  # noqa: BLE001, S110 - the context may be shutting down
                pass

    # ------------------------------------------------------------------ reporting
    def check_stamps(self, stats: StreamStats, stamps, topic: str) -> None:
        """Account for received `stamps` in `stats`; warn of disorder and gaps."""
        gaps, bad = stats.update(stamps)
        if bad:
            self.get_logger().warning(f'{topic}: {bad} samples out of order')
        if gaps:
            self.get_logger().warning(f'{topic}: {gaps} gaps in the stamps')

    def of_expected(self, topic: str) -> str:
        """' of N' once the end of stream has announced N messages on `topic`, else ''."""
        expected = self.eos_expected.get(topic)
        return f' of {expected}' if expected is not None else ''

    def decode_checked(self, decode: Callable, msgs: list, topic: str, msgtype: str):
        """`decode(msgs)`, or, if some message is not a valid `msgtype`, the decoded valid
        ones (None if none): each bad one is refused (exit status 2) naming its index in
        the stream (messages taken before it + its place in the batch)."""
        decoded, bad = decode_valid(decode, msgs)
        for k, cause in bad:
            self.refuse(f'{topic}: message {self.taken.get(topic, 0) + k} is not a valid '
                        f'{msgtype} ({type(cause).__name__}: {cause}): dropped')
        return decoded

    def problem(self, text: str) -> None:
        """Log an error that makes the stream's result doubtful (kept in `problems`)."""
        self.problems.append(text)
        self.get_logger().error(text)

    def say(self, text: str) -> None:
        """Log at info level, also when the context is already shut down (SIGINT)."""
        import rclpy
        if rclpy.ok(context=self.context):
            self.get_logger().info(text)
        else:
            print(f'[INFO] [{time.time():.9f}] [{self.get_name()}]: {text}', file=sys.stderr,
                  flush=True)

    def cpu_s(self) -> float:
        """CPU time of the process so far, s."""
        t = os.times()
        return t.user + t.system

    def summary(self) -> str:
        """One line on the stream so far ('' for none)."""
        return ''

    def close(self) -> None:
        """Called once by run_main on the way out (also after SIGINT/SIGTERM): the final
        counts (`final_progress`), the node's summary line (`summary()`, if any) and the
        trace."""
        self.final_progress()
        text = self.summary()
        if text:
            self.say(f'summary: {text}' + (f'; problems: {self.problems}' if self.problems else ''))
        self.trace.dump()
