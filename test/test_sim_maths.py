"""Plant simulation maths (no rclpy): RK4, wrench, ground contact, Plant, sensors."""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from mip_control.conventions import chassis_wheel_angles
from mip_control.models.base import PlantModel
from mip_control.models.registry import make_model
from mip_control.parameters.files import read_params_file
from mip_sim.integrator import MassMatrix, Plant, Wrench, derivative8, rk4_step, rk4_step_floats
from mip_sim.sensors import SensorConfig, Sensors, body_rates, quantise, specific_force


@pytest.fixture(params=['mip', 'twsbt'])
def model(request, repo_root):
    path = repo_root / 'config' / f'{request.param}.yaml'
    return make_model(read_params_file(path), str(path))


@pytest.fixture
def mip(repo_root):
    path = repo_root / 'config' / 'mip.yaml'
    return make_model(read_params_file(path), str(path))


class LinearModel(PlantModel):
    """``x' = A x + B u`` of a real model's linearisation (same interface)."""

    def __init__(self, base: PlantModel, point: str):
        self.base = base
        self.A, self.B = base.linearize(point)
        for k in ('name', 'input_unit', 'input_limit', 'wheel_radius', 'track', 'gravity',
                  'params'):
            setattr(self, k, getattr(base, k))

    def accelerations(self, xp, x_dot, phi, phi_dot, delta_dot, u_l, u_r):
        # rows x'', phi'', delta'' of A z + B u (the x and delta columns are zero: the robot
        # is invariant to where it stands and which way it faces)
        assert not self.A[:, [0, 4]].any()
        z = (x_dot, phi, phi_dot, delta_dot)
        return tuple(sum(self.A[i, j] * zj for j, zj in zip((1, 2, 3, 5), z))
                     + self.B[i, 0] * u_l + self.B[i, 1] * u_r for i in (1, 3, 5))

    def mechanical_linearization(self, phi0):
        return self.base.mechanical_linearization(phi0)

    def energy(self, state):
        return self.base.energy(state)


# --- integrator --------------------------------------------------------------------

def test_rk4_fourth_order_on_linear_model(model):
    lin = LinearModel(model, 'hanging')
    x0 = np.array([0.1, 0.2, 0.5, -0.3, 0.2, 0.4, 0.0, 0.0])
    u = np.array([0.3, -0.2]) * model.input_limit / 10
    T = 0.5
    # exact ZOH solution with the augmented matrix exponential
    Z = np.zeros((8, 8))
    Z[:6, :6], Z[:6, 6:] = lin.A, lin.B
    exact = (scipy.linalg.expm(Z * T) @ np.concatenate([x0[:6], u]))[:6]
    errors = []
    for n in (20, 40, 80):
        s = x0.copy()
        for _ in range(n):
            s = rk4_step(lin, s, u, T / n)
        errors.append(np.linalg.norm(s[:6] - exact))
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert errors[2] < 1e-7
    for r in ratios:                      # 2^4 = 16 for a 4th-order method
        assert 13.0 < r < 19.0, (errors, ratios)


def test_rk4_matches_solve_ivp_nonlinear(model):
    x0 = np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.5, 0.0, 0.0])
    u = np.zeros(2)
    dt, n = 1e-3, 500
    s = x0.copy()
    for _ in range(n):
        s = rk4_step(model, s, u, dt)
    ref = solve_ivp(lambda t, y: derivative8(model, y, u), (0, dt * n), x0, rtol=1e-11,
                    atol=1e-12).y[:, -1]
    np.testing.assert_allclose(s, ref, atol=1e-8)
    assert abs(s[2] - 0.3) > 0.1                  # it really fell


