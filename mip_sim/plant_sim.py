"""plant_sim node: the simulated robot and the time source (thin shell over mip_sim).

Integrates the nonlinear model (mip_sim.integrator.Plant, RK4 at ``physics_rate``),
samples the sensors (mip_sim.sensors) at ``sensor_rate``, publishes ``clock``, ``imu``,
``joint_states``, ``ground_truth/odom`` and ``diagnostics``; takes ``wheel_cmd`` and
``disturbance``; serves ``plant_sim/reset``.

The plant is the time source: its own node clock is the wall clock (``use_sim_time`` is
forced off), it stamps every message with the simulated time and paces itself on a
steady wall-clock timer. In lockstep it advances one period only when the ``wheel_cmd``
stamped with the last sensor stamp arrived (stepping from inside that callback), or after
``lockstep_timeout`` wall seconds (then it holds the last command and counts a timeout).
Until the first matching command ever arrives it re-publishes the current sample every
``lockstep_timeout`` without advancing, so start-up works in any discovery order.
"""
from __future__ import annotations

import math
import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from rclpy.time import Time
from rcl_interfaces.msg import SetParametersResult
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from mip_control.parameters.spec import ParameterError, model_schema
from mip_control.ros.common import (COMMAND_QOS, SENSOR_QOS, WHEEL_JOINTS, declare,
                                    declare_sensor_config,
                                    declare_model, diagnostic_array, quaternion_yaw_pitch,
                                    run_node, stamp_to_ns)
from mip_sim.integrator import STATE8_NAMES, Plant
from mip_sim.sensors import Sensors

__all__ = ['PlantSim', 'declare_sensor_config', 'main']

CLOCK_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       history=HistoryPolicy.KEEP_LAST)
_READ_ONLY = {'physics_rate', 'sensor_rate', 'seed'}



