"""The parameters of the four nodes: one table per node, the one source of their defaults.

Each node declares its table in a loop (:func:`mip_control.ros.parameters.declare_table`);
``mip model``, ``mip run --set``, the ROS-free closed loop and the docs read the same
tables, and the pure classes take their defaults from here (``defaults(...)``), so a
default is written once. ``read_only`` entries are read at start-up; the others can be
changed at run time with ``ros2 param set`` (the node validates the whole new set, then
rebuilds what depends on it).

Every node also declares the robot description: ``model`` and the selected model's
physical parameters (:data:`MODEL`, expanded by :mod:`mip_control.models.registry`);
plant_sim and state_estimator declare the sensor description (:data:`SENSORS`).

No rclpy here.
"""
from __future__ import annotations

import math

from mip_control.parameters.spec import REQUIRED, ParamSpec, by_name

__all__ = ['MODEL', 'SENSORS', 'DRIVE', 'CONTROL_RATE', 'STAMP_TOLERANCE', 'CMD_VEL_TIMEOUT',
           'CMD_VEL_STAMPED', 'PLANT_SIM', 'STATE_ESTIMATOR', 'BALANCE_CONTROLLER',
           'STEERING_CONTROLLER', 'PRBS', 'TELEOP', 'NODE_TABLES', 'NODE_NAMES', 'STATE8_NAMES',
           'DRIVER_FAULTS', 'BALANCE_LAWS', 'HELPER_TABLES', 'PACKAGE_NODES', 'group',
           'node_table', 'uses_model']

P = ParamSpec

#: The model selector; the selected model adds its physical parameters after it.
MODEL = P('model', REQUIRED, "dynamic model: 'mip' (document 000) or 'twsbt' (document 003), "
          'or any model registered in mip_control.models', kind='string', read_only=True)

#: Control and sensor rate, shared by plant_sim and the controllers.
CONTROL_RATE = P('sensor_rate', 200.0, 'sensor sample and control rate', 'Hz', 1.0, 1e4,
                 read_only=True)

#: Stamps further than this from the node's clock are dropped (zero, far past, far future).
STAMP_TOLERANCE = P('stamp_tolerance', 1.0, 'a message stamped further than this from the '
                    "node's clock (zero, far past, far future) is dropped and counted", 's',
                    1e-3, 1e6, read_only=True)

#: Sensor description (under ``/**``: the plant simulates it, the estimator models it).
SENSORS = (
    P('sensors.imu_height', 0.10, 'IMU height above the wheel axis along body z', 'm',
      -10.0, 10.0, read_only=True),
    P('sensors.gyro_noise_std', 0.002, 'gyro white noise per sample, every axis', 'rad/s',
      0.0, 100.0, read_only=True),
    P('sensors.accel_noise_std', 0.04, 'accelerometer white noise per sample, every axis',
      'm/s^2', 0.0, 1000.0, read_only=True),
    P('sensors.gyro_bias', [0.0, 0.0, 0.0], 'constant gyro bias per body axis [x, y, z]',
      'rad/s', -100.0, 100.0, read_only=True, length=3),
    P('sensors.accel_bias', [0.0, 0.0, 0.0], 'constant accelerometer bias per body axis '
      '[x, y, z]', 'm/s^2', -100.0, 100.0, read_only=True, length=3),
    P('sensors.gyro_bias_random_walk', 0.0, 'gyro bias random walk; 0 keeps the bias '
      'constant', 'rad/s/sqrt(s)', 0.0, 100.0, read_only=True),
    P('sensors.encoder_ticks_per_rev', 4096.0, 'encoder counts per wheel revolution '
      '(0: no quantisation)', 'counts', 0.0, 1e9, read_only=True),
    P('sensors.latency', 0.0, 'measurement delay, rounded to whole sample periods', 's',
      0.0, 10.0, read_only=True),
    P('sensors.imu_misalignment', [0.0, 0.0], 'mounting misalignment [roll, pitch] of the '
      'IMU frame against base_link (Z-Y-X angles); gyro and accelerometer read in the '
      'rotated frame', 'rad', -0.5, 0.5, read_only=True, length=2),
    P('sensors.gyro_scale_error', [0.0, 0.0, 0.0], 'gyro scale-factor error per IMU axis '
      '[x, y, z]: reads (1 + e) times the rate (0: none)', '', -0.5, 0.5, read_only=True,
      length=3),
    P('sensors.accel_scale_error', [0.0, 0.0, 0.0], 'accelerometer scale-factor error per '
      'IMU axis [x, y, z]: reads (1 + e) times the specific force (0: none)', '', -0.5, 0.5,
      read_only=True, length=3),
    P('sensors.gyro_range', 0.0, 'gyro full-scale range: each axis reads within +-range '
      '(saturation; 0: unlimited)', 'rad/s', 0.0, 1e4, read_only=True),
    P('sensors.drop_rate', 0.0, 'fraction of IMU samples lost (seeded Bernoulli draws, '
      'independent of the noise): plant_sim does not publish them and the closed loop '
      'has no estimate that period (0: none)', '', 0.0, 0.5, read_only=True),
    P('sensors.gyro_lowpass_hz', 0.0, "corner frequency of the gyro's on-chip digital "
      'low-pass (DLPF; first order at the sample rate, the noise std is before it); at most '
      'sensor_rate / 2; simulated by plant_sim, not modelled by the estimator (0: off)', 'Hz',
      0.0, 5e3, read_only=True),
    P('sensors.accel_lowpass_hz', 0.0, "corner frequency of the accelerometer's on-chip "
      'digital low-pass (DLPF; first order at the sample rate, the noise std is before it); '
      'at most sensor_rate / 2; simulated by plant_sim, not modelled by the estimator (0: '
      'off)', 'Hz', 0.0, 5e3, read_only=True),
)