def test_batch_equals_single_steps(model):
    rng = np.random.default_rng(3)
    S = rng.normal(0, 0.3, (4, 8))
    U = rng.normal(0, 1.0, (4, 2))
    w = Wrench(np.array([5.0, 0.0, 1.0]), np.array([0.0, 0.5, 0.2]))
    batch = rk4_step(model, S, U, 1e-3, wrench=w, ground_pitch_limit=1.55)
    for i in range(4):
        single = rk4_step(model, S[i:i + 1], U[i:i + 1], 1e-3, wrench=w,
                          ground_pitch_limit=1.55)
        np.testing.assert_allclose(batch[i], single[0], rtol=0, atol=1e-14)
        np.testing.assert_allclose(batch[i], rk4_step(model, S[i], U[i], 1e-3, wrench=w,
                                                      ground_pitch_limit=1.55), atol=1e-14)
        floats = rk4_step_floats(model, S[i].tolist(), *U[i].tolist(), 1e-3, w,
                                 MassMatrix(model), model.center_of_mass_height, 1.55)
        np.testing.assert_allclose(floats, batch[i], rtol=0, atol=1e-13)


def test_one_robot_on_floats_is_the_batch_path(model):
    """The plant steps one robot on Python floats and a batch on numpy arrays, with the
    same equations: over 2 s of a push, a fall and the ground contact they agree to
    rounding."""
    x0 = np.array([0.0, 0.2, 0.3, -0.5, 0.0, 0.4, 0.0, 0.0])
    one = Plant(model, initial_state=x0)
    many = Plant(model, initial_state=np.stack([x0, x0 * 0.5, x0]))
    for p in (one, many):
        p.set_command([0.3 * model.input_limit, 0.1 * model.input_limit])
    for k in range(400):
        if k == 50:
            for p in (one, many):
                p.apply_disturbance([40.0, 0.0, 0.0], [0.0, 1.0, 0.5])
        if k == 100:
            for p in (one, many):
                p.set_command([0.0, 0.0])
        one.step_control_period()
        many.step_control_period()
    assert one.on_ground()                            # the contact branch was exercised
    np.testing.assert_allclose(one.state, many.state[2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(one.accel, many.accel[2], rtol=0, atol=1e-9)


def test_world_position_integrates_heading():
    class Coast(LinearModel):
        def __init__(self):
            pass

        def accelerations(self, xp, x_dot, phi, phi_dot, delta_dot, u_l, u_r):
            return 0.0 * x_dot, 0.0 * x_dot, 0.0 * x_dot   # constant speed and yaw rate

    s = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0])
    for _ in range(1000):
        s = rk4_step(Coast(), s, np.zeros(2), math.pi / 1000)
    # half a circle of radius 1 counter-clockwise: from (0,0) to (0, 2)
    np.testing.assert_allclose(s[6:], [0.0, 2.0], atol=1e-9)


def test_wrench_generalised_forces(model):
    phi = 0.4
    state = np.array([0.0, 0.3, phi, 0.2, 0.0, 0.1, 0.0, 0.0])
    u = np.zeros(2)
    F = np.array([20.0, 7.0, -5.0])
    T = np.array([0.3, 1.5, 2.0])
    d = derivative8(model, state, u, wrench=Wrench(F, T))
    d0 = model.derivative(state[:6], u)
    M = model.mechanical_linearization(phi)[0]
    L = model.center_of_mass_height
    s, c = math.sin(phi), math.cos(phi)
    Q = np.array([F[0] * c + F[2] * s, L * F[0] + T[1], T[2] * c - T[0] * s])
    if model.name == 'mip':               # yaw row of (4.40) is per unit J_Pdelta
        M = M.copy()
        M[2, 2] = model.params['pendulum.J_P_delta']
    qdd = np.linalg.solve(M, Q)
    np.testing.assert_allclose(d[[1, 3, 5]] - d0[[1, 3, 5]], qdd, rtol=1e-10)
    assert L == (0.152 if model.name == 'mip' else 0.9)


