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
    control_rate: 200.0        # ASSUMPTION: Hz, sensor and control rate (SPEC default)
