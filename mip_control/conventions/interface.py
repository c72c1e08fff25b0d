"""The ROS interface of mip_balance as tables: topics, services, frames, QoS profiles and
diagnostics keys (no rclpy).

This is the one description of what the nodes publish, subscribe and serve:
``docs/interface.md`` is generated from it (``mip params --interface``,
:func:`mip_control.reference.interface_markdown`), the recorder records
:data:`RECORDED_TOPICS` with their types (:data:`mip_control.bags.writer.TOPIC_TYPES`) and
QoS, the QoS profiles of :mod:`mip_control.ros.qos` are the ones named in :data:`QOS`, and
``test/test_interface.py`` checks the running nodes against every row (names, types,
reliability, depth, services, diagnostics keys). All names are relative, so a namespace
(``mip run --namespace robot2``) moves all of them.

Nodes are named as ROS names them: the four of the loop (``plant_sim``,
``state_estimator``, ``steering_controller``, ``balance_controller``) and the ``mip``
commands' own (``mip_run``: the scripted teleop and log of ``mip run``; ``mip_record``;
``mip_teleop``; ``mip_view``; ``mip_prbs``: the PRBS input of ``mip identify
--experiment``; ``mip_doctor``: the probe of ``mip doctor``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

__all__ = ['QosProfile', 'Topic', 'Service', 'Frame', 'DiagnosticKey', 'QOS', 'TOPICS',
           'SERVICES', 'FRAMES', 'DIAGNOSTICS', 'CONVENTIONS', 'LOOP_NODES', 'RCLPY_TOPICS',
           'topic', 'node_name', 'RECORDED_TOPICS', 'SENSOR_TOPICS', 'diagnostic_keys',
           'plant_loop_latency']

#: The four nodes of the closed loop, in the order of the chain.
LOOP_NODES = ('plant_sim', 'state_estimator', 'steering_controller', 'balance_controller')
#: Topics every rclpy node has of its own (not part of this interface).
RCLPY_TOPICS = ('rosout', 'parameter_events')


@dataclass(frozen=True)
class QosProfile:
    """A QoS profile of the interface (history keep-last, durability volatile)."""

    name: str
    reliability: str            # 'reliable' or 'best_effort'
    depth: int
    meaning: str


@dataclass(frozen=True)
class Topic:
    """One topic: relative name, message type, QoS profile name (:data:`QOS`), the nodes
    that publish and subscribe it, and what it carries."""

    name: str
    type: str
    qos: str
    publishers: tuple[str, ...]
    subscribers: tuple[str, ...]
    meaning: str
    frame: str = ''             # header.frame_id (-> child_frame_id)
    hot: bool = False           # read and written as CDR bytes (mip_control.ros.cdr)
    recorded: bool = True       # in mip record's default set
    condition: str = ''         # exists only when this holds
    subscriber_qos: str = ''    # the subscribers' profile, where it is not ``qos``


@dataclass(frozen=True)
class Service:
    """One service: relative name, type, the node serving it, its callers, what it does."""

    name: str
    type: str
    server: str
    clients: tuple[str, ...]
    meaning: str


@dataclass(frozen=True)
class Frame:
    """A coordinate frame: name, parent (``''``: a root) and what it is."""

    name: str
    parent: str
    meaning: str


@dataclass(frozen=True)
class DiagnosticKey:
    """One key of a node's ``diagnostics`` status values: name, unit, meaning."""

    key: str
    unit: str
    meaning: str
    condition: str = ''         # present only when this holds


#: The condition of the MPC's diagnostics keys.
MPC = '`balance.law: mpc`'
#: The conditions of the compensations' diagnostics keys (all off in the packaged configs).
TRIM = '`compensation.trim: true`'
INTEGRAL = '`compensation.integral: true`'
INPUT_OFFSET = '`compensation.input_offset: true`'
BATTERY = '`compensation.battery_nominal > 0`'
SLIP = '`compensation.slip_threshold > 0`'
TRACTION = '`compensation.traction_grip > 0`'
COMPENSATIONS = (TRIM, INPUT_OFFSET, INTEGRAL, BATTERY, SLIP, TRACTION)

