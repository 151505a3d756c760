#!/usr/bin/env python3
"""occupant_probe: the acceleration of an occupant's head, from the rollover stream.

A minimal downstream node, written the plain ros2/examples way (rclpy only, the default
QoS `10`: reliable, volatile, keep last 10). It subscribes to

    /rollover/odometry  nav_msgs/Odometry: pose.orientation = q_world_base,
                        twist.angular = body rate w (rad/s, base_link)
    /rollover/accel     geometry_msgs/AccelStamped: linear = gravity-free CG
                        acceleration a_CG, angular = angular acceleration (world)

pairs them by header stamp and publishes the rigid-body acceleration of the head

    a_P = a_CG + M (alpha x r + w x (w x r))         m/s^2, world

(M = R(q_world_base), alpha = M^T angular acceleration, r = head_position_base: the head
relative to the CG, m, base_link) on /occupant/head/accel (geometry_msgs/AccelStamped,
frame world, the samples' stamp, angular = the angular acceleration, world). Once a
second it logs how many messages it has received and published. The vectors are tuples
and the rotation is the quaternion formula: about 5 us a pair (numpy's small-array calls
took 80 us).

Run the graph so that it neither starts before this node has matched nor outruns it:

    rollover-kinematics run BAG -o OUT --rate 1.0 --filter-mode causal \
        --publish-rate 1000 --wait-for-subscribers /rollover/odometry \
        --wait-for-subscribers /rollover/accel --ack-topic /occupant/head/accel

A volatile reader gets only what is published after it matched (--wait-for-subscribers),
and keep last 10 holds 10 ms of a 1 kHz topic: on a small machine such a reader loses
the oldest messages whenever it takes none for longer (after a long tick of the
pipeline, a late wake-up; measured here: 2210-2470 of 2501, docs/consuming.md "Rates and
bursts"). Its results are stamped with the samples' stamps, so they acknowledge them:
with --ack-topic the graph sends at most 10 (--ack-window) outputs past the last stamp
published here, and this node gets every message however late it runs
(test/test_occupant_probe.py; the stream waits for it meanwhile). Without --ack-topic,
subscribe with the graph's own QoS (reliable, transient-local, keep last 4000) instead.
"""
import rclpy
from geometry_msgs.msg import AccelStamped
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


def cross(a, b):
    """a x b of 3-tuples."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def rotate(q, v):
    """M(q) v for q = (x, y, z, w): v + w t + u x t, t = 2 u x v, u = (x, y, z)."""
    u, w = q[:3], q[3]
    t = cross(u, v)
    t = (2 * t[0], 2 * t[1], 2 * t[2])
    c = cross(u, t)
    return (v[0] + w * t[0] + c[0], v[1] + w * t[1] + c[1], v[2] + w * t[2] + c[2])


def head_acceleration(q, w, a_cg, alpha_world, r):
    """a_P = a_CG + M (alpha x r + w x (w x r)), alpha = M^T alpha_world (world, m/s^2)."""
    alpha = rotate((-q[0], -q[1], -q[2], q[3]), alpha_world)      # M^T: the conjugate
    a, b = cross(alpha, r), cross(w, cross(w, r))
    rel = rotate(q, (a[0] + b[0], a[1] + b[1], a[2] + b[2]))
    return (a_cg[0] + rel[0], a_cg[1] + rel[1], a_cg[2] + rel[2])


def vector(v):
    return (v.x, v.y, v.z)


class OccupantProbe(Node):

    def __init__(self):
        super().__init__('occupant_probe')
        self.declare_parameter('head_position_base', [0.0, 0.35, 0.6])
        self.r = tuple(float(v) for v in self.get_parameter('head_position_base').value)
        qos = 10     # run the graph with --ack-topic /occupant/head/accel (see above)
        self.odometry = {}      # stamp -> (q_world_base (x, y, z, w), w)
        self.accel = {}         # stamp -> (a_CG, angular acceleration), world
        self.received = {'odometry': 0, 'accel': 0}
        self.published = 0
        self.publisher = self.create_publisher(AccelStamped, '/occupant/head/accel', qos)
        self.create_subscription(Odometry, '/rollover/odometry', self.on_odometry, qos)
        self.create_subscription(AccelStamped, '/rollover/accel', self.on_accel, qos)
        self.create_timer(1.0, self.report)
        self.last_report = None
        self.get_logger().info(f'head at {list(self.r)} m (base_link, from the CG) -> '
                               '/occupant/head/accel')

    def on_odometry(self, msg):
        self.received['odometry'] += 1
        o = msg.pose.pose.orientation
        self.odometry[self.key(msg)] = ((o.x, o.y, o.z, o.w), vector(msg.twist.twist.angular))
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
        (q, w), (a_cg, alpha_world) = self.odometry.pop(key), self.accel.pop(key)
        for older in [k for k in self.odometry if k < key]:   # their partner was lost
            del self.odometry[older]
        for older in [k for k in self.accel if k < key]:
            del self.accel[older]
        out = AccelStamped()
        out.header.stamp = msg.header.stamp
        out.header.frame_id = 'world'
        out.accel.linear.x, out.accel.linear.y, out.accel.linear.z = head_acceleration(
            q, w, a_cg, alpha_world, self.r)
        out.accel.angular.x, out.accel.angular.y, out.accel.angular.z = alpha_world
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
