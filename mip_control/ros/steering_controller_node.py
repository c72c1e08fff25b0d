"""steering_controller: yaw-rate tracking of cmd_vel.angular.z with integral action."""
from __future__ import annotations

import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState

from mip_control.control.laws import SteeringLaw
from mip_control.control.design import DesignError, design_steering
from mip_control.parameters.spec import ParameterError
from mip_control.ros.common import (COMMAND_QOS, WHEEL_JOINTS, CmdVelInput, StampGate, ThrottledWarning,
                         declare, declare_model, diagnostic_array, odom_state, run_node,
                         stamp_to_ns)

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
        try:
            design = self._design({})
        except DesignError as exc:               # a bad gain in the params file
            raise ParameterError(str(exc)) from None
        self.law = SteeringLaw(design, limit)
        self.pub = self.create_publisher(JointState, 'steering_cmd', COMMAND_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', 10)
        self.create_subscription(Odometry, 'odom', self._on_odom, COMMAND_QOS)
        self.warn = ThrottledWarning(self)
        self.cmd = CmdVelInput(self, 'angular.z', ('max_yaw_rate', 1.5, 'rad/s'),
                               ('max_yaw_accel', 3.0, 'rad/s^2'), self.warn)
        self.rate_ref = self.cmd.filter
        # after every declaration: the callbacks use what they declare
        self.add_on_set_parameters_callback(self._check_params)
        self.add_post_set_parameters_callback(self._apply_params)
        self.gate = StampGate(self.pub, self.dt)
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
        self.cmd.apply(params)
        for p in params:
            if p.name in _GAIN_PARAMS:
                self.law.design = self._next_design
            elif p.name == 'integral_limit':
                self.law.integral_limit = p.value

    def _on_odom(self, msg: Odometry):
        stamp = stamp_to_ns(msg.header.stamp)
        dt = self.gate.accept(stamp)
        if dt is None:
            return
        _, phi, _, _, yaw_rate = odom_state(msg)
        self.cmd.time = stamp * 1e-9
        if np.isfinite(yaw_rate):
            r_ref = self.cmd.step(stamp * 1e-9, dt)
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