QOS: dict[str, QosProfile] = {q.name: q for q in (
    QosProfile('sensor', 'best_effort', 5, "rclpy's sensor-data profile: a sample late is "
               'a sample lost, never a queue'),
    QosProfile('command', 'reliable', 10, 'every command and estimate arrives, in order'),
    QosProfile('clock', 'reliable', 10, 'what plant_sim offers on `clock` (and what '
               '`mip record` asks for)'),
    QosProfile('time_source', 'best_effort', 1, "how rclpy's time source subscribes "
               '`/clock` (`use_sim_time`): only the newest time counts'),
    QosProfile('default', 'reliable', 10, "rclpy's default (a depth of 10)"),
    QosProfile('tf', 'reliable', 100, 'a deeper queue for RViz'),
)}

_JOINT_ORDER = '`left_wheel_joint`, `right_wheel_joint` (any order is read by name)'
_PER_WHEEL = ('`effort` [left, right] per wheel (V for `mip`, motor N m for `twsbt`), '
              + _JOINT_ORDER)

TOPICS: tuple[Topic, ...] = (
    Topic('clock', 'rosgraph_msgs/msg/Clock', 'clock', ('plant_sim',),
          ('state_estimator', 'steering_controller', 'balance_controller', 'mip_view'),
          'the simulated time, once per sample; every node of the loop but plant_sim runs on '
          'it (`use_sim_time`)', hot=True, subscriber_qos='time_source'),
    Topic('imu', 'sensor_msgs/msg/Imu', 'sensor', ('plant_sim',),
          ('state_estimator', 'mip_doctor'),
          'angular velocity (rad/s) and specific force (m/s²) in the body frame, with the '
          "sensor model's noise, gyro bias and latency; no orientation "
          '(`orientation_covariance[0]` = -1)', frame='base_link', hot=True),
    Topic('joint_states', 'sensor_msgs/msg/JointState', 'sensor', ('plant_sim',),
          ('state_estimator', 'mip_prbs (lockstep)', 'mip_doctor'),
          '`position`: encoder angles of the wheels relative to the chassis (rad, quantised '
          'to the encoder resolution), `velocity` (rad/s), `effort`: the input applied; '
          + _JOINT_ORDER, hot=True),
    Topic('ground_truth/odom', 'nav_msgs/msg/Odometry', 'sensor', ('plant_sim',),
          ('mip_run', 'mip_view'),
          "the simulated robot's true state, in the layout of `odom`", frame='odom -> base_link',
          hot=True),
    Topic('odom', 'nav_msgs/msg/Odometry', 'command', ('state_estimator',),
          ('steering_controller', 'balance_controller', 'mip_run', 'mip_view'),
          'the estimate, stamped with the `imu`/`joint_states` pair it fused: position X, Y '
          '(m), orientation q(yaw, pitch); twist `linear.x` forward speed (m/s), `angular.y` '
          'pitch rate, `angular.z` yaw rate (rad/s); covariances, the pitch variance at '
          '`pose.covariance[28]`', frame='odom -> base_link', hot=True),
    Topic('steering_cmd', 'sensor_msgs/msg/JointState', 'command', ('steering_controller',),
          ('balance_controller',),
          "the yaw loop's differential effort, [-u/2, +u/2] per wheel, stamped with the "
          '`odom` it answers; ' + _PER_WHEEL, frame='base_link', hot=True),
    Topic('wheel_cmd', 'sensor_msgs/msg/JointState', 'command',
          ('balance_controller', 'mip_prbs', 'mip_doctor (--active pulses)'),
          ('plant_sim', 'mip_run', 'mip_view'),
          'balance plus steering, saturated with balance priority, stamped with the `odom` '
          'it answers (lockstep: the plant steps when it arrives); ' + _PER_WHEEL,
          frame='base_link', hot=True),
    Topic('cmd_vel', 'geometry_msgs/msg/Twist', 'command', ('mip_run', 'mip_teleop', 'mip_view'),
          ('steering_controller', 'balance_controller', 'mip_view'),
          '`linear.x` speed (m/s), `angular.z` yaw rate (rad/s); held for `cmd_vel_timeout`; '
          'geometry_msgs/msg/TwistStamped instead with `cmd_vel_stamped`'),
    Topic('disturbance', 'geometry_msgs/msg/WrenchStamped', 'default',
          ('mip_run', 'mip_teleop'), ('plant_sim',),
          'a push: a force (N) at the centre of mass and a torque (N m), held for '
          '`disturbance_duration` (a scenario\'s push sets `force.x`, `torque.y`, '
          '`torque.z`)', frame='base_link'),
    Topic('diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', 'default', LOOP_NODES,
          ('state_estimator', 'mip_run', 'mip_view'),
          'one status per node, `mip_balance/<node>`, hardware_id its full name; the keys '
          'are tabled below'),
    Topic('battery_state', 'sensor_msgs/msg/BatteryState', 'default', ('plant_sim',),
          ('balance_controller',),
          'the simulated battery, 20 a sim second: terminal `voltage` (V), `current` (A, '
          'negative discharging), `charge` left and `capacity` (A h), `percentage` (0..1); '
          'the publisher always exists, messages only with a battery; the balance '
          'controller scales its commands by the voltage (`compensation.battery_nominal`)',
          frame='base_link', condition='`battery.capacity > 0`'),
    Topic('robot_markers', 'visualization_msgs/msg/MarkerArray', 'default', ('plant_sim',),
          ('RViz',), 'body, wheels and spokes placed in `odom`, 30 a sim second',
          frame='odom', recorded=False, condition='`publish_markers: true`'),
    Topic('tf', 'tf2_msgs/msg/TFMessage', 'tf', ('plant_sim',), ('RViz',),
          '`odom -> base_link` of the true state', frame='odom -> base_link', recorded=False,
          condition='`publish_markers: true` and tf2_msgs installed'),
)