def test_mass_matrix_matches_model(model):
    mm = MassMatrix(model)
    for phi in (0.0, 0.3, 1.2, 2.5):
        M = model.mechanical_linearization(phi)[0]
        assert mm.m12(phi) == pytest.approx(M[0, 1], rel=1e-12)
        scale = model.params['pendulum.J_P_delta'] if model.name == 'mip' else 1.0
        assert mm.yaw(phi) == pytest.approx(M[2, 2] * scale, rel=1e-12)


def test_ground_clamp_holds_body_and_frees_wheels(model):
    plant = Plant(model, 1000.0, 200.0, command_timeout=0.0, ground_pitch_limit=1.55,
                  initial_state=[0, 0, 0.1, 0, 0, 0, 0, 0])
    for _ in range(600):                  # 3 s: falls forward onto the ground
        plant.step_control_period()
    assert plant.state[2] == 1.55
    assert plant.state[3] == 0.0
    assert plant.on_ground()
    # wheels free: a push along x moves the wheels, the body stays on the ground
    plant.state[1] = 0.5
    x0 = plant.state[0]
    plant.step_control_period()
    assert plant.state[2] == 1.55
    assert plant.state[0] - x0 == pytest.approx(0.5 * 0.005, rel=0.1)
    if model.name != 'mip':     # 2 x 15 N m cannot lift an 80 kg rider off the ground
        return
    # a command that lifts the body is not blocked: its reaction pitches the body back
    # (B4 < 0: a forward command with the physical reaction, a backward one as printed)
    lift = -math.copysign(model.input_limit, model.linearize('upright')[1][3, 0])
    plant.state[1] = 0.0
    plant.set_command([lift, lift])
    plant.step_control_period()
    assert plant.state[2] < 1.55


def test_command_timeout_and_clamp(mip):
    plant = Plant(mip, 1000.0, 200.0, command_timeout=0.1, ground_pitch_limit=math.pi,
                  initial_state=[0, 0, math.pi, 0, 0, 0, 0, 0])
    plant.step_control_period()
    assert plant.timed_out and plant.command_timeouts == 0     # never had a command
    plant.set_command([50.0, -3.0])
    t_cmd = plant.t_ns
    plant.step_control_period()
    np.testing.assert_array_equal(plant.u_applied, [12.0, -3.0])      # clamped at 12 V
    assert plant.saturated
    while plant.t_ns - t_cmd <= 100_000_000:
        plant.step_control_period()
        assert not plant.timed_out
    plant.step_control_period()          # now 0.105 s old > 0.1 s: zero input
    np.testing.assert_array_equal(plant.u_applied, [0.0, 0.0])
    assert plant.timed_out and plant.command_timeouts == 1
    # zero volts still brakes (back-emf): a rolling robot hanging down slows down
    plant.reset([0, 1.0, math.pi, 0, 0, 0, 0, 0])
    e0 = mip.energy(plant.state[:6]) - mip.energy(mip.operating_point('hanging'))
    for _ in range(200):
        plant.step_control_period()
    e1 = mip.energy(plant.state[:6]) - mip.energy(mip.operating_point('hanging'))
    assert e1 < 0.4 * e0, (e0, e1)             # 38 J -> 10 J in 1 s
    # the same with the back-emf term removed conserves the energy: the loss is braking
    from mip_control.models.mip import MipModel
    free = Plant(MipModel(mip.params, back_emf=False), ground_pitch_limit=math.pi,
                 initial_state=[0, 1.0, math.pi, 0, 0, 0, 0, 0])
    for _ in range(200):
        free.step_control_period()
    assert mip.energy(free.state[:6]) - mip.energy(mip.operating_point('hanging')) \
        == pytest.approx(e0, rel=1e-6)


