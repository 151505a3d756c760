"""imu_pipeline: imu_conditioner + kinematics_integrator in one process, one executor.

The conditioner hands its conditioned samples (and the initial attitude) straight to
the integrator (no DDS in between); both keep their node names and parameters, so the
same parameter file and remappings apply as when they run as separate processes. The
conditioner still publishes /rollover/imu_filtered (thinned by its publish_rate_hz).

`record:=OUT` writes every output sample to the rosbag2 MCAP bag OUT in this process
(/rollover/imu_filtered and the integrator's topics at full rate, whatever
publish_rate_hz thins on the wire, /rollover/data_quality, and the viewer topics /tf,
/tf_static and /rollover/vehicle derived from the odometry; the topics, types and
offered QoS a `ros2 bag record` of the live topics would store; io/recording.py), so
that no recorder process has to receive them over DDS (`run --layout composed`). The
live topics are still published at publish_rate_hz (0 = every sample), for any
downstream node. `log_time`: 'header', 'receive' or 'auto' (io/recording.py). A bag is
complete at the end of each stream (OUT, then OUT-0002, ... when exit_at_end is false)
and on SIGINT/SIGTERM; a write error (a full disk) stops the process with exit status 1.

`play_bag:=BAG` plays BAG's imu_topic in this process (nodes/bag_feed.py, paced by
`play_rate` as bag_player paces by `rate`, after the nodes of `wait_for_nodes` have
reported progress) instead of subscribing to it: no player process and no DDS for the
input (`run --layout single`); the topic is then not on the wire.

The recording is paced (io/recording.py): the nodes' ticks only gather what they record,
and a timer of its own (every tick_s) hands the writer a piece or two of about
chunk_size bytes, so that no tick waits for the writer's whole backlog (a live stream's
latency).
"""
from __future__ import annotations

import gc
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rollover_kinematics.errors import BagWriteError, NodeError
from rollover_kinematics.io import cdr, outputs
from rollover_kinematics.io.recording import CHUNK_SIZE, LOG_TIME_MODES, Recording
from rollover_kinematics.nodes.bag_feed import BagFeed
from rollover_kinematics.nodes.imu_conditioner import PARAMS as CONDITIONER_PARAMS
from rollover_kinematics.nodes.imu_conditioner import ImuConditioner
from rollover_kinematics.nodes.kinematics_integrator import PARAMS as INTEGRATOR_PARAMS
from rollover_kinematics.nodes.kinematics_integrator import KinematicsIntegratorNode
from rollover_kinematics.nodes.node_main import run_main
from rollover_kinematics.nodes.node_params import Param
from rollover_kinematics.nodes.qos import offered_profiles
from rollover_kinematics.nodes.ticking import steady_timer

NAME = 'imu_pipeline'

RECORD_PARAMS = [
    Param('record', '', 'write every output sample to this rosbag2 MCAP bag directory, in '
                        "this process ('' = do not record)"),
    Param('log_time', 'auto', f"record:= log time: {', '.join(LOG_TIME_MODES)} (header = "
                              'the header stamps; auto = header when the stamps are more '
                              'than 10 s off the wall clock, i.e. a replay)'),
    Param('overwrite', False, 'record:= replaces an existing bag'),
    Param('chunk_size', CHUNK_SIZE, 'record:= MCAP chunk size, bytes (a killed process '
                                    'loses at most the chunk being filled)'),
]


PLAY_PARAMS = [
    Param('play_bag', '', 'play this bag in this process (its imu_topic) instead of subscribing '
                     "to imu_topic: no bag_player, no DDS for the input; one stream, then "
                     "exit ('' = subscribe)"),
    Param('play_rate', 1.0, 'play_bag:= playback rate: 1.0 = real time, 0 = as fast as the '
                            'pipeline takes them'),
    Param('wait_for_nodes', [], 'play_bag:= nodes that must have reported progress before '
                                'playing starts', 'string_array'),
    Param('wait_for_nodes_s', 60.0, 'play_bag:= wait at most this long for wait_for_nodes, s; '
                                    'then exit 1 naming them'),
]


def bag_feed(integrator: KinematicsIntegratorNode,
             nodes: list) -> Callable[[str], BagFeed] | None:
    """play_bag:= the conditioner's input (nodes/bag_feed.py), which starts once the nodes of
    wait_for_nodes have reported progress to either node of `nodes` (filled in later)."""
    v = integrator.values
    if not v['play_bag']:
        return None
    names = [n.lstrip('/') for n in v['wait_for_nodes']]
    wait_s = integrator.number('wait_for_nodes_s', 0.0)
    rate = integrator.number('play_rate', 0.0)
    t_wait = time.monotonic()

    def ready() -> bool:
        heard = {r.lstrip('/') for node in nodes for r in node.reporters}
        missing = [n for n in names if n not in heard]
        if not missing:
            nodes[0].get_logger().info(f'playing {v["play_bag"]} at rate {rate:g}')
            return True
        if time.monotonic() - t_wait < wait_s:
            return False
        error = NodeError(f'not played: after waiting {wait_s:g} s (wait_for_nodes_s) no '
                          f'progress report yet from {", ".join(missing)} (are they running, '
                          'on the same ROS_DOMAIN_ID and RMW_IMPLEMENTATION?)')
        error.exit_status = 1
        raise error
    return lambda topic: BagFeed(v['play_bag'], topic, rate, ready=ready)


