"""kinematics_integrator: /rollover/imu_filtered -> /rollover/{odometry,accel,accel_body,euler}.

The core `KinematicsIntegrator` (attitude by RK4 or exp, gravity removal, velocity and
displacement) from the initial attitude on /rollover/initial_orientation (its stamp is
the time origin), outputs encoded by io/outputs.chunk_topics (the OUTPUTS table) exactly as
`reconstruct` writes them. Every sample is integrated; `publish_rate_hz` publishes every
k-th result (0 = every sample). The core `KinematicsStream` holds one sample back so that
the angular acceleration (central differences) equals the offline one at batch boundaries
too; it also moves the accelerations to the CG (`imu_position_base`) and computes the named
body points (`point_names`, /rollover/points/<name>/{odometry,accel}). Samples that the
conditioner bridged across a gap (covariance[0] = -1 on both vectors: no measurement) are
integrated but not published, as `reconstruct` does.
"""
from __future__ import annotations

import sys
from collections.abc import Sequence

import numpy as np

from rollover_kinematics.core.causal import ALIGNMENTS
from rollover_kinematics.core.pipeline import (
    FILTER_MODES,
    ImuSamples,
    KinematicsStream,
    nominal_rate_hz,
)
from rollover_kinematics.core.rest import END_NOT_CHECKED, RestTail
from rollover_kinematics.errors import NodeError, RolloverError
from rollover_kinematics.io import cdr, outputs
from rollover_kinematics.io.recording import OutputSink
from rollover_kinematics.nodes.ack_window import AckWindow
from rollover_kinematics.nodes.node_main import run_main
from rollover_kinematics.nodes.node_params import (PROCESSING_PARAMS, Param,
                                                  reconstruction_param_specs, tick_period)
from rollover_kinematics.nodes.publishing import PolledSubscription, message_class
from rollover_kinematics.nodes.qos import data_qos, latched_qos
from rollover_kinematics.nodes.sending import Sender
from rollover_kinematics.nodes.stream_node import StreamNode
from rollover_kinematics.nodes.stream_stats import Inbox, StreamStats
from rollover_kinematics.nodes.subscriber_gate import SubscriberGate

NAME = 'kinematics_integrator'

PARAMS = reconstruction_param_specs() + [
    Param('filter_mode', 'zero_phase', "how the conditioner filters: 'zero_phase' or 'causal' "
                                       "(then the causal filters' delays are aligned, "
                                       'core/causal.py); set it as on the conditioner'),
    Param('causal_alignment', 'predict', "causal only: 'predict' (results for their stamps), "
                                         "'gravity' (for earlier instants) or 'none' (as "
                                         'the plain integration of the lagging input)'),
    Param('sample_rate_hz', 0.0, 'causal only: the sample rate the delays are computed for '
                                 '(0 = the conditioner\'s, in imu_pipeline; else from the '
                                 'stamps of the first conditioned samples)'),
    Param('publish_rate_hz', 0.0, 'publish every k-th result, k = sample rate / this '
                                  '(0 = every sample, as when recording); CLI --publish-rate'),
    Param('ack_topics', [], 'topics on which downstream nodes publish results stamped with '
                            "the outputs' stamps (header.stamp): a stamp there acknowledges "
                            'every output up to it, and at most ack_window outputs are sent '
                            'past the last one acknowledged (nodes/ack_window.py); the node '
                            'takes no input until each has a publisher; CLI --ack-topic',
          'string_array'),
    Param('ack_window', 10, 'ack_topics: outputs sent past the last acknowledged stamp, at '
                            "most (no more than the consumers' history depth: the "
                            'ros2/examples default is 10); CLI --ack-window'),
] + PROCESSING_PARAMS