#: The mistakes plant_sim's simulated driver can make (``driver_faults``; what each does:
#: :mod:`mip_sim.driver_faults`).
DRIVER_FAULTS = ('imu_z_flipped', 'imu_x_flipped', 'gyro_deg_per_s', 'wheels_swapped',
                 'left_encoder_reversed', 'wall_clock_stamps', 'half_rate',
                 'joint_states_late', 'wrong_frame_id')

#: Plant state components of ``initial_state.*`` (the state order of docs/interface.md
#: plus world X, Y).
STATE8_NAMES = ('x', 'x_dot', 'phi', 'phi_dot', 'delta', 'delta_dot', 'X', 'Y')
_STATE_UNITS = {'x': 'm', 'x_dot': 'm/s', 'phi': 'rad', 'phi_dot': 'rad/s', 'delta': 'rad',
                'delta_dot': 'rad/s', 'X': 'm', 'Y': 'm'}

#: The non-ideal drive of plant_sim (:mod:`mip_sim.drive`), every entry off by default.
DRIVE = (
    P('drive.coulomb_torque', 0.0, 'Coulomb friction torque of each drive, motor/gear side '
      '(relative wheel-body motion), referred to the wheel; 0 = none', 'N m', 0.0, 1e3,
      read_only=True),
    P('drive.breakaway_torque', 0.0, 'static (break-away) friction torque of each drive, '
      '>= drive.coulomb_torque; 0 = equal to the Coulomb torque', 'N m', 0.0, 1e3,
      read_only=True),
    P('drive.backlash', 0.0, 'gear backlash of each drive: total free play between motor '
      'and wheel, referred to the wheel; 0 = none', 'rad', 0.0, 1.0, read_only=True),
    P('battery.capacity', 0.0, 'battery capacity (voltage-driven model); 0 = ideal source, '
      'the requested volts are delivered', 'A h', 0.0, 1e4, read_only=True),
    P('battery.full_voltage', 12.6, 'open-circuit voltage at full charge', 'V', 0.0, 1e3,
      low_open=True, read_only=True),
    P('battery.empty_voltage', 9.9, 'open-circuit voltage at empty (below full_voltage); '
      'linear in the charge between', 'V', 0.0, 1e3, read_only=True),
    P('battery.internal_resistance', 0.0, 'battery internal resistance (sag = current x '
      'resistance)', 'ohm', 0.0, 1e3, read_only=True),
    P('battery.initial_charge', 1.0, 'state of charge at start-up and on plant_sim/reset',
      '', 0.0, 1.0, read_only=True),
    P('driver.pwm_bits', 0, 'PWM resolution of the motor driver (voltage-driven model); '
      '0 = continuous', 'bits', 0, 24, read_only=True),
    P('driver.deadzone', 0.0, 'deadzone of the motor driver (voltage-driven model): a '
      'request below it in magnitude delivers 0 V, one at or above it is delivered as '
      'asked (not shifted); 0 = none', 'V', 0.0, 1e3, read_only=True),
)

