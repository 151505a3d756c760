"""imu_conditioner: /imu/data_raw -> /rollover/imu_filtered (core `Conditioner`).

Collects the bias window, estimates the offsets (gravity-aware, as `reconstruct` does),
then streams the offset-corrected, SAE J211 filtered samples. `filter_mode: zero_phase`
equals the offline phaseless filter (output delayed by the filter look-ahead; the end of
stream is flushed exactly); `causal` has no look-ahead (live use, lags the signal).
Publishes the initial attitude q_world_base0 on /rollover/initial_orientation
(transient-local geometry_msgs/QuaternionStamped, stamp = the first sample's stamp).
Raw CDR in, decoded and filtered in numpy batches, raw CDR out.

Data quality (core.quality.StreamRepair, the offline rules): gaps up to max_gap_s are
bridged by linear interpolation and the bridged samples are published flagged as no
measurement (angular_velocity_covariance[0] = linear_acceleration_covariance[0] = -1) so
that the integrator integrates across them but does not output them; non-finite values
are interpolated; what offline is an error (duplicate stamps, gaps too long, ...) is
refused here too (logged, one line naming the topic, exit status 2). Findings go to /diagnostics
(diagnostic_msgs/DiagnosticArray) as they happen, and at the end of the stream also to
/rollover/data_quality (transient-local), which the recorder stores.
"""
from __future__ import annotations

import sys
import time
from collections.abc import Callable

import numpy as np

from rollover_kinematics.core.pipeline import FILTER_MODES, Conditioner, ImuSamples
from rollover_kinematics.core.quality import CHANNELS, StreamRepair
from rollover_kinematics.core.rest import END_BY_STREAM, RestAttitude, start_rest_attitude
from rollover_kinematics.errors import NodeError, RolloverError
from rollover_kinematics.io import cdr, outputs
from rollover_kinematics.io.diagnostics import diagnostic_array_cdr, rest_attitude_array_cdr
from rollover_kinematics.io.recording import OutputSink
from rollover_kinematics.nodes.bag_feed import BagFeed
from rollover_kinematics.nodes.handoff import ConditionedSink
from rollover_kinematics.nodes.node_main import run_main
from rollover_kinematics.nodes.node_params import (PROCESSING_PARAMS, Param,
                                                  reconstruction_param_specs, tick_period)
from rollover_kinematics.nodes.publishing import PolledSubscription
from rollover_kinematics.nodes.qos import data_qos, latched_qos
from rollover_kinematics.nodes.sending import Sender
from rollover_kinematics.nodes.stream_node import StreamNode
from rollover_kinematics.nodes.stream_stats import Inbox, StreamStats
from rollover_kinematics.nodes.subscriber_gate import SubscriberGate

NAME = 'imu_conditioner'

PARAMS = reconstruction_param_specs() + [
    Param('imu_topic', outputs.IMU_RAW_TOPIC, 'input sensor_msgs/Imu topic (or remap it)'),
    Param('filter_mode', 'zero_phase', "'zero_phase' (equals the offline filter, delayed by "
                                       "its look-ahead) or 'causal' (no look-ahead, lags)"),
    Param('filter_lag_s', 0.0, 'zero-phase look-ahead in s (0 = automatic, to 1e-9 of the '
                               'signal range)'),
    Param('publish_rate_hz', 0.0, 'publish every k-th sample on /rollover/imu_filtered '
                                  '(0 = every sample; keep 0 when a separate integrator '
                                  'consumes the topic)'),
] + PROCESSING_PARAMS


def _flag_bridged(samples: ImuSamples, is_input: np.ndarray) -> cdr.CdrBlock:
    """Imu CDR with covariance[0] = -1 on both vectors of the bridged samples."""
    covariance = np.zeros((len(samples.stamps_ns), 9))
    covariance[~is_input, 0] = -1.0
    return cdr.encode_imu(samples.stamps_ns, outputs.BASE_FRAME,
                          orientation=np.array([0, 0, 0, 1.0]),
                          orientation_covariance=outputs.NO_ORIENTATION,
                          angular_velocity=samples.gyro, angular_velocity_covariance=covariance,
                          linear_acceleration=samples.accel,
                          linear_acceleration_covariance=covariance)


def _empty() -> ImuSamples:
    return ImuSamples(np.empty(0, np.int64), np.empty((0, 3)), np.empty((0, 3)))