def test_ground_off_for_hanging(mip):
    plant = Plant(mip, ground_pitch_limit=math.pi, initial_state=[0, 0, 2.8, 0, 0, 0, 0, 0])
    plant.step_control_period()
    assert plant.ground_pitch_limit is None and not plant.on_ground()
    assert plant.state[2] == pytest.approx(2.8, abs=1e-3)
    grounded = Plant(mip, initial_state=[0, 0, 2.8, 0, 0, 0, 0, 0])
    grounded.step_control_period()
    assert grounded.state[2] == 1.55          # a start below the ground lands on it


def test_disturbance_duration(mip):
    plant = Plant(mip, 1000.0, 200.0, disturbance_duration=0.02)
    plant.apply_disturbance([10.0, 0, 0], [0, 0, 0])      # push forward, upright
    for _ in range(8):                    # 0.02 s = 4 periods with, 4 without
        plant.step_control_period()
    assert plant.active_wrench(plant.t_ns) is None
    w = Wrench(np.array([10.0, 0, 0]), np.zeros(3))
    s = np.zeros(8)
    for k in range(40):
        s = rk4_step(mip, s, np.zeros(2), 1e-3, wrench=w if k < 20 else None,
                     ground_pitch_limit=1.55)
    np.testing.assert_allclose(plant.state, s, rtol=0, atol=1e-15)
    assert plant.state[3] > 0.03          # leans forward after the push (~2.4 rad/s^2 x 0.02 s)
    # x'' = F J_P / det(M) > 0 at the first instant (forward)
    d = derivative8(mip, np.zeros(8), np.zeros(2), wrench=w)
    M = mip.mechanical_linearization(0.0)[0][:2, :2]
    assert d[1] == pytest.approx(10.0 * mip.params['pendulum.J_P'] / np.linalg.det(M))


# --- sensors -----------------------------------------------------------------------

G = 9.81


def _orientation(phi, delta):
    c, s = math.cos(phi), math.sin(phi)
    Ry = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    cz, sz = math.cos(delta), math.sin(delta)
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry


def test_accelerometer_at_rest():
    np.testing.assert_allclose(specific_force(np.zeros(6), np.zeros(6), 0.1, G), [0, 0, G])
    phi = 0.3
    f = specific_force(np.array([0, 0, phi, 0, 0, 0.0]), np.zeros(6), 0.1, G)
    # pitched forward (about +y): gravity appears along -x of the body
    np.testing.assert_allclose(f, [-G * math.sin(phi), 0, G * math.cos(phi)], atol=1e-12)
    # spinning about the axle: centripetal acceleration towards the axle (-z body)
    f = specific_force(np.array([0, 0, 0, 2.0, 0, 0]), np.zeros(6), 0.1, G)
    np.testing.assert_allclose(f, [0, 0, G - 0.1 * 4.0], atol=1e-12)


def test_accelerometer_and_gyro_match_finite_differences():
    """Specific force and body rates against numerical derivatives of a trajectory."""
    h = 0.12

    def traj(t):     # x, phi, delta as smooth functions of time
        return (0.3 * t + 0.2 * math.sin(2 * t), 0.4 * math.sin(3 * t) + 0.1,
                0.5 * t + 0.3 * math.cos(1.5 * t))

    def deriv(f, t, k=1, e=1e-4):
        if k == 1:
            return (np.array(f(t + e)) - np.array(f(t - e))) / (2 * e)
        return (np.array(f(t + e)) - 2 * np.array(f(t)) + np.array(f(t - e))) / e ** 2

    def imu_velocity(t):      # world velocity of the IMU: axle velocity + d(h R z)/dt
        x_dot = deriv(traj, t)[0]
        _, phi, delta = traj(t)
        z_world = lambda tt: _orientation(traj(tt)[1], traj(tt)[2])[:, 2] * h  # noqa: E731
        return x_dot * np.array([math.cos(delta), math.sin(delta), 0]) + deriv(z_world, t)

    t = 0.7
    q = np.array(traj(t))
    qd = deriv(traj, t)
    qdd = deriv(traj, t, 2)
    state = np.array([q[0], qd[0], q[1], qd[1], q[2], qd[2]])
    accel = np.array([qd[0], qdd[0], qd[1], qdd[1], qd[2], qdd[2]])
    a_world = deriv(imu_velocity, t, e=1e-4)
    R = _orientation(q[1], q[2])
    expected = R.T @ (a_world + np.array([0, 0, G]))
    np.testing.assert_allclose(specific_force(state, accel, h, G), expected, atol=2e-4)
    # gyro: skew(omega_b) = R^T dR/dt
    Rdot = (_orientation(*traj(t + 1e-6)[1:]) - _orientation(*traj(t - 1e-6)[1:])) / 2e-6
    W = R.T @ Rdot
    np.testing.assert_allclose(body_rates(state), [W[2, 1], W[0, 2], W[1, 0]], atol=1e-6)


