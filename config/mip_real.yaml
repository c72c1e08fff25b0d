# A REAL MIP: config/mip.yaml with the non-idealities of a real robot (issue 19).
# Same robot as mip.yaml (Tables 4.1-4.3); plant_sim adds friction, stiction and a
# battery with an 8-bit PWM driver. The controllers are designed as in mip.yaml
# (they do not know of these; compensation is a separate set of parameters).
#
# mip_balance parameters for the MIP of document 000 (thesis chapter 4).
# ROS 2 params file: `ros2 run mip_balance <node> --ros-args --params-file config/mip.yaml`.
#
# Physical parameters are Tables 4.1-4.3 VERBATIM (SI units, efficiencies as fractions).
# Note (see `mip model`): the printed matrices (4.46)/(4.52) do not follow from these
# tables; they follow from J_P ~ 0.61 kg m^2 and J_m ~ 7.2e-6 kg m^2:
#   mip model --set pendulum.J_P=0.61 --set motor.J_m=7.195e-6
# Everything the document does not give is marked ASSUMPTION with its rationale.
/**:
  ros__parameters:
    model: mip                 # document 000: voltage-driven, eqs. (4.38)-(4.40)
    reaction_torque: physical  # 'physical': the motor's reaction on the body is opposite to its
                               #   torque on the wheels, as a body-fixed stator requires (document
                               #   003, Fig. 2), and the back-emf sees the wheel speed relative to
                               #   the body; 'document': as printed in (4.27), -(C_WL + C_WR) in
                               #   theta_P, which leans the robot back to accelerate. `mip model`
                               #   compares with (4.46)/(4.52) on the document's own equations
                               #   either way. Not a table value.
    yaw_equation: physical     # override: the yaw with the wheels' masses, the wheels' and rotors'
                               #   inertia J_eq and the back-emf (J_y delta'' = D/(2 r) (kt (V_R -
                               #   V_L) - kb D delta'/r), the route of (4.29)-(4.33)); 'document':
                               #   (4.40) as printed, the body's J_Pdelta alone, which the
                               #   backlash's impacts kick (docs/real_robot.md). Every node: the
                               #   steering controller designs on it. Not a table value.
    pendulum:                  # Table 4.1: pendulum's variables
      g: 9.81                  # g, gravity constant, m/s^2
      r: 0.093                 # r, radius of the wheels, m
      M_W: 1.282               # M_W, mass of the wheels (each), kg
      M_P: 9.6                 # M_P, mass of the pendulum, kg
      J_W: 0.0111              # J_W, wheel moment of inertia, kg m^2
      J_P: 0.36                # J_P, pendulum moment of inertia (pitch axis), kg m^2
      J_P_delta: 0.563         # J_Pdelta, pendulum moment of inertia (yaw axis), kg m^2
      L: 0.152                 # L, wheel centre to centre of gravity, m
      D: 0.35                  # D, lateral distance between the wheel contact patches, m
    motor:                     # Table 4.2: motor's variables
      K_m: 0.0333              # K_m, motor torque constant, N m/A
      K_e: 0.0333              # K_e, back-emf constant, V s/rad
      R_a: 0.62                # R_a, armature resistance, ohm
      eta_m: 0.85              # eta_m, motor efficiency, 85 %
      J_m: 0.000635            # J_m, motor moment of inertia, kg m^2
      B_eq: 0.0                # B_eq, output viscous damping of (4.13), N m s/rad.
                               #   ASSUMPTION: not in the tables; the robot model (4.38)-(4.40)
                               #   has none, so 0 keeps (4.14) consistent with it.
    gear:                      # Table 4.3: gear's variables
      eta_g: 0.80              # eta_g, gearbox efficiency, 80 %
      K_g: 23.0                # K_g, gear ratio
    actuator:
      limit: 12.0              # ASSUMPTION: supply voltage, V (+-12 V across each motor;
                               #   a safe continuous rating for 12 V Faulhaber motors)
    use_sim_time: true         # every node runs on /clock from plant_sim (plant_sim overrides)
    sensor_rate: 200.0         # ASSUMPTION: Hz, sensor and control rate (SPEC default)
    sensors:                   # ASSUMPTION: none of the sensor values are in the document
      imu_height: 0.10         # m, IMU above the wheel axis along body z (on the body,
                               #   between the axle and the centre of mass, L = 0.152 m)
      gyro_noise_std: 0.002    # rad/s per sample, every axis (MEMS class, ~0.005 deg/s/sqrt(Hz)
                               #   over 100 Hz is 0.001; doubled for vibration)
      accel_noise_std: 0.04    # m/s^2 per sample (MEMS class, 400 ug/sqrt(Hz) over 100 Hz)
      gyro_bias: [0.002, 0.005, -0.003]  # override (default 0): rad/s per body axis, constant
                               #   (uncalibrated MEMS: a few 0.1 deg/s); the estimator
                               #   has to estimate it
      accel_bias: [0.0, 0.0, 0.0]        # m/s^2 per body axis (0: calibrated)
      imu_misalignment: [0.005, 0.0175]  # override: rad [roll, pitch] of the IMU on its mount: a
                               #   breakout board screwed on by hand sits within about 1 deg;
                               #   1.0 deg of pitch and 0.3 deg of roll (the estimator is not told)
      gyro_scale_error: [0.02, -0.015, 0.01]   # override: fraction per axis: MPU-6050 data sheet, gyro
                               #   sensitivity scale factor tolerance +-3 % at 25 C
      accel_scale_error: [0.01, -0.02, 0.015]  # override: fraction per axis: MPU-6050 data sheet,
                               #   accelerometer initial calibration tolerance +-3 %
      gyro_range: 4.3633       # override: rad/s = 250 deg/s: the MPU-6050's power-on full scale
                               #   (FS_SEL = 0); balancing stays below 2 rad/s
      drop_rate: 0.005         # override: fraction: ASSUMPTION, 1 sample in 200 lost to an I2C read
                               #   timing out on a bus shared with the motor driver
      gyro_bias_random_walk: 0.0         # rad/s/sqrt(s); 0 = constant bias
      encoder_ticks_per_rev: 4096.0      # counts per WHEEL revolution (quadrature, at the wheel)
      latency: 0.0             # s, measurement delay (rounded to whole sample periods)
/**/plant_sim:                     # the simulated plant (mip_sim/plant_sim.py); ASSUMPTION values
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
    # drive and battery (issue 19; mip_sim/drive.py). Typical values of a real MIP of this
    # size: 12 V brushed gear motors (K_m = 0.0333 N m/A, K_g = 23, eta 0.85 x 0.80) on a
    # 3-cell LiPo through an 8-bit PWM H-bridge.
    drive:
      coulomb_torque: 0.15     # override: N m at the wheel: a no-load current of ~0.25 A, typical of a
                               #   12 V brushed gear motor of this class, times K_m K_g eta_g
                               #   (0.25 x 0.0333 x 23 x 0.80 = 0.15); about 0.18 V of deadzone
      breakaway_torque: 0.22   # override: N m: static ~1.5 x Coulomb, the usual stiction ratio of a
                               #   brushed motor with a spur gearbox (grease, brush friction)
      backlash: 0.02           # override: rad at the wheel: a hobby spur gearbox of this size has
                               #   1-2 deg (0.02-0.035 rad) of output free play; the low end, about
                               #   1 deg. Needs yaw_equation: physical above: with the printed
                               #   (4.40) the gap's impacts kick the yaw (3.4 rad/s in the demo)
    battery:
      capacity: 2.2            # override: A h: a common 3S 2200 mAh LiPo pack
      full_voltage: 12.6       # V: 3 cells x 4.2 V at full charge
      empty_voltage: 9.9       # V: 3 cells x 3.3 V, the usual cut-off under load (the curve
                               #   between is taken as linear)
      internal_resistance: 0.08  # override: ohm: ~20 mohm a cell of a consumer 2200 mAh pack, plus the
                               #   connector and wiring (~20 mohm)
      initial_charge: 1.0      # fraction: a freshly charged pack
    driver:
      pwm_bits: 8              # override: bits: 8-bit PWM, as an Arduino-class motor shield
                               #   (analogWrite, 255 steps of 12 V: 47 mV)
    ground:                    # ground and IMU (mip_sim/ground.py, sensors.* above)
      slope: 0.0               # rad: flat; a slope is a condition of a trial (mip trials)
      grip: 0.6                # override: mu: rubber tyres on an indoor floor (wood, tiles, lino)
                               #   are 0.5-0.85; the lower part of that range (a dusty floor).
                               #   The demo's largest contact force is 5.3 N of mu N = 72 N:
                               #   it grips throughout (and standing on a 5 deg slope); a hard
                               #   push may not

