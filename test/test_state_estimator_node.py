"""The state_estimator node on a private rclpy context: pairing, dropping, staleness."""
from __future__ import annotations

import math
import os
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState

from mip_control.conventions import WHEEL_JOINTS, odom_state
from mip_control.conventions import stamp_ns as stamp_to_ns
from mip_control.parameters.spec import ParameterError
from mip_control.ros.qos import COMMAND_QOS, SENSOR_QOS
from mip_control.ros.state_estimator_node import StateEstimatorNode as StateEstimator

G = 9.81
CONFIG = Path(__file__).resolve().parents[1] / 'config'
PERIOD_NS = 5_000_000


class Harness:
    """The node under test plus a tester node in a private namespace."""

    def __init__(self, context, overrides=(), config='mip.yaml'):
        from rclpy.node import Node
        ns = f'/se_test_{os.getpid()}_{id(self)}'   # private topics whatever the domain
        # on sim time: the tester's /clock is the node's clock (set before each sample)
        overrides = [Parameter('use_sim_time', value=True)] + list(overrides)
        self.node = StateEstimator(context=context, parameter_overrides=overrides,
                                   cli_args=['--ros-args', '--params-file',
                                             str(CONFIG / config), '-r', f'__ns:={ns}'])
        self.tester = Node('tester', namespace=ns, context=context)
        self.imu_pub = self.tester.create_publisher(Imu, 'imu', SENSOR_QOS)
        self.js_pub = self.tester.create_publisher(JointState, 'joint_states', SENSOR_QOS)
        self.clock_pub = self.tester.create_publisher(Clock, '/clock', 10)
        self.odom: list[Odometry] = []
        self.diag: list[DiagnosticStatus] = []
        self.tester.create_subscription(Odometry, 'odom', self.odom.append, COMMAND_QOS)
        self.tester.create_subscription(
            DiagnosticArray, 'diagnostics',
            lambda m: self.diag.extend(s for s in m.status if s.name.endswith('state_estimator')),
            10)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.tester)
        assert self.spin_until(lambda: self.imu_pub.get_subscription_count() > 0
                               and self.js_pub.get_subscription_count() > 0
                               and self.tester.count_publishers(f'{ns}/odom') > 0)
        # one spin round so the tester's odom subscription is matched too
        self.spin_until(lambda: False, max_iter=5)

    def spin_until(self, condition, max_iter=200, step=0.02) -> bool:
        for _ in range(max_iter):
            if condition():
                return True
            self.executor.spin_once(timeout_sec=step)
        return condition()

    def imu(self, stamp_ns, gyro=(0.0, 0.0, 0.0), accel=(0.0, 0.0, G)):
        msg = Imu()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.header.frame_id = 'base_link'
        msg.orientation_covariance[0] = -1.0
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = gyro
        a = msg.linear_acceleration
        a.x, a.y, a.z = accel
        self.imu_pub.publish(msg)

    def joints(self, stamp_ns, position=(0.0, 0.0), names=WHEEL_JOINTS):
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.name = list(names)
        msg.position = [float(p) for p in position]
        msg.velocity = [0.0] * len(position)
        self.js_pub.publish(msg)

    def clock(self, stamp_ns, wait=False):
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(stamp_ns, 1_000_000_000)
        self.clock_pub.publish(msg)
        if wait:
            assert self.spin_until(lambda: self.node.get_clock().now().nanoseconds == stamp_ns)

    def pair(self, stamp_ns, clock=True, **kw):
        if clock:
            self.clock(stamp_ns, wait=True)
        n = len(self.odom)
        self.imu(stamp_ns, **{k: v for k, v in kw.items() if k in ('gyro', 'accel')})
        self.joints(stamp_ns, **{k: v for k, v in kw.items() if k == 'position'})
        assert self.spin_until(lambda: len(self.odom) > n), f'no odom for {stamp_ns}'
        return self.odom[-1]

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.tester.destroy_node()


@pytest.fixture
def harness(ros_context):
    h = Harness(ros_context)
    yield h
    h.close()