def test_encoder_angles_quantisation_and_velocity():
    r, D = 0.1, 0.4
    # left turn (delta > 0): the right wheel has rolled further
    a = chassis_wheel_angles(np.array([0.0, 0, 0.0, 0, 0.1, 0]), r, D)
    np.testing.assert_allclose(a, [-0.2, 0.2])
    # pitch forward with the wheels fixed on the ground: the encoders read -phi
    a = chassis_wheel_angles(np.array([0.0, 0, 0.25, 0, 0, 0]), r, D)
    np.testing.assert_allclose(a, [-0.25, -0.25])
    step = 2 * math.pi / 4096
    assert quantise(10.5 * step, 4096) == pytest.approx(10 * step)
    assert quantise(-0.5 * step, 4096) == pytest.approx(-step)
    assert quantise(0.123, 0) == 0.123
    cfg = SensorConfig(encoder_ticks_per_rev=4096, gyro_noise_std=0, accel_noise_std=0)
    sens = Sensors(cfg, r, D, G, 0.005, seed=0)
    v = 0.3                                       # m/s: 3 rad/s at the wheel
    pos = []
    for k in range(5):
        m = sens.sample(k * 5_000_000, np.array([v * k * 0.005, v, 0, 0, 0, 0]), np.zeros(6))
        pos.append(m.wheel_pos[0])
        wheel = np.asarray(m.wheel_pos)
        assert np.all(np.abs(wheel / step - np.round(wheel / step)) < 1e-9)
    assert m.wheel_vel[0] == pytest.approx((pos[-1] - pos[-2]) / 0.005)
    assert abs(m.wheel_vel[0] - 3.0) <= step / 0.005 + 1e-9


def test_seeded_noise_repeatable_and_bias():
    cfg = SensorConfig(gyro_bias=(0.01, -0.02, 0.03), gyro_noise_std=0.002,
                       accel_noise_std=0.03)
    state = np.zeros(6)

    def run(seed, n=400):
        s = Sensors(cfg, 0.1, 0.4, G, 0.005, seed=seed)
        return np.array([np.concatenate([m.gyro, m.accel]) for m in
                         (s.sample(k, state, np.zeros(6)) for k in range(n))])

    a, b, c = run(7), run(7), run(8)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3
    np.testing.assert_allclose(a[:, :3].mean(axis=0), [0.01, -0.02, 0.03], atol=4e-4)
    np.testing.assert_allclose(a[:, :3].std(axis=0), 0.002, rtol=0.15)
    np.testing.assert_allclose(a[:, 3:].mean(axis=0), [0, 0, G], atol=5e-3)


def test_latency_ring_buffer():
    cfg = SensorConfig(gyro_noise_std=0, accel_noise_std=0, latency=0.01)
    s = Sensors(cfg, 0.1, 0.4, G, 0.005, seed=0)
    assert s.delay == 2
    out = [s.sample(k, np.array([0, 0, 0, 0.1 * k, 0, 0]), np.zeros(6)).gyro[1]
           for k in range(6)]
    np.testing.assert_allclose(out, [0.0, 0.0, 0.0, 0.1, 0.2, 0.3])