PLANT_SIM = (
    MODEL, CONTROL_RATE, *SENSORS,
    P('physics_rate', 1000.0, 'fixed-step RK4 rate, an integer multiple of sensor_rate',
      'Hz', 1.0, 1e6, read_only=True),
    P('real_time_factor', 1.0, 'sim seconds per wall second; 0 = as fast as possible', '',
      0.0, 1000.0),
    P('lockstep', False, 'advance one period only after the wheel_cmd stamped with the '
      'last sensor stamp (or lockstep_timeout)'),
    P('paused', False, 'hold the simulation at the current sample; a plant started paused '
      'publishes nothing until unpaused (a runner starts it so and unpauses it once its '
      'clients are up)'),
    P('lockstep_timeout', 1.0, 'wall time to wait for the lockstep wheel_cmd before '
      'holding the last command', 's', 1e-3, 3600.0),
    P('command_timeout', 0.25, 'sim time after which a wheel_cmd is stale and the input is '
      'zero (0 V / 0 N m; 0 = never)', 's', 0.0, 3600.0, read_only=True),
    P('seed', 0, 'seed of the sensor noise', '', 0, 2 ** 31 - 1, read_only=True),
    *(P(f'initial_state.{n}', 0.0, f'initial {n} (REP-103), at start-up and on '
        'plant_sim/reset', _STATE_UNITS[n]) for n in STATE8_NAMES),
    P('ground.slope', 0.0, 'constant ground slope along the heading (+ uphill ahead): '
      'gravity tilted in the sagittal plane, x measured along the slope, pitch against the '
      'vertical; refused where the robot cannot stand (mip_sim.ground)', 'rad', -1.0, 1.0,
      read_only=True),
    P('ground.grip', math.inf, 'friction coefficient mu of the wheel-ground contact: beyond '
      'mu times the weight the wheels slip (wheel rotation apart from travel); .inf: the '
      "no-slip model of the documents; 0: ice", '', 0.0, None, read_only=True, infinite=True),
    P('ground_pitch_limit', 1.55, '|pitch| where the body rests on the ground; >= pi: no '
      "ground (a free pendulum, for the document's hanging experiments)", 'rad', 0.01, 10.0,
      read_only=True),
    P('fall_pitch_limit', 0.9, "|pitch| beyond which diagnostics say 'fallen'", 'rad', 0.0,
      math.pi),
    P('auto_reset_after_fall', False, 'reset automatically after a fall'),
    P('auto_reset_delay', 2.0, 'sim time fallen before the automatic reset', 's', 0.0,
      3600.0),
    P('disturbance_duration', 0.1, 'sim time a disturbance wrench is applied', 's', 0.0,
      3600.0, read_only=True),
    P('held', False, 'body held upright in the air, wheels spinning free (motor '
      'identification, document 000 section 4.2)', read_only=True),
    P('stand', '', "identification rig (mip_sim/stand.py): 'axle' the axle fixed and the "
      "wheels locked to the stand, the body swinging about the axle (swing and hold "
      "experiments); 'upright' the body held upright by hand, wheels on the ground (spin "
      "experiment); '' none", choices=('', 'axle', 'upright'), read_only=True),
    P('publish_markers', False, 'publish robot_markers (visualization_msgs/MarkerArray, '
      'frame odom, 30 per sim second) for RViz, and tf odom -> base_link where tf2_msgs '
      'is installed', read_only=True),
    *DRIVE,
    P('driver_faults', [], 'mistakes the simulated driver makes on imu and joint_states, '
      'for testing mip doctor (mip_sim.driver_faults): imu_z_flipped (accelerometer and '
      'gyro z negated), imu_x_flipped (accelerometer and gyro x negated), gyro_deg_per_s '
      '(gyro in deg/s), wheels_swapped (left and right encoders swapped), '
      'left_encoder_reversed (left encoder counts backwards), wall_clock_stamps (stamps on '
      'the wall clock under sim time), half_rate (imu and joint_states at half '
      'sensor_rate), joint_states_late (joint_states 20 ms after the imu of its stamp), '
      'wrong_frame_id (imu frame_id imu_link); [] = the correct driver', kind='string_array',
      read_only=True, choices=DRIVER_FAULTS),
)