SERVICES: tuple[Service, ...] = (
    Service('balance_controller/arm', 'std_srvs/srv/SetBool', 'balance_controller',
            ('mip_run', 'mip_teleop', 'mip_view'),
            '`true` arms (refused with the reason unless |pitch| < `arm_max_angle`, the '
            'estimate has converged, `odom` is on time and, with '
            '`compensation.trim_at_rest`, a robot at rest has taught its trim for '
            '`arm_hold_time`); `false` disarms until the next arm request'),
    Service('plant_sim/reset', 'std_srvs/srv/Trigger', 'plant_sim', ('mip_view',),
            'puts the robot back to `initial_state.*` (announced on diagnostics: `resets`, '
            '`reset_first_stamp`)'),
)

FRAMES: tuple[Frame, ...] = (
    Frame('odom', '', 'world-fixed, z up, the origin where the run started; X, Y the '
          'position on the ground'),
    Frame('base_link', 'odom', 'the body at the axle centre, r above the ground: x forward, '
          'y left, z up along the body; oriented q(yaw, pitch), no roll'),
    Frame('left_wheel', 'base_link', 'at (0, +D/2, 0), turned about y by the left joint '
          'angle (URDF, Foxglove, RViz)'),
    Frame('right_wheel', 'base_link', 'at (0, -D/2, 0), turned about y by the right joint '
          'angle'),
)

_DROPPED = tuple(DiagnosticKey(f'dropped_{kind}', 'count', f'messages dropped: stamp {why}')
                 for kind, why in (('zero', 'zero'), ('past', 'too far behind the clock'),
                                   ('future', 'ahead of the clock'),
                                   ('old', 'older than the last pair')))

#: The controllers' cmd_vel input (:class:`mip_control.ros.cmd_vel.CmdVelInbox`).
_CMD_VEL = tuple(DiagnosticKey(f'cmd_vel_{kind}', 'count', f'`cmd_vel` messages {what}')
                 for kind, what in (
                     ('taken', 'taken by the control loop'),
                     ('used', 'obeyed (the newest valid one of a period)'),
                     ('superseded', 'replaced by a newer one within the period'),
                     ('full_queue', '(periods) found with the queue full: the middleware '
                      'dropped more unseen'),
                     ('malformed', 'dropped: not a Twist/TwistStamped'),
                     ('not_finite', 'dropped: a value not finite'),
                     ('stale_stamp', 'dropped: stamped older than `cmd_vel_timeout`'),
                     ('future_stamp', 'dropped: stamped beyond `stamp_tolerance` ahead')))
