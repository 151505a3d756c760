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
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.pipeline import ImuSamples, Kinematics, stamps_to_seconds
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

NO_ORIENTATION = np.array([-1.0] + [0.0] * 8)   # orientation_covariance[0] = -1: not estimated


def xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    """Message order (x, y, z, w) from numpy order (w, x, y, z)."""
    return np.asarray(q_wxyz)[..., [1, 2, 3, 0]]


def wxyz(q_xyzw: np.ndarray) -> np.ndarray:
    """Numpy order (w, x, y, z) from message order (x, y, z, w)."""
    return np.asarray(q_xyzw)[..., [3, 0, 1, 2]]


def angular_acceleration(stamps_ns: np.ndarray, gyro_base: np.ndarray) -> np.ndarray:
    """d(omega)/dt (N, 3) in rad/s^2 by central differences over the real stamps."""
    if len(stamps_ns) < 2:
        return np.zeros_like(gyro_base)
    return np.gradient(gyro_base, stamps_to_seconds(stamps_ns, stamps_ns[0]), axis=0)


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


def kinematics_topics(conditioned: ImuSamples, kin: Kinematics) -> list[TopicArrays]:
    """The five output topics of a reconstruction."""
    alpha_base = angular_acceleration(kin.stamps_ns, kin.gyro_base)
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