/**/balance_controller:
  ros__parameters:
    compensation:              # the compensations of a real robot (docs/running.md); all off
                               #   in mip.yaml (each changes the ideal robot's runs)
      trim: true               # override: balance-point trim: the 1 deg crooked IMU above
                               #   (and any off-centre mass) would make it creep away
      trim_at_rest: true       # override: the trim learns while disarmed at rest, and an arm
                               #   request waits for arm_hold_time of it (armed on its balance
                               #   point: standstill drift 0.27 cm, was 0.42; 3 deg crooked IMU
                               #   0.28 cm, was 0.98; mip trials, measured)
      input_offset: true       # override: the trim's observer also finds the common-mode input
                               #   offset (the drive's mean friction, a slope's pull) and the
                               #   command is given less it: a 5 deg slope held within 1.1 cm
                               #   (0.35 m with the integral alone), standstill pitch p2p
                               #   0.0041 rad (0.0118 without)
      integral: true           # override: integral action: holds position on a slope
      deadzone: 0.18           # override: V: the drive's Coulomb torque 0.15 N m over the
                               #   0.84 N m per volt at the wheel (break-away is 0.26 V)
      battery_nominal: 12.0    # override: V: the driver delivers the requested volts at 12 V
                               #   (actuator.limit); the 3S pack sags to 9.9 V when empty
      slip_threshold: 5.0      # override: m/s^2: above the largest residual of the ideal robot
                               #   (1.4 m/s^2, a fall after a 240 N push)
    balance:
      law: lqr                   # 'lqr', 'pid' (balance.pid.*) or 'mpc' (balance.mpc.*); another
                                 #   law at run time only while disarmed
      mpc:
        lean_limit: 0.15         # rad, the MPC's soft lean bound (the issue's 0.15 rad)
      gain_mode: bryson          # LQR weights by Bryson's rule from the deviations below
      max_deviation: [0.5, 0.5, 0.15, 5.0]
                                 # [position m, speed m/s, pitch rad, pitch rate rad/s] that may
                                 #   each take the whole +-24 V common mode: pitch 0.15 rad (the
                                 #   lean bound); position 0.5 m and speed 0.5 m/s, how far and
                                 #   fast a push may carry the robot: tighter values make it fight
                                 #   a push (at 0.02 m it recovers from 80 N instead of 200 N,
                                 #   measured) and the feed-forward does the tracking
    max_position_error: 0.1    # m: position-error clamp (limits catch-up overshoot)
    max_speed: 1.0             # m/s
    max_accel: 1.0             # m/s^2, cap; the lean bound gives 0.24 m/s^2 here
    max_lean: 0.145            # rad: 0.15 rad bound less the measured tracking and noise excess
    max_rollback: 0.05         # m/s the wheels may run backwards to lean into a forward step
    reference_smoothing: 0.05  # s: finite snap, so the feed-forward voltage stays finite
    cmd_vel_timeout: 0.5       # s (0 disables)
    tip_over_angle: 0.85       # rad: disarm beyond this pitch