#: The guard of a sim-time node's clock (:class:`mip_control.ros.sim_clock.ClockGuard`).
_CLOCK = (DiagnosticKey('dropped_clock_future', 'count', '`clock` messages dropped: a jump '
                        'ahead beyond `stamp_tolerance`'),
          DiagnosticKey('dropped_clock_past', 'count', '`clock` messages dropped: a jump '
                        'back not (yet) a new time line'),
          DiagnosticKey('clock_restarts', 'count', 'new time lines adopted (consistent '
                        '`clock` messages after a jump)'))

DIAGNOSTICS: dict[str, tuple[DiagnosticKey, ...]] = {
    'plant_sim': (
        DiagnosticKey('sim_time', 's', 'simulated time'),
        DiagnosticKey('real_time_factor_target', 'x', '`real_time_factor` (0: as fast as '
                      'possible)'),
        DiagnosticKey('real_time_factor_achieved', 'x', 'sim time over wall time since the '
                      'last status'),
        DiagnosticKey('lockstep', '', '`lockstep`'),
        DiagnosticKey('fallen', '', 'the true pitch is beyond `fall_pitch_limit`'),
        DiagnosticKey('on_ground', '', 'the body rests on the ground (`ground_pitch_limit`)'),
        DiagnosticKey('pitch', 'rad', 'true pitch'),
        DiagnosticKey('lockstep_timeouts', 'count', 'periods advanced after '
                      '`lockstep_timeout` without their `wheel_cmd`'),
        DiagnosticKey('command_timeouts', 'count', 'times the input went to zero after '
                      '`command_timeout` without `wheel_cmd`'),
        DiagnosticKey('command_stale', '', 'the input is zero for want of a `wheel_cmd`'),
        DiagnosticKey('saturated', '', 'the last command was clipped at the actuator limit'),
        DiagnosticKey('dropped_messages', 'count', '`wheel_cmd` dropped (NaN, unknown joints, '
                      'undecodable) and non-finite `disturbance`'),
        DiagnosticKey('wheel_cmd_publishers', 'count', 'publishers on `wheel_cmd` (more than '
                      'one: a rogue commander, warned once)'),
        DiagnosticKey('steps', 'count', 'sample periods simulated'),
        DiagnosticKey('resets', 'count', '`plant_sim/reset` calls served'),
        DiagnosticKey('reset_first_stamp', 'ns', 'stamp of the first sample after the last '
                      'reset (the estimator re-initialises on it)'),
        DiagnosticKey('loop_latency_p50_ms', 'ms', 'wall time from a sample going out to its '
                      '`wheel_cmd` coming back, median over the last 60 s (`none` before '
                      'the first)'),
        DiagnosticKey('loop_latency_p99_ms', 'ms', 'the same, 99th percentile: what '
                      '`mip run` and `mip analyze` set beside the delay margin'),
        DiagnosticKey('loop_latency_max_ms', 'ms', 'the same, largest (start-up included)'),
        DiagnosticKey('wheel_slipping', '', 'the wheels slip on the ground (true contact, '
                      '`ground.grip`; always false with the default no-slip ground)'),
        DiagnosticKey('wheel_slip_speed', 'm/s', 'travel speed minus the wheel surface speed '
                      '(true; 0 while the wheels grip)'),
        DiagnosticKey('imu_samples_lost', 'count', 'IMU samples not published '
                      '(`sensors.drop_rate`)'),
    ),
    'state_estimator': (
        DiagnosticKey('updates', 'count', 'estimates published'),
        DiagnosticKey('dropped', 'count', 'messages dropped (bad stamps, undecodable)'),
        *_DROPPED,
        DiagnosticKey('time_restarts', 'count', 'times the sim time started over'),
        DiagnosticKey('reinitialisations', 'count', 'filter restarts (plant reset, '
                      'encoders outside the innovation gate twice)'),
        DiagnosticKey('reinit_reason', '', 'why the last restart'),
        DiagnosticKey('gated_samples', 'count', 'encoder samples left out by the gate'),
        DiagnosticKey('stale_timeout', 's', '`stale_timeout`'),
        DiagnosticKey('input_age', 's', 'node time since the last imu/joint_states pair '
                      '(`none` before the first)'),
        *_CLOCK,
        DiagnosticKey('gyro_bias_y', 'rad/s', 'learnt gyro bias about y', 'once estimating'),
        DiagnosticKey('gyro_bias_z', 'rad/s', 'learnt gyro bias about z', 'once estimating'),
        DiagnosticKey('pitch_std', 'rad', 'standard deviation of the pitch estimate',
                      'once estimating'),
    ),
    'steering_controller': (
        DiagnosticKey('yaw_rate', 'rad/s', 'estimated yaw rate'),
        DiagnosticKey('reference', 'rad/s', 'yaw-rate reference (the shaped `cmd_vel`)'),
        DiagnosticKey('u_delta', 'V or N m', 'differential effort'),
        DiagnosticKey('integral', '', 'integral state of the yaw loop'),
        DiagnosticKey('cmd_vel_timed_out', '', 'no `cmd_vel` for `cmd_vel_timeout`'),
        DiagnosticKey('dropped', 'count', 'messages dropped'),
        *_CMD_VEL,
        *_CLOCK,
        DiagnosticKey('K', '', 'the designed gains'),
    ),
    'balance_controller': (
        DiagnosticKey('state', '', '`disarmed`, `armed` or `tipped`; `idle` when armed but no '
                      '`wheel_cmd` went out for `stale_timeout`'),
        DiagnosticKey('reason', '', 'why the last change of state'),
        DiagnosticKey('u_left', 'V or N m', 'last left command'),
        DiagnosticKey('u_right', 'V or N m', 'last right command'),
        DiagnosticKey('unit', '', '`V` or `N m`'),
        DiagnosticKey('saturated', '', 'the last command hit the output limit'),
        DiagnosticKey('cmd_vel_timed_out', '', 'no `cmd_vel` for `cmd_vel_timeout`'),
        DiagnosticKey('commands', 'count', '`wheel_cmd` published'),
        DiagnosticKey('dropped', 'count', 'messages dropped'),
        *_DROPPED,
        DiagnosticKey('time_restarts', 'count', 'times the sim time started over'),
        DiagnosticKey('estimate_restarts', 'count', 'estimator restarts seen'),
        DiagnosticKey('pitch_std', 'rad', "the estimate's pitch standard deviation (`none` "
                      'before the first)'),
        DiagnosticKey('manual_disarm', '', 'disarmed by request, held until the next arm'),
        *_CMD_VEL,
        *_CLOCK,
        DiagnosticKey('law', '', 'the balance law: `lqr`, `pid` or `mpc` (`balance.law`)'),
        DiagnosticKey('K', '', "the designed gains (the PID cascade's equivalent state "
                      'feedback)'),
        DiagnosticKey('mpc_solves', 'count', 'periods the MPC solved a QP (a constraint bound)',
                      condition=MPC),
        DiagnosticKey('mpc_fallbacks', 'count', 'periods the LQR command stood in for a '
                      'failed or late solve', condition=MPC),
        DiagnosticKey('mpc_status', '', "the last solve's OSQP status", condition=MPC),
        DiagnosticKey('pitch_trim', 'rad', 'the balance-point trim: the pitch offset found '
                      'from the motion, subtracted from the estimate', condition=TRIM),
        DiagnosticKey('input_offset', 'V or N m', "the trim's common-mode input offset, "
                      'subtracted from u_theta', condition=INPUT_OFFSET),
        DiagnosticKey('integral_command', 'V or N m', "the integral action's share of "
                      'u_theta', condition=INTEGRAL),
        DiagnosticKey('battery_voltage', 'V', 'the last `battery_state` voltage (`none` '
                      'before the first)', condition=BATTERY),
        DiagnosticKey('slip', '', 'a wheel slip is detected (the commands backed off)',
                      condition=SLIP),
        DiagnosticKey('slips', 'count', 'slips detected', condition=SLIP),
        DiagnosticKey('slip_accel', 'm/s²', "the speed residual against the model's "
                      'prediction, low-passed', condition=SLIP),
        DiagnosticKey('traction_held', 'count', 'periods the traction control held the '
                      'common-mode command to the contact force the grip carries',
                      condition=TRACTION),
    ),
}

