# A REAL TRANSPORTER: config/twsbt.yaml with the non-idealities of a real machine
# (issue 19). Same robot as twsbt.yaml; plant_sim adds drive friction and stiction.
# The controllers are designed as in twsbt.yaml.
#
# mip_balance parameters for the Two-Wheel Self-Balancing Transporter of document 003.
# ROS 2 params file: `ros2 run mip_balance <node> --ros-args --params-file config/twsbt.yaml`.
#
# The document gives only the rider (80 kg, 1.80 m, a cylinder of height 2L) and the
# results: balance poles (27) 0, 2.3267, -2.3315, -0.0167 and steering transfer function
# (28) 7.2 / (s (s + 0.09861)). Every other value below is ASSUMED (with its rationale) or
# FITTED. The fit is closed-form (mip_control/twsbt_fit.py, fit_twsbt): with the assumed
# values it solves the coefficients of the balance characteristic polynomial for
# J_theta_P, J_m/rho^2 and psi/rho^2, the steering gain for rho and the steering pole for
# J_delta_P. `mip model --config config/twsbt.yaml` prints the poles and the transfer
# function beside (27) and (28); test/test_twsbt.py re-runs the fit and checks both.
#
# Why a small wheel: the fit needs J_m/rho^2 <= psi/(0.09861 rho^2), i.e. the steering pole
# (28) is at most psi/J_m once (27) holds. For Segway-PT-sized wheels (r >= 0.15 m) that
# bound is below 0.0986 for every positive J_delta_P, so (27) and (28) together are only
# reachable with hoverboard-sized wheels (r ~ 0.06-0.12 m) and a heavy wheel/platform mass.
/**:
  ros__parameters:
    model: twsbt               # document 003: torque-driven, Lagrangian model (13)-(17)
    g: 9.81                    # g, m/s^2
    rider:
      m_P: 80.0                # m_P, rider mass, kg (document 003, "80kg")
      height: 1.80             # 2L, rider height, m (document 003, "1.80m"; L = 0.90 m, eq. 9)
      J_theta_P: 89.0856       # J_thetaP, rider pitch inertia, kg m^2. FITTED to (27).
                               #   (eq. 9 with h = 1.80 m gives m_P h^2/3 = 86.4: within 3 %)
      J_delta_P: 1.84274       # J_deltaP, rider yaw inertia, kg m^2. FITTED to the pole of (28)
                               #   (a 80 kg cylinder of radius 0.2 m: 1.6 kg m^2)
    wheel:
      r: 0.085                 # r, wheel radius, m. ASSUMED: 6.5-inch hoverboard-class wheel
      m_w: 30.0                # m_w, mass per wheel, kg. ASSUMED: 4 kg hub wheel plus half of a
                               #   52 kg platform and battery (the model has no base body)
      J_w: 0.01445             # J_w, wheel inertia, kg m^2. ASSUMED: 4 kg disc, r = 0.085 m
      D: 0.5                   # D, wheel distance, m. ASSUMED: platform width
    drive:
      rho: 0.179574            # rho, wheel/motor rotation ratio (1:5.57). FITTED to the gain 7.2 of (28)
      J_m: 0.000805329         # J_m, motor rotor inertia, kg m^2. FITTED to (27)
      psi: 0.000418101         # psi, viscous friction at the motor, N m s/rad. FITTED to (27)
    actuator:
      limit: 15.0              # ASSUMED: peak motor torque per wheel, N m (84 N m at the wheel)
    use_sim_time: true         # every node runs on /clock from plant_sim (plant_sim overrides)
    sensor_rate: 200.0         # ASSUMED: Hz, sensor and control rate (SPEC default)
    sensors:                   # ASSUMED: none of the sensor values are in the document
      imu_height: 0.10         # m, IMU above the wheel axis along body z (in the platform,
                               #   just above the axle)
      gyro_noise_std: 0.002    # rad/s per sample, every axis (MEMS class, ~0.005 deg/s/sqrt(Hz)
                               #   over 100 Hz is 0.001; doubled for vibration)
      accel_noise_std: 0.04    # m/s^2 per sample (MEMS class, 400 ug/sqrt(Hz) over 100 Hz)
      gyro_bias: [0.002, 0.005, -0.003]  # override (default 0): rad/s per body axis, constant
                               #   (uncalibrated MEMS: a few 0.1 deg/s); the estimator
                               #   has to estimate it
      accel_bias: [0.0, 0.0, 0.0]        # m/s^2 per body axis (0: calibrated)
      imu_misalignment: [0.005, 0.0175]  # override: rad [roll, pitch]: IMU board in the base,
                               #   within about 1 deg of the platform as mounted by hand
      gyro_scale_error: [0.02, -0.015, 0.01]   # override: fraction: MEMS gyro (MPU-6050 class), +-3 %
      accel_scale_error: [0.01, -0.02, 0.015]  # override: fraction: MEMS accelerometer, +-3 %
      gyro_range: 4.3633       # override: rad/s = 250 deg/s (MPU-6050 FS_SEL = 0); a rider-carrying
                               #   platform pitches far slower than that
      drop_rate: 0.005         # override: fraction: ASSUMPTION, as for the MIP (I2C on a shared bus)
      gyro_bias_random_walk: 0.0         # rad/s/sqrt(s); 0 = constant bias
      encoder_ticks_per_rev: 4096.0      # counts per WHEEL revolution (quadrature, at the wheel)
      latency: 0.0             # s, measurement delay (rounded to whole sample periods)
/**/plant_sim:                     # the simulated plant (mip_sim/plant_sim.py); ASSUMED values
  ros__parameters:
    physics_rate: 1000.0       # Hz, fixed-step RK4 (an integer multiple of sensor_rate)
    real_time_factor: 1.0      # sim s per wall s; 0 = as fast as possible
    lockstep: false            # advance one period only after the wheel_cmd of the last stamp
    lockstep_timeout: 1.0      # wall s to wait for that wheel_cmd, then hold and warn
    command_timeout: 0.25      # sim s; an older wheel_cmd becomes zero input (0 V / 0 N m)
    seed: 0                    # sensor noise seed
    ground_pitch_limit: 1.55   # rad, the body rests on the ground here (just under pi/2)
    fall_pitch_limit: 0.9      # rad, diagnostics say 'fallen' beyond this
    auto_reset_after_fall: false
    auto_reset_delay: 2.0      # sim s on the ground before an automatic reset
    disturbance_duration: 0.1  # sim s a disturbance wrench is applied
    publish_markers: false     # true: robot_markers (and tf) for RViz, 30 per sim second
    initial_state:             # state after start-up and plant_sim/reset (REP-103, SI)
      x: 0.0
      x_dot: 0.0
      phi: 0.0
      phi_dot: 0.0
      delta: 0.0
      delta_dot: 0.0
      X: 0.0
      Y: 0.0
    # drive and battery (issue 19; mip_sim/drive.py). document 003's transporter is
    # torque-driven (the input is the motor torque): a battery and PWM do not apply.
    drive:
      coulomb_torque: 2.0      # override: N m at the wheel: ~2.5 % of the 84 N m peak, the running
                               #   friction of a hoverboard-class hub/gear drive (bearing,
                               #   seals, gear mesh)
      breakaway_torque: 3.0    # override: N m: static ~1.5 x Coulomb (grease and seals at rest)
      backlash: 0.01           # override: rad at the wheel (~0.6 deg): a single-stage
                               #   planetary reduction of this ratio (1:5.6), 0.3-1 deg
    ground:                    # ground and IMU (mip_sim/ground.py, sensors.* above)
      slope: 0.0               # rad: flat; a slope is a condition of a trial (mip trials)
      grip: 0.7                # override: mu: a pneumatic tyre on dry asphalt is 0.7-0.9; the low
                               #   end (worn tread, dusty road). The demo's largest contact force
                               #   is 500 N of mu N = 961 N: it grips throughout. On the 5 deg
                               #   slope the LQR's saturated arming kick needs 1140 N of 958 N:
                               #   it spins its tyres and falls (docs/real_robot.md)