def test_one_odom_per_pair_with_its_stamp(harness):
    phi, delta = 0.1, 0.05
    r, D = harness.node.config.wheel_radius, harness.node.config.track
    accel = (-G * math.sin(phi), 0.0, G * math.cos(phi))      # pitched forward, at rest
    # encoder yaw r (theta_R - theta_L) / D = delta (document 003 eq. 2, REP-103 sign)
    wheels = (-0.5 * D * delta / r - phi, 0.5 * D * delta / r - phi)
    stamps = [1_000_000_000 + k * PERIOD_NS for k in range(20)]
    for t in stamps:
        harness.pair(t, accel=accel, position=wheels)
    harness.spin_until(lambda: False, max_iter=5)
    assert [stamp_to_ns(m.header.stamp) for m in harness.odom] == stamps
    last = harness.odom[-1]
    assert (last.header.frame_id, last.child_frame_id) == ('odom', 'base_link')
    v, phi_e, phi_dot, delta_e, delta_dot = odom_state(last)
    assert phi_e == pytest.approx(phi, abs=1e-3)
    assert delta_e == pytest.approx(delta, abs=1e-3)
    assert abs(v) < 1e-3 and abs(phi_dot) < 1e-6 and abs(delta_dot) < 1e-6
    pose_cov = list(last.pose.covariance)
    assert pose_cov[4 * 7] > 0 and pose_cov[5 * 7] > 0      # pitch and yaw variances
    assert list(last.twist.covariance)[0] > 0
    assert harness.node.updates == 20


def test_unpaired_and_bad_messages_produce_nothing(harness):
    t0 = 2_000_000_000
    harness.clock(t0, wait=True)
    harness.imu(t0)
    harness.joints(t0 + PERIOD_NS)                     # different stamps: no pair
    harness.imu(t0 + 2 * PERIOD_NS, gyro=(0.0, math.nan, 0.0))   # NaN: dropped
    harness.joints(t0 + 2 * PERIOD_NS)
    harness.joints(t0 + 3 * PERIOD_NS, names=['left_wheel_joint', 'caster'])  # unknown
    harness.imu(t0 + 3 * PERIOD_NS)
    harness.joints(t0 + 4 * PERIOD_NS, position=(0.0,), names=WHEEL_JOINTS)   # wrong length
    harness.imu(t0 + 4 * PERIOD_NS)
    assert not harness.spin_until(lambda: harness.odom, max_iter=15)
    assert harness.node.warn.count == 3
    # the stored joint_states of t0 + 2T still pairs with a good imu of the same stamp
    harness.imu(t0 + 2 * PERIOD_NS)
    assert harness.spin_until(lambda: harness.odom)
    assert stamp_to_ns(harness.odom[0].header.stamp) == t0 + 2 * PERIOD_NS


def test_stale_on_diagnostics_and_paused_sim_time_is_not_stale(ros_context):
    h = Harness(ros_context, [Parameter('stale_timeout', value=0.05)])
    try:
        t = 5_000_000_000
        h.pair(t)
        assert h.spin_until(lambda: h.diag and h.diag[-1].level == DiagnosticStatus.OK)
        # the simulation pauses (no /clock) for much longer than stale_timeout of wall time
        # (12 rounds of up to 20 ms: 0.24 s, about five stale_timeout)
        h.spin_until(lambda: False, max_iter=12)
        assert h.diag[-1].level == DiagnosticStatus.OK
        h.clock(t + 200_000_000)                  # 0.2 s of sim time without a pair
        assert h.spin_until(lambda: h.diag[-1].level == DiagnosticStatus.STALE)
        assert 'stale' in h.diag[-1].message
        h.pair(t + 200_000_000 + PERIOD_NS)      # inputs again: recovered
        assert h.spin_until(lambda: h.diag[-1].level == DiagnosticStatus.OK)
    finally:
        h.close()


def test_bad_parameter_stops_the_node(ros_context):
    with pytest.raises(ParameterError, match='buffer_size'):
        StateEstimator(context=ros_context, parameter_overrides=[
            Parameter('buffer_size', value=0)],
            cli_args=['--ros-args', '--params-file', str(CONFIG / 'mip.yaml')])
    with pytest.raises(ParameterError, match='imu_height'):
        StateEstimator(context=ros_context, parameter_overrides=[
            Parameter('sensors.imu_height', value=-0.1)],
            cli_args=['--ros-args', '--params-file', str(CONFIG / 'twsbt.yaml')])
