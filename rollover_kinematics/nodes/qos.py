"""rclpy QoS profiles of the streaming graph's topics (the policies: io/qos.py).

* Data topics (sensor_msgs/Imu, nav_msgs/Odometry, ...): io.qos.DATA, reliable, keep-last
  `DATA_DEPTH` (4000), transient-local. Transient-local lets a subscriber that matches late
  still get the last `DATA_DEPTH` samples; volatile subscribers (ros2 topic echo,
  Foxglove) match as well. Flow control (stream_node.py) keeps what is in flight below
  `DATA_DEPTH` (`max_in_flight` < `DATA_DEPTH`, publishes sliced to fit), so nothing
  overflows a history.
* Protocol topics (end of stream, progress, initial orientation, data quality): reliable,
  transient-local, a short history (`latched_qos`).

`offered_profiles` reads the QoS the publishers of a topic offer (discovery), as the
bags store them.
"""
from __future__ import annotations

from rollover_kinematics.errors import NodeError
from rollover_kinematics.io import qos as io_qos
from rollover_kinematics.io.qos import DATA_DEPTH, QosSpec

__all__ = ['DATA_DEPTH', 'data_qos', 'latched_qos', 'max_in_flight', 'offered_profiles',
           'profile']


def profile(spec: QosSpec):
    """The rclpy QoSProfile of an io.qos.QosSpec."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy[spec.history.upper()], depth=spec.depth,
                      reliability=ReliabilityPolicy[spec.reliability.upper()],
                      durability=DurabilityPolicy[spec.durability.upper()])


def data_qos():
    """Reliable, keep-last `DATA_DEPTH`, transient-local (the samples)."""
    return profile(io_qos.DATA)


def latched_qos(depth: int = 1):
    """Transient-local, reliable (end of stream, initial orientation, progress)."""
    return profile(io_qos.latched(depth))


def offered_profiles(node, topic: str) -> list:
    """The QoS profiles the publishers of `topic` offer, as rosbags Qos (what a bag
    records: rosbag2 stores the same from get_publishers_info_by_topic); [] once the
    context is shut down (SIGINT)."""
    if not node.context.ok():
        return []
    try:
        infos = node.get_publishers_info_by_topic(topic)
    except Exception:   # rclpy's RCLError when the context goes meanwhile
        if node.context.ok():
            raise
        return []
    out = []
    for info in infos:
        q = info.qos_profile
        out.append(io_qos.qos(
            q.history.name, q.depth, q.reliability.name, q.durability.name,
            deadline_ns=q.deadline.nanoseconds, lifespan_ns=q.lifespan.nanoseconds,
            liveliness=q.liveliness.name, lease_ns=q.liveliness_lease_duration.nanoseconds,
            avoid_ros_namespace_conventions=q.avoid_ros_namespace_conventions))
    return out


def max_in_flight(node) -> int:
    """A StreamNode's parameter max_in_flight, checked: below the data depth (a keep-last
    history loses what is in flight beyond its depth)."""
    value = int(node.number('max_in_flight', 1))
    if value >= DATA_DEPTH:
        raise NodeError(f"parameter 'max_in_flight' must be below the data topics' history "
                        f'depth {DATA_DEPTH} (else samples in flight can be lost), got {value}')
    return value