class PlantSim(Node):
    """The plant simulation node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('plant_sim', **kwargs)
        # The plant is the time source: it must not follow /clock itself.
        if self.get_parameter('use_sim_time').value:
            self.get_logger().info('plant_sim is the time source: use_sim_time forced off')
            self.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, False)])
        self.model = declare_model(self)
        self._model_names = {s.name for s in model_schema(self.model.name)} | {'model'}
        physics_rate = declare(self, 'physics_rate', 1000.0, 'RK4 rate (Hz), an integer '
                               'multiple of sensor_rate', 1.0, 1e6, read_only=True)
        sensor_rate = declare(self, 'sensor_rate', 200.0, 'sensor and control rate (Hz)',
                              1.0, 1e4, read_only=True)
        declare(self, 'real_time_factor', 1.0, 'sim seconds per wall second; 0 = as fast '
                'as possible', 0.0, 1000.0)
        declare(self, 'lockstep', False, 'advance only after the wheel_cmd stamped with '
                'the last sensor stamp (or lockstep_timeout)')
        declare(self, 'lockstep_timeout', 1.0, 'wall seconds to wait for the lockstep '
                'wheel_cmd before holding the last command', 1e-3, 3600.0)
        command_timeout = declare(self, 'command_timeout', 0.1, 'sim seconds after which a '
                                  'wheel_cmd is stale and the input is zero (0 = never)',
                                  0.0, 3600.0, read_only=True)
        seed = declare(self, 'seed', 0, 'sensor noise seed', read_only=True)
        for name in STATE8_NAMES:
            declare(self, f'initial_state.{name}', 0.0,
                    f'initial {name} (SI, REP-103), used at start and by plant_sim/reset')
        ground = declare(self, 'ground_pitch_limit', 1.55, '|pitch| (rad) where the body '
                         'rests on the ground; >= pi: no ground (free pendulum, for the '
                         "document's hanging experiments)", 0.01, 10.0, read_only=True)
        declare(self, 'fall_pitch_limit', 0.9, "|pitch| (rad) beyond which diagnostics say "
                "'fallen'", 0.0, math.pi)
        declare(self, 'auto_reset_after_fall', False, 'reset automatically after a fall')
        declare(self, 'auto_reset_delay', 2.0, 'sim seconds fallen before the automatic '
                'reset', 0.0, 3600.0)
        duration = declare(self, 'disturbance_duration', 0.1, 'sim seconds a disturbance '
                           'wrench is applied', 0.0, 3600.0, read_only=True)
        self.sensor_config = declare_sensor_config(self)
        if not (isinstance(seed, int) and seed >= 0):
            raise ParameterError(f"parameter 'seed' must be a non-negative integer, got {seed!r}")
        ratio = physics_rate / sensor_rate
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ParameterError(f"parameter 'physics_rate' ({physics_rate:g} Hz) must be an "
                                 f"integer multiple of 'sensor_rate' ({sensor_rate:g} Hz)")

        held = declare(self, 'held', False, 'body held upright in the air, wheels spinning '
                       'free (motor identification, document 000 section 4.2)',
                       read_only=True)
        self.plant = Plant(self.model, physics_rate, sensor_rate, command_timeout, ground,
                           duration, self._initial_state(), held=held)
        self.period = self.plant.period_ns * 1e-9
        self.sensors = Sensors(self.sensor_config, self.model.wheel_radius, self.model.track,
                               self.model.gravity, self.period, seed)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.pub_clock = self.create_publisher(ClockMsg, 'clock', CLOCK_QOS)
        self.pub_imu = self.create_publisher(Imu, 'imu', SENSOR_QOS)
        self.pub_joints = self.create_publisher(JointState, 'joint_states', SENSOR_QOS)
        self.pub_truth = self.create_publisher(Odometry, 'ground_truth/odom', SENSOR_QOS)
        from diagnostic_msgs.msg import DiagnosticArray
        self.pub_diag = self.create_publisher(DiagnosticArray, 'diagnostics', 10)
        self.create_subscription(JointState, 'wheel_cmd', self._on_wheel_cmd, COMMAND_QOS)
        self.create_subscription(WrenchStamped, 'disturbance', self._on_disturbance, 10)
        self.create_service(Trigger, 'plant_sim/reset', self._on_reset)

        # counters and pacing state
        self.lockstep_timeouts = 0
        self.dropped_commands = 0
        self.steps = 0
        self.fallen_since_ns = None
        self.chain_started = False     # a matching lockstep wheel_cmd has arrived once
        self.ready = False             # the wheel_cmd for the current stamp has arrived
        self._diag_every = max(1, int(round(sensor_rate)))
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._mode = None
        self._timer = None
        self._rebase()
        self._read_mode()
        self._publish_sample()          # the first sample, t = 0

    # --- parameters ---------------------------------------------------------------
    def _initial_state(self) -> np.ndarray:
        return np.array([self.get_parameter(f'initial_state.{n}').value
                         for n in STATE8_NAMES], float)

    def _on_set_parameters(self, params):
        for p in params:
            if p.name in self._model_names:
                return SetParametersResult(successful=False, reason=f"'{p.name}': the plant's "
                                           'physical parameters are fixed; restart plant_sim')
            if p.name == 'use_sim_time' and p.value:
                return SetParametersResult(successful=False,
                                           reason='plant_sim is the time source')
            if p.name.startswith('initial_state.') and p.type_ == Parameter.Type.DOUBLE \
                    and not math.isfinite(p.value):
                return SetParametersResult(successful=False, reason=f"'{p.name}' not finite")
        return SetParametersResult(successful=True)

    def _read_mode(self) -> None:
        rtf = self.get_parameter('real_time_factor').value
        lockstep = self.get_parameter('lockstep').value
        self._lockstep_timeout = self.get_parameter('lockstep_timeout').value
        timeout = self._lockstep_timeout
        if (rtf, lockstep, timeout) != self._mode:
            self._mode = (rtf, lockstep, timeout)
            self._rtf, self._lockstep = rtf, lockstep
            self._rebase()
            # wall-clock (steady) pacing timer: one sensor period / rtf; as fast as
            # possible: 1 ms slices, or only the lockstep timeout checks
            if rtf > 0:
                tick = self.period / rtf
            else:
                tick = timeout / 4 if lockstep else 1e-3
            if lockstep:
                tick = min(tick, timeout / 4)
            if self._timer is not None:
                self.destroy_timer(self._timer)
            self._timer = self.create_timer(tick, self._on_timer, clock=self._steady)

    def _wall(self) -> int:
        return self._steady.now().nanoseconds

    def _rebase(self) -> None:
        """Re-anchor real-time pacing at (now, current sim time)."""
        self._anchor_wall = self._wall()
        self._anchor_sim = self.plant.t_ns
        self._stats_wall, self._stats_sim = self._anchor_wall, self.plant.t_ns
        self._achieved_rtf = float('nan')
        self._published_wall = self._anchor_wall

    def _allowed_sim(self, wall: int) -> float:
        if self._rtf <= 0:
            return math.inf
        return self._anchor_sim + self._rtf * (wall - self._anchor_wall)

    # --- stepping -----------------------------------------------------------------
    def _advance(self) -> None:
        self.plant.step_control_period()
        self.steps += 1
        self.ready = False
        self._check_fall()
        self._publish_sample()

    def _on_timer(self) -> None:
        self._read_mode()
        wall = self._wall()
        if self._lockstep:
            if self.ready:
                self._try_advance()
            elif wall - self._published_wall > self._lockstep_timeout * 1e9:
                if self.chain_started and self._resent_ns != self.plant.t_ns:
                    # a lost sample (best-effort QoS) or answer: send it once more first,
                    # so one lost message costs a wait, not the determinism of the run
                    self._resent_ns = self.plant.t_ns
                    self._publish_sample(resend=True)
                elif self.chain_started:
                    self.lockstep_timeouts += 1
                    self.get_logger().warning(
                        f'lockstep: no wheel_cmd for t = {self.plant.t:.3f} s within '
                        f'{self._lockstep_timeout:g} s; holding the last command '
                        f'({self.lockstep_timeouts} timeouts)', throttle_duration_sec=5.0)
                    self._advance()
                else:
                    self._publish_sample(resend=True)
            return
        if self._rtf <= 0:                # as fast as possible, in 5 ms slices
            end = wall + 5_000_000
            while self._wall() < end:
                self._advance()
            return
        allowed = self._allowed_sim(wall)
        if allowed - self.plant.t_ns > 0.1e9:        # far behind (overload): drop the debt
            self._rebase()
            allowed = self._allowed_sim(wall) + self.plant.period_ns
        n = 0
        while self.plant.t_ns + self.plant.period_ns <= allowed + 1 and n < 50:
            self._advance()
            n += 1

    def _try_advance(self) -> None:
        wall = self._wall()
        allowed = self._allowed_sim(wall)
        if self.plant.t_ns + self.plant.period_ns > allowed + 1:
            return                        # too early for rtf: the timer will advance
        if allowed - self.plant.t_ns > 2 * self.plant.period_ns:
            self._anchor_wall, self._anchor_sim = wall, self.plant.t_ns   # no bursts
        self._advance()

    def _check_fall(self) -> None:
        fallen = abs(self.plant.state[2]) > self.get_parameter('fall_pitch_limit').value
        if not fallen:
            self.fallen_since_ns = None
            return
        if self.fallen_since_ns is None:
            self.fallen_since_ns = self.plant.t_ns
        if (self.get_parameter('auto_reset_after_fall').value
                and self.plant.t_ns - self.fallen_since_ns
                >= self.get_parameter('auto_reset_delay').value * 1e9):
            self.get_logger().info(f'fallen at t = {self.plant.t:.2f} s: automatic reset')
            self._reset_state()

    def _reset_state(self) -> None:
        self.plant.reset(self._initial_state())
        self.sensors.reset_history()
        self.fallen_since_ns = None

    # --- callbacks ----------------------------------------------------------------
    def _on_wheel_cmd(self, msg: JointState) -> None:
        effort = list(msg.effort)
        names = list(msg.name)
        if len(effort) != 2 or not all(math.isfinite(e) for e in effort):
            return self._drop(f'wheel_cmd needs 2 finite efforts, got {effort}')
        if names and sorted(names) != sorted(WHEEL_JOINTS):
            return self._drop(f'wheel_cmd names {names} are not {WHEEL_JOINTS}')
        if names:
            effort = [effort[names.index(j)] for j in WHEEL_JOINTS]
        self.plant.set_command(effort)
        if self._lockstep and stamp_to_ns(msg.header.stamp) == self.plant.t_ns:
            self.chain_started = True
            self.ready = True
            self._try_advance()

    def _drop(self, why: str) -> None:
        self.dropped_commands += 1
        self.get_logger().warning(f'dropped: {why}', throttle_duration_sec=2.0)

    def _on_disturbance(self, msg: WrenchStamped) -> None:
        f, t = msg.wrench.force, msg.wrench.torque
        values = [f.x, f.y, f.z, t.x, t.y, t.z]
        if not all(math.isfinite(v) for v in values):
            return self._drop(f'disturbance with non-finite values {values}')
        self.plant.apply_disturbance(values[:3], values[3:])
        self.get_logger().info(f'disturbance at t = {self.plant.t:.3f} s: force {values[:3]} '
                               f'N, torque {values[3:]} N m')

    def _on_reset(self, request, response):
        self._reset_state()
        response.success = True
        s = self.plant.state
        response.message = 'state reset to ' + ', '.join(
            f'{n}={v:g}' for n, v in zip(STATE8_NAMES, s))
        return response

    # --- output -------------------------------------------------------------------
    def _publish_sample(self, resend: bool = False) -> None:
        p = self.plant
        stamp = Time(nanoseconds=p.t_ns).to_msg()
        self._published_wall = self._wall()
        if not resend or self._last_msgs is None:
            body = None
            if p.held:                    # x, delta carry the wheel angles; the body rests
                body = p.state.copy()
                body[..., [1, 3, 5]] = 0.0
            m = self.sensors.sample(p.t_ns, p.state, p.accel, imu_state=body)
            self._last_msgs = (self._imu_msg(stamp, m), self._joint_msg(stamp, m),
                               self._odom_msg(stamp))
        clock = ClockMsg()
        clock.clock = stamp
        self.pub_clock.publish(clock)
        imu, joints, odom = self._last_msgs
        self.pub_imu.publish(imu)
        self.pub_joints.publish(joints)
        self.pub_truth.publish(odom)
        if self.steps % self._diag_every == 0 or resend:
            self._publish_diagnostics(stamp)

    _last_msgs = None
    _resent_ns = None

    def _imu_msg(self, stamp, m) -> Imu:
        msg = Imu()
        msg.header.stamp = stamp
        msg.header.frame_id = 'base_link'
        msg.orientation_covariance[0] = -1.0
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = (
            float(v) for v in m.gyro)
        msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = (
            float(v) for v in m.accel)
        gv = self.sensor_config.gyro_noise_std ** 2
        av = self.sensor_config.accel_noise_std ** 2
        for i in (0, 4, 8):
            msg.angular_velocity_covariance[i] = gv
            msg.linear_acceleration_covariance[i] = av
        return msg

    def _joint_msg(self, stamp, m) -> JointState:
        msg = JointState()
        msg.header.stamp = stamp
        msg.name = list(WHEEL_JOINTS)
        msg.position = [float(v) for v in m.wheel_pos]
        msg.velocity = [float(v) for v in m.wheel_vel]
        msg.effort = [float(v) for v in self.plant.u_applied]
        return msg

    def _odom_msg(self, stamp) -> Odometry:
        x, x_dot, phi, phi_dot, delta, delta_dot, X, Y = (float(v) for v in self.plant.state)
        msg = Odometry()
        msg.header.stamp = stamp
        msg.header.frame_id = 'odom'
        msg.child_frame_id = 'base_link'
        msg.pose.pose.position.x = X
        msg.pose.pose.position.y = Y
        o = msg.pose.pose.orientation
        o.x, o.y, o.z, o.w = quaternion_yaw_pitch(delta, phi)
        msg.twist.twist.linear.x = x_dot
        msg.twist.twist.angular.y = phi_dot
        msg.twist.twist.angular.z = delta_dot
        for i in range(6):                  # ground truth: exact, tiny covariance
            msg.pose.covariance[7 * i] = 1e-12
            msg.twist.covariance[7 * i] = 1e-12
        return msg

    def _publish_diagnostics(self, stamp) -> None:
        wall = self._wall()
        if wall - self._stats_wall > 0:
            self._achieved_rtf = (self.plant.t_ns - self._stats_sim) / (wall - self._stats_wall)
        self._stats_wall, self._stats_sim = wall, self.plant.t_ns
        fallen = self.fallen_since_ns is not None
        problems = []
        if fallen:
            problems.append('fallen')
        if self.plant.timed_out:
            problems.append('no wheel_cmd (zero input)')
        if self.lockstep_timeouts:
            problems.append(f'{self.lockstep_timeouts} lockstep timeouts')
        level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        message = ', '.join(problems) if problems else 'running'
        s = self.plant.state
        values = {
            'sim_time': f'{self.plant.t:.3f}',
            'real_time_factor_target': self._rtf,
            'real_time_factor_achieved': f'{self._achieved_rtf:.3f}',
            'lockstep': self._lockstep,
            'fallen': fallen,
            'on_ground': bool(self.plant.on_ground()),
            'pitch': f'{s[2]:.4f}',
            'lockstep_timeouts': self.lockstep_timeouts,
            'command_timeouts': self.plant.command_timeouts,
            'command_stale': self.plant.timed_out,
            'saturated': self.plant.saturated,
            'dropped_messages': self.dropped_commands,
            'steps': self.steps,
        }
        arr = diagnostic_array(self, level, message, values)
        arr.header.stamp = stamp
        self.pub_diag.publish(arr)


def main(args=None):
    """Console script ``plant_sim``."""
    sys.exit(run_node(PlantSim, args))


if __name__ == '__main__':
    main()
