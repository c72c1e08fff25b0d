"""The bare four-hop loop: what rclpy allows a lockstep closed loop like ours.

The same graph as ``mip run`` in lockstep -- a time source publishing ``clock``, ``imu``,
``joint_states`` and ``ground_truth/odom`` every period; an estimator answering each
``imu``/``joint_states`` pair with ``odom``; a steering node answering ``odom`` with
``steering_cmd``; a balance node answering ``odom`` and ``steering_cmd`` with ``wheel_cmd``
stamped with the odom's stamp; the time source stepping when that ``wheel_cmd`` arrives
-- with the same message types, the same QoS, sim time from ``/clock`` in the three
followers, and no maths: each node fills one preallocated message with a stamp and
publishes it. The ratio of our loop's real-time factor to this one's says how much of
the framework's allowance our own per-period work takes.
"""
from __future__ import annotations

import time

__all__ = ['run_bare_loop']


def _nodes(context, period_ns: int):
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState

    from mip_control.conventions import WHEEL_JOINTS
    from mip_control.ros.qos import CLOCK_QOS, COMMAND_QOS, SENSOR_QOS

    sim_time = [Parameter('use_sim_time', value=True)]

    def joints(n_fields=3):
        msg = JointState()
        msg.name = list(WHEEL_JOINTS)
        msg.position, msg.velocity, msg.effort = ([0.0, 0.0] for _ in range(3))
        if n_fields == 1:
            msg.position, msg.velocity = [], []
        return msg

    def same_stamp(msg, stamp):
        msg.header.stamp.sec, msg.header.stamp.nanosec = stamp.sec, stamp.nanosec

    class Plant(Node):
        def __init__(self):
            super().__init__('bare_plant', context=context)
            self.t_ns = 0
            self.steps = 0
            self.clock_msg, self.imu, self.js, self.truth = Clock(), Imu(), joints(), Odometry()
            self.pubs = [self.create_publisher(Clock, 'clock', CLOCK_QOS),
                         self.create_publisher(Imu, 'imu', SENSOR_QOS),
                         self.create_publisher(JointState, 'joint_states', SENSOR_QOS),
                         self.create_publisher(Odometry, 'ground_truth/odom', SENSOR_QOS)]
            self.create_subscription(JointState, 'wheel_cmd', self.on_cmd, COMMAND_QOS)
            self.create_timer(0.05, self.offer)        # until the chain answers

        def publish(self):
            sec, nsec = divmod(self.t_ns, 1_000_000_000)
            self.clock_msg.clock.sec, self.clock_msg.clock.nanosec = sec, nsec
            msgs = (self.clock_msg, self.imu, self.js, self.truth)
            for msg in msgs[1:]:
                msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
            for pub, msg in zip(self.pubs, msgs):
                pub.publish(msg)

        def offer(self):
            if self.steps == 0:
                self.publish()

        def on_cmd(self, msg):
            s = msg.header.stamp
            if s.sec * 1_000_000_000 + s.nanosec == self.t_ns:
                self.t_ns += period_ns
                self.steps += 1
                self.publish()

    class Estimator(Node):
        def __init__(self):
            super().__init__('bare_estimator', context=context, parameter_overrides=sim_time)
            self.odom = Odometry()
            self.pending = {}
            self.pub = self.create_publisher(Odometry, 'odom', COMMAND_QOS)
            self.create_subscription(Imu, 'imu', self.on_msg, SENSOR_QOS)
            self.create_subscription(JointState, 'joint_states', self.on_msg, SENSOR_QOS)

        def on_msg(self, msg):
            s = msg.header.stamp
            key = (s.sec, s.nanosec)
            if self.pending.pop(key, None) is None:
                self.pending = {key: msg}
                return
            same_stamp(self.odom, s)
            self.pub.publish(self.odom)

    class Steering(Node):
        def __init__(self):
            super().__init__('bare_steering', context=context, parameter_overrides=sim_time)
            self.cmd = joints(1)
            self.pub = self.create_publisher(JointState, 'steering_cmd', COMMAND_QOS)
            self.create_subscription(Odometry, 'odom', self.on_odom, COMMAND_QOS)

        def on_odom(self, msg):
            same_stamp(self.cmd, msg.header.stamp)
            self.pub.publish(self.cmd)

    class Balance(Node):
        def __init__(self):
            super().__init__('bare_balance', context=context, parameter_overrides=sim_time)
            self.cmd = joints(1)
            self.odom_stamp = None
            self.pub = self.create_publisher(JointState, 'wheel_cmd', COMMAND_QOS)
            self.create_subscription(Odometry, 'odom', self.on_odom, COMMAND_QOS)
            self.create_subscription(JointState, 'steering_cmd', self.on_steering,
                                     COMMAND_QOS)

        def on_odom(self, msg):
            self.odom_stamp = msg.header.stamp
            same_stamp(self.cmd, msg.header.stamp)
            self.pub.publish(self.cmd)

        def on_steering(self, msg):
            pass                         # ours holds the latest steering effort

    return Plant(), Estimator(), Steering(), Balance()


def run_bare_loop(sim_seconds: float, period: float = 0.005, executor: str = 'events',
                  wall_timeout: float = 120.0) -> dict:
    """Run the bare loop for ``sim_seconds`` of sim time; return its real-time factor.

    Returns
    -------
    dict
        ``rtf`` (sim seconds per wall second, from the first answered period),
        ``periods``, ``wall`` (s).
    """
    from mip_control.ros.lifecycle import RosSession

    period_ns = int(round(period * 1e9))
    with RosSession(executor=executor, signals=False) as ros:
        nodes = _nodes(ros.context, period_ns)
        ros.add(*nodes)
        plant = nodes[0]
        ros.spin_until(lambda: plant.steps > 0, wall_timeout=wall_timeout)
        start, t0 = time.monotonic(), plant.t_ns
        end_ns = t0 + int(round(sim_seconds * 1e9))
        ros.spin_until(lambda: plant.t_ns >= end_ns, wall_timeout=wall_timeout)
        wall = time.monotonic() - start
        sim = (plant.t_ns - t0) * 1e-9
    return {'rtf': sim / wall, 'periods': int(round(sim / period)), 'wall': wall}
