"""balance_controller: balance LQR, speed tracking, mixing with steering, arming/safety."""
from __future__ import annotations

import dataclasses
import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from mip_control.control.laws import BalanceLaw, SafetyMonitor, SafetyState, mix
from mip_control.control.design import DesignError, design_balance
from mip_control.parameters.spec import ParameterError
from mip_control.ros.common import (COMMAND_QOS, WHEEL_JOINTS, CmdVelInput, StampGate, ThrottledWarning,
                         declare, declare_model, diagnostic_array, odom_state, run_node,
                         stamp_to_ns)

_GAIN_PARAMS = ('balance.Q', 'balance.R', 'balance.gain_mode', 'balance.K')
_SAFETY = ('tip_over_angle', 'arm_max_angle', 'auto_arm', 'arm_hold_angle', 'arm_hold_time',
           'saturation_timeout', 'soft_start_time')


class BalanceController(Node):
    """Balance controller node (SPEC.md: odom, cmd_vel, steering_cmd -> wheel_cmd)."""

    def __init__(self, **kwargs):
        super().__init__('balance_controller', **kwargs)
        self.model = declare_model(self)
        rate = declare(self, 'sensor_rate', 200.0, 'control rate (Hz) = sensor rate', 1.0, 1e4,
                       read_only=True)
        self.dt = 1.0 / rate
        declare(self, 'balance.Q', [10.0, 20.0, 10.0, 1.0],
                'LQR state weights on [x error, speed error, pitch, pitch rate]')
        declare(self, 'balance.R', 1.0, 'LQR weight on u_theta = u_L + u_R', 0.0, None)
        declare(self, 'balance.gain_mode', 'lqr', "'lqr' (design from Q, R) or 'manual' "
                '(use balance.K as given; must stabilise the model)')
        declare(self, 'balance.K', [0.0, 0.0, 0.0, 0.0],
                "manual gains, u_theta = -K [x_err, v_err, phi_err, phi_dot], gain_mode 'manual'")
        declare(self, 'max_position_error', 0.1, 'clamp of the position error (m)', 0.0, None)
        self.stale_timeout = declare(self, 'stale_timeout', 0.1, 'odom older than this (s) '
                                     'is stale: disarm', 0.0, None, read_only=True)
        defaults = SafetyMonitor()
        safety = {name: declare(self, name, getattr(defaults, name), f'safety: {name}',
                                *((None, None) if name == 'auto_arm' else (0.0, None)))
                  for name in _SAFETY}
        self.safety = SafetyMonitor(**safety)
        try:
            design = self._design(self._gain_values({}))
        except DesignError as exc:               # a bad gain in the params file
            raise ParameterError(str(exc)) from None
        self.law = BalanceLaw(design, self.get_parameter('max_position_error').value)

        self.pub = self.create_publisher(JointState, 'wheel_cmd', COMMAND_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', 10)
        self.create_subscription(Odometry, 'odom', self._on_odom, COMMAND_QOS)
        self.create_subscription(JointState, 'steering_cmd', self._on_steering, COMMAND_QOS)
        self.create_service(SetBool, '~/arm', self._on_arm)
        self.warn = ThrottledWarning(self)
        self.cmd = CmdVelInput(self, 'linear.x', ('max_speed', 1.0, 'm/s'),
                               ('max_accel', 1.0, 'm/s^2'), self.warn)
        self.speed = self.cmd.filter
        # after every declaration: the callbacks use what they declare
        self.add_on_set_parameters_callback(self._check_params)
        self.add_post_set_parameters_callback(self._apply_params)

        self._pending: Odometry | None = None     # odom waiting for its steering_cmd
        self._steering: dict[int, float] = {}     # stamp ns -> u_delta
        self.gate = StampGate(self.pub, self.dt)
        self._last_odom_time = None
        self._phi: float | None = None
        self._last_cmd = (0.0, 0.0)
        self._saturated = False
        self._n = 0
        self.create_timer(1.0, self._publish_diagnostics)
        self.create_timer(max(self.stale_timeout, self.dt), self._check_stale)

    # -- design ------------------------------------------------------------------------
    def _gain_values(self, changes):
        return {n: changes.get(n, self.get_parameter(n).value) for n in _GAIN_PARAMS}

    def _design(self, g):
        if g['balance.gain_mode'] == 'lqr':
            return design_balance(self.model, g['balance.Q'], g['balance.R'], self.dt)
        if g['balance.gain_mode'] != 'manual':
            raise DesignError(f"balance.gain_mode must be 'lqr' or 'manual', got "
                              f"{g['balance.gain_mode']!r}")
        K = np.asarray(g['balance.K'], float)
        if K.shape != (4,) or not np.all(np.isfinite(K)):
            raise DesignError('balance.K must be 4 finite numbers')
        base = design_balance(self.model, [1.0, 1.0, 1.0, 1.0], 1.0, self.dt)
        poles = np.linalg.eigvals(base.Ad - base.Bd @ K[None, :])
        rho = float(np.max(np.abs(poles)))
        if not rho < 1.0:
            raise DesignError(f'balance.K does not stabilise the model (closed-loop spectral '
                              f'radius {rho:.4f} >= 1)')
        return dataclasses.replace(base, K=K, closed_loop_poles=poles, spectral_radius=rho)

    def _check_params(self, params):
        changes = {p.name: p.value for p in params if p.name in _GAIN_PARAMS}
        if changes:
            try:
                self._next_design = self._design(self._gain_values(changes))
            except DesignError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_params(self, params):
        self.cmd.apply(params)
        names = {p.name for p in params}
        if names & set(_GAIN_PARAMS):
            self.law.design = self._next_design
            self.get_logger().info(f'balance gains now K = {np.round(self.law.design.K, 4)}')
        for p in params:
            if p.name in _SAFETY:
                setattr(self.safety, p.name, p.value)
            elif p.name == 'max_position_error':
                self.law.max_position_error = p.value

    # -- inputs ------------------------------------------------------------------------
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_arm(self, request, response):
        response.success, response.message = self.safety.request_arm(
            request.data, self._phi, self.cmd.now())
        if response.success and request.data:
            self.law.reset()
        return response

    def _on_steering(self, msg: JointState):
        try:
            eff = dict(zip(msg.name, msg.effort))
            u_delta = eff['right_wheel_joint'] - eff['left_wheel_joint']
        except KeyError:
            self.warn('steering_cmd without both wheel joints: ignored')
            return
        if not np.isfinite(u_delta):
            self.warn('steering_cmd effort not finite: ignored')
            return
        stamp = stamp_to_ns(msg.header.stamp)
        self._steering[stamp] = u_delta
        if len(self._steering) > 50:
            for k in sorted(self._steering)[:-20]:
                del self._steering[k]
        if self._pending is not None and stamp_to_ns(self._pending.header.stamp) == stamp:
            odom, self._pending = self._pending, None
            self._control(odom, u_delta)

    def _on_odom(self, msg: Odometry):
        stamp = stamp_to_ns(msg.header.stamp)
        if stamp in self._steering:
            self._control(msg, self._steering[stamp])
        elif self.count_publishers('steering_cmd') == 0:
            self._control(msg, 0.0)
        else:
            pending = self._pending
            if pending is not None and stamp_to_ns(pending.header.stamp) != stamp:
                self._control(pending, self._latest_steering())   # its steering never came
            self._pending = msg

    def _latest_steering(self) -> float:
        return self._steering[max(self._steering)] if self._steering else 0.0

    # -- the control step --------------------------------------------------------------
    def _control(self, odom: Odometry, u_delta: float):
        stamp = stamp_to_ns(odom.header.stamp)
        dt = self.gate.accept(stamp)
        if dt is None:
            return
        v, phi, phi_dot, _, _ = odom_state(odom)
        now = stamp * 1e-9
        self.cmd.time = now
        if not all(np.isfinite([v, phi, phi_dot])):
            self.warn('odom not finite: answered with zero effort')
            self._publish_command(odom, (0.0, 0.0))
            return
        self._phi = phi
        self._last_odom_time = self._now()
        before = self.safety.state
        state = self.safety.update(phi, now, stale=False)
        v_ref = self.cmd.step(now, dt)
        if state is SafetyState.ARMED:
            if before is not SafetyState.ARMED:
                self.law.reset()
            limit = self.model.input_limit * self.safety.limit_scale(now, phi)
            u_theta = self.law.command(v, phi, phi_dot, v_ref, dt)
            m = mix(u_theta, u_delta, limit)
            full = mix(u_theta, u_delta, self.model.input_limit)
            self.safety.report_saturation(full.balance_saturated, now)
            self._saturated = full.balance_saturated
            cmd = (m.left, m.right) if self.safety.state is SafetyState.ARMED else (0.0, 0.0)
        else:
            self.speed.reset()
            cmd = (0.0, 0.0)
            self._saturated = False
        self._publish_command(odom, cmd)

    def _publish_command(self, odom: Odometry, cmd):
        self._last_cmd = cmd
        out = JointState(name=list(WHEEL_JOINTS), effort=[float(cmd[0]), float(cmd[1])])
        out.header.stamp = odom.header.stamp
        out.header.frame_id = 'base_link'
        self.gate.sent(out)
        self._n += 1

    def _check_stale(self):
        if (self.safety.state is SafetyState.ARMED and self._last_odom_time is not None
                and self._now() - self._last_odom_time > self.stale_timeout):
            self.safety.update(self._phi or 0.0, self._now(), stale=True)

    def _publish_diagnostics(self):
        st = self.safety.state
        level = {SafetyState.ARMED: DiagnosticStatus.OK, SafetyState.DISARMED:
                 DiagnosticStatus.WARN, SafetyState.TIPPED: DiagnosticStatus.ERROR}[st]
        self.diag_pub.publish(diagnostic_array(self, level, f'{st.value}: {self.safety.reason}', {
            'state': st.value, 'reason': self.safety.reason,
            'u_left': f'{self._last_cmd[0]:.3f}', 'u_right': f'{self._last_cmd[1]:.3f}',
            'unit': self.model.input_unit, 'saturated': self._saturated,
            'cmd_vel_timed_out': self.speed.timed_out, 'commands': self._n,
            'K': np.round(self.law.design.K, 4).tolist()}))


def main(args=None):
    """Entry point of ``ros2 run mip_balance balance_controller``."""
    sys.exit(run_node(BalanceController, args))


if __name__ == '__main__':
    main()
