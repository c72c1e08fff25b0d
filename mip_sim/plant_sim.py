"""plant_sim node: the simulated robot and the time source (thin shell over mip_sim).

Integrates the nonlinear model (mip_sim.integrator.Plant, RK4 at ``physics_rate``),
samples the sensors (mip_sim.sensors) at ``sensor_rate`` (both built by
mip_sim.simulator.Simulator, as the ROS-free closed loop builds them), publishes
``clock``, ``imu``, ``joint_states``, ``ground_truth/odom``, ``diagnostics`` and, with a
battery (``battery.capacity > 0``, :mod:`mip_sim.drive`), ``battery_state``; takes
``wheel_cmd`` and ``disturbance``; serves ``plant_sim/reset``; with ``publish_markers``
also publishes ``robot_markers`` (and ``tf``) for RViz (:mod:`mip_control.ros.markers`).
Parameters: the plant_sim table (:data:`mip_control.parameters.tables.PLANT_SIM`).

The plant is the time source: its own node clock is the wall clock (``use_sim_time`` is
forced off), it stamps every message with the simulated time and paces itself on a
steady wall-clock timer. In lockstep it advances one period only when the ``wheel_cmd``
stamped with the last sensor stamp arrived (stepping from inside that callback), or after
``lockstep_timeout`` wall seconds (then it holds the last command and counts a timeout);
past a lost ``imu`` (``sensors.drop_rate``: no command answers it) it goes on at once.
Until the first matching command ever arrives it re-publishes the current sample every
``lockstep_timeout`` without advancing, so start-up works in any discovery order.
"""
from __future__ import annotations

import collections
import math
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import BatteryState, Imu, JointState
from std_srvs.srv import Trigger

from mip_control.conventions import WHEEL_JOINTS, quaternion_yaw_pitch
from mip_control.parameters.spec import ParameterError
from mip_control.parameters.tables import PLANT_SIM, STATE8_NAMES
from mip_control.ros.cdr import (
    CdrError,
    ClockWriter,
    ImuWriter,
    JointStateWriter,
    OdometryWriter,
    read_joint_state,
)
from mip_control.ros.diagnostics import diagnostic_array
from mip_control.ros.lifecycle import node_usage, run_node
from mip_control.ros.parameters import ParameterTable
from mip_control.ros.qos import CLOCK_QOS, COMMAND_QOS, DIAGNOSTICS_DEPTH, SENSOR_QOS
from mip_control.ros.taps import Tap
from mip_sim.driver_faults import DriverFaults, check_faults
from mip_sim.simulator import Simulator, initial_state

__all__ = ['PlantSimNode', 'main']

# wall s between offers of the first sample until a lockstep wheel_cmd answers one (the
# subscribers of a starting graph match within tens of ms)
_STARTUP_RESEND = 0.1


def _latency_values(latencies) -> dict[str, str]:
    """p50/p99/max (ms) of the sample -> wheel_cmd round trips (wall ns) for diagnostics."""
    if not latencies:
        return {'loop_latency_p50_ms': 'none', 'loop_latency_p99_ms': 'none',
                'loop_latency_max_ms': 'none'}
    p50, p99 = np.percentile(np.fromiter(latencies, float, len(latencies)), [50, 99]) * 1e-6
    return {'loop_latency_p50_ms': f'{p50:.3f}', 'loop_latency_p99_ms': f'{p99:.3f}',
            'loop_latency_max_ms': f'{max(latencies) * 1e-6:.3f}'}


def _check(snapshot):
    check_faults(snapshot['driver_faults'])
    ratio = snapshot['physics_rate'] / snapshot['sensor_rate']
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ParameterError(f"parameter 'physics_rate' ({snapshot['physics_rate']:g} Hz) must "
                             f"be an integer multiple of 'sensor_rate' "
                             f"({snapshot['sensor_rate']:g} Hz)")
    return snapshot