/**/steering_controller:
  ros__parameters:
    steering:
      gain_mode: bryson          # LQR weights by Bryson's rule from the deviations below
      max_deviation: [24.0, 4.8] # [yaw-rate error rad/s, its integral rad] that may take the
                                 #   whole 12 V steering share: the feed-forward tracks, the
                                 #   feedback only corrects, so it is sized for a delay margin
                                 #   above the balance loop's (69 ms against 47 ms: `mip model`)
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
    filter:                    # ASSUMPTION: tuning, checked by test/test_estimator.py
      initial_bias_std: 0.02   # rad/s, prior std of each gyro bias (~1 deg/s)
      initial_pitch_std: 0.01  # rad, prior std of the first (accelerometer-only) pitch
      initial_speed_std: 0.1   # m/s, prior std of the speed at (re-)initialisation
      bias_random_walk: 1.0e-6 # rad^2/s^3, lets the bias estimate keep adapting
      pitch_process_noise: 1.0e-6  # rad^2/s, extra pitch/yaw random walk (gyro scale error)
      accel_floor: 0.3         # m/s^2 per sample, unmodelled accelerometer error (vibration)
      adaptive_gain: 0.5       # extra accel noise per m/s^2 of | |f| - g | (violent motion)
      yaw_encoder_std: 0.002   # rad, encoder-yaw noise for wheel slip (plus quantisation)
      travel_encoder_std: 1.0e-4   # m, encoder-travel noise for slip (plus quantisation)
      slip_keeps_pitch: true   # override: a restart by the encoder gate (wheels slipping) keeps the
                               #   inertial pitch, bias and speed (the accelerometer read as if at
                               #   rest is off by a/g mid-slip); the MIP's trials never restart
                               #   (mip trials: every number as with it off)
