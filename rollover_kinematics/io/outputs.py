"""Reconstruction results and simulated truth as ROS 2 topics (arrays -> CDR blocks).

Topics written by `reconstruct` (and published by the integrator node), each message
stamped with its input sample's header stamp:
- /rollover/imu_filtered  sensor_msgs/Imu: offset-corrected, CFC-filtered, base_link
- /rollover/odometry      nav_msgs/Odometry: world <- base_link; pose = CG position and
                          q_world_base; twist = CG velocity and angular rate in base_link
- /rollover/accel         geometry_msgs/AccelStamped: gravity-free CG acceleration, world
                          (angular: angular acceleration, world)
- /rollover/accel_body    the same in base_link
- /rollover/euler         geometry_msgs/Vector3Stamped: ZYX roll, pitch, yaw (rad) of
                          base_link in world
- /rollover/points/<name>/odometry, /accel   the same for each named body point
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.pipeline import ImuSamples, Kinematics, stamps_to_seconds
from rollover_kinematics.core.points import PointKinematics, angular_acceleration
from rollover_kinematics.io import cdr
from rollover_kinematics.io.mcap_writer import TopicArrays

WORLD_FRAME = 'world'
BASE_FRAME = 'base_link'

IMU_RAW_TOPIC = '/imu/data_raw'
IMU_FILTERED_TOPIC = '/rollover/imu_filtered'
ODOMETRY_TOPIC = '/rollover/odometry'
ACCEL_TOPIC = '/rollover/accel'
ACCEL_BODY_TOPIC = '/rollover/accel_body'
EULER_TOPIC = '/rollover/euler'
TRUTH_ODOMETRY_TOPIC = '/truth/odometry'
TRUTH_ACCEL_TOPIC = '/truth/accel'
POINTS_PREFIX = '/rollover/points'

NO_ORIENTATION = np.array([-1.0] + [0.0] * 8)   # orientation_covariance[0] = -1: not estimated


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


def kinematics_topics(conditioned: ImuSamples, kin: Kinematics,
                      alpha_base: np.ndarray | None = None) -> list[TopicArrays]:
    """The five output topics of a reconstruction (alpha_base: rad/s^2, base_link; by
    central differences of the chunk's rates when not given)."""
    if alpha_base is None:
        alpha_base = angular_acceleration(stamps_to_seconds(kin.stamps_ns, kin.stamps_ns[0]),
                                          kin.gyro_base)
    alpha_world = quat.rotate(kin.q_world_base, alpha_base)
    euler = cdr.encode_vector3_stamped(kin.stamps_ns, WORLD_FRAME, vector=kin.rpy)
    return [
        imu_topic(IMU_FILTERED_TOPIC, conditioned),
        odometry_topic(ODOMETRY_TOPIC, kin.stamps_ns, kin.position_world, kin.q_world_base,
                       kin.velocity_base, kin.gyro_base),
        accel_topic(ACCEL_TOPIC, kin.stamps_ns, WORLD_FRAME, kin.accel_world, alpha_world),
        accel_topic(ACCEL_BODY_TOPIC, kin.stamps_ns, BASE_FRAME, kin.accel_base, alpha_base),
        TopicArrays(EULER_TOPIC, cdr.VECTOR3_STAMPED, np.asarray(kin.stamps_ns, np.int64), euler),
    ]


def point_topics(name: str, kin: Kinematics, point: PointKinematics,
                 alpha_base: np.ndarray) -> list[TopicArrays]:
    """/rollover/points/<name>/odometry (world <- the point, twist in base_link axes) and
    /rollover/points/<name>/accel (gravity-free, world)."""
    velocity_base = quat.rotate_inverse(kin.q_world_base, point.velocity_world)
    return [
        odometry_topic(f'{POINTS_PREFIX}/{name}/odometry', kin.stamps_ns, point.position_world,
                       kin.q_world_base, velocity_base, kin.gyro_base),
        accel_topic(f'{POINTS_PREFIX}/{name}/accel', kin.stamps_ns, WORLD_FRAME,
                    point.accel_world, quat.rotate(kin.q_world_base, alpha_base)),
    ]


class Truth(NamedTuple):
    """Ground truth read back from /truth/odometry and /truth/accel."""

    stamps_ns: np.ndarray
    position_world: np.ndarray   # m (N, 3)
    q_world_base: np.ndarray     # (N, 4) scalar first
    velocity_base: np.ndarray    # m/s (N, 3)
    gyro_base: np.ndarray        # rad/s (N, 3)
    accel_world: np.ndarray      # m/s^2 (N, 3), gravity-free


def truth_from_messages(odometry: cdr.OdometryArrays, accel: cdr.AccelStampedArrays) -> Truth:
    """Truth record from decoded truth topics."""
    return Truth(odometry.stamps_ns, odometry.position, wxyz(odometry.orientation),
                 odometry.linear, odometry.angular, accel.linear)


def kinematics_from_bag(bag) -> Kinematics:
    """The CG kinematics recorded in a reconstruction output bag (`reconstruct` or `run`)."""
    from rollover_kinematics.io.bag import read_topic_raw

    def read(topic, decode):
        return decode(read_topic_raw(bag, topic)[1])
    odometry = read(ODOMETRY_TOPIC, cdr.decode_odometry)
    accel = read(ACCEL_TOPIC, cdr.decode_accel_stamped)
    accel_body = read(ACCEL_BODY_TOPIC, cdr.decode_accel_stamped)
    euler = read(EULER_TOPIC, cdr.decode_vector3_stamped)
    q_world_base = wxyz(odometry.orientation)
    return Kinematics(stamps_ns=odometry.stamps_ns, q_world_base=q_world_base, rpy=euler.vector,
                      position_world=odometry.position,
                      velocity_world=quat.rotate(q_world_base, odometry.linear),
                      velocity_base=odometry.linear, accel_world=accel.linear,
                      accel_base=accel_body.linear, gyro_base=odometry.angular)