/**/balance_controller:
  ros__parameters:
    compensation:              # the compensations of a real robot (docs/running.md); all off
                               #   in twsbt.yaml (each changes the ideal robot's runs)
      trim: true               # override: balance-point trim: the 1 deg crooked IMU above
                               #   (and the rider's off-centre mass) would make it creep away
      trim_prior: 0.1          # override: s: the trim's prior memory (20 samples, not the rule's
                               #   8.6): with stiction at arming one sample's residual reaches
                               #   0.7 rad, and the rule's prior lets the first ones throw the
                               #   trim 0.07 rad (the 3 deg crooked IMU trial then falls)
      trim_at_rest: true       # override: the trim learns while disarmed at rest, and an arm
                               #   request waits for arm_hold_time of it: armed on its balance
                               #   point, the robot has no arming kick to drift by (largest
                               #   distance from the arm point, seeds 0-5: standstill 2.2 cm,
                               #   mean 2.3, was 3.8 / 3.1; 3 deg crooked IMU 2.2 cm, mean 2.8,
                               #   was 13.1 / 12.8; mip trials, measured)
      input_offset: true       # override: the trim's observer also finds the common-mode input
                               #   offset (the drive's mean friction, a slope's pull): the pitch
                               #   offset is then not taken from the friction's residual
                               #   (standstill pitch RMS 0.0064 -> 0.0022 rad with the
                               #   deadzone off) and a slope is held at its lean
      integral: true           # override: integral action: holds position on a slope
      deadzone: 0.0            # N m: off: with the 0.01 rad backlash the compensation (the
                               #   Coulomb 2.0 N m over 5.57, 0.36 N m) pumps the backlash limit
                               #   cycle: a straight IMU's standstill pitch RMS 0.0021 rad
                               #   without, 0.0040 with (mip trials, measured)
      slip_threshold: 5.0      # override: m/s^2: above the largest residual of the ideal robot,
                               #   and 2.9 x the real one's in every trial that does not slip
                               #   (1.73 m/s^2, crooked IMU; mip trials, measured)
      slip_backoff: 0.3        # override: grip 0.1 carries some 2.3 N m of the 30 N m common
                               #   mode; at 0.5 the backed-off 7.5 N m per wheel still spins
                               #   the tyres while the estimate, lost to the slip, keeps the
                               #   robot armed: 5800 J slid in the low-grip demo, 36 J at 0.3
                               #   (mip trials --trial low_grip, measured; it falls either way)
      traction_grip: 0.0       # mu the ground is known to have (0: traction control off): the
                               #   tyre on asphalt (0.7) needs none; on a low grip the rider says
                               #   so (mip trials' low_grip tells 0.1: the demo completes on
                               #   seeds 0-5, 1.7 J slid, docs/real_robot.md)
    balance:
      law: lqr                   # 'lqr', 'pid' (balance.pid.*) or 'mpc' (balance.mpc.*); another
                                 #   law at run time only while disarmed
      mpc:
        lean_limit: 0.06         # override: rad, the MPC's soft lean bound: the rider's 0.06 rad
      gain_mode: bryson          # LQR weights by Bryson's rule from the deviations below
      max_deviation: [0.5, 0.5, 0.15, 5.0]
                                 # [position m, speed m/s, pitch rad, pitch rate rad/s] that may
                                 #   each take the whole +-30 N m common mode (as for the MIP;
                                 #   tighter position or speed, <= 0.1, make the loop with the
                                 #   estimator ring at 5-7 Hz under sensor noise, measured)
    max_position_error: 0.03   # override: m, position-error clamp (limits catch-up overshoot)
    max_speed: 1.0             # m/s
    max_accel: 1.0             # m/s^2, cap; the lean bound gives 0.47 m/s^2 here
    max_lean: 0.06             # override: rad, lean bound for a standing rider
    max_rollback: 0.037        # override: m/s, 0.05 m/s less 0.013 m/s for the speed jitter the
                               #   sensor noise causes at standstill (1.5 x its std, measured)
    reference_smoothing: 0.05  # s: finite snap, so the feed-forward torque stays finite
    cmd_vel_timeout: 0.5       # s (0 disables)
    tip_over_angle: 0.85       # rad: disarm beyond this pitch
    soft_start_angle: 0.1      # override: rad: the soft start's band (arm_hold_angle's 0.05 by
                               #   default). Armed on a 5 deg slope, the robot rolling free reads
                               #   its acceleration down it as 0.08 rad of tilt (measured); beyond
                               #   the band the LQR's full 15 N m kick needs 1965 N of the
                               #   tyres' 958 N at grip 0.7: it spins them and falls