_FILTER = (
    P('filter.initial_bias_std', 0.02, 'prior std of each gyro bias', 'rad/s', 0.0, 10.0,
      read_only=True),
    P('filter.initial_pitch_std', 0.01, 'prior std of the first (accelerometer-only) pitch',
      'rad', 0.0, 10.0, read_only=True),
    P('filter.initial_speed_std', 0.1, 'prior std of the speed at (re-)initialisation',
      'm/s', 0.0, 100.0, read_only=True),
    P('filter.bias_random_walk', 1.0e-6, 'gyro bias random walk of the filter',
      'rad^2/s^3', 0.0, 1.0, read_only=True),
    P('filter.pitch_process_noise', 1.0e-6, 'extra pitch and yaw random walk (gyro scale '
      'error, latency)', 'rad^2/s', 0.0, 1.0, read_only=True),
    P('filter.accel_floor', 0.3, 'unmodelled accelerometer error per sample (vibration)',
      'm/s^2', 0.0, 100.0, read_only=True),
    P('filter.adaptive_gain', 0.5, 'extra accelerometer noise per m/s^2 of | |f| - g | '
      '(violent motion)', '', 0.0, 100.0, read_only=True),
    P('filter.yaw_encoder_std', 0.002, 'encoder yaw noise for wheel slip, on top of '
      'quantisation', 'rad', 0.0, 10.0, read_only=True),
    P('filter.travel_encoder_std', 1.0e-4, 'encoder travel noise for wheel slip, on top of '
      'quantisation', 'm', 0.0, 10.0, read_only=True),
    P('filter.reinit_pitch_std', 0.05, 'prior std of the pitch at a re-initialisation (the '
      'robot may be accelerating when it was moved: an error of about a/g)', 'rad', 0.0,
      10.0, read_only=True),
    P('filter.innovation_gate', 10.0, 'encoder readings further than this many standard '
      'deviations from the prediction are left out; two in a row re-initialise the filters '
      '(the robot was moved or reset); 0 turns the gate off', 'sigma', 0.0, 1e6,
      read_only=True),
    P('filter.slip_keeps_pitch', False, 'a restart by the innovation gate (the wheels '
      'slipped or were moved) keeps the inertial pitch, gyro bias and IMU speed with their '
      'covariance and re-bases only travel and yaw on the encoders; the accelerometer\'s '
      'pitch, read as if at rest, is off by a/g while the base accelerates (unless the gyro '
      'reached sensors.gyro_range since the filters started)', read_only=True),
)

STATE_ESTIMATOR = (
    MODEL, *SENSORS,
    P('stale_timeout', 0.1, 'no imu+joint_states pair for this long (node clock) -> stale',
      's', 1e-3, 3600.0, read_only=True),
    P('max_gap', 0.5, 'a pair further than this from the previous one re-initialises the '
      'filters', 's', 1e-3, 3600.0, read_only=True),
    P('buffer_size', 20, 'unpaired messages kept per topic', '', 1, 100000, read_only=True),
    STAMP_TOLERANCE,
    P('diagnostics_period', 1.0, 'diagnostics publishing period', 's', 1e-3, 3600.0,
      read_only=True, low_open=True),
    *_FILTER,
)


#: cmd_vel settings shared by both controllers (one ``--set cmd_vel_timeout=...`` sets both).
CMD_VEL_TIMEOUT = P('cmd_vel_timeout', 0.5, 'cmd_vel older than this ramps the reference to '
                    'zero; 0 disables', 's', 0.0, 3600.0)
CMD_VEL_STAMPED = P('cmd_vel_stamped', False, 'subscribe cmd_vel as '
                    'geometry_msgs/TwistStamped instead of Twist', read_only=True)


def _cmd_vel(limit: ParamSpec, rate: ParamSpec) -> tuple[ParamSpec, ...]:
    return (limit, rate, CMD_VEL_TIMEOUT, CMD_VEL_STAMPED)


#: The balance laws of ``balance.law`` (:mod:`mip_control.control.law_choice` builds them).
BALANCE_LAWS = ('lqr', 'pid', 'mpc')

