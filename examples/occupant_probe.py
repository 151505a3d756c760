#!/usr/bin/env python3
"""occupant_probe: the acceleration of an occupant's head, from the rollover stream.

A minimal downstream node, written the plain ros2/examples way (rclpy and numpy only).
It subscribes, with the QoS the graph publishes with (reliable, transient-local, keep last
`depth` = 20000; see "QoS" below), to

    /rollover/odometry  nav_msgs/Odometry: pose.orientation = q_world_base,
                        twist.angular = body rate w (rad/s, base_link)
    /rollover/accel     geometry_msgs/AccelStamped: linear = gravity-free CG
                        acceleration a_CG, angular = angular acceleration (world)

pairs them by header stamp and publishes the rigid-body acceleration of the head

    a_P = a_CG + M (alpha x r + w x (w x r))         m/s^2, world

(M = R(q_world_base), alpha = M^T angular acceleration, r = head_position_base: the head
relative to the CG, m, base_link) on /occupant/head/accel (geometry_msgs/AccelStamped,
frame world, the samples' stamp, angular = the angular acceleration, world). Once a
second it logs how many messages it has received and published.

QoS: the examples' usual `10` (reliable, volatile, keep last 10) loses messages here. The
integrator publishes in bursts (when the bias window completes, the results of its 0.3 s
at once; after any stall, what piled up), and a keep-last reader drops the oldest messages
it has not taken yet, so its depth must cover the longest time this node falls behind;
and a volatile reader that fell behind sometimes stopped receiving altogether (Fast DDS
2.14 of the Jazzy wheels). Measured at publish_rate_hz 1000 on a loaded 2-core machine,
2501 odometry messages: volatile depth 10 received 477; volatile depth 1000 all of them,
then 2221 while the test suite ran beside it; volatile depth 20000 stopped after 527 and
623 in 2 of 3 runs; transient-local depth 1000 1679 and 2060; transient-local depth 20000
(the publishers' own QoS) all of them in 6 of 6 runs.
"""
import numpy as np
import rclpy
from geometry_msgs.msg import AccelStamped
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile


def rotation_matrix(x, y, z, w):
    """M(q): body (base_link) components -> world components, for q = (x, y, z, w)."""
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def head_acceleration(m, w, a_cg, alpha_world, r):
    """a_P = a_CG + M (alpha x r + w x (w x r)), alpha = M^T alpha_world (world, m/s^2)."""
    alpha = m.T @ alpha_world
    return a_cg + m @ (np.cross(alpha, r) + np.cross(w, np.cross(w, r)))


def vector(v):
    return np.array([v.x, v.y, v.z])


class OccupantProbe(Node):

    def __init__(self):
        super().__init__('occupant_probe')
        self.declare_parameter('head_position_base', [0.0, 0.35, 0.6])
        self.declare_parameter('depth', 4000)
        self.r = np.array(self.get_parameter('head_position_base').value, dtype=float)
        qos = QoSProfile(depth=self.get_parameter('depth').value,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)   # reliable by default
        self.odometry = {}      # stamp -> (M, w)
        self.accel = {}         # stamp -> (a_CG, angular acceleration), world
        self.received = {'odometry': 0, 'accel': 0}
        self.published = 0
        self.publisher = self.create_publisher(AccelStamped, '/occupant/head/accel', qos)
        self.create_subscription(Odometry, '/rollover/odometry', self.on_odometry, qos)
        self.create_subscription(AccelStamped, '/rollover/accel', self.on_accel, qos)
        self.create_timer(1.0, self.report)
        self.last_report = None
        self.get_logger().info(f'head at {self.r.tolist()} m (base_link, from the CG) -> '
                               '/occupant/head/accel')

    def on_odometry(self, msg):
        self.received['odometry'] += 1
        o = msg.pose.pose.orientation
        self.odometry[self.key(msg)] = (rotation_matrix(o.x, o.y, o.z, o.w),
                                        vector(msg.twist.twist.angular))
        self.pair(msg)

    def on_accel(self, msg):
        self.received['accel'] += 1
        self.accel[self.key(msg)] = (vector(msg.accel.linear), vector(msg.accel.angular))
        self.pair(msg)

    @staticmethod
    def key(msg):
        return (msg.header.stamp.sec, msg.header.stamp.nanosec)

    def pair(self, msg):
        key = self.key(msg)
        if key not in self.odometry or key not in self.accel:
            return
        (m, w), (a_cg, alpha_world) = self.odometry.pop(key), self.accel.pop(key)
        for older in [k for k in self.odometry if k < key]:   # their partner was lost
            del self.odometry[older]
        for older in [k for k in self.accel if k < key]:
            del self.accel[older]
        out = AccelStamped()
        out.header.stamp = msg.header.stamp
        out.header.frame_id = 'world'
        a = head_acceleration(m, w, a_cg, alpha_world, self.r)
        out.accel.linear.x, out.accel.linear.y, out.accel.linear.z = (float(v) for v in a)
        out.accel.angular.x, out.accel.angular.y, out.accel.angular.z = (
            float(v) for v in alpha_world)
        self.publisher.publish(out)
        self.published += 1

    def report(self):
        now = (self.received['odometry'], self.received['accel'], self.published)
        if now != self.last_report:
            self.last_report = now
            self.get_logger().info(f'received {now[0]} odometry, {now[1]} accel; '
                                   f'published {now[2]}')


def main(args=None):
    rclpy.init(args=args)
    node = OccupantProbe()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        print(f'occupant_probe: received {node.received["odometry"]} odometry, '
              f'{node.received["accel"]} accel; published {node.published}', flush=True)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
