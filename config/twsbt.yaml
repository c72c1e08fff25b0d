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
    control_rate: 200.0        # ASSUMED: Hz, sensor and control rate (SPEC default)
