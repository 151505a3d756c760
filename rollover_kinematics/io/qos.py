"""QoS of the package's topics: one home for the nodes and for the bags.

The nodes build their rclpy profiles from `DATA` and `latched` (nodes/qos.py); every bag
the package writes (`simulate`, `import`, `reconstruct`, the recorder, `imu_pipeline`'s
`record:=`) stores the QoS each topic was offered with, as rosbag2 Jazzy does, so that
`ros2 bag play` offers the same reliability and durability (with an empty list it offers
volatile, and the nodes' transient-local subscriptions would receive nothing).

* `DATA` (the samples: sensor_msgs/Imu, nav_msgs/Odometry, ...): reliable, keep-last
  `DATA_DEPTH`, transient-local. Flow control (nodes/stream_node.py) keeps what is in
  flight below the depth (`max_in_flight` < `DATA_DEPTH`, publishes sliced to fit).
* `latched(depth)` (end of stream, progress, initial orientation, data quality):
  reliable, keep-last `depth`, transient-local.

How a profile is recorded (`recorded`): as `ros2 bag record` stores what
`get_publishers_info_by_topic` reports for a Fast DDS publisher. DDS discovery does not
carry the history, so it is `unknown` with depth 0 (rosbag2's player replaces it by its
default history anyway); deadline, lifespan and liveliness lease are infinite
({sec: 9223372036, nsec: 854775807}, RMW_DURATION_INFINITE), liveliness automatic. The
recorder and the in-process recording store what the publishers' info reports; the
batch commands store `recorded(...)` of the profile the node publishing the topic
offers, which is the same thing.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rosbags.interfaces import Qos

DATA_DEPTH = 4000
INFINITE_NS = 9_223_372_036_854_775_807     # RMW_DURATION_INFINITE


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile by policy names (rmw's lower-case names)."""

    reliability: str            # 'reliable' | 'best_effort'
    durability: str             # 'transient_local' | 'volatile'
    depth: int
    history: str = 'keep_last'


DATA = QosSpec('reliable', 'transient_local', DATA_DEPTH)
"""The samples: reliable, keep-last DATA_DEPTH, transient-local."""


def latched(depth: int = 1) -> QosSpec:
    """Reliable, keep-last `depth`, transient-local (protocol topics, data quality)."""
    return QosSpec('reliable', 'transient_local', depth)


def qos(history: str, depth: int, reliability: str, durability: str, *,
        deadline_ns: int = INFINITE_NS, lifespan_ns: int = INFINITE_NS,
        liveliness: str = 'automatic', lease_ns: int = INFINITE_NS,
        avoid_ros_namespace_conventions: bool = False) -> Qos:
    """A rosbags Qos (what the MCAP writer stores) from policy names and ns durations."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    def time(ns: int) -> QosTime:
        return QosTime(*divmod(min(int(ns), INFINITE_NS), 1_000_000_000))
    return Qos(QosHistory[history.upper()], int(depth), QosReliability[reliability.upper()],
               QosDurability[durability.upper()], time(deadline_ns), time(lifespan_ns),
               QosLiveliness[liveliness.upper()], time(lease_ns),
               bool(avoid_ros_namespace_conventions))


def recorded(spec: QosSpec) -> Qos:
    """`spec` as rosbag2 records a Fast DDS publisher's offer (history unknown, depth 0)."""
    return qos('unknown', 0, spec.reliability, spec.durability)
