"""steering_controller: odom + cmd_vel.angular.z -> steering_cmd (yaw-rate tracking).

A shell around :class:`mip_control.control.steering.SteeringController`: parameters from
the steering_controller table, one step per new odom stamp, ``steering_cmd`` stamped with
that odom's stamp.
"""
from __future__ import annotations

import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import JointState

from mip_control.control.pairing import StampPairer
from mip_control.control.steering import SteeringController, steering_config, wheel_split
from mip_control.conventions import WHEEL_JOINTS
from mip_control.models.registry import make_model
from mip_control.parameters.tables import STEERING_CONTROLLER
from mip_control.ros.cdr import JointStateWriter, read_odometry
from mip_control.ros.cmd_vel import CmdVelInbox
from mip_control.ros.diagnostics import ThrottledWarning, decoded, diagnostic_array, pair_checked
from mip_control.ros.lifecycle import node_usage, run_node
from mip_control.ros.parameters import ParameterTable
from mip_control.ros.qos import COMMAND_QOS, DIAGNOSTICS_DEPTH
from mip_control.ros.sim_clock import clock_values, guard_sim_clock

__all__ = ['SteeringControllerNode', 'main']

JUMP_BACK_NS = 500_000_000      # a stamp this far behind the last: the time base restarted


class SteeringControllerNode(Node):
    """Steering controller node (odom, cmd_vel -> steering_cmd)."""

    def __init__(self, **kwargs):
        super().__init__('steering_controller', **kwargs)
        self.params = ParameterTable(self, STEERING_CONTROLLER, self._build, self._apply)
        values = self.params.values
        self.model = make_model(values)
        self.ctrl = SteeringController(self.model, values)
        self.warn = ThrottledWarning(self)
        # /clock an hour ahead (or behind) is dropped, not believed (mip_control.ros.sim_clock)
        self.clock_guard = guard_sim_clock(self, int(values['stamp_tolerance'] * 1e9),
                                           self.warn)
        self.pub = self.create_publisher(JointState, 'steering_cmd', COMMAND_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', DIAGNOSTICS_DEPTH)
        self.create_subscription(Odometry, 'odom', self._on_odom, COMMAND_QOS, raw=True)
        # taken by the control step, never dispatched: a flood cannot delay odom
        self.cmd_vel = CmdVelInbox(self, 'angular.z', values['cmd_vel_stamped'],
                                   self.ctrl.set_rate_target, lambda: self.ctrl.rate.timeout,
                                   int(values['stamp_tolerance'] * 1e9), self.warn)
        self.pairer = StampPairer(('odom',), jump_back_ns=JUMP_BACK_NS,
                                  tolerance_ns=int(values['stamp_tolerance'] * 1e9))
        self._cmd = JointStateWriter(WHEEL_JOINTS, ('effort',), 'base_link')
        self._last_msg: bytes | None = None
        self.create_timer(1.0, self._publish_diagnostics)

    def _build(self, snapshot):
        model = getattr(self, 'model', None) or make_model(snapshot)
        return steering_config(model, snapshot)

    def _apply(self, config):
        self.ctrl.apply(config)

    def _on_odom(self, raw: bytes):
        msg = decoded(read_odometry, raw, self.warn, 'odom')
        if msg is None:
            return
        stamp = msg.stamp_ns
        result = pair_checked(self, self.pairer, self.warn, 'odom', stamp, msg)
        if result is None:
            return
        if result.restarted:
            self.ctrl.restart()
            self.get_logger().warning('sim time jumped back (plant restarted): integrator '
                                      'and reference start over')
        if result.kind == 'repeat' and self._last_msg is not None:
            self.pub.publish(self._last_msg)
            return
        if result.kind != 'paired':
            return
        self.cmd_vel.take(self.ctrl.now(stamp * 1e-9), self.get_clock().now().nanoseconds)
        dt = self.ctrl.dt if result.previous is None else (stamp - result.previous) * 1e-9
        u, valid = self.ctrl.step(stamp * 1e-9, dt, msg.delta_dot, msg.pitch_var)
        if not valid:
            self.warn('odom yaw rate not finite: answered with zero effort')
        self._last_msg = self._cmd.write(stamp, effort=wheel_split(u))
        self.pub.publish(self._last_msg)

    def _publish_diagnostics(self):
        yaw_rate, ref, u = self.ctrl.last
        self.diag_pub.publish(diagnostic_array(self, DiagnosticStatus.OK, 'tracking yaw rate', {
            'yaw_rate': f'{yaw_rate:.4f}', 'reference': f'{ref:.4f}', 'u_delta': f'{u:.4f}',
            'integral': f'{self.ctrl.law.integral:.4f}',
            'cmd_vel_timed_out': self.ctrl.rate.timed_out, 'dropped': self.warn.count,
            **self.cmd_vel.diagnostics(),
            **clock_values(self.clock_guard),
            'K': np.round(self.ctrl.law.design.K, 4).tolist()}))

    def destroy_node(self):
        self.cmd_vel.close()
        return super().destroy_node()


USAGE = node_usage(
    'steering_controller', 'steering_controller (mip_balance): yaw-rate tracking -- odom '
    'and cmd_vel.angular.z ->\nsteering_cmd, stamped with the odom it answers.',
    subscribes=['odom (nav_msgs/Odometry)',
                'cmd_vel (geometry_msgs/Twist, or TwistStamped with cmd_vel_stamped)'],
    publishes=['steering_cmd (sensor_msgs/JointState)',
               'diagnostics (diagnostic_msgs/DiagnosticArray)'])


def main(args=None):
    """Entry point of ``ros2 run mip_balance steering_controller``."""
    sys.exit(run_node(SteeringControllerNode, args, usage=USAGE))


if __name__ == '__main__':
    main()