_LAWS = (
    P('balance.law', 'lqr', "balance law: 'lqr', the discrete LQR of balance.gain_mode; "
      "'pid', the cascade of a pitch PD loop (D on the gyro rate) inside a speed PI loop "
      "(balance.pid.*); 'mpc', a constrained MPC on the LQR's model and weights with hard "
      'input limits and a soft lean bound (balance.mpc.*; falls back to the LQR command '
      'for a period the solver fails). All three track the shaped speed reference with '
      'its feed-forward. Set at start-up, or at run time while disarmed (refused while '
      'armed)', kind='string'),
    P('balance.pid.gain_mode', 'rule', "'rule': gains shaped on the linear model by "
      "balance.pid.crossover and balance.pid.phase_margin; 'manual': balance.pid.gains as "
      'given (must stabilise the model)', choices=('rule', 'manual')),
    P('balance.pid.crossover', [3.0, 10.0], 'rule: [inner crossover per unstable pole of '
      'the balance subsystem, inner crossover / outer crossover]', '', 0.0, 1e3, length=2,
      low_open=True),
    P('balance.pid.phase_margin', [75.0, 50.0], 'rule: phase margin of [the inner pitch '
      'loop, the outer speed loop] at its crossover', 'deg', 0.0, 89.0, length=2,
      low_open=True),
    P('balance.pid.gains', [0.0, 0.0, 0.0, 0.0], "manual gains [kp (per rad of pitch "
      'error), kd (per rad/s of pitch rate), kp_v (rad of pitch target per m/s of speed '
      "error), ki_v (rad per m of its integral)], each >= 0 (gain_mode 'manual'; the law "
      "applies the model's signs)", '', 0.0, 1e12, length=4),
    P('balance.pid.max_pitch_target', 0.3, 'output limit of the speed loop: the largest '
      'pitch target it sets (the speed integral stops while it holds there)', 'rad', 0.0,
      math.pi / 2, low_open=True),
    P('balance.mpc.horizon', 0.3, 'prediction horizon (at least one control period)', 's',
      0.0, 10.0, low_open=True),
    P('balance.mpc.moves', 8, 'free input corrections over the horizon, on blocks growing '
      'quadratically from one period (the constraints are imposed at their boundaries)', '',
      1, 1000),
    P('balance.mpc.lean_limit', 0.15, 'soft bound on |pitch| over the horizon', 'rad', 0.0,
      math.pi / 2, low_open=True),
    P('balance.mpc.lean_weight', 100.0, 'price of exceeding balance.mpc.lean_limit per '
      'period: this many times the cost of the whole input range, per lean_limit of excess '
      '(linear plus quadratic)', '', 0.0, 1e9, low_open=True),
    P('balance.mpc.max_iter', 400, 'OSQP iterations per period; beyond them the LQR command '
      'is used for the period and counted', '', 1, 100000),
    P('balance.mpc.time_limit', 0.0, 'OSQP wall-time limit per period, beyond which the LQR '
      'command is used and counted (0: none; a limit makes runs depend on the machine, '
      'so simulations leave it at 0)', 's', 0.0, 1.0),
)

