"""balance_controller: odom + steering_cmd + cmd_vel -> wheel_cmd, arm service, diagnostics.

A shell around :class:`mip_control.control.balance.BalanceController`: parameters from the
balance_controller table, ``odom`` paired with ``steering_cmd`` by stamp
(:class:`~mip_control.control.pairing.StampPairer`), one controller step per pair,
``wheel_cmd`` stamped with the odom it answers (``docs/interface.md``).
"""
from __future__ import annotations

import math
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import BatteryState, JointState
from std_srvs.srv import SetBool

from mip_control.control.balance import BalanceController, balance_config
from mip_control.control.pairing import StampPairer
from mip_control.control.safety import SafetyState
from mip_control.conventions import WHEEL_JOINTS
from mip_control.models.registry import make_model
from mip_control.parameters.tables import BALANCE_CONTROLLER
from mip_control.ros.cdr import JointStateWriter, OdomFields, read_joint_state, read_odometry
from mip_control.ros.cmd_vel import CmdVelInbox
from mip_control.ros.diagnostics import ThrottledWarning, decoded, diagnostic_array, pair_checked
from mip_control.ros.lifecycle import node_usage, run_node
from mip_control.ros.parameters import ParameterTable
from mip_control.ros.qos import COMMAND_QOS, DIAGNOSTICS_DEPTH
from mip_control.ros.sim_clock import clock_values, guard_sim_clock
from mip_control.ros.taps import Tap

__all__ = ['BalanceControllerNode', 'main']

JUMP_BACK_NS = 500_000_000      # a stamp this far behind the last: the time base restarted
_LEVEL = {SafetyState.ARMED: DiagnosticStatus.OK, SafetyState.DISARMED: DiagnosticStatus.WARN,
          SafetyState.TIPPED: DiagnosticStatus.ERROR}


