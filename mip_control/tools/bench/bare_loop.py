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

``raw=True`` is the same loop on bytes (subscriptions with ``raw=True``, messages
published serialised, as our nodes do on the hot topics, :mod:`mip_control.ros.cdr`):
the framework's allowance once message objects are out of the way.
"""
from __future__ import annotations

import struct
import time

__all__ = ['run_bare_loop']


def _nodes(context, period_ns: int, raw: bool = False):
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState

    from mip_control.conventions import WHEEL_JOINTS
    from mip_control.ros.qos import CLOCK_QOS, COMMAND_QOS, SENSOR_QOS

    from rclpy.serialization import serialize_message

    from mip_control.ros.cdr import stamp_of

    sim_time = [Parameter('use_sim_time', value=True)]

    class Out:
        """One message per topic: filled with a stamp, published as an object or bytes."""

        def __init__(self, msg):
            self.msg = msg
            self.buf = bytearray(serialize_message(msg)) if raw else None

        def stamped(self, sec, nsec):
            if raw:
                struct.pack_into('<iI', self.buf, 4, sec, nsec)
                return bytes(self.buf)
            stamp = self.msg.clock if hasattr(self.msg, 'clock') else self.msg.header.stamp
            stamp.sec, stamp.nanosec = sec, nsec
            return self.msg

    def stamp(msg):
        return divmod(stamp_of(msg), 1_000_000_000) if raw else (msg.header.stamp.sec,
                                                                 msg.header.stamp.nanosec)

    def joints(n_fields=3):
        msg = JointState()
        msg.name = list(WHEEL_JOINTS)
        msg.position, msg.velocity, msg.effort = ([0.0, 0.0] for _ in range(3))
        if n_fields == 1:
            msg.position, msg.velocity = [], []
        return msg

    class Plant(Node):
        def __init__(self):
            super().__init__('bare_plant', context=context)
            self.t_ns = 0
            self.steps = 0
            self.outs = [Out(Clock()), Out(Imu()), Out(joints()), Out(Odometry())]
            self.pubs = [self.create_publisher(Clock, 'clock', CLOCK_QOS),
                         self.create_publisher(Imu, 'imu', SENSOR_QOS),
                         self.create_publisher(JointState, 'joint_states', SENSOR_QOS),
                         self.create_publisher(Odometry, 'ground_truth/odom', SENSOR_QOS)]
            self.create_subscription(JointState, 'wheel_cmd', self.on_cmd, COMMAND_QOS,
                                     raw=raw)
            self.create_timer(0.05, self.offer)        # until the chain answers

        def publish(self):
            sec, nsec = divmod(self.t_ns, 1_000_000_000)
            for pub, out in zip(self.pubs, self.outs):
                pub.publish(out.stamped(sec, nsec))

        def offer(self):
            if self.steps == 0:
                self.publish()

        def on_cmd(self, msg):
            sec, nsec = stamp(msg)
            if sec * 1_000_000_000 + nsec == self.t_ns:
                self.t_ns += period_ns
                self.steps += 1
                self.publish()

    class Estimator(Node):
        def __init__(self):
            super().__init__('bare_estimator', context=context, parameter_overrides=sim_time)
            self.odom = Out(Odometry())
            self.pending = {}
            self.pub = self.create_publisher(Odometry, 'odom', COMMAND_QOS)
            self.create_subscription(Imu, 'imu', self.on_msg, SENSOR_QOS, raw=raw)
            self.create_subscription(JointState, 'joint_states', self.on_msg, SENSOR_QOS,
                                     raw=raw)

        def on_msg(self, msg):
            key = stamp(msg)
            if self.pending.pop(key, None) is None:
                self.pending = {key: msg}
                return
            self.pub.publish(self.odom.stamped(*key))

    class Steering(Node):
        def __init__(self):
            super().__init__('bare_steering', context=context, parameter_overrides=sim_time)
            self.cmd = Out(joints(1))
            self.pub = self.create_publisher(JointState, 'steering_cmd', COMMAND_QOS)
            self.create_subscription(Odometry, 'odom', self.on_odom, COMMAND_QOS, raw=raw)

        def on_odom(self, msg):
            self.pub.publish(self.cmd.stamped(*stamp(msg)))

    class Balance(Node):
        def __init__(self):
            super().__init__('bare_balance', context=context, parameter_overrides=sim_time)
            self.cmd = Out(joints(1))
            self.pub = self.create_publisher(JointState, 'wheel_cmd', COMMAND_QOS)
            self.create_subscription(Odometry, 'odom', self.on_odom, COMMAND_QOS, raw=raw)
            self.create_subscription(JointState, 'steering_cmd', self.on_steering,
                                     COMMAND_QOS, raw=raw)

        def on_odom(self, msg):
            self.pub.publish(self.cmd.stamped(*stamp(msg)))

        def on_steering(self, msg):
            pass                         # ours holds the latest steering effort

    return Plant(), Estimator(), Steering(), Balance()


def run_bare_loop(sim_seconds: float, period: float = 0.005, executor: str = 'events',
                  wall_timeout: float = 120.0, raw: bool = False) -> dict:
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
        nodes = _nodes(ros.context, period_ns, raw)
        ros.add(*nodes)
        plant = nodes[0]
        ros.spin_until(lambda: plant.steps > 0, wall_timeout=wall_timeout)
        start, t0 = time.monotonic(), plant.t_ns
        end_ns = t0 + int(round(sim_seconds * 1e9))
        ros.spin_until(lambda: plant.t_ns >= end_ns, wall_timeout=wall_timeout)
        wall = time.monotonic() - start
        sim = (plant.t_ns - t0) * 1e-9
    return {'rtf': sim / wall, 'periods': int(round(sim / period)), 'wall': wall}
