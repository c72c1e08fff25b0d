"""What the nodes take from outside, and what they refuse: stamped commands, parameters
that cannot change, a second commander on wheel_cmd, log lines per cause.

The four nodes in one process, lockstep on sim time (the ``loop`` fixture of conftest):
every number below is the same on every run.
"""
from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState

from mip_control.parameters.tables import NODE_NAMES
from mip_control.ros.diagnostics import ThrottledWarning
from mip_control.ros.qos import COMMAND_QOS

pytestmark = pytest.mark.slow


class StampedTeleop:
    """The four nodes with ``cmd_vel_stamped: true`` and a teleop publishing TwistStamped
    (no Director: its Twist publisher could not share cmd_vel with TwistStamped in one
    DDS participant), lockstep, stepped on the ground truth."""

    def __init__(self, ctx, config):
        from nav_msgs.msg import Odometry
        from rclpy.node import Node
        from std_srvs.srv import SetBool

        from mip_control.ros.graph import build_nodes
        from mip_control.ros.lifecycle import RosSession
        from mip_control.ros.qos import SENSOR_QOS
        stamped = {'cmd_vel_stamped': True}
        self.ros = RosSession(context=ctx, signals=False).__enter__()
        self.nodes = build_nodes(config, context=ctx, lockstep=True, node_extra={
            'balance_controller': stamped, 'steering_controller': stamped})
        self.plant, _, self.steering, self.balance = self.nodes
        self.node = Node('stamped_teleop', context=ctx)
        self.pub = self.node.create_publisher(TwistStamped, 'cmd_vel', COMMAND_QOS)
        self.arm = self.node.create_client(SetBool, 'balance_controller/arm')
        self.truth = []                                   # (t, v)
        self.node.create_subscription(Odometry, 'ground_truth/odom', lambda m: self.truth.append(
            (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.twist.twist.linear.x)),
            SENSOR_QOS)
        self.ros.add(*self.nodes, self.node)
        self.ros.spin_until(lambda: self.pub.get_subscription_count() >= 2
                            and self.arm.service_is_ready(), wall_timeout=20)
        self.plant.set_parameters([Parameter('paused', value=False)])

    @property
    def t(self) -> float:
        return self.truth[-1][0] if self.truth else 0.0

    def until(self, t_end, speed=None, offset=None):
        """Run to ``t_end`` s of sim time; with ``speed``, publish it at 20 Hz of sim time
        stamped ``now + offset`` (``offset`` None: a zero stamp)."""
        while self.t < t_end:
            if speed is not None:
                msg = TwistStamped()
                stamp = 0 if offset is None else int(round((self.t + offset) * 1e9))
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
                msg.twist.linear.x = speed
                self.pub.publish(msg)
            t = self.t
            self.ros.spin_until(lambda: self.t >= t + 0.05, wall_timeout=30)

    def speed(self, t0, t1):
        t, v = np.array(self.truth).T
        sel = (t >= t0) & (t < t1)
        assert sel.sum() > 50
        return v[sel]

    def close(self):
        self.ros.__exit__(None, None, None)


def test_stamped_commands_too_old_or_from_the_future_are_dropped_and_counted(ros_context,
                                                                            repo_root):
    """cmd_vel_stamped: a TwistStamped older than cmd_vel_timeout (0.5 s) or stamped an
    hour ahead is dropped (counted on diagnostics); a zero stamp is the arrival time, a
    fresh stamp is obeyed."""
    from std_srvs.srv import SetBool
    lp = StampedTeleop(ros_context, repo_root / 'config' / 'mip.yaml')
    try:
        lp.until(1.0)
        fut = lp.arm.call_async(SetBool.Request(data=True))
        lp.ros.spin_until(fut.done, wall_timeout=20)
        assert fut.result().success, fut.result().message
        lp.until(1.5)
        lp.until(3.5, 0.3, -1.0)                 # 1 s old: past cmd_vel_timeout
        lp.until(5.5, 0.3, 3600.0)               # an hour ahead
        lp.until(8.5, 0.3, None)                 # zero stamp: arrival time
        lp.until(11.5, -0.2, 0.0)                # fresh
        assert np.abs(lp.speed(1.5, 5.5)).max() < 0.02     # neither old nor future moved it
        assert lp.speed(8.0, 8.5).mean() == pytest.approx(0.3, abs=0.02)    # zero: obeyed
        assert lp.speed(11.0, 11.5).mean() == pytest.approx(-0.2, abs=0.02)  # fresh: obeyed
        counts, steer = lp.balance.cmd_vel.counts, lp.steering.cmd_vel.counts
        print(f'\nstamped cmd_vel: balance {counts}, steering {steer}')
        for c in (counts, steer):
            assert c['stale_stamp'] >= 35 and c['future_stamp'] >= 35   # 40 sent of each
            assert c['used'] >= 110 and c['not_finite'] == c['malformed'] == 0
        assert lp.balance.warn.count >= counts['stale_stamp'] + counts['future_stamp']
    finally:
        lp.close()