class BalanceControllerNode(Node):
    """Balance controller node (odom, cmd_vel, steering_cmd -> wheel_cmd)."""

    def __init__(self, **kwargs):
        super().__init__('balance_controller', **kwargs)
        self.params = ParameterTable(self, BALANCE_CONTROLLER, self._build, self._apply)
        values = self.params.values
        self.model = make_model(values)
        self.ctrl = BalanceController(self.model, values)
        self.warn = ThrottledWarning(self)
        # /clock an hour ahead (or behind) is dropped, not believed (mip_control.ros.sim_clock)
        self.clock_guard = guard_sim_clock(self, int(values['stamp_tolerance'] * 1e9),
                                           self.warn)

        self.pub = Tap(self.create_publisher(JointState, 'wheel_cmd', COMMAND_QOS))
        self.diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', DIAGNOSTICS_DEPTH)
        # odom and steering_cmd as bytes (mip_control.ros.cdr): no message objects per period
        self.create_subscription(Odometry, 'odom', self._on_odom, COMMAND_QOS, raw=True)
        self._steering_sub = self.create_subscription(JointState, 'steering_cmd',
                                                      self._on_steering, COMMAND_QOS,
                                                      raw=True)
        self.create_service(SetBool, '~/arm', self._on_arm)
        # the battery's voltage for compensation.battery_nominal (mip_control.control.compensation)
        self.create_subscription(BatteryState, 'battery_state', self._on_battery, 10)
        # taken by the control step, never dispatched: a flood cannot delay odom
        self.cmd_vel = CmdVelInbox(self, 'linear.x', values['cmd_vel_stamped'],
                                   self.ctrl.set_speed_target, lambda: self.ctrl.speed.timeout,
                                   int(values['stamp_tolerance'] * 1e9), self.warn)
        self.pairer = StampPairer(('odom', 'steering'), capacity=20,
                                  jump_back_ns=JUMP_BACK_NS,
                                  tolerance_ns=int(values['stamp_tolerance'] * 1e9))
        self._cmd = JointStateWriter(WHEEL_JOINTS, ('effort',), 'base_link')
        self._last_msg: bytes | None = None
        self._u_delta = 0.0                        # the last steering command paired
        self._events_logged = 0
        # diagnostics on the wall clock: they go on when sim time stands still (a dead or
        # paused plant), and say 'idle', not 'armed', while no wheel_cmd goes out
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._last_output = None      # steady time (time.monotonic_ns) of the last wheel_cmd
        self.create_timer(1.0, self._publish_diagnostics, clock=self._steady)
        # bridges gaps in odom (prediction, decay, disarm: BalanceController.coast); on sim
        # time it ticks only while the simulation runs, so a paused lockstep plant is no gap.
        # Every odom winds it up again: it fires only in a gap, 1.5 periods after the last
        # odom, then every period (a timer firing every period costs a callback each)
        self._wait_ns = int(round(1.5 * self.ctrl.dt * 1e9))
        self._gap_ns = int(round(self.ctrl.dt * 1e9))
        self._coast_timer = self.create_timer(1.5 * self.ctrl.dt, self._on_timer)
        self._coast_period_ns = self._wait_ns

    # -- parameters --------------------------------------------------------------------
    def _build(self, snapshot):
        model = getattr(self, 'model', None) or make_model(snapshot)
        ctrl = getattr(self, 'ctrl', None)
        if ctrl is not None and snapshot['balance.law'] != ctrl.law.name and ctrl.safety.armed:
            raise ValueError(f"balance.law: switching from '{ctrl.law.name}' to "
                             f"'{snapshot['balance.law']}' is refused while armed; disarm "
                             'first (the arm service with false)')
        return balance_config(model, snapshot)

    def _apply(self, config):
        self.ctrl.apply(config)
        self.get_logger().info(f'balance law {config.law}, gains now K = '
                               f'{np.round(config.design.K, 4)}')

    # -- inputs ------------------------------------------------------------------------
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _time_base(self) -> float:
        return self.ctrl.now(self._now())

    def _on_arm(self, request, response):
        response.success, response.message = self.ctrl.request_arm(
            request.data, self._time_base(), self._now())
        self._log_events()
        return response

    def _log_events(self):
        """Each safety state change once in the log, and on diagnostics at once (not only
        at the next 1 s tick)."""
        events = self.ctrl.safety.events
        if len(events) == self._events_logged:
            return
        for t, state, reason in events[self._events_logged:]:
            text = f'{state.value} at t = {t:.3f} s: {reason}'
            if state is SafetyState.ARMED:       # rclpy wants one severity per call site
                self.get_logger().info(text)
            else:
                self.get_logger().warning(text)
        self._events_logged = len(events)
        self._publish_diagnostics()

    def _on_battery(self, msg):
        if not self.ctrl.set_battery(msg.voltage):
            self.warn(f'battery_state voltage {msg.voltage} is not a positive number: ignored')

    def _on_steering(self, raw: bytes):
        msg = decoded(read_joint_state, raw, self.warn, 'steering_cmd')
        if msg is None:
            return
        if msg.name == WHEEL_JOINTS and len(msg.effort) == 2:      # (ours: in this order)
            u_delta = msg.effort[1] - msg.effort[0]
        else:
            eff = dict(zip(msg.name, msg.effort))
            if WHEEL_JOINTS[0] not in eff or WHEEL_JOINTS[1] not in eff:
                self.warn('steering_cmd without both wheel joints: ignored')
                return
            u_delta = eff[WHEEL_JOINTS[1]] - eff[WHEEL_JOINTS[0]]
        if not math.isfinite(u_delta):
            self.warn('steering_cmd effort not finite: ignored')
            return
        self._take('steering', msg.stamp_ns, u_delta)

    def _on_odom(self, raw: bytes):
        msg = decoded(read_odometry, raw, self.warn, 'odom')
        if msg is None:
            return
        timer = self._coast_timer
        if self._coast_period_ns != self._wait_ns:           # (kept here: reading the
            timer.timer_period_ns = self._coast_period_ns = self._wait_ns   # timer's is a call)
        timer.reset()
        stamp = msg.stamp_ns
        if stamp not in self.pairer.waiting('steering'):
            if self._steering_sub.get_publisher_count() == 0:   # matched, not the graph
                self._take('steering', stamp, 0.0)     # no steering controller: u_delta = 0
            else:
                # an older odom still waiting for its steering_cmd never gets it now
                for old in sorted(t for t in self.pairer.waiting('odom') if t < stamp):
                    self._take('steering', old, self._u_delta)
        self._take('odom', stamp, msg)

    def _take(self, stream: str, stamp: int, value) -> None:
        result = pair_checked(self, self.pairer, self.warn, stream, stamp, value)
        if result is None:
            return
        if result.restarted:
            self.ctrl.restart(stamp * 1e-9, 'sim time jumped back (plant restarted)')
            self._log_events()
        if result.kind == 'repeat' and stream == 'odom' and self._last_msg is not None:
            self.pub.publish(self._last_msg)          # a re-sent sample: answer again
        elif result.kind == 'paired':
            dt = (self.ctrl.dt if result.previous is None
                  else (stamp - result.previous) * 1e-9)
            self._u_delta = result.values['steering']
            self._control(result.values['odom'], self._u_delta, dt)

    # -- the control step --------------------------------------------------------------
    def _control(self, odom: OdomFields, u_delta: float, dt: float):
        clock_ns = self.get_clock().now().nanoseconds
        self.cmd_vel.take(self.ctrl.now(odom.stamp_ns * 1e-9), clock_ns)
        v, phi, phi_dot, _, _ = odom.state()
        out = self.ctrl.step(odom.stamp_ns * 1e-9, dt, v, phi, phi_dot, u_delta, odom.pitch_var,
                             clock_ns * 1e-9)
        if not out.valid:
            self.warn('odom not finite: answered with zero effort')
        self._last_msg = self._cmd.write(odom.stamp_ns, effort=(out.left, out.right))
        self.pub.publish(self._last_msg)
        self._last_output = time.monotonic_ns()
        self._log_events()

    def _on_timer(self):
        if self._coast_period_ns != self._gap_ns:
            self._coast_timer.timer_period_ns = self._coast_period_ns = self._gap_ns
        now = self._now()
        self.cmd_vel.take(self.ctrl.now(now), int(now * 1e9))
        if self.ctrl.time is not None and now < self.ctrl.time - JUMP_BACK_NS * 1e-9:
            # the clock went back (plant restarted) before any new odom came: not armed
            self.ctrl.restart(now, 'sim time jumped back (plant restarted)')
            self.pairer.restart()
        out = self.ctrl.coast(now)
        if out is not None:
            self.pub.publish(self._cmd.write(self.get_clock().now().nanoseconds,
                                             effort=(out.left, out.right)))
            self._last_output = time.monotonic_ns()
        self._log_events()

    def _publish_diagnostics(self):
        c = self.ctrl
        st = c.safety.state
        left, right = c.last_command
        state, level, message = st.value, _LEVEL[st], f'{st.value}: {c.safety.reason}'
        quiet = (None if self._last_output is None
                 else (time.monotonic_ns() - self._last_output) * 1e-9)
        if st is SafetyState.ARMED and (quiet is None or quiet > self.ctrl.config.params[
                'stale_timeout']):
            state, level = 'idle', DiagnosticStatus.WARN
            message = ('armed, but no wheel_cmd for '
                       + ('ever' if quiet is None else f'{quiet:.1f} s')
                       + ' (no odom: the simulation is paused, or a node upstream is down)')
        self.diag_pub.publish(diagnostic_array(self, level, message, {
            'state': state, 'reason': c.safety.reason,
            'u_left': f'{left:.3f}', 'u_right': f'{right:.3f}',
            'unit': self.model.input_unit, 'saturated': c.saturated,
            'cmd_vel_timed_out': c.speed.timed_out, 'commands': c.commands,
            'dropped': self.warn.count,
            **{f'dropped_{k}': n for k, n in self.pairer.dropped.items()},
            'time_restarts': self.pairer.restarts, 'estimate_restarts': c.restarts,
            'pitch_std': 'none' if c.pitch_std is None else f'{c.pitch_std:.4f}',
            'manual_disarm': c.safety.held_disarmed, **self.cmd_vel.diagnostics(),
            **clock_values(self.clock_guard), **c.law.diagnostics(),
            **c.compensation.diagnostics()}))

    def destroy_node(self):
        self.cmd_vel.close()
        return super().destroy_node()


USAGE = node_usage(
    'balance_controller', 'balance_controller (mip_balance): the balance loop -- odom, the '
    'steering share and cmd_vel\n-> wheel_cmd stamped with the odom it answers; arms and '
    'disarms itself (safety).',
    subscribes=['odom (nav_msgs/Odometry)', 'steering_cmd (sensor_msgs/JointState)',
                'battery_state (sensor_msgs/BatteryState)',
                'cmd_vel (geometry_msgs/Twist, or TwistStamped with cmd_vel_stamped)'],
    publishes=['wheel_cmd (sensor_msgs/JointState)',
               'diagnostics (diagnostic_msgs/DiagnosticArray)'],
    services=['~/arm (std_srvs/SetBool)'])


def main(args=None):
    """Entry point of ``ros2 run mip_balance balance_controller``."""
    sys.exit(run_node(BalanceControllerNode, args, usage=USAGE))


if __name__ == '__main__':
    main()
