"""The topics the package writes, in one table, and their encoding (arrays -> CDR blocks).

`OUTPUTS` names every output topic once: its name, type, what it holds (frame, units),
which node of the graph publishes it, whether `run` and the recorder record it by default,
and the encoder that turns a result chunk into its messages. `reconstruct`, the integrator
and conditioner nodes, the recorder, the exporters and the README derive from it, so a new
output topic is a new row here (plus its encoder, here or in io/cdr.py). Every message is
stamped with its input sample's header stamp. Frames: base_link (REP-103 FLU) at the CG,
world ENU (origin at the CG at the first sample, x along the initial heading).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.pipeline import (ImuSamples, Kinematics, KinematicsChunk,
                                               stamps_to_seconds)
from rollover_kinematics.core.points import PointKinematics, angular_acceleration
from rollover_kinematics.core.summary import Truth
from rollover_kinematics.errors import ParamError
from rollover_kinematics.io import cdr, qos, visual
from rollover_kinematics.io.mcap_writer import TopicArrays

WORLD_FRAME = 'world'
BASE_FRAME = 'base_link'

IMU_RAW_TOPIC = '/imu/data_raw'
VALIDATION_IMU_TOPIC = '/imu/validation'
TRUTH_ODOMETRY_TOPIC = '/truth/odometry'
TRUTH_ACCEL_TOPIC = '/truth/accel'
IMU_FILTERED_TOPIC = '/rollover/imu_filtered'
ODOMETRY_TOPIC = '/rollover/odometry'
ACCEL_TOPIC = '/rollover/accel'
ACCEL_BODY_TOPIC = '/rollover/accel_body'
EULER_TOPIC = '/rollover/euler'
POINTS_PREFIX = '/rollover/points'
POINT_ODOMETRY_TOPIC = POINTS_PREFIX + '/{point}/odometry'
POINT_ACCEL_TOPIC = POINTS_PREFIX + '/{point}/accel'
DATA_QUALITY_TOPIC = '/rollover/data_quality'
INITIAL_ORIENTATION_TOPIC = '/rollover/initial_orientation'
VALIDATION_TOPIC = '/rollover/validation/{kind}_position'     # kind: integrated | predicted

DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
CONDITIONER = 'imu_conditioner'
INTEGRATOR = 'kinematics_integrator'
BATCH = 'reconstruct'              # written by the batch command only

NO_ORIENTATION = np.array([-1.0] + [0.0] * 8)   # orientation_covariance[0] = -1: not estimated

Encoder = Callable[[KinematicsChunk, str], cdr.CdrBlock]
"""Messages of one topic for the rows of a chunk (and the body point's name, or '')."""


@dataclass(frozen=True)
class OutputTopic:
    """One output topic of the package (a row of `OUTPUTS`)."""

    name: str                 # topic name; '{point}' in a per-body-point topic
    msgtype: str              # ROS 2 type, e.g. 'nav_msgs/msg/Odometry'
    publisher: str            # CONDITIONER, INTEGRATOR or BATCH
    recorded: bool            # recorded by `run` / bag_recorder by default
    description: str          # what it holds: frames, units
    encode: Encoder | None = None   # rows of a chunk; None: written by its own code

    @property
    def per_point(self) -> bool:
        """One topic per named body point."""
        return '{point}' in self.name

    def topic(self, point: str = '') -> str:
        """The topic name (of body point `point` for a per-point topic)."""
        return self.name.format(point=point) if self.per_point else self.name

def xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    """Message order (x, y, z, w) from numpy order (w, x, y, z)."""
    return np.asarray(q_wxyz)[..., [1, 2, 3, 0]]


def wxyz(q_xyzw: np.ndarray) -> np.ndarray:
    """Numpy order (w, x, y, z) from message order (x, y, z, w)."""
    return np.asarray(q_xyzw)[..., [3, 0, 1, 2]]


def imu_topic(topic: str, samples: ImuSamples, frame_id: str = BASE_FRAME) -> TopicArrays:
    """sensor_msgs/Imu messages of IMU samples (no orientation)."""
    block = cdr.encode_imu(samples.stamps_ns, frame_id, orientation=np.array([0, 0, 0, 1.0]),
                           orientation_covariance=NO_ORIENTATION,
                           angular_velocity=samples.gyro, linear_acceleration=samples.accel)
    return TopicArrays(topic, cdr.IMU, np.asarray(samples.stamps_ns, np.int64), block)


def odometry_topic(topic: str, stamps_ns: np.ndarray, position_world: np.ndarray,
                   q_world_base: np.ndarray, velocity_base: np.ndarray,
                   gyro_base: np.ndarray) -> TopicArrays:
    """nav_msgs/Odometry world <- base_link (twist in base_link, the nav_msgs convention)."""
    block = cdr.encode_odometry(stamps_ns, WORLD_FRAME, BASE_FRAME, position=position_world,
                                orientation=xyzw(q_world_base), linear=velocity_base,
                                angular=gyro_base)
    return TopicArrays(topic, cdr.ODOMETRY, np.asarray(stamps_ns, np.int64), block)


def accel_topic(topic: str, stamps_ns: np.ndarray, frame_id: str, linear: np.ndarray,
                angular: np.ndarray) -> TopicArrays:
    """geometry_msgs/AccelStamped: linear m/s^2 and angular rad/s^2 in `frame_id`."""
    block = cdr.encode_accel_stamped(stamps_ns, frame_id, linear=linear, angular=angular)
    return TopicArrays(topic, cdr.ACCEL_STAMPED, np.asarray(stamps_ns, np.int64), block)


# --------------------------------------------------------------------------- encoders
def _imu_filtered(chunk: KinematicsChunk, point: str) -> cdr.CdrBlock:
    return imu_topic(IMU_FILTERED_TOPIC, chunk.conditioned).payloads


def _odometry(chunk: KinematicsChunk, point: str) -> cdr.CdrBlock:
    kin = chunk.kinematics
    return odometry_topic(ODOMETRY_TOPIC, kin.stamps_ns, kin.position_world, kin.q_world_base,
                          kin.velocity_base, kin.gyro_base).payloads


def _accel_world(chunk: KinematicsChunk, point: str) -> cdr.CdrBlock:
    kin = chunk.kinematics
    return cdr.encode_accel_stamped(kin.stamps_ns, WORLD_FRAME, linear=kin.accel_world,
                                    angular=quat.rotate(kin.q_world_base, chunk.alpha_base))


def _accel_base(chunk: KinematicsChunk, point: str) -> cdr.CdrBlock:
    kin = chunk.kinematics
    return cdr.encode_accel_stamped(kin.stamps_ns, BASE_FRAME, linear=kin.accel_base,
                                    angular=chunk.alpha_base)


def _euler(chunk: KinematicsChunk, point: str) -> cdr.CdrBlock:
    kin = chunk.kinematics
    return cdr.encode_vector3_stamped(kin.stamps_ns, WORLD_FRAME, vector=kin.rpy)


def _point_odometry(chunk: KinematicsChunk, point: str) -> cdr.CdrBlock:
    kin, at = chunk.kinematics, chunk.points[point]
    return odometry_topic('', kin.stamps_ns, at.position_world, kin.q_world_base,
                          quat.rotate_inverse(kin.q_world_base, at.velocity_world),
                          kin.gyro_base).payloads


def _point_accel(chunk: KinematicsChunk, point: str) -> cdr.CdrBlock:
    kin = chunk.kinematics
    return cdr.encode_accel_stamped(kin.stamps_ns, WORLD_FRAME,
                                    linear=chunk.points[point].accel_world,
                                    angular=quat.rotate(kin.q_world_base, chunk.alpha_base))


def _tf(chunk: KinematicsChunk, point: str) -> cdr.CdrBlock:
    kin = chunk.kinematics
    return visual.encode_tf(kin.stamps_ns, [(WORLD_FRAME, BASE_FRAME)], kin.position_world,
                            xyzw(kin.q_world_base))


# --------------------------------------------------------------------------- the table
OUTPUTS: tuple[OutputTopic, ...] = (
    OutputTopic(IMU_FILTERED_TOPIC, cdr.IMU, CONDITIONER, True,
                'offset-corrected, SAE J211-filtered specific force (m/s^2) and angular '
                'rate (rad/s), base_link axes at the IMU', _imu_filtered),
    OutputTopic(ODOMETRY_TOPIC, cdr.ODOMETRY, INTEGRATOR, True,
                'world <- base_link: pose = CG position (m, world) and q_world_base; twist = '
                'CG velocity (m/s) and angular rate (rad/s), both in base_link', _odometry),
    OutputTopic(ACCEL_TOPIC, cdr.ACCEL_STAMPED, INTEGRATOR, True,
                'gravity-free CG acceleration (m/s^2) and angular acceleration (rad/s^2), '
                'world', _accel_world),
    OutputTopic(ACCEL_BODY_TOPIC, cdr.ACCEL_STAMPED, INTEGRATOR, True,
                'gravity-free CG acceleration (m/s^2) and angular acceleration (rad/s^2), '
                'base_link', _accel_base),
    OutputTopic(EULER_TOPIC, cdr.VECTOR3_STAMPED, INTEGRATOR, True,
                'ZYX roll, pitch, yaw (rad) of base_link in world (x, y, z)', _euler),
    OutputTopic(POINT_ODOMETRY_TOPIC, cdr.ODOMETRY, INTEGRATOR, True,
                'world <- the body point (point_names): position (m, world), q_world_base, '
                'velocity (m/s) and angular rate (rad/s) in base_link axes', _point_odometry),
    OutputTopic(POINT_ACCEL_TOPIC, cdr.ACCEL_STAMPED, INTEGRATOR, True,
                'gravity-free acceleration of the body point (m/s^2) and angular '
                'acceleration (rad/s^2), world', _point_accel),
    OutputTopic(DATA_QUALITY_TOPIC, DIAGNOSTIC_ARRAY, CONDITIONER, True,
                'data-quality findings and the offsets (one message, at the end of the '
                'stream, stamped at the first sample)'),
    OutputTopic(INITIAL_ORIENTATION_TOPIC, cdr.QUATERNION_STAMPED, CONDITIONER, False,
                'q_world_base at the first sample (stamp = the first sample\'s stamp, the '
                'time origin of the integration)'),
    OutputTopic(VALIDATION_TOPIC.format(kind='integrated'), cdr.VECTOR3_STAMPED, BATCH, True,
                'the second accelerometer integrated on its own (m, world; '
                'validation_accel_topic, offline only)'),
    OutputTopic(VALIDATION_TOPIC.format(kind='predicted'), cdr.VECTOR3_STAMPED, BATCH, True,
                'the rigid-body prediction of its position (m, world)'),
    OutputTopic(visual.TF_TOPIC, visual.TF_MESSAGE, BATCH, True,
                'world -> base_link, one transform per /rollover/odometry message (its stamp, '
                'CG position and q_world_base); the recordings (imu_pipeline record:=, '
                'bag_recorder) and foxglove_bridge derive it from the odometry (rclpy cannot '
                'publish tf2_msgs without a ROS install)', _tf),
    OutputTopic(visual.TF_STATIC_TOPIC, visual.TF_MESSAGE, BATCH, True,
                'base_link -> imu_link (at imu_position_base) and base_link -> each body '
                'point (frame = its name), m; one message, transient-local (foxglove_bridge '
                'sends it to each viewer)'),
    OutputTopic(visual.VEHICLE_TOPIC, visual.MARKER_ARRAY, BATCH, True,
                'the vehicle model, frame base_link, frame_locked (vehicle_dimensions_m; roof '
                'red, front amber, rear grey, left side light blue, right side blue, floor '
                'and wheels dark); one message, transient-local (as /tf_static)'),
)
"""Every output topic of the package, once."""


class ResolvedTopic(NamedTuple):
    """A row of `OUTPUTS` with its topic name (for a per-point row: of one body point)."""

    row: OutputTopic
    topic: str
    point: str               # '' unless the row is per point


def subscriber_counts(entries) -> dict[str, int]:
    """{topic: matched subscriptions wanted} of the nodes' `wait_for_subscribers` entries
    (`run --wait-for-subscribers`): 'TOPIC' (1) or 'TOPIC=N' (N >= 1); ParamError naming
    the entry otherwise."""
    wanted: dict[str, int] = {}
    for entry in entries:
        text = str(entry).strip()
        topic, sep, count = text.rpartition('=')
        if not sep:
            topic, count = text, '1'
        if not topic or not count.isdigit() or int(count) < 1:
            raise ParamError(f'wait_for_subscribers: {entry!r} is not TOPIC or TOPIC=N '
                             '(N >= 1)')
        wanted[topic] = max(wanted.get(topic, 0), int(count))
    return wanted


def output_topics(publisher: str | None = None, point_names: tuple[str, ...] | list[str] = (),
                  recorded: bool | None = None) -> list[ResolvedTopic]:
    """The output topics, per-point rows once per name in `point_names`; only those of
    `publisher` and with `recorded` when given."""
    out = []
    for row in OUTPUTS:
        if publisher is not None and row.publisher != publisher:
            continue
        if recorded is not None and row.recorded != recorded:
            continue
        for point in (point_names if row.per_point else ('',)):
            out.append(ResolvedTopic(row, row.topic(point), point))
    return out


def chunk_topics(chunk: KinematicsChunk, publisher: str | None = None) -> list[TopicArrays]:
    """The messages of a result chunk on every output topic that has an encoder (of
    `publisher` only when given), in `output_topics` order; body points as in chunk.points."""
    stamps = np.asarray(chunk.kinematics.stamps_ns, np.int64)
    return [TopicArrays(t.topic, t.row.msgtype, stamps, t.row.encode(chunk, t.point))
            for t in output_topics(publisher, tuple(chunk.points)) if t.row.encode is not None]


def msgtype_of(topic: str) -> str | None:
    """The ROS 2 type of one of the package's topics (inputs, truth, outputs), or None."""
    inputs = {IMU_RAW_TOPIC: cdr.IMU, VALIDATION_IMU_TOPIC: cdr.IMU,
              TRUTH_ODOMETRY_TOPIC: cdr.ODOMETRY, TRUTH_ACCEL_TOPIC: cdr.ACCEL_STAMPED}
    if topic in inputs:
        return inputs[topic]
    for row in OUTPUTS:
        if row.topic() == topic or (row.per_point and point_of_topic(row.name, topic)):
            return row.msgtype
    return None


LATCHED_TOPICS = frozenset({DATA_QUALITY_TOPIC, INITIAL_ORIENTATION_TOPIC,
                            visual.TF_STATIC_TOPIC, visual.VEHICLE_TOPIC})
"""Topics published once per stream (transient-local, depth 1); every other one carries
samples (io.qos.DATA)."""


def topic_qos(topic: str) -> qos.QosSpec:
    """The QoS the package's node publishing `topic` offers (the player for the inputs)."""
    return qos.latched() if topic in LATCHED_TOPICS else qos.DATA


def offered_qos(topic: str) -> list:
    """`offered_qos_profiles` of `topic` in a bag the package writes (io/qos.py)."""
    return [qos.recorded(topic_qos(topic))]


def point_of_topic(template: str, topic: str) -> str:
    """The body point of `topic` under a per-point `template` such as POINT_ODOMETRY_TOPIC,
    or '' when `topic` is not one of its topics."""
    head, _, tail = template.partition('{point}')
    if topic.startswith(head) and topic.endswith(tail) and len(topic) > len(head) + len(tail):
        point = topic[len(head):len(topic) - len(tail)]
        return '' if '/' in point else point
    return ''


def kinematics_topics(conditioned: ImuSamples, kin: Kinematics,
                      alpha_base: np.ndarray | None = None,
                      points: dict[str, PointKinematics] | None = None) -> list[TopicArrays]:
    """The output topics of a reconstruction (alpha_base: rad/s^2, base_link; by central
    differences of the rates when not given)."""
    if alpha_base is None:
        alpha_base = angular_acceleration(stamps_to_seconds(kin.stamps_ns, kin.stamps_ns[0]),
                                          kin.gyro_base)
    return chunk_topics(KinematicsChunk(conditioned, kin, alpha_base, points or {}))


def truth_from_messages(odometry: cdr.OdometryArrays, accel: cdr.AccelStampedArrays) -> Truth:
    """Truth record from decoded truth topics."""
    return Truth(odometry.stamps_ns, odometry.position, wxyz(odometry.orientation),
                 odometry.linear, odometry.angular, accel.linear)


def read_truth(bag: Path | str) -> Truth | None:
    """Truth topics of a simulated bag, or None when it has none (read in one pass, only
    the fields of Truth, into arrays allocated once: io/bag.read_topics_fields)."""
    from rollover_kinematics.io.bag import list_topics, read_topics_fields

    topics = list_topics(bag)
    if TRUTH_ODOMETRY_TOPIC not in topics or TRUTH_ACCEL_TOPIC not in topics:
        return None
    found = read_topics_fields(bag, {
        TRUTH_ODOMETRY_TOPIC: ('position', 'orientation', 'linear', 'angular'),
        TRUTH_ACCEL_TOPIC: ('linear',)})
    return truth_from_messages(found[TRUTH_ODOMETRY_TOPIC].arrays(),
                               found[TRUTH_ACCEL_TOPIC].arrays())