#: The compensations of a real robot's non-idealities (:mod:`mip_control.control.compensation`).
_COMPENSATION = (
    P('compensation.trim', False, 'balance-point trim: the pitch the law balances on is the '
      "estimate less a trim, an observer of a constant pitch offset from the design model's "
      'one-period prediction of the speed and the pitch rate (a crooked IMU or an '
      'off-centre mass then leaves no position offset, and no run-away at the '
      'max_position_error clamp); it learns while the reference stands and the robot is '
      'within 0.05 rad of upright'),
    P('compensation.trim_slowdown', 10.0, "the trim's forgetting time over 1 / p, p the "
      "model's unstable open-loop pole (its memory starts at 1 / (slowdown p))", '', 1.0,
      1e6),
    P('compensation.trim_prior', 0.0, "the trim's prior memory k0 dt (the first samples' "
      'weight: one sample moves the trim by at most dt / (k0 dt + dt) of its residual); 0: '
      'the rule 1 / (trim_slowdown p)', 's', 0.0, 1e6),
    P('compensation.trim_limit', 0.15, 'largest |trim|', 'rad', 0.0, math.pi / 2,
      low_open=True),
    P('compensation.trim_at_rest', False, "the trim's observer learns while disarmed "
      'too, from the robot at rest (no command, |speed| below 0.01 m/s, trimmed pitch '
      'within 0.1 rad), and arming a robot at rest (on request or automatically) waits '
      'until it has learnt from arm_hold_time of rest, then keeps it: a robot released '
      'where it balances (held there, or standing still) arms on its own balance point; '
      'a robot in motion arms at once and its trim starts afresh; needs compensation.trim'),
    P('compensation.input_offset', False, "the trim's observer also estimates a constant "
      'offset of the common-mode input (a slope\'s pull, the drive\'s mean friction) from '
      'the same two rows, and the command is given less it: the pitch offset is then not '
      'thrown by input-like errors, and a slope is held at its lean with no position '
      'error; needs compensation.trim'),
    P('compensation.input_offset_limit', 2.0, 'largest |input offset| (model units: V or '
      'N m)', '', 0.0, 1e6),
    P('compensation.integral', False, 'integral action on the position error: u_i = '
      '-(K_x / T_i) times its integral, added to the law\'s command (holds position '
      'against a constant force along x, a slope)'),
    P('compensation.integral_time', 0.0, 'T_i of the integral action; 0: the T_i that makes '
      'the slowest closed-loop pole fastest (a start-up error if the loop is not stable)',
      's', 0.0, 1e6),
    P('compensation.integral_limit', 2.0, 'clamp of the integral command (model units: V '
      'or N m)', '', 0.0, 1e6),
    P('compensation.deadzone', 0.0, 'friction/deadzone compensation added to each wheel\'s '
      'command, u0 sign(u) (u / band inside compensation.deadzone_band), in the model\'s '
      'input unit (V for mip, N m for twsbt); 0: off', 'V or N m', 0.0, 1e3),
    P('compensation.deadzone_band', 0.1, 'command band about 0 where the deadzone '
      'compensation rises linearly (no chatter at rest); 0: a bare sign', 'V or N m', 0.0,
      1e3),
    P('compensation.battery_nominal', 0.0, 'battery compensation from battery_state: the '
      'voltage at which the driver delivers the requested volts; commands are scaled by '
      'nominal / measured and limited to actuator.limit times measured / nominal; 0: off',
      'V', 0.0, 1e4),
    P('compensation.slip_threshold', 0.0, 'slip detection: the wheel speed against the '
      "design model's one-period prediction, as an acceleration (low-passed with "
      'compensation.slip_filter), from unsaturated periods; beyond this, or the estimator '
      'starting over while armed, a slip (diagnostics), commands scaled by '
      'compensation.slip_backoff; 0: off', 'm/s^2', 0.0, 1e6),
    P('compensation.slip_filter', 0.02, 'time constant of the slip residual\'s low-pass',
      's', 0.0, 10.0),
    P('compensation.slip_hold', 0.2, 'the backoff lasts this long after the last slipping '
      'sample', 's', 0.0, 3600.0),
    P('compensation.slip_backoff', 0.5, 'factor on the commands as sent (the law\'s and '
      'the limit) while a slip is detected',
      '', 0.0, 1.0),
    P('compensation.traction_grip', 0.0, 'traction control for a ground of this grip mu: '
      'the common-mode command is clamped so that the contact force it asks of the tyres on '
      'the design model stays within mu m_t g (the tyres keep gripping, the estimate keeps '
      'the body\'s motion), and the speed reference accelerates at most '
      'compensation.traction_accel_share times mu g; the position integral holds while '
      'clamped; 0: off', '', 0.0, 10.0),
    P('compensation.traction_accel_share', 0.25, 'share of the grip\'s acceleration mu g '
      'the speed reference may use with compensation.traction_grip (the rest is for the '
      'lean\'s transients and balancing)', '', 0.0, 1.0),
)

