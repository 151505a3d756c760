#!/usr/bin/env python3
"""occupant_probe: the acceleration of an occupant's head, from the rollover stream.

A minimal downstream node, written the plain ros2/examples way (rclpy and numpy only).
It subscribes, with the QoS the graph publishes with (reliable, transient-local, keep last
4000; see "QoS" below), to

    /rollover/odometry  nav_msgs/Odometry: pose.orientation = q_world_base,
                        twist.angular = body rate w (rad/s, base_link)
    /rollover/accel     geometry_msgs/AccelStamped: linear = gravity-free CG
                        acceleration a_CG, angular = angular acceleration (world)

pairs them by header stamp and publishes the rigid-body acceleration of the head

    a_P = a_CG + M (alpha x r + w x (w x r))         m/s^2, world

(M = R(q_world_base), alpha = M^T angular acceleration, r = head_position_base: the head
relative to the CG, m, base_link) on /occupant/head/accel (geometry_msgs/AccelStamped,
frame world, the samples' stamp, angular = the angular acceleration, world; the same
QoS). Once a second it logs how many messages it has received and published.

QoS: the data QoS, because the examples' default `10` (reliable, volatile, keep last 10)
cannot get every message of a 1 kHz topic here. Causes, measured (docs/consuming.md,
"Rates and bursts"; run --rate 1.0, causal, --publish-rate 1000, composed; 2501 odometry
and 2501 accel messages; a 2-core machine, Fast DDS 2.14 of the Jazzy wheels;
bench/probe_live.py): (1) a volatile reader gets only what is published after it has
matched, and discovery took 3.5 s in 2 of 3 runs, when 2110-2388 messages had gone out
(now: `run --wait-for-subscribers /rollover/odometry --wait-for-subscribers
/rollover/accel`); (2) the graph held its stream for 5 s for a subscriber that never
reports progress, then released the backlog at once (fixed); (3) keep last 10 is 10 ms
of the stream, and this node (about 470 us of CPU per odometry/accel pair: rclpy's
executor and deserialisation, half a core at 1 kHz) pauses longer than that between
callbacks on a loaded machine. With (1) and (2) fixed and the graph waiting for it, `10`
still received 684, 1417, 1577, 2116 and 936 of 2501 in 5 runs (load 1.7-2.9); volatile
keep last 4000 (`QoSProfile(depth=4000)`, started before the graph, which waits for it)
all 2501 in 5 of 5 runs (load 2.5-3.2, and in test/test_occupant_probe.py); the data QoS
below all 2501 (its test) and needs no waiting: it also gets what was published before
it matched. With the graph's CPU cut later (`run --layout single`: no player process, no
DDS for the input), `10` received 2449-2490 of 2501 in 5 runs (load 1.1-1.4), the rest
lost mostly among its first, slow callbacks.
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
        self.r = np.array(self.get_parameter('head_position_base').value, dtype=float)
        # the data QoS (reliable, transient-local, keep last 4000): the examples' default
        # `10` loses messages here (see QoS above); QoSProfile(depth=4000), volatile,
        # works if the graph waits for this node (run --wait-for-subscribers)
        qos = QoSProfile(depth=4000, durability=DurabilityPolicy.TRANSIENT_LOCAL)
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