def _set(lp, node, params):
    client = AsyncParameterClient(lp.director, node)
    assert client.wait_for_services(timeout_sec=10.0)
    fut = client.set_parameters(params)
    lp.executor.spin_until_future_complete(fut, timeout_sec=10.0)
    return fut.result().results


def test_use_sim_time_is_fixed_and_an_undeclared_parameter_is_named(loop):
    lp = loop('mip.yaml', [{'arm': True}, {'duration': 30.0}])
    lp.run(1.0)
    for node in lp.nodes:
        name = node.get_name()
        now = node.get_parameter('use_sim_time').value
        (res,) = _set(lp, name, [Parameter('use_sim_time', value=not now)])
        why = 'the time source' if name == 'plant_sim' else 'use_sim_time is fixed'
        assert not res.successful and why in res.reason, (name, res.reason)
        assert node.get_parameter('use_sim_time').value == now
    for node in lp.nodes:
        (res,) = _set(lp, node.get_name(), [Parameter('no_such_parameter', value=1.0)])
        assert not res.successful and "'no_such_parameter'" in res.reason, res.reason
    assert [n.get_name() for n in lp.nodes] == list(NODE_NAMES)
    # the loop went on as if nothing had been asked: armed, balanced, no time restart
    truth, *_ = lp.run(2.5)
    assert lp.balance.ctrl.safety.armed and lp.balance.pairer.restarts == 0
    assert np.abs(truth['phi'][truth['t'] > 2.0]).max() < 0.01


def test_a_second_wheel_cmd_publisher_is_named_on_the_plants_diagnostics(loop):
    lp = loop('mip.yaml', [{'arm': True}, {'duration': 30.0}])
    seen = []
    lp.director.create_subscription(DiagnosticArray, 'diagnostics', seen.append, 10)
    lp.run(1.2)
    plant = lp.director.plant_status
    assert plant['wheel_cmd_publishers'] == '1'
    from rclpy.node import Node
    rogue = Node('rogue_teleop', context=lp.plant.context)
    rogue.create_publisher(JointState, 'wheel_cmd', COMMAND_QOS)
    lp.ros.add(rogue)
    lp.run(3.5)
    plant = lp.director.plant_status
    messages = [s.message for m in seen for s in m.status if s.name == 'mip_balance/plant_sim']
    print(f'\nplant_sim with a rogue publisher: {messages[-1]!r}')
    assert plant['wheel_cmd_publishers'] == '2'
    assert '2 publishers on wheel_cmd: /balance_controller, /rogue_teleop' in messages[-1]


class _Logger:
    def __init__(self):
        self.lines = []

    def warning(self, text):
        self.lines.append(('warn', text))

    def info(self, text):
        self.lines.append(('info', text))


class _Node:
    def __init__(self):
        self.logger = _Logger()

    def get_logger(self):
        return self.logger


def test_warnings_are_throttled_per_cause_with_the_count_held_back(monkeypatch):
    import mip_control.ros.diagnostics as diagnostics
    clock = [100.0]
    monkeypatch.setattr(diagnostics.time, 'monotonic', lambda: clock[0])
    node = _Node()
    warn = ThrottledWarning(node, period=5.0)
    for k in range(13):                         # 13 transitions in 0.26 s: one line
        warn.log(f'no imu/joint_states pair for {3600 + k:.3f} s: estimate stale', 'stale')
        warn('imu: stamp 1.0 s is past against the clock: dropped')
        clock[0] += 0.02
    assert [w for w, t in node.logger.lines] == ['warn', 'warn']
    assert 'estimate stale' in node.logger.lines[0][1]
    assert 'dropped 1 so far' in node.logger.lines[1][1] and warn.count == 13
    clock[0] += 5.0                             # the next period: one line with the count
    warn.log('no imu/joint_states pair for 0.200 s: estimate stale', 'stale')
    assert node.logger.lines[-1][1].endswith('[12 more like it in the last 5 s]')
    warn.log('imu/joint_states pairs again: estimate recovered', 'recovered', info=True)
    assert node.logger.lines[-1] == ('info', 'imu/joint_states pairs again: estimate '
                                     'recovered')