class ImuConditioner(StreamNode):
    """Thin adapter: raw Imu CDR -> core Conditioner -> Imu CDR, and to `handoff` (the
    integrator of imu_pipeline) when one is given."""

    def __init__(self, handoff: ConditionedSink | None = None,
                 feed: Callable[[str], BagFeed] | None = None, **kwargs) -> None:
        """`feed(imu_topic)`: the input read in this process (imu_pipeline play_bag:=, a
        nodes/bag_feed.BagFeed) instead of subscribed to."""
        super().__init__(NAME, PARAMS, **kwargs)
        from geometry_msgs.msg import QuaternionStamped
        from sensor_msgs.msg import Imu

        v = self.values
        self.params = self.reconstruction_params()
        self.filter_mode = v['filter_mode']
        if self.filter_mode not in FILTER_MODES:
            raise NodeError(f"parameter 'filter_mode' must be one of {', '.join(FILTER_MODES)}, "
                            f'got {self.filter_mode!r}')
        self.lag_s = self.number('filter_lag_s', 0.0)
        self.publish_rate_hz = self.number('publish_rate_hz', 0.0)
        self.batch_size = int(self.number('batch_size', 1))
        self.tick_s = tick_period(self.values)
        self.gap_limit_s = self.number('gap_limit_s', 0.0)
        self.check_end_condition(self.params, self.filter_mode)
        self.handoff: ConditionedSink | None = handoff
        self.recording: OutputSink | None = None     # imu_pipeline record:= (composed.py)
        self.inbox = Inbox(timed=self.tracing)
        self.feed = feed(self.resolve_topic_name(v['imu_topic'])) if feed is not None else None
        self.input = self.feed or PolledSubscription(self, Imu, v['imu_topic'], data_qos())
        self.in_name = self.input.topic_name
        if self.feed is not None:
            self.local_inputs.add(self.in_name)
        self.taken[self.in_name] = 0
        self.pub = self.create_publisher(Imu, outputs.IMU_FILTERED_TOPIC, data_qos())
        self.out_name = self.pub.topic_name
        self.output = Sender(self, [self.pub], self.tick_s)
        self.q0_pub = self.create_publisher(QuaternionStamped, outputs.INITIAL_ORIENTATION_TOPIC,
                                            latched_qos())
        self.q0_name = self.q0_pub.topic_name
        from diagnostic_msgs.msg import DiagnosticArray
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.quality_pub = self.create_publisher(DiagnosticArray, outputs.DATA_QUALITY_TOPIC,
                                                 latched_qos())
        self.gate = SubscriberGate(self, [self.pub], self.values)
        self.streams = 0
        self.new_stream()
        self.start_timer(self.tick_s, self._tick)
        self.get_logger().info(f'{self.in_name} -> {self.out_name}, {self.filter_mode}')

    def new_stream(self) -> None:
        # the core takes the sample rate from the stamps of its bias window
        self.core = Conditioner(self.params, None, self.filter_mode,
                                lag_s=self.lag_s if self.lag_s > 0 else None)
        self.q0_sent = False
        self.origin_ns: int | None = None
        self.decimate = 0   # 0: the sample rate is not known yet
        self.n_out = 0
        self.rx_stats = StreamStats('received', gap_limit_s=self.gap_limit_s)
        self.output.new_stream()
        self.repair = StreamRepair(self.params.max_gap_s, self.in_name)
        self.problems_seen: list[str] = []
        self.bridged_ns = np.empty(0, np.int64)   # stamps of bridged samples not yet sent
        self.findings_sent = 0
        self.quality_sent = False
        self.failed = False
        self.finite = np.zeros(6, np.int64)        # finite values per input channel
        self.last_stamp: int | None = None
        self.disorder_seen = False
        self.ending: tuple | None = None   # (problem, state): done, once all is published
        self.rest_checks: tuple[RestAttitude, ...] = ()   # at-rest attitude, as they are made

    # ------------------------------------------------------------------ input
    def blocked(self) -> bool:
        if self.waiting_for_subscribers() or self.output.held():
            return True
        return self.handoff is not None and self.handoff.blocked()

    def _tick(self) -> None:
        self.output.send()
        if not self.blocked():
            self.inbox.fill(self.input, self.batch_size)
            if self.feed is not None and self.feed.ended and self.in_name not in self.eos_expected:
                self._end_of_bag(self.feed.total)
        if self.inbox:
            self._process()
        self.report_progress()
        if self.ending is not None:
            self._end_when_sent()
            return
        state = self.end_state()
        if state != 'running' and not self.inbox:
            self._finish(state)

    def _end_of_bag(self, count: int) -> None:
        """play_bag:= the whole bag has been read (no upstream end of stream: local_inputs)."""
        self.eos_expected[self.in_name] = int(count)
        self.eos_time = self.eos_time or time.monotonic()
        self.get_logger().info(f'end of the bag: {self.in_name} {count} messages')

    def _process(self, force: bool = False) -> None:
        if self.failed:                       # counted as taken, not processed
            self.taken[self.in_name] += len(self.inbox.take()[0])
            return
        if not self.inbox or (not force and self.blocked()):
            return
        msgs, rx_t = self.inbox.take()
        arr = self.decode_checked(cdr.decode_imu, msgs, self.in_name, 'sensor_msgs/Imu')
        if arr is None:                       # none of them could be decoded
            self.taken[self.in_name] += len(msgs)
            return
        if len(arr.stamps_ns) == len(msgs):   # else rx_t does not line up: not traced
            self.trace.add('received', arr.stamps_ns, rx_t)
            due = self.feed.due_wall_ns(arr.stamps_ns) \
                if self.feed is not None and self.trace.path is not None else None
            if due is not None:      # a sensor's real time: the live latency's origin
                self.trace.add('due', arr.stamps_ns, due)
        self.check_stamps(self.rx_stats, arr.stamps_ns, self.in_name)
        values = np.hstack([arr.angular_velocity, arr.linear_acceleration])
        self._check_input(arr.stamps_ns, values)
        repaired = self.repair.push(arr.stamps_ns, values)
        self.bridged_ns = np.concatenate([self.bridged_ns,
                                          repaired.stamps_ns[~repaired.is_input]])
        samples = ImuSamples(repaired.stamps_ns, repaired.values[:, :3], repaired.values[:, 3:])
        self._report_quality()
        self._emit(self._push(samples))
        self.taken[self.in_name] += len(msgs)
        self.report_progress()

    def _check_input(self, stamps: np.ndarray, values: np.ndarray) -> None:
        """What the batch command refuses, named as it names it: the first out-of-order
        stamp (its sample index in the stream); finite values per channel are counted
        for the end (`_finish`)."""
        self.finite += np.isfinite(values).sum(axis=0)
        if stamps.size == 0 or self.disorder_seen:
            return
        before = np.concatenate([[self.last_stamp if self.last_stamp is not None
                                  else np.iinfo(np.int64).min], stamps[:-1]])
        bad = np.flatnonzero(stamps <= np.maximum.accumulate(before))
        if bad.size:
            k = int(bad[0])
            prev = int(np.max(before[:k + 1]))
            self.disorder_seen = True
            kind = 'duplicate' if int(stamps[k]) == prev else 'out-of-order'
            self.refuse(f'{self.in_name}: {kind} stamp at sample '
                        f'{self.taken[self.in_name] + k} ({int(stamps[k])} ns after {prev} ns)'
                        ': the batch command refuses it too')
        top = int(stamps.max())
        self.last_stamp = top if self.last_stamp is None else max(self.last_stamp, top)

    def _rate_known(self) -> None:
        """Once the core has its sample rate: the decimation and a log line."""
        rate = self.core.rate_hz
        if self.decimate or rate is None:
            return
        self.decimate = 1
        if self.publish_rate_hz > 0:
            self.decimate = max(1, int(round(rate / self.publish_rate_hz)))
        self.get_logger().info(f'sample rate {rate:.1f} Hz, look-ahead {self.core.lag_samples} '
                               f'samples, publishing every {self.decimate}. sample')

    def _push(self, samples: ImuSamples) -> ImuSamples:
        if self.origin_ns is None and len(samples.stamps_ns):
            self.origin_ns = int(samples.stamps_ns[0])
        try:
            out = self.core.push(samples)
        except RolloverError as error:     # e.g. motion in the bias window, a CFC too high
            self._fail(f'{self.in_name}: {error}')
            return _empty()
        self._rate_known()
        self._send_q0()
        return out

    def _fail(self, text: str) -> None:
        """Bad input that ends the stream here (the core refused it): reported once,
        exit status 2; the rest of the stream is taken and not processed."""
        self.refuse(text)
        self.failed = True

    def _send_q0(self) -> None:
        if self.q0_sent or self.core.offsets is None:
            return
        q0 = np.asarray(self.core.offsets.q_world_base0, float)
        assert self.origin_ns is not None     # set by the stream's first sample
        origin = int(self.origin_ns)   # the first sample's stamp: the integrator's t = 0
        block = cdr.encode_quaternion_stamped(np.array([origin]), outputs.WORLD_FRAME,
                                              quaternion=outputs.xyzw(q0)[None, :])
        self.q0_pub.publish(block.message(0))
        if self.handoff is not None:
            self.handoff.accept_initial(q0, origin, self.core.rate_hz)
        self.q0_sent = True
        self.get_logger().info(f'offsets estimated; initial q_world_base {np.round(q0, 7)}')
        self._check_rest_attitude(origin)

    def _check_rest_attitude(self, origin: int) -> None:
        """The bias window closed: its at-rest attitude check (core/rest.py), live on
        /diagnostics (WARN above rest_attitude_warn_deg) and in /rollover/data_quality."""
        p = self.params
        assert self.core.offsets is not None  # called once the bias window has closed
        check = start_rest_attitude(self.core.offsets, p.gravity, p.bias_window_s,
                                    p.rest_attitude_warn_deg)
        self.rest_checks += (check,)
        (self.get_logger().warning if check.warning else self.get_logger().info)(check.line())
        self.diagnostics_pub.publish(rest_attitude_array_cdr(origin, (check,)))

    def _report_quality(self, final: bool = False) -> None:
        """New findings (and at the end the whole report) on /diagnostics."""
        for text in self.repair.problems[len(self.problems_seen):]:
            self.refuse(text)                 # what the batch command refuses
        self.problems_seen = list(self.repair.problems)
        report = self.repair.report()
        findings = report.lines()
        if len(findings) == self.findings_sent and not final:
            return
        for line in findings[self.findings_sent:]:
            self.get_logger().warning(f'data quality: {line}')
        self.findings_sent = len(findings)
        if not report.nominal_step_s > 0:   # fewer than 2 samples: no rate to report
            return
        stamp = self.origin_ns if self.origin_ns is not None else 0
        message = diagnostic_array_cdr(stamp, report, self.core.offsets,
                                       rest_attitude=self.rest_checks, end_note=END_BY_STREAM)
        self.diagnostics_pub.publish(message)
        if final:
            self.quality_pub.publish(message)
            self.quality_sent = True
            if self.recording is not None:
                self.recording.write(self.quality_pub.topic_name, [message],
                                     np.array([stamp], np.int64))

    def _emit(self, out: ImuSamples) -> None:
        n = len(out.stamps_ns)
        if n == 0:
            return
        is_input = ~np.isin(out.stamps_ns, self.bridged_ns)
        if not is_input.all():
            self.bridged_ns = self.bridged_ns[self.bridged_ns > out.stamps_ns[-1]]
        if self.recording is not None:     # every sample, before thinning
            self.recording.write(self.out_name, _encode(out, is_input), out.stamps_ns)
        if self.handoff is not None:
            self.handoff.accept(out, is_input)
        index = self.n_out + np.arange(n)
        self.n_out += n
        if self.decimate > 1:
            sel = index % self.decimate == 0
            out = ImuSamples(out.stamps_ns[sel], out.gyro[sel], out.accel[sel])
            is_input = is_input[sel]
        if len(out.stamps_ns) == 0:
            return
        self.output.put([_encode(out, is_input).rows], out.stamps_ns)

    # ------------------------------------------------------------------ end of stream
    def _finish(self, state: str) -> None:
        self._process(force=True)
        problem = False
        received = self.rx_stats.count
        if not self.failed and received < 2:
            self._fail(f'{self.in_name}: {received} samples: at least 2 are needed')
        for name, count in zip(CHANNELS, self.finite.tolist()):
            if not self.failed and received >= 2 and count < 2:
                self._fail(f'{self.in_name}: channel {name} has fewer than 2 finite values')
        try:
            if self.failed:
                problem = True
            else:
                out = self.core.finish()
                self._rate_known()
                self._send_q0()
                self._emit(out)
            self.repair.finish()
            self._report_quality(final=True)
        except RolloverError as error:
            self.refuse(f'{self.in_name}: end of stream: {error}')
            problem = True
        if self.problems_seen:          # what offline would have refused
            problem = True
        problem = self.lost_input() or problem
        if self.handoff is not None:
            self.handoff.end(problem)          # the integrator finishes right away
        self.streams += 1
        self.ending = (problem, state)
        self._end_when_sent()

    def _end_when_sent(self) -> None:
        """End the stream once the outbox is empty (every sample published)."""
        self.output.send()
        if self.output or self.ending is None:
            return
        (problem, state), self.ending = self.ending, None
        counts = {self.out_name: self.sent[self.out_name], self.q0_name: int(self.q0_sent),
                  self.quality_pub.topic_name: int(self.quality_sent)}
        self.end_stream(counts, problem, state, [self.pub, self.q0_pub, self.quality_pub])

    def summary(self) -> str:
        return (f'{self.rx_stats.text()}{self.of_expected(self.in_name)} on {self.in_name}, '
                f'{self.output.stats.text()} on '
                f'{self.out_name}, lost {sum(self.input_losses().values())}, '
                f'cpu {self.cpu_s():.2f} s')

    def destroy_node(self) -> None:
        self.input.destroy()
        super().destroy_node()


def _encode(samples: ImuSamples, is_input: np.ndarray) -> cdr.CdrBlock:
    """Imu CDR of conditioned samples; bridged ones flagged as no measurement."""
    if is_input.all():
        return outputs.imu_topic(outputs.IMU_FILTERED_TOPIC, samples).payloads
    return _flag_bridged(samples, is_input)   # covariance[0] = -1


def main(argv=None) -> int:
    return run_main(NAME, __doc__.strip(), PARAMS, lambda: [ImuConditioner()], argv)


if __name__ == '__main__':
    sys.exit(main())