BALANCE_CONTROLLER = (
    MODEL, CONTROL_RATE, *_LAWS, *_COMPENSATION,
    P('balance.gain_mode', 'bryson', "'bryson': LQR with Bryson's weights from "
      "balance.max_deviation and the actuator's range; 'lqr': LQR from balance.Q and "
      "balance.R; 'manual': balance.K as given (must stabilise the model)",
      choices=('bryson', 'lqr', 'manual')),
    P('balance.max_deviation', [0.5, 0.5, 0.15, 5.0], "Bryson's rule: largest acceptable "
      'deviation from the reference of [position (m), speed (m/s), pitch (rad), pitch rate '
      '(rad/s)], each costing as much as the whole common-mode range 2 actuator.limit: '
      'Q = diag(1/e^2), R = 1/(2 actuator.limit)^2', '', 0.0, 1e6, length=4, low_open=True),
    P('balance.Q', [10.0, 20.0, 10.0, 1.0], "LQR state weights on [x error, speed error, "
      "pitch, pitch rate] (gain_mode 'lqr')", '', 0.0, 1e12, length=4),
    P('balance.R', 1.0, "LQR weight on u_theta = u_L + u_R (gain_mode 'lqr')", '', 0.0,
      1e12, low_open=True),
    P('balance.K', [0.0, 0.0, 0.0, 0.0], 'manual gains, u_theta = -K [x_err, v_err, '
      "phi_err, phi_dot_err] (gain_mode 'manual')", '', -1e12, 1e12, length=4),
    P('max_position_error', 0.1, 'clamp of the position error (limits the catch-up '
      'overshoot)', 'm', 0.0, 1e6),
    P('max_lean', 0.145, 'lean the speed reference may ask for: its acceleration is at most '
      'the steady acceleration of the model at this pitch (about max_lean / kappa, kappa the '
      'lean per m/s^2)', 'rad', 0.0, math.pi / 2, low_open=True),
    P('max_rollback', 0.05, 'speed at which the wheels may run against a speed step while '
      'the robot leans into it (the non-minimum-phase zero of the wheel speed): bounds the '
      "rising jerk of the reference", 'm/s', 0.0, 1e3, low_open=True),
    P('max_jerk', 10.0, 'jerk limit of the speed reference', 'm/s^3', 0.0, 1e6,
      low_open=True),
    P('reference_smoothing', 0.05, 'time constant of the first-order filter on the shaped '
      'motion: its snap, hence the feed-forward input, stays finite (0: none)', 's', 0.0,
      10.0),
    P('stale_timeout', 0.5, 'no odom for this long (node clock): disarm; shorter gaps are '
      'bridged (prediction_horizon, then the last command decays)', 's', 0.0, 3600.0,
      read_only=True, low_open=True),
    P('prediction_horizon', 0.25, 'during a gap in odom, keep balancing on the model '
      'prediction for this long', 's', 0.0, 3600.0),
    P('command_decay', 0.1, 'after the prediction horizon, the last command decays with '
      'this time constant until stale_timeout', 's', 1e-3, 3600.0),
    STAMP_TOLERANCE,
    P('tip_over_angle', 0.85, 'disarm (tipped) beyond this |pitch|', 'rad', 0.0, math.pi),
    P('arm_max_angle', 0.5, 'the arm service refuses beyond this |pitch|', 'rad', 0.0,
      math.pi),
    P('arm_max_pitch_std', 0.02, 'arm only on a converged estimate: pitch std (from the '
      'odom covariance) at most this (the estimator starts at filter.initial_pitch_std at '
      'rest, at filter.reinit_pitch_std after the robot was moved)', 'rad', 0.0, math.pi,
      low_open=True),
    P('auto_arm', True, 'arm when held within arm_hold_angle of upright for arm_hold_time'),
    P('arm_hold_angle', 0.05, '|pitch| band for automatic arming (and the soft start: '
      'soft_start_angle)',
      'rad', 0.0, math.pi),
    P('arm_hold_time', 1.0, 'time held upright before automatic arming', 's', 0.0, 3600.0),
    P('saturation_timeout', 0.4, 'disarm after this long of continuous balance saturation',
      's', 0.0, 3600.0),
    P('soft_start_time', 0.7, 'ramp of the output limit after arming (near upright)', 's',
      0.0, 3600.0),
    P('soft_start_angle', 0.0, '|pitch| band of the soft start: beyond it the full limit at '
      'once (a robot already falling); 0: arm_hold_angle', 'rad', 0.0, math.pi),
    *_cmd_vel(P('max_speed', 1.0, 'limit of cmd_vel linear.x', 'm/s', 0.0, 1e3),
              P('max_accel', 1.0, 'acceleration limit of the speed reference (max_lean '
                'may give a lower one)', 'm/s^2', 0.0, 1e3)),
)