/**/steering_controller:
  ros__parameters:
    steering:
      gain_mode: bryson          # LQR weights by Bryson's rule from the deviations below
      max_deviation: [6.0, 1.2]  # override: [yaw-rate error rad/s, its integral rad] that may
                                 #   take the whole 15 N m steering share, sized for a delay
                                 #   margin above the balance loop's (62 ms against 50 ms; the
                                 #   yaw gain 7.2 of (28) is a quarter of the MIP's)
    max_yaw_rate: 1.5          # rad/s
    max_yaw_accel: 3.0         # rad/s^2
    cmd_vel_timeout: 0.5       # s (0 disables)

/**/state_estimator:               # mip_control/state_estimator_node.py; sensor noise from sensors.*
  ros__parameters:
    stale_timeout: 0.1         # s of node (sim) time without an imu+joint_states pair -> stale
                               #   (diagnostics; the balance controller bridges gaps)
    max_gap: 0.5               # s between pairs beyond which the filters re-initialise
    buffer_size: 20            # unpaired messages kept per topic
    diagnostics_period: 1.0    # s
    filter:                    # ASSUMED: tuning, checked by test/test_estimator.py
      initial_bias_std: 0.02   # rad/s, prior std of each gyro bias (~1 deg/s)
      initial_pitch_std: 0.01  # rad, prior std of the first (accelerometer-only) pitch
      initial_speed_std: 0.1   # m/s, prior std of the speed at (re-)initialisation
      bias_random_walk: 1.0e-6 # rad^2/s^3, lets the bias estimate keep adapting
      pitch_process_noise: 1.0e-6  # rad^2/s, extra pitch/yaw random walk (gyro scale error)
      accel_floor: 0.3         # m/s^2 per sample, unmodelled accelerometer error (vibration)
      adaptive_gain: 0.5       # extra accel noise per m/s^2 of | |f| - g | (violent motion)
      yaw_encoder_std: 0.002   # rad, encoder-yaw noise for wheel slip (plus quantisation)
      travel_encoder_std: 1.0e-4   # m, encoder-travel noise for slip (plus quantisation)
      innovation_gate: 3.0     # override: sigma (10 by default): with slip_keeps_pitch a restart
                               #   costs nothing inertial, so the gate can trip early in a slip,
                               #   before the spinning wheels' travel (inside a 10-sigma gate)
                               #   pulls the pitch: demo at grip 0.1, pitch error before the fall
                               #   RMS 0.05-0.08 rad (0.18-0.25 at 10), seeds 0-5, measured
      slip_keeps_pitch: true   # override: a restart by the encoder gate (tyres slipping) keeps the
                               #   inertial pitch, bias and speed: the accelerometer read as if at
                               #   rest is off by a/g mid-slip (0.15 rad against a true -0.008 at
                               #   grip 0.1)
