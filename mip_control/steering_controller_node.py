"""steering_controller: yaw-rate tracking of cmd_vel.angular.z with integral action."""
from __future__ import annotations

import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState

from .controller import CommandFilter, SteeringLaw
from .design import DesignError, design_steering
from .params import ParameterError
from .ros_common import (COMMAND_QOS, WHEEL_JOINTS, ThrottledWarning, declare, declare_model,
                         StampGate, diagnostic_array, odom_state, run_node,
                         stamp_to_ns,
                         subscribe_cmd_vel)

_GAIN_PARAMS = ('steering.Q', 'steering.R')


class SteeringController(Node):
    """Steering controller node (SPEC.md: odom, cmd_vel -> steering_cmd)."""

    def __init__(self, **kwargs):
        super().__init__('steering_controller', **kwargs)
        self.model = declare_model(self)
        rate = declare(self, 'sensor_rate', 200.0, 'control rate (Hz) = sensor rate', 1.0, 1e4,
                       read_only=True)
        self.dt = 1.0 / rate
        declare(self, 'steering.Q', [1.0, 1.0],
                'LQR weights on [yaw-rate error, integral of the yaw-rate error]')
        declare(self, 'steering.R', 0.1, 'LQR weight on u_delta = u_R - u_L', 0.0, None)
        limit = declare(self, 'integral_limit', 0.5, 'clamp of the yaw error integral (rad)',
                        0.0, None)
        max_rate = declare(self, 'max_yaw_rate', 1.5, 'cmd_vel.angular.z limit (rad/s)',
                           0.0, None)
        max_acc = declare(self, 'max_yaw_accel', 3.0, 'yaw-rate reference slope (rad/s^2)',
                          0.0, None)
        timeout = declare(self, 'cmd_vel_timeout', 0.5, 'cmd_vel older than this (s) ramps '
                          'to zero; 0 disables', 0.0, None)
        stamped = declare(self, 'cmd_vel_stamped', False, 'cmd_vel is TwistStamped',
                          read_only=True)
        try:
            design = self._design({})
        except DesignError as exc:               # a bad gain in the params file
            raise ParameterError(str(exc)) from None
        self.law = SteeringLaw(design, limit)
        self.rate_ref = CommandFilter(max_rate, max_acc, timeout)
        self.pub = self.create_publisher(JointState, 'steering_cmd', COMMAND_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', 10)
        self.create_subscription(Odometry, 'odom', self._on_odom, COMMAND_QOS)
        subscribe_cmd_vel(self, stamped, self._on_cmd_vel)
        self.add_on_set_parameters_callback(self._check_params)
        self.add_post_set_parameters_callback(self._apply_params)
        self.warn = ThrottledWarning(self)
        self.gate = StampGate(self.pub, self.dt)
        self._stamp_time: float | None = None
        self._last = (0.0, 0.0, 0.0)    # yaw rate, reference, command
        self.create_timer(1.0, self._publish_diagnostics)

    def _design(self, changes):
        g = {n: changes.get(n, self.get_parameter(n).value) for n in _GAIN_PARAMS}
        return design_steering(self.model, g['steering.Q'], g['steering.R'], self.dt)

    def _check_params(self, params):
        changes = {p.name: p.value for p in params if p.name in _GAIN_PARAMS}
        if changes:
            try:
                self._next_design = self._design(changes)
            except DesignError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_params(self, params):
        for p in params:
            if p.name in _GAIN_PARAMS:
                self.law.design = self._next_design
            elif p.name == 'integral_limit':
                self.law.integral_limit = p.value
            elif p.name == 'max_yaw_rate':
                self.rate_ref.max_value = p.value
            elif p.name == 'max_yaw_accel':
                self.rate_ref.max_rate = p.value
            elif p.name == 'cmd_vel_timeout':
                self.rate_ref.timeout = p.value

    def _on_cmd_vel(self, twist):
        # the time base of the ramp: the last odom stamp (node clock before any)
        now = (self.get_clock().now().nanoseconds * 1e-9 if self._stamp_time is None
               else self._stamp_time)
        if not self.rate_ref.set_target(twist.angular.z, now):
            self.warn(f'cmd_vel.angular.z = {twist.angular.z} is not finite: ignored')

    def _on_odom(self, msg: Odometry):
        stamp = stamp_to_ns(msg.header.stamp)
        dt = self.gate.accept(stamp)
        if dt is None:
            return
        _, phi, _, _, yaw_rate = odom_state(msg)
        self._stamp_time = stamp * 1e-9
        if np.isfinite(yaw_rate):
            r_ref = self.rate_ref.step(stamp * 1e-9, dt)
            u = self.law.command(yaw_rate, r_ref, dt)
        else:
            self.warn('odom yaw rate not finite: answered with zero effort')
            r_ref, u = 0.0, 0.0
        self._last = (yaw_rate, r_ref, u)
        out = JointState(name=list(WHEEL_JOINTS), effort=[-u / 2, u / 2])
        out.header.stamp = msg.header.stamp
        out.header.frame_id = 'base_link'
        self.gate.sent(out)

    def _publish_diagnostics(self):
        yaw_rate, ref, u = self._last
        self.diag_pub.publish(diagnostic_array(self, DiagnosticStatus.OK, 'tracking yaw rate', {
            'yaw_rate': f'{yaw_rate:.4f}', 'reference': f'{ref:.4f}', 'u_delta': f'{u:.4f}',
            'integral': f'{self.law.integral:.4f}', 'cmd_vel_timed_out': self.rate_ref.timed_out,
            'K': np.round(self.law.design.K, 4).tolist()}))


def main(args=None):
    """Entry point of ``ros2 run mip_balance steering_controller``."""
    sys.exit(run_node(SteeringController, args))


if __name__ == '__main__':
    main()