#: The conventions every topic follows, ``(subject, text)``, as docs/interface.md gives them.
CONVENTIONS: tuple[tuple[str, str], ...] = (
    ('Units', 'SI throughout: m, s, rad, kg, N, N m; the actuator command in volts for the '
     'model `mip` (document 000) and in motor N m for `twsbt` (document 003).'),
    ('Axes and signs', 'REP-103: x forward, y left, z up; the pitch is positive leaning '
     'forward (a rotation about +y), the yaw counter-clockwise seen from above. The '
     "documents' own signs are mapped in one place each (`mip_control/models/mip.py`, "
     '`mip_control/models/twsbt.py`).'),
    ('State', '`[x, x_dot, phi, phi_dot, delta, delta_dot]`: distance rolled forward (m), '
     'pitch (rad, 0 upright), yaw (rad) and their rates; the plant adds the world position '
     'X, Y (`mip_control/models/base.py`, `mip_sim/integrator.py`).'),
    ('Orientation', '`q = q_z(delta) q_y(phi)`: yaw, then pitch, no roll '
     '(`mip_control.conventions.quaternion_yaw_pitch` and its inverse `yaw_pitch`).'),
    ('Wheel angles', 'relative to the chassis, as an encoder on the body reads them: the '
     "wheel's angle over the ground minus the pitch; `delta = r (theta_R - theta_L) / D` "
     '(`mip_control.conventions.wheel_angles`).'),
    ('Stamps', 'every message carries the sim time of the sample it comes from: `odom` the '
     'stamp of the `imu`/`joint_states` pair it fused, `steering_cmd` and `wheel_cmd` that of '
     'the `odom` they answer. With `lockstep` plant_sim advances one period only when the '
     '`wheel_cmd` of the current stamp has arrived (four hops), so a run is deterministic. A '
     'stamp the node clock says cannot be right (zero, far behind or ahead) is dropped and '
     'counted (`dropped_*`).'),
    ('Time', 'plant_sim is the time source: it publishes `clock` and runs on the wall clock; '
     'every other node runs on sim time (`use_sim_time`).'),
    ('Namespaces', 'every name is relative: `mip run --namespace robot2` puts the graph '
     'under `/robot2` and remaps `/clock` to `/robot2/clock` for each node, so two robots '
     'share a domain.'),
    ('Wire format', 'the topics marked *bytes* are read and written as CDR bytes by our nodes '
     '(`mip_control/ros/cdr.py`); on the wire they are ordinary messages, in any frame ids '
     'and joint order a sender chooses.'),
    ('Bad messages', 'a `wheel_cmd` with NaN or unknown joint names, a non-finite '
     '`cmd_vel` or `disturbance`, undecodable CDR: dropped, counted on diagnostics, warned '
     'about at most every few seconds.'),
)