class PlantSimNode(Node):
    """The plant simulation node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('plant_sim', **kwargs)
        # The plant is the time source: it must not follow /clock itself.
        if self.get_parameter('use_sim_time').value:
            self.get_logger().info('plant_sim is the time source: use_sim_time forced off')
            self.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, False)])
        self.params = ParameterTable(self, PLANT_SIM, _check, self._apply)
        self.add_on_set_parameters_callback(self._refuse_sim_time)
        s = self.settings = self.params.values
        self.sim = Simulator(s)
        self.model, self.plant = self.sim.model, self.sim.plant
        self.period = self.plant.period_ns * 1e-9

        self.pub_clock = self.create_publisher(ClockMsg, 'clock', CLOCK_QOS)
        self.pub_imu = self.create_publisher(Imu, 'imu', SENSOR_QOS)
        self.pub_joints = self.create_publisher(JointState, 'joint_states', SENSOR_QOS)
        self.pub_truth = Tap(self.create_publisher(Odometry, 'ground_truth/odom', SENSOR_QOS))
        self.pub_diag = self.create_publisher(DiagnosticArray, 'diagnostics', DIAGNOSTICS_DEPTH)
        self.pub_battery = self.create_publisher(BatteryState, 'battery_state', 10)
        drive = self.plant.drive
        self._battery = drive if drive is not None and drive.battery else None
        self._battery_every = max(1, int(s['sensor_rate'] // 20))      # 20 Hz of sim time
        self._wheel_sub = self.create_subscription(JointState, 'wheel_cmd', self._on_wheel_cmd,
                                                   COMMAND_QOS, raw=True)
        self.create_subscription(WrenchStamped, 'disturbance', self._on_disturbance, 10)
        self.create_service(Trigger, 'plant_sim/reset', self._on_reset)
        self.markers = None
        if s['publish_markers']:                       # RViz: robot_markers (and tf)
            from mip_control.ros.markers import MarkerPublisher
            from mip_control.view.geometry import RobotGeometry
            self.markers = MarkerPublisher(self, RobotGeometry.from_model(self.model))

        # counters and pacing state
        self.lockstep_timeouts = 0
        self.resets = 0
        self._reset_first_ns = 0       # stamp of the first sample after the last reset
        self.dropped_commands = 0
        self.imu_lost = 0               # IMU samples lost (sensors.drop_rate)
        self._sample_lost = False
        self.steps = 0
        self.fallen_since_ns = None
        self.chain_started = False     # a matching lockstep wheel_cmd has arrived once
        self.ready = False             # the wheel_cmd for the current stamp has arrived
        self._diag_every = max(1, int(round(s['sensor_rate'])))
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = None
        self._resent_ns = None
        # wall ns from a sample going out to its wheel_cmd coming back, the last 60 s
        self.loop_latencies: collections.deque = collections.deque(
            maxlen=int(60 * s['sensor_rate']))
        self._sent = (-1, 0)            # (stamp, wall ns) of the last fresh sample
        self._make_messages()
        self._configure_pacing()        # (and the first sample, t = 0, unless paused)

    # --- parameters ---------------------------------------------------------------
    @staticmethod
    def _refuse_sim_time(params):
        if any(p.name == 'use_sim_time' and p.value for p in params):
            return SetParametersResult(successful=False, reason='plant_sim is the time source')
        return SetParametersResult(successful=True)

    def _apply(self, snapshot) -> None:
        pacing = ('real_time_factor', 'lockstep', 'lockstep_timeout', 'paused')
        changed = any(snapshot[k] != self.settings[k] for k in pacing)
        self.settings = snapshot
        if changed:
            self._configure_pacing()

    def _configure_pacing(self) -> None:
        s = self.settings
        self._rtf, self._lockstep, self._paused = (s['real_time_factor'], s['lockstep'],
                                                   s['paused'])
        self._lockstep_timeout = timeout = s['lockstep_timeout']
        self._rebase()
        # wall-clock (steady) pacing timer: one sensor period / rtf; as fast as
        # possible: 1 ms slices, or only the lockstep timeout checks
        if self._rtf > 0:
            tick = self.period / self._rtf
        else:
            tick = timeout / 4 if self._lockstep else 1e-3
        if self._lockstep or self._paused:
            tick = min(tick, timeout / 4, _STARTUP_RESEND / 2)
        if self._timer is not None:
            self.destroy_timer(self._timer)
        self._timer = self.create_timer(tick, self._on_timer, clock=self._steady)
        if self._sample is None and not self._paused:
            # the first sample, t = 0: a plant started paused says nothing until unpaused,
            # so a runner that finds another robot on its domain disturbs nobody
            self._publish_sample()

    @staticmethod
    def _wall() -> int:
        # the steady clock of the pacing timer (CLOCK_MONOTONIC), without building a Time
        return time.monotonic_ns()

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
        self._step()
        # lockstep: the wheel_cmd of a lost imu (sensors.drop_rate) never comes (the
        # estimator pairs imu and joint_states): on at once on the held command, as far
        # as the pacing allows (the timer goes on from there)
        while (self._lockstep and self._sample_lost and self.chain_started
               and not self._paused and self.plant.t_ns + self.plant.period_ns
               <= self._allowed_sim(self._wall()) + 1):
            self._step()

    def _step(self) -> None:
        self.plant.step_control_period()
        self.steps += 1
        self.ready = False
        self._check_fall()
        self._publish_sample()

    def _on_timer(self) -> None:
        wall = self._wall()
        if self._paused:
            if (self._sample is not None and not self.chain_started
                    and wall - self._published_wall > _STARTUP_RESEND * 1e9):
                self._publish_sample(resend=True)
            return
        if self._lockstep:
            # a lost imu (sensors.drop_rate) gets no wheel_cmd: hold the last command
            if self.ready or (self._sample_lost and self.chain_started):
                self._try_advance()
            elif not self.chain_started and wall - self._published_wall > min(
                    _STARTUP_RESEND, self._lockstep_timeout) * 1e9:
                self._publish_sample(resend=True)     # nobody listening yet: offer it again
            elif wall - self._published_wall > self._lockstep_timeout * 1e9:
                if self._resent_ns != self.plant.t_ns:
                    # a lost sample (best-effort QoS) or answer: send it once more first,
                    # so one lost message costs a wait, not the determinism of the run
                    self._resent_ns = self.plant.t_ns
                    self._publish_sample(resend=True)
                else:
                    self.lockstep_timeouts += 1
                    self.get_logger().warning(
                        f'lockstep: no wheel_cmd for t = {self.plant.t:.3f} s within '
                        f'{self._lockstep_timeout:g} s; holding the last command '
                        f'({self.lockstep_timeouts} timeouts)', throttle_duration_sec=5.0)
                    self._advance()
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
        if self._paused:
            return
        wall = self._wall()
        allowed = self._allowed_sim(wall)
        if self.plant.t_ns + self.plant.period_ns > allowed + 1:
            return                        # too early for rtf: the timer will advance
        if allowed - self.plant.t_ns > 2 * self.plant.period_ns:
            self._anchor_wall, self._anchor_sim = wall, self.plant.t_ns   # no bursts
        self._advance()

    def _check_fall(self) -> None:
        s = self.settings
        fallen = abs(self.plant.state[2]) > s['fall_pitch_limit']
        if not fallen:
            self.fallen_since_ns = None
            return
        if self.fallen_since_ns is None:
            self.fallen_since_ns = self.plant.t_ns
        if (s['auto_reset_after_fall']
                and self.plant.t_ns - self.fallen_since_ns >= s['auto_reset_delay'] * 1e9):
            self.get_logger().info(f'fallen at t = {self.plant.t:.2f} s: automatic reset')
            self._reset_state()

    def _reset_state(self) -> None:
        self.sim.reset(initial_state(self.settings))
        self.fallen_since_ns = None
        self.resets += 1
        self._reset_first_ns = self.plant.t_ns + self.plant.period_ns
        # announce it at once: the estimator starts over at the first sample of the new
        # state (the next one; the current sample is already out)
        self._publish_diagnostics(Time(nanoseconds=self.plant.t_ns).to_msg())
        self.get_logger().info(f'reset at t = {self.plant.t:.3f} s to the initial state')

    # --- callbacks ----------------------------------------------------------------
    def _on_wheel_cmd(self, raw: bytes) -> None:
        try:
            msg = read_joint_state(raw)
        except CdrError as exc:
            return self._drop(f'wheel_cmd: {exc}')
        effort, names = msg.effort, msg.name
        if len(effort) != 2 or not (math.isfinite(effort[0]) and math.isfinite(effort[1])):
            return self._drop(f'wheel_cmd needs 2 finite efforts, got {list(effort)}')
        if names and names != WHEEL_JOINTS:                  # (ours: in this order)
            if sorted(names) != sorted(WHEEL_JOINTS):
                return self._drop(f'wheel_cmd names {list(names)} are not {WHEEL_JOINTS}')
            effort = [effort[names.index(j)] for j in WHEEL_JOINTS]
        self.plant.set_command(effort)
        sent_stamp, sent_wall = self._sent
        if msg.stamp_ns == sent_stamp:
            self.loop_latencies.append(self._wall() - sent_wall)
            self._sent = (-1, 0)                      # the first answer counts
        if self._lockstep and msg.stamp_ns == self.plant.t_ns:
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
    def _make_messages(self) -> None:
        """The sample topics' writers (:mod:`mip_control.ros.cdr`: bytes, no objects)."""
        self.faults = DriverFaults(self.settings['driver_faults'], self.plant.period_ns,
                                   time.time_ns())
        self._w_clock = ClockWriter()
        self._w_imu = ImuWriter(self.sim.sensors.g_std ** 2, self.sim.sensors.a_std ** 2,
                                frame_id=self.faults.imu_frame)
        self._w_joints = JointStateWriter(WHEEL_JOINTS)
        tiny = [1e-12 if i % 7 == 0 else 0.0 for i in range(36)]   # ground truth: exact
        self._w_truth = OdometryWriter(tiny, tiny)
        self._sample = None

    def _publish_sample(self, resend: bool = False) -> None:
        p = self.plant
        self._published_wall = self._wall()
        if not resend or self._sample is None:
            self._sent = (p.t_ns, self._published_wall)
            m = self.sim.sample()
            self._sample_lost = bool(m.imu_lost)
            self.imu_lost += self._sample_lost
            t = p.t_ns
            x, x_dot, phi, phi_dot, delta, delta_dot, X, Y = p.state.tolist()
            truth = self._w_truth.write(t, X, Y, quaternion_yaw_pitch(delta, phi), x_dot,
                                        phi_dot, delta_dot)
            if self.faults:
                imu, joints = self._faulty_sample(t, m)
            else:
                imu = self._w_imu.write(t, m.gyro, m.accel)
                joints = self._w_joints.write(t, position=m.wheel_pos, velocity=m.wheel_vel,
                                              effort=p.u_applied.tolist())
            self._sample = (self._w_clock.write(t), imu, joints, truth)
        clock, imu, joints, truth = self._sample
        self.pub_clock.publish(clock)
        if imu is not None and not self._sample_lost:   # sensors.drop_rate: this imu is lost
            self.pub_imu.publish(imu)
        if joints is not None:                  # (driver_faults: half_rate, joint_states_late)
            self.pub_joints.publish(joints)
        self.pub_truth.publish(truth)
        if self._battery is not None and not resend and self.steps % self._battery_every == 0:
            self._publish_battery()
        diagnostics = self.steps % self._diag_every == 0 or resend
        if diagnostics or self.markers is not None:
            stamp = Time(nanoseconds=p.t_ns).to_msg()
            if diagnostics:
                self._publish_diagnostics(stamp)
            if self.markers is not None:
                x, _, phi, _, delta, _, X, Y = p.state.tolist()
                self.markers.publish(stamp, p.t_ns, X, Y, delta, phi, x)

    def _faulty_sample(self, t: int, m) -> tuple[bytes | None, bytes | None]:
        """The ``imu`` and ``joint_states`` bytes of the sample as the faulty driver sends
        them (:mod:`mip_sim.driver_faults`; ``None``: nothing goes out)."""
        f = self.faults
        if not f.publishes(t):
            return None, None
        stamp = f.stamp(t)
        gyro, accel = f.imu(m.gyro, m.accel)
        position, velocity = f.wheels(m.wheel_pos, m.wheel_vel)
        imu = self._w_imu.write(stamp, gyro, accel)
        joints = self._w_joints.write(stamp, position=position, velocity=velocity,
                                      effort=self.plant.u_applied.tolist())
        return imu, f.late(joints)

    def _ground_values(self) -> dict:
        """The truth of the wheel-ground contact (``ground.grip``) and the lost IMU samples."""
        g = self.plant.ground
        slipping = g is not None and g.traction and bool(g.slipping)
        speed = (self.plant.state[1] - g.wheel[1]) if g is not None and g.traction else 0.0
        return {'wheel_slipping': slipping, 'wheel_slip_speed': f'{speed:.4f}',
                'imu_samples_lost': self.imu_lost}

    def _publish_battery(self) -> None:
        """``battery_state``: terminal voltage, current (negative discharging, as
        sensor_msgs/BatteryState has it), charge left, capacity, percentage."""
        d, c = self._battery, self._battery.config
        msg = BatteryState()
        msg.header.stamp = Time(nanoseconds=self.plant.t_ns).to_msg()
        msg.header.frame_id = 'base_link'
        soc = float(d.state_of_charge())
        msg.voltage = float(d.voltage)
        msg.current = -float(d.current)
        msg.charge = soc * float(c.capacity)
        msg.capacity = msg.design_capacity = float(c.capacity)
        msg.percentage = soc
        msg.temperature = math.nan
        msg.power_supply_status = (BatteryState.POWER_SUPPLY_STATUS_DISCHARGING
                                   if d.current > 0 else BatteryState.POWER_SUPPLY_STATUS_CHARGING
                                   if d.current < 0 else
                                   BatteryState.POWER_SUPPLY_STATUS_NOT_CHARGING)
        msg.power_supply_health = BatteryState.POWER_SUPPLY_HEALTH_GOOD
        msg.present = True
        self.pub_battery.publish(msg)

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
        writers = self._wheel_sub.get_publisher_count()
        if writers > 1:                   # a second commander: name them (a graph query)
            problems.append(f'{writers} publishers on wheel_cmd: ' + ', '.join(
                sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in
                       self.get_publishers_info_by_topic(self._wheel_sub.topic_name))))
            self.get_logger().warning(problems[-1], throttle_duration_sec=5.0)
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
            'wheel_cmd_publishers': writers,
            'steps': self.steps,
            'resets': self.resets,
            'reset_first_stamp': self._reset_first_ns,
            **_latency_values(self.loop_latencies),
            **self._ground_values(),
        }
        self.pub_diag.publish(diagnostic_array(self, level, message, values, stamp=stamp))


USAGE = node_usage(
    'plant_sim', 'plant_sim (mip_balance): the simulated robot and the time source -- the '
    'nonlinear model of\nthe params file\'s `model` (RK4 at physics_rate), its sensors at '
    'sensor_rate, stamped with\nthe simulated time.',
    subscribes=['wheel_cmd (sensor_msgs/JointState)',
                'disturbance (geometry_msgs/WrenchStamped)'],
    publishes=['clock (rosgraph_msgs/Clock)', 'imu (sensor_msgs/Imu)',
               'joint_states (sensor_msgs/JointState)', 'ground_truth/odom (nav_msgs/Odometry)',
               'diagnostics (diagnostic_msgs/DiagnosticArray)',
               'battery_state (sensor_msgs/BatteryState, with battery.capacity > 0)',
               'robot_markers, tf (with publish_markers)'],
    services=['plant_sim/reset (std_srvs/Trigger)'])


def main(args=None):
    """Console script ``plant_sim``."""
    sys.exit(run_node(PlantSimNode, args, usage=USAGE))


if __name__ == '__main__':
    main()