STEERING_CONTROLLER = (
    MODEL, CONTROL_RATE,
    P('steering.gain_mode', 'bryson', "'bryson': LQR with Bryson's weights from "
      "steering.max_deviation and the actuator's range; 'lqr': from steering.Q and "
      'steering.R', choices=('bryson', 'lqr')),
    P('steering.max_deviation', [24.0, 4.8], "Bryson's rule: [yaw-rate error (rad/s), its "
      'integral (rad)] that may each take the whole steering share actuator.limit: Q = '
      'diag(1/e^2), R = 1/actuator.limit^2', '', 0.0, 1e6, length=2, low_open=True),
    P('steering.Q', [1.0, 1.0], 'LQR weights on [yaw-rate error, integral of the yaw-rate '
      "error] (gain_mode 'lqr')", '', 0.0, 1e12, length=2),
    P('steering.R', 0.1, "LQR weight on u_delta = u_R - u_L (gain_mode 'lqr')", '', 0.0,
      1e12, low_open=True),
    P('integral_limit', 0.5, 'clamp of the yaw-rate error integral', 'rad', 0.0, 1e6),
    STAMP_TOLERANCE,
    *_cmd_vel(P('max_yaw_rate', 1.5, 'limit of cmd_vel angular.z', 'rad/s', 0.0, 1e3),
              P('max_yaw_accel', 3.0, 'slope limit of the yaw-rate reference', 'rad/s^2',
                0.0, 1e3)),
)

#: The PRBS source of ``mip identify --experiment`` (node ``mip_prbs``; not one of the four).
PRBS = (
    P('sample_time', 0.04, 'PRBS bit time (document 000 section 4.2: 0.04 s)', 's', 1e-4,
      3600.0, read_only=True),
    P('amplitude', 6.0, 'PRBS levels +-amplitude', 'V', 0.0, 1000.0, read_only=True),
    P('seed', 0, 'PRBS seed (the phase of the sequence)', '', 0, 2 ** 31 - 1, read_only=True),
    P('order', 11, 'LFSR length m: period 2^m - 1 bits', '', 2, 32, read_only=True),
    P('lockstep', False, 'answer each joint_states sample (stamped like it) instead of a '
      'timer', read_only=True),
)

#: The teleop of ``mip teleop`` (node ``mip_teleop``; not one of the four).
TELEOP = (
    P('rate', 20.0, 'cmd_vel publication rate', 'Hz', 0.1, 1000.0),
    P('stamped', False, 'publish geometry_msgs/TwistStamped instead of Twist',
      read_only=True),
    P('frame_id', 'base_link', 'frame of a TwistStamped', read_only=True),
)

#: Node name -> its table, in the order the closed loop runs them.
NODE_TABLES: dict[str, tuple[ParamSpec, ...]] = {
    'plant_sim': PLANT_SIM,
    'state_estimator': STATE_ESTIMATOR,
    'steering_controller': STEERING_CONTROLLER,
    'balance_controller': BALANCE_CONTROLLER,
}
NODE_NAMES = tuple(NODE_TABLES)

#: The package's other nodes that may read a params file, and what they declare: the PRBS
#: source of ``mip identify --experiment``, ``mip teleop``, ``mip record`` (its
#: ``cmd_vel_stamped``), the live view and ``mip run``'s director (rclpy's own only).
HELPER_TABLES: dict[str, tuple[ParamSpec, ...]] = {
    'mip_prbs': PRBS,
    'mip_teleop': TELEOP,
    'mip_record': (CMD_VEL_STAMPED,),
    'mip_view': (),
    'mip_run': (),
}
#: Every node of mip_balance by name: a params file section naming none of them is another
#: package's (:func:`mip_control.config.check_sections`).
PACKAGE_NODES: dict[str, tuple[ParamSpec, ...]] = {**NODE_TABLES, **HELPER_TABLES}

for _table in NODE_TABLES.values():          # names unique within a node
    by_name(_table)


def node_table(node: str) -> tuple[ParamSpec, ...]:
    """The table of ``node`` (one of :data:`NODE_NAMES`)."""
    try:
        return NODE_TABLES[node]
    except KeyError:
        raise KeyError(f"unknown node {node!r} (one of {', '.join(NODE_NAMES)})") from None


def uses_model(table) -> bool:
    """Whether a table declares the robot description (:data:`MODEL`)."""
    return any(s is MODEL for s in table)


def group(table, prefix: str) -> tuple[ParamSpec, ...]:
    """The entries of ``table`` whose names start with ``prefix`` (e.g. ``'filter.'``)."""
    return tuple(s for s in table if s.name.startswith(prefix))