#: Topics ``mip record`` records by default, with their types.
RECORDED_TOPICS: dict[str, str] = {t.name: t.type for t in TOPICS if t.recorded}
#: Topics on the best-effort sensor profile.
SENSOR_TOPICS: tuple[str, ...] = tuple(t.name for t in TOPICS if t.qos == 'sensor')


def topic(name: str) -> Topic:
    """The row of a topic by its relative name (``KeyError`` for another)."""
    for t in TOPICS:
        if t.name == name:
            return t
    raise KeyError(name)


def node_name(endpoint: str) -> str:
    """The node of a publisher/subscriber entry (``'mip_prbs (lockstep)'`` -> ``mip_prbs``)."""
    return endpoint.split(' ', 1)[0]


def diagnostic_keys(node: str, absent: tuple[str, ...] = (MPC, *COMPENSATIONS)
                    ) -> tuple[str, ...]:
    """The keys of ``node``'s diagnostics values, in table order, less those whose condition
    is in ``absent`` (by default what the packaged configs leave off: the MPC's and the
    compensations' keys)."""
    return tuple(d.key for d in DIAGNOSTICS[node] if d.condition not in absent)


def plant_loop_latency(values: Mapping[str, str] | None) -> dict[str, float] | None:
    """``{'p50', 'p99', 'max'}`` (ms) of plant_sim's diagnostics values, or ``None`` when
    absent or not measured yet (``none``)."""
    try:
        return {k: float(values[f'loop_latency_{k}_ms']) for k in ('p50', 'p99', 'max')}
    except (KeyError, TypeError, ValueError):
        return None