class KinematicsIntegratorNode(StreamNode):
    """Thin adapter: conditioned Imu CDR -> core -> output CDR. With `direct` it does not
    subscribe: it is the conditioner's `handoff.ConditionedSink` (imu_pipeline)."""

    def __init__(self, direct: bool = False, extra_params: Sequence[Param] = (),
                 **kwargs) -> None:
        super().__init__(NAME, PARAMS + list(extra_params), **kwargs)
        from geometry_msgs.msg import QuaternionStamped
        from sensor_msgs.msg import Imu

        self.params = self.reconstruction_params()
        self.filter_mode = self.values['filter_mode']
        if self.filter_mode not in FILTER_MODES:
            raise NodeError(f"parameter 'filter_mode' must be one of {', '.join(FILTER_MODES)}, "
                            f'got {self.filter_mode!r}')
        self.alignment = self.values['causal_alignment']
        if self.alignment not in ALIGNMENTS:
            raise NodeError(f"parameter 'causal_alignment' must be one of "
                            f"{', '.join(ALIGNMENTS)}, got {self.alignment!r}")
        self.sample_rate_hz = self.number('sample_rate_hz', 0.0)
        self.check_end_condition(self.params, self.filter_mode)
        self.publish_rate_hz = self.number('publish_rate_hz', 0.0)
        self.batch_size = int(self.number('batch_size', 1))
        self.tick_s = tick_period(self.values)
        self.gap_limit_s = self.number('gap_limit_s', 0.0)
        self.direct = direct
        self.recording: OutputSink | None = None     # imu_pipeline record:= (composed.py)
        self.pubs = [self.create_publisher(message_class(t.row.msgtype), t.topic, data_qos())
                     for t in outputs.output_topics(outputs.INTEGRATOR, self.params.point_names)]
        self.out_names = [p.topic_name for p in self.pubs]
        self.acks = AckWindow(self, self.values['ack_topics'] or [],
                              int(self.number('ack_window', 1)))
        self.output = Sender(self, self.pubs, self.tick_s, self.acks)
        self.gate = SubscriberGate(self, self.pubs, self.values)
        self.gate.wait_for_publishers([t.name for t in self.acks.topics],
                                      self.acks.publisher_count)
        self.in_name = 'direct hand-off'
        self.input: PolledSubscription | None = None
        if not direct:
            self.input = PolledSubscription(self, Imu, outputs.IMU_FILTERED_TOPIC, data_qos())
            self.in_name = self.input.topic_name
            self.taken[self.in_name] = 0
            self.q0_sub = self.create_subscription(
                QuaternionStamped, outputs.INITIAL_ORIENTATION_TOPIC, self._on_q0, latched_qos())
        from diagnostic_msgs.msg import DiagnosticArray
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.inbox = Inbox(timed=self.tracing)
        self.ended = False        # direct mode: the conditioner said end of stream
        self.end_problem = False
        self.new_stream()
        self.start_timer(self.tick_s, self._tick)
        self.get_logger().info(f'{"direct hand-off" if direct else self.in_name} -> '
                               f'{", ".join(self.out_names)}')

    def new_stream(self) -> None:
        self.output.new_stream()
        self.q0: np.ndarray | None = None
        self.origin_ns: int | None = None
        self.core: KinematicsStream | None = None
        self.rate_hz: float | None = self.sample_rate_hz or None
        self.failed = False
        self.waiting: list[tuple[ImuSamples, np.ndarray]] = []   # (samples, is_input) before q0
        self.decimate = 0   # 0: not known yet
        self.n_out = 0
        self.rx_stats = StreamStats('received', gap_limit_s=self.gap_limit_s)
        self.ended = False
        self.end_problem = False
        self.ending: tuple | None = None   # (problem, state): done, once all is published
        self.tail = RestTail()             # the stream's end, for its at-rest attitude check

    # ------------------------------------------------------------------ input
    def _on_q0(self, msg) -> None:
        q = msg.quaternion
        self.accept_initial(np.array([q.w, q.x, q.y, q.z]),
                            msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)

    def accept_initial(self, q_world_base0: np.ndarray, origin_ns: int,
                       rate_hz: float | None = None) -> None:
        """q_world_base at the first sample and its stamp (ConditionedSink.accept_initial;
        in imu_pipeline also the conditioner's sample rate): starts the core and
        integrates the samples that were waiting for it."""
        if self.q0 is not None:
            if int(origin_ns) != self.origin_ns:
                self.get_logger().warning('a second initial orientation with another origin: '
                                          'ignored (restart the integrator for a new stream)')
            return
        self.q0 = np.asarray(q_world_base0, float)
        self.origin_ns = int(origin_ns)
        if rate_hz and self.rate_hz is None:
            self.rate_hz = float(rate_hz)
        self._start_core()

    def _start_core(self, final: bool = False) -> None:
        """The core, once q0 is known and, causal, the sample rate (given, the
        conditioner's, or from the stamps of the first conditioned samples); then the
        samples that waited for it."""
        if self.core is not None or self.q0 is None or self.failed:
            return
        assert self.origin_ns is not None     # set with q0 (accept_initial)
        filter_mode = self.filter_mode
        if filter_mode == 'causal' and self.rate_hz is None:
            stamps = np.concatenate([c.stamps_ns for c, _ in self.waiting]
                                    or [np.empty(0, np.int64)])
            if stamps.size >= 2:
                self.rate_hz = nominal_rate_hz(stamps)
            elif not final:
                return
            else:
                filter_mode = 'zero_phase'   # one sample in all: nothing to align
        try:
            self.core = KinematicsStream(self.params, self.q0, self.origin_ns, filter_mode,
                                         self.rate_hz, self.alignment)
        except RolloverError as error:
            self._fail(f'cannot integrate {self.in_name}: {error}')
            return
        self.is_input = np.empty(0, bool)   # flags of the samples the core holds back
        waiting, self.waiting = self.waiting, []
        for chunk, is_input in waiting:
            self._integrate(chunk, is_input)

    def _fail(self, text: str) -> None:
        """Input the core refuses: reported once, exit status 2; the rest is dropped."""
        self.refuse(text)
        self.failed = True
        self.waiting = []

    def blocked(self) -> bool:
        """The outputs of wait_for_subscribers lack their subscribers, results wait to be
        published, or more than half `max_in_flight` output samples are not yet taken
        downstream."""
        return self.waiting_for_subscribers() or self.output.held()

    def _tick(self) -> None:
        self.output.send()
        if self.input is not None and not self.blocked():
            self.inbox.fill(self.input, self.batch_size)
        if self.inbox:
            self._process()
        self.report_progress()
        if self.ending is not None:
            self._end_when_sent()
        elif not self.direct:
            state = self.end_state()
            if state != 'running' and not self.inbox:
                self._finish(state)

    def _process(self, force: bool = False) -> None:
        if not self.inbox or (not force and self.blocked()):
            return
        msgs, rx_t = self.inbox.take()
        arr = self.decode_checked(cdr.decode_imu, msgs, self.in_name, 'sensor_msgs/Imu')
        if arr is None:
            self.taken[self.in_name] += len(msgs)
            return
        if len(arr.stamps_ns) == len(msgs):
            self.trace.add('received', arr.stamps_ns, rx_t)
        bridged = ((arr.angular_velocity_covariance[:, 0] == -1)
                   & (arr.linear_acceleration_covariance[:, 0] == -1))
        self.accept(ImuSamples(arr.stamps_ns, arr.angular_velocity, arr.linear_acceleration),
                    ~bridged)
        self.taken[self.in_name] += len(msgs)
        self.report_progress()

    def accept(self, conditioned: ImuSamples, is_input: np.ndarray | None = None) -> None:
        """Conditioned samples (from the topic or handed over directly); `is_input` False
        for samples bridged across a gap (integrated, not published)."""
        if len(conditioned.stamps_ns) == 0:
            return
        if is_input is None:
            is_input = np.ones(len(conditioned.stamps_ns), bool)
        self.check_stamps(self.rx_stats, conditioned.stamps_ns, self.in_name)
        if self.failed:
            return
        if self.core is None:
            self.waiting.append((conditioned, is_input))
            self._start_core()
            return
        self._integrate(conditioned, is_input)

    def end(self, problem: bool = False) -> None:
        """Direct hand-off: the conditioner has finished the stream."""
        self.ended = True
        self.end_problem = problem
        self._finish('complete')

    # ------------------------------------------------------------------ core
    def _integrate(self, conditioned: ImuSamples, is_input: np.ndarray,
                   final: bool = False) -> None:
        if self.decimate == 0 and len(conditioned.stamps_ns) >= 2:
            k = 1
            if self.publish_rate_hz > 0:
                k = max(1, int(round(nominal_rate_hz(conditioned.stamps_ns)
                                     / self.publish_rate_hz)))
            self.decimate = k
        self.is_input = np.concatenate([self.is_input, is_input])
        core = self.core
        assert core is not None               # called once the core exists
        try:
            chunks = [core.push(conditioned)] + ([core.finish()] if final else [])
        except RolloverError as error:
            self._fail(f'cannot integrate {self.in_name}: {error}')
            return
        for chunk in chunks:
            if chunk is None:
                continue
            n = len(chunk.kinematics.stamps_ns)
            if len(chunk.conditioned.stamps_ns) == n:
                self.tail.push(chunk.conditioned.stamps_ns, chunk.conditioned.gyro,
                               chunk.conditioned.accel, chunk.kinematics.q_world_base)
            keep, self.is_input = self.is_input[:n], self.is_input[n:]
            self._publish(outputs.chunk_topics(chunk, outputs.INTEGRATOR), np.flatnonzero(keep))

    def _publish(self, topics, rows: np.ndarray) -> None:
        """Publish the chosen rows of each topic (every k-th with publish_rate_hz)."""
        index = self.n_out + np.arange(rows.size)
        self.n_out += rows.size
        self.decimate = max(self.decimate, 1)
        if self.recording is not None and rows.size:     # every result, before thinning
            whole = rows.size == len(topics[0].log_time_ns)
            for name, item in zip(self.out_names, topics):
                block = item.payloads if whole else cdr.CdrBlock(item.payloads.rows[rows])
                self.recording.write(name, block, item.log_time_ns[rows])
        sel = rows[index % self.decimate == 0] if self.decimate > 1 else rows
        if sel.size == 0:
            return
        self.output.put([np.ascontiguousarray(item.payloads.rows[sel]) for item in topics],
                        topics[0].log_time_ns[sel])

    # ------------------------------------------------------------------ end of stream
    def _finish(self, state: str) -> None:
        self._process(force=True)
        problem = self.end_problem or self.failed
        self._start_core(final=True)
        if self.core is None and self.waiting:
            self.problem('end of stream without an initial orientation on '
                         f'{outputs.INITIAL_ORIENTATION_TOPIC}: '
                         f'{sum(len(w.stamps_ns) for w, _ in self.waiting)} samples not '
                         'integrated')
            self.waiting = []
            problem = True
        elif self.core is not None and not self.failed:
            self._integrate(ImuSamples(np.empty(0, np.int64), np.empty((0, 3)),
                                       np.empty((0, 3))), np.empty(0, bool), final=True)
            self._check_end_at_rest()
        problem = self.lost_input() or problem
        self.ending = (problem, state)
        self._end_when_sent()

    def _check_end_at_rest(self) -> None:
        """The end window's at-rest attitude check (core/rest.RestTail) when the stream
        ends at rest: logged (WARN above rest_attitude_warn_deg) and on /diagnostics."""
        from rollover_kinematics.io.diagnostics import rest_attitude_array_cdr
        p = self.params
        origin = self.origin_ns
        assert origin is not None             # called once the core exists
        check = self.tail.check(origin, p.gravity, p.rest_attitude_warn_deg,
                                p.bias_window_s[1])
        if check is None:
            self.get_logger().info(END_NOT_CHECKED)
            return
        (self.get_logger().warning if check.warning else self.get_logger().info)(check.line())
        self.diagnostics_pub.publish(rest_attitude_array_cdr(origin, (check,)))

    def _end_when_sent(self) -> None:
        """End the stream once the outbox is empty (every result published); the
        recording (imu_pipeline record:=) is complete then."""
        self.output.send()
        if self.output or self.ending is None:
            return
        (problem, state), self.ending = self.ending, None
        problem = self._close_recording() or problem
        self.end_stream({n: self.sent[n] for n in self.out_names}, problem, state, self.pubs)
        if not self.exit_at_end and self.recording is not None:
            self.recording.next_stream()

    def _close_recording(self) -> bool:
        """Finish the recorded bag, if any; True if that failed (the sink reports it)."""
        if self.recording is None or not self.recording.is_open:
            return False
        path = self.recording.close()
        if path is not None:
            self.get_logger().info(f'recorded {path}')
        return path is None

    def summary(self) -> str:
        return (f'{self.rx_stats.text()}{self.of_expected(self.in_name)} on {self.in_name}, '
                f'{self.output.stats.text()} on each '
                f'of {len(self.out_names)} topics (every {max(self.decimate, 1)}.), lost '
                f'{sum(self.input_losses().values())}, cpu {self.cpu_s():.2f} s')


    def close(self) -> None:
        try:
            self._close_recording()       # SIGINT/SIGTERM: a complete bag of what came
            super().close()
        finally:
            if self.recording is not None:
                self.recording.close()    # after a write error: its line, last

    def destroy_node(self) -> None:
        if self.input is not None:
            self.input.destroy()
        self.acks.destroy()
        super().destroy_node()


def main(argv=None) -> int:
    return run_main(NAME, __doc__.strip(), PARAMS, lambda: [KinematicsIntegratorNode()], argv)


if __name__ == '__main__':
    sys.exit(main())