class PipelineRecording:
    """The conditioner's and the integrator's outputs to one `Recording`; a write error
    stops both nodes (exit status 1, the error as the process's last line)."""

    def __init__(self, recording: Recording, nodes: list) -> None:
        self.recording = recording
        self.nodes = nodes
        self.error: str | None = None
        self.printed = False
        self.timer = None          # the pump timer (pipeline_recording)

    @property
    def is_open(self) -> bool:
        return self.error is None and self.recording.is_open

    def write(self, topic: str, payloads, stamps_ns: np.ndarray) -> None:
        if self.error is not None:
            return
        try:
            self.recording.write(topic, payloads, stamps_ns)
        except BagWriteError as error:
            self.fail(str(error))

    def pump(self) -> None:
        """The timer's call: hand the writer a piece or two (io/recording.py, paced;
        a later stream's bag opens with its first piece)."""
        if self.error is not None:
            return
        try:
            self.recording.pump()
        except BagWriteError as error:
            self.fail(str(error))

    def fail(self, text: str) -> None:
        self.error = text
        self.nodes[0].problem(text)
        for node in self.nodes:
            node.exit_code = 1
            node.stop()

    def close(self) -> Path | None:
        """Finish the bag: its path; None if none is open, or after a write error (whose
        line is then printed, once, as the process's last)."""
        if self.error is None:
            try:
                return self.recording.close()
            except BagWriteError as error:
                self.fail(str(error))
        if not self.printed:
            self.printed = True
            print(f'{NAME}: error: {self.error}', file=sys.stderr, flush=True)
        return None

    def next_stream(self) -> Path:
        return self.recording.next_stream()


def pipeline_recording(integrator: KinematicsIntegratorNode,
                       conditioner: ImuConditioner) -> PipelineRecording | None:
    """The record:= bag of the pipeline's published topics (None without record:=)."""
    v = integrator.values
    if not v['record']:
        return None
    topics = {conditioner.out_name: cdr.IMU}
    topics.update((pub.topic_name, msgtype) for pub, msgtype in zip(
        integrator.pubs, (t.row.msgtype for t in outputs.output_topics(
            outputs.INTEGRATOR, integrator.params.point_names))))
    topics[conditioner.quality_pub.topic_name] = outputs.DIAGNOSTIC_ARRAY

    def qos(topic: str) -> list:      # what the publishers offer (this process's own)
        return offered_profiles(integrator, topic) or outputs.offered_qos(topic)
    recording = Recording(v['record'], topics, qos=qos, log_time=str(v['log_time']),
                          overwrite=bool(v['overwrite']),
                          chunk_size=int(integrator.number('chunk_size', 1024)),
                          register_at_open=True, viewer=integrator.params,
                          paced=True)
    recording.open()
    integrator.get_logger().info(f'recording {", ".join(topics)} -> {v["record"]} '
                                 f'(log time {v["log_time"]})')
    sink = PipelineRecording(recording, [integrator, conditioner])
    sink.timer = steady_timer(integrator, integrator.tick_s, sink.pump)
    return sink


def build() -> list:
    integrator = KinematicsIntegratorNode(direct=True, extra_params=RECORD_PARAMS + PLAY_PARAMS)
    nodes: list = []
    try:
        conditioner = ImuConditioner(handoff=integrator, feed=bag_feed(integrator, nodes))
        nodes += [conditioner, integrator]
    except BaseException:
        integrator.destroy_node()
        raise
    try:
        recording = pipeline_recording(integrator, conditioner)
    except BaseException:
        conditioner.destroy_node()
        integrator.destroy_node()
        raise
    integrator.recording = conditioner.recording = recording
    if conditioner.feed is not None:       # play_bag:= is one stream: the process ends with it
        integrator.exit_at_end = conditioner.exit_at_end = True
    if conditioner.gate is not None and integrator.gate is not None:
        conditioner.gate.add(integrator.gate)    # the conditioner takes both nodes' input
    # What start-up made (modules, rclpy, numpy, scipy: most of the tracked objects)
    # stays: out of the collector's way, a full collection mid-stream took 35-60 ms
    # (a live stream's latency); after the freeze it scans only what the stream made.
    gc.freeze()
    return [integrator, conditioner]


def main(argv=None) -> int:
    names = {p.name for p in CONDITIONER_PARAMS}
    specs = CONDITIONER_PARAMS + [p for p in INTEGRATOR_PARAMS + RECORD_PARAMS + PLAY_PARAMS
                                  if p.name not in names]
    return run_main(NAME, __doc__.strip(), specs, build, argv)


if __name__ == '__main__':
    sys.exit(main())
