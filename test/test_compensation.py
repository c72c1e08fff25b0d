"""The compensations of a real robot's non-idealities (``compensation.*``,
:mod:`mip_control.control.compensation`), each against an oracle.

- trim: on the linear ZOH model the trim's error goes exactly as ``prod (1 - gamma_k)``
  (the observer's algebra); in the closed loop a crooked IMU (an accelerometer bias of 3
  degrees of pitch) and an off-centre mass (a constant body torque) are held: the true
  lean is the closed-form static balance ``sin(phi) = -tau / (M g L)``, the drift over 30 s
  at most 5 cm, against the run-away without the trim;
- integral action: the closed-loop poles of the blocks are python-control's of the
  type-1 loop, and under a constant force along x the position error goes from the
  linear model's steady offset (without) to 0 (with);
- deadzone: through a deadzone of ``u0`` the delivered command is the designed one
  outside the band, continuous inside; the robot's standstill limit cycle shrinks;
- battery: the delivered volts (a driver's duty cycle on the battery) are the designed
  ones and the limit follows the battery; the node takes ``battery_state``;
- slip: a synthetic slip (the encoder speed jumps, nothing in the model's prediction
  matches) is detected within a period and the commands are backed off, and the ideal
  demo never trips it;
- robot ``k`` of a batch with every compensation on is its one-robot loop.
"""
from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from mip_control.config import load_config
from mip_control.control.balance import BalanceController, balance_config
from mip_control.control.compensation import Compensation, integral_loop
from mip_control.control.design import DesignError
from mip_control.control.law_choice import make_law
from mip_control.control.reference import Reference
from mip_control.scenario import DEFAULT_SCENARIO, Scenario
from mip_sim.closed_loop import ClosedLoop
from mip_sim.integrator import Wrench, derivative8

CONFIGS = ['mip.yaml', 'twsbt.yaml']
G = 9.80665
ZERO = Reference(0.0, 0.0, 0.0, 0.0)
ALL_ON = {'compensation.trim': True, 'compensation.input_offset': True,
          'compensation.integral': True, 'compensation.deadzone': 0.3,
          'compensation.slip_threshold': 5.0}


def make(config, plant=(), balance=(), **kw):
    return ClosedLoop.from_config(load_config(config), overrides={
        'plant_sim': dict(plant), 'balance_controller': dict(balance)}, **kw)


def standstill(loop, duration, push=None):
    """Arm at the first command tick (and apply ``push`` then), stand for ``duration``."""
    steps = [{'arm': True}] + ([{'push': list(push)}] if push else []) + [
        {'duration': duration}]
    return loop.run(duration, Scenario(steps)).arrays()


def drift(truth, t0=1.0):
    i = np.searchsorted(truth['t'], t0)
    return truth['X'][-1] - truth['X'][i]


def controller(config, **params):
    cfg = load_config(config)
    model = cfg.model('balance_controller')
    p = {**cfg.node_params('balance_controller'), 'soft_start_time': 0.0, 'auto_arm': False,
         **params}
    return BalanceController(model, p), balance_config(model, p)


# --------------------------------------------------------------------------- the trim

@pytest.mark.parametrize('config', CONFIGS)
def test_trim_follows_the_observer_recursion_on_the_linear_model(config):
    """A pitch offset ``b`` in the estimate, jumping by ``db`` later, on the linear ZOH
    model in closed loop: the trim is, to 1e-9, the recursion ``theta -= gamma_n (theta -
    b)`` (``b`` of the sample predicted from) with ``gamma_n = max(dt / tau_trim, 1 / (n +
    k0))``, whatever the loop does; ``tau_trim = 10 / p``, ``k0 dt = 1 / (10 p)``, ``p`` the
    unstable open-loop pole."""
    ctrl, bc = controller(config, **{'compensation.trim': True})
    model = load_config(config).model('balance_controller')
    p = np.real(model.subsystems('upright')[0].eigenvalues).max()
    d, dt, c = bc.design, bc.dt, bc.compensation
    assert c.trim_time == pytest.approx(10.0 / p) and c.trim_gain == pytest.approx(dt * p / 10)
    assert c.trim_prior * dt == pytest.approx(0.1 / p)
    x = np.zeros(4)
    b, db, jump = 0.02, 0.01, int(round(2 * c.trim_time / dt))
    ctrl.step(0.0, dt, 0.0, b, 0.0, 0.0)                      # a first estimate, disarmed
    assert ctrl.request_arm(True, 0.0)[0]
    trims, offsets, held = [], [], None
    for k in range(1, jump + 400):
        offsets.append(b if k < jump else b + db)
        held = x[0] if k == jump else held
        out = ctrl.step(k * dt, dt, x[1], x[2] + offsets[-1], x[3], 0.0)
        trims.append(ctrl.compensation.trim)
        x = d.Ad @ x + d.Bd[:, 0] * (out.left + out.right)
    expected, theta = [0.0], 0.0           # the first armed sample has no prediction yet
    for n in range(1, len(trims)):
        theta -= max(c.trim_gain, 1.0 / (n + c.trim_prior)) * (theta - offsets[n - 1])
        expected.append(theta)
    assert np.abs(np.array(trims) - expected).max() < 1e-9 * b
    assert abs(trims[jump - 2] - b) < 1e-2 * b         # found before the jump
    assert abs(held) < 0.01                            # until the jump, the robot stood


@pytest.mark.parametrize('config', CONFIGS)
def test_input_offset_and_trim_follow_the_joint_recursion_on_the_linear_model(config):
    """A pitch offset ``b`` in the estimate and a constant input disturbance ``e`` on the
    plant (a slope's pull, in the common-mode input's unit), on the linear ZOH model in
    closed loop with ``compensation.input_offset``: the two-row residual is ``a (theta -
    b) + B (e - d)``, solved for both, so to 1e-9 the trim is ``theta -= gamma_n (theta -
    b)`` and the input offset ``d += gamma_n (e - d)``, whatever the loop does (the pitch
    offset no longer takes the input error for its own); the command given less ``d``, the
    robot then stands where it armed (no integral action)."""
    ctrl, bc = controller(config, **{'compensation.trim': True,
                                     'compensation.input_offset': True,
                                     'compensation.trim_prior': 0.1})
    d, dt, c = bc.design, bc.dt, bc.compensation
    assert c.trim_prior * dt == pytest.approx(0.1)
    x = np.zeros(4)
    b, e, n_steps = 0.02, 0.4, int(round(8 * c.trim_time / dt))
    ctrl.step(0.0, dt, 0.0, b, 0.0, 0.0)                      # a first estimate, disarmed
    assert ctrl.request_arm(True, 0.0)[0]
    trims, offsets = [], []
    for k in range(1, n_steps):
        out = ctrl.step(k * dt, dt, x[1], x[2] + b, x[3], 0.0)
        trims.append(ctrl.compensation.trim)
        offsets.append(ctrl.compensation.input_offset)
        x = d.Ad @ x + d.Bd[:, 0] * (out.left + out.right + e)
    theta, dhat = [0.0], [0.0]             # the first armed sample has no prediction yet
    for n in range(1, len(trims)):
        g = max(c.trim_gain, 1.0 / (n + c.trim_prior))
        theta.append(theta[-1] - g * (theta[-1] - b))
        dhat.append(dhat[-1] + g * (e - dhat[-1]))
    assert np.abs(np.array(trims) - theta).max() < 1e-9 * b
    assert np.abs(np.array(offsets) - dhat).max() < 1e-9 * e
    assert abs(trims[-1] - b) < 1e-3 * b and abs(offsets[-1] - e) < 1e-3 * e
    assert abs(x[0]) < 1e-3 and abs(x[2]) < 1e-5      # stands at the arm point, upright


def test_input_offset_needs_the_trim():
    with pytest.raises(DesignError, match='compensation.input_offset'):
        controller('mip.yaml', **{'compensation.input_offset': True})


@pytest.mark.parametrize('config', CONFIGS)
@pytest.mark.slow
def test_trim_holds_a_robot_with_a_crooked_imu(config):
    """An accelerometer bias of ``g sin 3 deg`` along x (a 3 deg IMU pitch offset): the
    estimate is off by about 3 deg; without the trim the LQR's position offset ``K_phi b /
    K_x`` is beyond max_position_error and the robot runs away (more than 0.5 m in its first
    15 s), with it the drift over 30 s is at most 5 cm, the true pitch is upright and the
    trim is the estimate's offset."""
    offset = math.radians(3.0)
    plant = {'sensors.accel_bias': [G * math.sin(offset), 0.0, 0.0]}
    runs = {}
    for trim in (False, True):
        loop = make(config, plant, {'compensation.trim': trim})
        truth, est, *_ = standstill(loop, 31.0 if trim else 16.0)
        runs[trim] = (truth, est, loop)
    truth, est, loop = runs[True]
    print(f'\n{config}: crooked IMU drift: {drift(runs[False][0]):.3f} m in 15 s without '
          f'the trim, {drift(truth):.4f} m in 30 s with (trim {loop.balance.compensation.trim:.4f} '
          'rad)')
    assert abs(drift(runs[False][0])) > 0.5
    assert abs(drift(truth)) <= 0.05
    late = truth['t'] > 21.0
    assert abs(truth['phi'][late].mean()) < 1e-3
    n = len(est['t'])                                  # (truth has the next sample too)
    assert np.array_equal(est['t'], truth['t'][:n])
    estimate_offset = (est['phi'] - truth['phi'][:n])[late[:n]].mean()
    assert loop.balance.compensation.trim == pytest.approx(estimate_offset, abs=5e-4)
    assert abs(estimate_offset) == pytest.approx(offset, rel=0.02)


@pytest.mark.parametrize('config', CONFIGS)
@pytest.mark.slow
def test_trim_finds_the_lean_of_an_off_centre_mass(config):
    """A constant body torque ``tau`` (an off-centre mass): at rest the motor gives no
    torque and the body leans where gravity balances it, ``sin(phi) = -tau / (M g L)``
    (``M g L`` the potential energy's amplitude, ``PlantModel.energy``); the trimmed robot
    stands there with a drift over 30 s of at most 5 cm, the untrimmed one runs away (more
    than 12 cm in its first 10 s: it creeps at 1.2 cm/s or more)."""
    lean = 0.03
    runs = {}
    for trim in (False, True):
        loop = make(config, {'disturbance_duration': 1000.0}, {'compensation.trim': trim})
        model = loop.plant_model
        up, side = np.zeros(6), np.zeros(6)
        side[2] = math.pi / 2
        mgl = float(model.energy(up) - model.energy(side))
        tau = -mgl * math.sin(lean)
        runs[trim] = standstill(loop, 31.0 if trim else 11.0, push=[0.0, tau, 0.0])[0], loop
    truth, loop = runs[True]
    late = truth['t'] > 21.0
    print(f'\n{config}: off-centre mass ({tau:.3f} N m): drift {drift(runs[False][0]):.3f} m '
          f'without the trim, {drift(truth):.4f} m with; lean {truth["phi"][late].mean():.5f} '
          f'rad (closed form {math.asin(-tau / mgl):.5f})')
    assert truth['phi'][late].mean() == pytest.approx(math.asin(-tau / mgl), abs=3e-4)
    assert abs(drift(truth)) <= 0.05
    assert abs(drift(runs[False][0])) > 0.12


# --------------------------------------------------------------------------- the integral

def one_step_map(bc):
    """The law and the integral's one-period map of ``[x_dot, phi, phi_dot, p, z]`` on the
    ZOH model, measured column by column (``p`` the law's position error, ``z`` the sum
    of it the integral holds: ``u_i = integral_gain z``)."""
    law, comp, d, h = make_law(bc), Compensation(bc.compensation), bc.design, 1e-4
    ki = bc.compensation.integral_gain
    F = np.zeros((5, 5))
    for j in range(5):
        s = np.zeros(5)
        s[j] = h
        law.reset()
        comp.reset()
        law.position_error = s[3]
        comp.integral = ki * s[4]
        u = comp.command(law.command(s[0], s[1], s[2], ZERO, d.dt))
        comp.update(law.position_error, False, True, s[0], s[1], s[2], u)
        F[:3, j] = d.Ad[1:, 1:] @ s[:3] + d.Bd[1:, 0] * u
        F[3, j] = law.position_error
        F[4, j] = comp.integral / ki
    return F / h


@pytest.mark.parametrize('config', CONFIGS)
def test_integral_loop_poles_are_python_controls(config):
    """The blocks' one-period map has python-control's closed-loop poles of
    :func:`integral_loop`; the automatic ``T_i`` is the fastest: 20 % either way is
    slower."""
    _, bc = controller(config, **{'compensation.integral': True})
    A, B, Gain = integral_loop(bc.design, bc.compensation.integral_gain, bc.dt)
    plant = ct.ss(A, B, np.eye(5), np.zeros((5, 1)), bc.dt)
    poles = ct.feedback(plant, ct.ss([], [], [], Gain, bc.dt)).poles()
    measured = np.linalg.eigvals(one_step_map(bc))
    d = np.abs(np.sort_complex(measured)[:, None] - np.sort_complex(poles)[None, :])
    assert max(d.min(0).max(), d.min(1).max()) < 1e-9
    rho = np.abs(poles).max()
    assert rho < 1.0
    ti = -bc.design.gains[0] / bc.compensation.integral_gain
    for other in (0.8 * ti, 1.2 * ti):
        A, B, Gain = integral_loop(bc.design, -bc.design.gains[0] / other, bc.dt)
        assert np.abs(np.linalg.eigvals(A - B @ Gain)).max() > rho


@pytest.mark.parametrize('config', CONFIGS)
@pytest.mark.slow
def test_integral_action_holds_position_against_a_constant_force(config):
    """A constant force ``F`` along x at the centre of mass: without the integral the
    loop settles at the position offset of the linear model (``A x + B u + d = 0`` at rest
    with ``u = -K x``), with it the offset goes to 0 (a type-1 loop in position). Each
    against the same run (seed, noise) without the force: what the force did. Without the
    integral the offset has settled after 12 s, with it after 20 s (several T_i)."""
    cfg = load_config(config)
    model = cfg.model('balance_controller')
    bc = balance_config(model, cfg.node_params('balance_controller'))
    sub = model.subsystems('upright')[0]
    # the plant's own accelerations per N of the force, at rest upright
    rest = np.zeros(8)
    per_newton = (derivative8(model, rest, np.zeros(2), Wrench(np.array([1.0, 0.0, 0.0])))
                  - derivative8(model, rest, np.zeros(2)))
    accel = per_newton[[1, 3]]
    k0, _, k2, _ = bc.design.gains
    A, B = sub.A, sub.B[:, 0]
    M = np.array([[A[1, 2], B[1]], [A[3, 2], B[3]]])
    phi, u = np.linalg.solve(M, -accel)                # per N: at rest, x_dot = phi_dot = 0
    offset_per_newton = -(u + k2 * phi) / k0
    force = 0.02 / abs(offset_per_newton)     # a 2 cm offset: within the clamp, and its
    # integral command within compensation.integral_limit
    ends = {}
    for on in (False, True):
        for f in (0.0, force):
            loop = make(config, {'disturbance_duration': 1000.0},
                        {'compensation.integral': on, 'compensation.trim': False})
            truth = standstill(loop, 20.0 if on else 12.0, push=[f, 0.0, 0.0])[0]
            i = np.searchsorted(truth['t'], 0.05)
            ends[on, f] = truth['X'][-1] - truth['X'][i]
        ends[on] = ends[on, force] - ends[on, 0.0]
    ti = loop.balance.config.compensation.integral_gain
    print(f'\n{config}: constant force {force:.2f} N: offset {ends[False]:.4f} m without '
          f'the integral (linear model {offset_per_newton * force:.4f} m), {ends[True]:.5f} m '
          f'with (T_i = {-k0 / ti:.2f} s)')
    assert ends[False] == pytest.approx(offset_per_newton * force, rel=0.02)
    assert abs(ends[True]) < 0.001


# --------------------------------------------------------------------------- the deadzone

def deadzone(u, u0):
    return np.sign(u) * np.maximum(np.abs(u) - u0, 0.0)


def test_deadzone_compensation_delivers_the_designed_command_outside_its_band():
    _, bc = controller('mip.yaml', **{'compensation.deadzone': 0.8,
                                      'compensation.deadzone_band': 0.1})
    comp = Compensation(bc.compensation, robots=2001)
    u = np.linspace(-11.0, 11.0, 2001)
    left, right = comp.wheels(u, -u, 12.0)
    delivered = deadzone(left, 0.8)
    outside = np.abs(u) >= 0.1
    assert np.abs(delivered[outside] - u[outside]).max() < 1e-12
    assert np.array_equal(right, -left)
    inside = ~outside
    assert np.all(np.abs(delivered[inside]) <= np.abs(u[inside]) + 1e-15)
    # continuous: the steepest slope is inside the band, 1 + u0 / band (no jump at 0)
    assert np.abs(np.diff(left)).max() < (1.0 + 0.8 / 0.1) * (u[1] - u[0]) + 1e-9
    assert left[1000] == 0.0                                              # u = 0: nothing


def deadzone_plant(loop, u0):
    """Every command through a deadzone of ``u0`` on the way to the plant."""
    give = loop.plant.set_command

    def set_command(u):
        give((float(deadzone(u[0], u0)), float(deadzone(u[1], u0))))
    loop.plant.set_command = set_command


@pytest.mark.parametrize('config,u0', [('mip.yaml', 1.0), ('twsbt.yaml', 2.0)])
@pytest.mark.slow
def test_deadzone_compensation_shrinks_the_standstill_limit_cycle(config, u0):
    rms = {}
    for comp in (0.0, u0):
        loop = make(config, {'initial_state.phi': 0.02}, {'compensation.deadzone': comp})
        deadzone_plant(loop, u0)
        truth = standstill(loop, 31.0)[0]
        phi = truth['phi'][truth['t'] > 1.0]
        rms[comp] = float(np.sqrt(np.mean(phi ** 2)))
        assert loop.balance.safety.armed
    print(f'\n{config}: deadzone {u0}: standstill pitch RMS {rms[0.0]:.5f} rad without, '
          f'{rms[u0]:.5f} rad with the compensation')
    assert rms[0.0] > 0.004
    assert rms[u0] < 0.2 * rms[0.0]


# --------------------------------------------------------------------------- the battery

def test_battery_compensation_delivers_the_designed_volts_and_its_limit_follows():
    nominal, battery = 12.0, 9.0
    _, bc = controller('mip.yaml', **{'compensation.battery_nominal': nominal})
    comp = Compensation(bc.compensation, robots=401)
    u = np.linspace(-12.0, 12.0, 401)
    assert np.all(comp.limit(12.0, 12.0) == 12.0)     # no reading yet: as designed
    assert np.array_equal(comp.wheels(u, u, 12.0)[0], u)
    assert comp.set_battery(battery) and not comp.set_battery(math.nan)
    assert not comp.set_battery(-1.0)
    each = Compensation(bc.compensation, robots=3)       # a batch: one voltage each
    assert not each.set_battery([9.0, math.nan, 6.0])
    assert np.array_equal(each.limit(12.0, 12.0), [9.0, 12.0, 6.0])
    limit = comp.limit(12.0, 12.0)
    assert np.allclose(limit, battery)                # duty 1 on 9 V
    requested, _ = comp.wheels(np.clip(u, -limit, limit), u, 12.0)
    delivered = requested / nominal * battery         # the driver's duty on the battery
    assert np.abs(delivered - np.clip(u, -battery, battery)).max() < 1e-12
    assert np.abs(requested).max() == pytest.approx(12.0)


def battery_driver(loop, volts, nominal):
    """A driver on a battery of ``volts``: the request's duty cycle (over ``nominal``) of
    the battery, as the plant receives it."""
    give = loop.plant.set_command

    def set_command(u):
        duty = np.clip(np.asarray(u, float) / nominal, -1.0, 1.0)
        give(tuple(float(d * volts) for d in duty))
    loop.plant.set_command = set_command


def step_time(truth, target=0.5, start=2.0):
    """The first time after ``start`` from which the speed stays within 5 % of ``target``
    (until 5 s, the end of the demo's speed step)."""
    t, v = truth['t'], truth['v']
    sel = (t >= start) & (t < 5.0)
    out = np.nonzero(np.abs(v[sel] - target) > 0.05 * target)[0]
    if out.size and out[-1] == sel.sum() - 1:
        return math.inf                                 # not within 5 % at the end
    return t[sel][out[-1] + 1] - start if out.size else 0.0


def test_battery_compensation_keeps_the_demo_of_a_sagging_battery_as_designed():
    """The demo on a 9 V battery behind a driver referred to 12 V: without the
    compensation the loop gain is 3/4 of the design's and the run departs from the full
    battery's; with it (battery_state 9 V) the run is the full battery's to 1e-9 (the
    driver delivers exactly the designed volts, none beyond the 9 V limit)."""
    ideal = make('mip.yaml').run(5.0, Scenario(DEFAULT_SCENARIO)).arrays()[0]
    runs = {}
    for nominal in (0.0, 12.0):
        loop = make('mip.yaml', balance={'compensation.battery_nominal': nominal})
        battery_driver(loop, 9.0, 12.0)
        loop.set_battery(9.0)
        runs[nominal] = loop.run(5.0, Scenario(DEFAULT_SCENARIO)).arrays()[0]
        assert np.abs(loop.trace.arrays()[3]['left']).max() < 12.0
    times = {k: step_time(r) for k, r in runs.items()}
    print(f'\nmip.yaml on 9 V of 12: 0.5 m/s step within 5 % after {step_time(ideal):.3f} s '
          f'(full battery), {times[0.0]:.3f} s uncompensated, {times[12.0]:.3f} s compensated')
    for key in ('v', 'phi', 'X'):
        assert np.abs(runs[12.0][key] - ideal[key]).max() < 1e-9
    assert times[12.0] == step_time(ideal)
    assert np.abs(runs[0.0]['v'] - ideal['v']).max() > 0.01


def test_the_balance_node_takes_battery_state(ros_context, repo_root):
    from rclpy.node import Node
    from sensor_msgs.msg import BatteryState

    from mip_control.ros.graph import build_nodes
    from mip_control.ros.lifecycle import RosSession
    nodes = build_nodes(repo_root / 'config' / 'mip.yaml', context=ros_context, node_extra={
        'balance_controller': {'compensation.battery_nominal': 12.0}})
    balance = nodes[-1]
    with RosSession(context=ros_context, signals=False) as ros:
        node = Node('battery_publisher', context=ros_context)
        pub = node.create_publisher(BatteryState, 'battery_state', 10)
        ros.add(balance, node)
        ros.spin_until(lambda: pub.get_subscription_count() >= 1, wall_timeout=20)
        for volts in (float('nan'), 9.5):
            msg = BatteryState()
            msg.voltage = volts
            pub.publish(msg)
        ros.spin_until(lambda: balance.ctrl.compensation.voltage == 9.5, wall_timeout=20)
        assert balance.warn.count >= 1                  # the NaN: ignored with a warning
        assert balance.ctrl.compensation.limit(12.0, 12.0) == pytest.approx(9.5)
        assert balance.ctrl.compensation.diagnostics()['battery_voltage'] == '9.50'
    for n in nodes[:-1]:                                # (the session destroyed its own)
        n.destroy_node()


# --------------------------------------------------------------------------- slip

def test_a_synthetic_slip_is_detected_and_backs_the_command_off():
    """The linear model's own motion never trips the detector; an encoder speed jump of
    0.05 m/s in one period (10 m/s^2 that neither the pitch nor the command explains)
    trips it at once and the commands are halved (against the same controller without
    detection) while it lasts and slip_hold after; the jump back is a second slip."""
    ctrl, bc = controller('mip.yaml', **{'compensation.slip_threshold': 3.0,
                                         'compensation.slip_filter': 0.0,
                                         'compensation.slip_hold': 0.1})
    ref, _ = controller('mip.yaml', **{'compensation.slip_threshold': 0.0})
    d, dt = bc.design, bc.dt
    x = np.array([0.0, 0.0, 0.01, 0.0])
    for c in (ctrl, ref):
        c.step(0.0, dt, 0.0, x[2], 0.0, 0.0)
        assert c.request_arm(True, 0.0)[0]
    slip_at, seen = 300, []
    for k in range(1, 500):
        t = k * dt
        v = x[1] + (0.05 if slip_at <= k < slip_at + 40 else 0.0)   # the encoders' speed
        out = ctrl.step(t, dt, v, x[2], x[3], 0.2)
        plain = ref.step(t, dt, v, x[2], x[3], 0.2)
        seen.append((ctrl.compensation.slipping, out.left, plain.left, out.right, plain.right))
        x = d.Ad @ x + d.Bd[:, 0] * (out.left + out.right)
    slipping = np.array([s[0] for s in seen])
    assert not slipping[:slip_at - 1].any()            # the model's own motion: no slip
    assert slipping[slip_at - 1]                        # detected on the jump's sample
    assert ctrl.compensation.slips == 2                 # the jump on and the jump off
    row = seen[slip_at - 1]
    assert row[1] == pytest.approx(0.5 * row[2]) and row[3] == pytest.approx(0.5 * row[4])
    # after the jump off and slip_hold, no more slip
    hold = int(round(0.1 / dt))
    assert not slipping[slip_at + 40 + hold:].any()
    diag = ctrl.compensation.diagnostics()
    assert diag['slip'] is False and diag['slips'] == 2


def _slip_pair(**params):
    """A controller with slip detection (threshold 3 m/s^2, no filter, hold 0.1 s) and
    the same without, both armed on the linear model at rest."""
    ctrl, bc = controller('mip.yaml', **{'compensation.slip_threshold': 3.0,
                                         'compensation.slip_filter': 0.0,
                                         'compensation.slip_hold': 0.1, **params})
    ref, _ = controller('mip.yaml', **{'compensation.slip_threshold': 0.0, **params})
    for c in (ctrl, ref):
        c.step(0.0, bc.dt, 0.0, 0.0, 0.0, 0.0, 1e-5)
        assert c.request_arm(True, 0.0)[0]
    return ctrl, ref, bc


def test_an_estimator_restart_while_armed_is_a_slip_and_while_disarmed_is_not():
    """The estimate's pitch variance jumping back to its prior (the estimator started over:
    its encoders left its innovation gate) while armed is a slip: the commands as sent are
    halved from that period for slip_hold, a saturated one too (the limit is halved with
    it); the same restart of a disarmed robot is not."""
    ctrl, ref, bc = _slip_pair()
    dt = bc.dt
    for k in range(1, 5):
        ctrl.step(k * dt, dt, 0.0, 0.01, 0.0, 0.2, 1e-5)
        ref.step(k * dt, dt, 0.0, 0.01, 0.0, 0.2, 1e-5)
    assert ctrl.compensation.slips == 0
    out = ctrl.step(5 * dt, dt, 0.0, 0.01, 0.0, 0.2, 1e-4)       # the restart
    plain = ref.step(5 * dt, dt, 0.0, 0.01, 0.0, 0.2, 1e-4)
    assert ctrl.restarts == 1 and ctrl.compensation.slips == 1 and ctrl.compensation.slipping
    assert out.left == pytest.approx(0.5 * plain.left) and plain.left != 0.0
    assert out.right == pytest.approx(0.5 * plain.right)
    hold = int(round(0.1 / dt))
    for k in range(6, 7 + hold):
        ctrl.step(k * dt, dt, 0.0, 0.01, 0.0, 0.2, 1e-4)
    assert not ctrl.compensation.slipping
    # at the limit (a pitch of 0.3 rad asks for more than it): the command as sent is
    # backed off too, to slip_backoff times the limit
    ctrl, ref, _ = _slip_pair()
    limit = ctrl.model.input_limit
    out = ctrl.step(dt, dt, 0.0, 0.3, 0.0, 0.0, 1e-4)
    plain = ref.step(dt, dt, 0.0, 0.3, 0.0, 0.0, 1e-4)
    assert plain.saturated and plain.left == pytest.approx(limit)
    assert out.left == pytest.approx(0.5 * limit) and out.right == pytest.approx(0.5 * limit)
    idle, _ = controller('mip.yaml', **{'compensation.slip_threshold': 3.0})
    idle.step(0.0, dt, 0.0, 0.0, 0.0, 0.0, 1e-5)
    idle.step(dt, dt, 0.0, 0.0, 0.0, 0.0, 1e-4)
    assert idle.restarts == 1 and idle.compensation.slips == 0


@pytest.mark.parametrize('grip,slips,at_rest', [(0.1, True, False), (0.7, False, False),
                                                (0.1, False, True)])
def test_the_real_transporter_detects_its_slip_at_grip_0_1_and_none_at_its_grip(grip, slips,
                                                                                at_rest):
    """twsbt_real armed at rest for 1 s with the trim from 0 at arming (its arming
    transient): at grip 0.1 its tyres slide (the plant's slip work) and the detector fires;
    at its real grip 0.7 they do not and it never fires. Armed on the trim learnt at rest
    (the profile as packaged) there is no transient, and no slip even at grip 0.1."""
    loop = ClosedLoop.from_config(load_config('twsbt_real.yaml', [
        f'plant_sim.ground.grip={grip}', f'compensation.trim_at_rest={str(at_rest).lower()}']))
    while not loop.request_arm(True)[0]:
        loop.advance(loop.t + 0.005)
    loop.advance(loop.t + 1.0)
    slid = float(loop.plant.ground.slip_work)
    detected = int(loop.balance.compensation.slips)
    if slips:
        assert slid < -1.0 and detected >= 1
    else:
        assert slid == 0.0 and detected == 0


@pytest.mark.parametrize('sets,largest', [
    ((), 0.06),                                   # the profile: gate 3, slip_keeps_pitch
    (('state_estimator.filter.innovation_gate=10',
      'state_estimator.filter.slip_keeps_pitch=false'), 0.5)])   # the accelerometer restart
def test_the_real_transporter_keeps_its_pitch_through_a_slip(sets, largest):
    """twsbt_real armed at rest at grip 0.1 for 1 s, its tyres sliding in the arming
    transient of the trim from 0 (``compensation.trim_at_rest`` off): the estimated
    pitch stays within 0.06 rad of the truth (the 0.0175 rad crooked mount included)
    with the profile's estimator; restarting from an accelerometer that reads the
    slide's acceleration as tilt, it is more than 0.5 rad off."""
    loop = ClosedLoop.from_config(load_config('twsbt_real.yaml',
                                              ['plant_sim.ground.grip=0.1',
                                               'compensation.trim_at_rest=false', *sets]))
    while not loop.request_arm(True)[0]:
        loop.advance(loop.t + 0.005)
    loop.advance(loop.t + 1.0)
    truth, estimate = loop.trace.arrays()[:2]
    error = np.max(np.abs(np.interp(truth['t'], estimate['t'], estimate['phi'])
                          - truth['phi']))
    assert loop.estimator.reinitialisations >= 1 and float(loop.plant.ground.slip_work) < -1.0
    assert (error < largest) if not sets else (error > largest)


@pytest.mark.parametrize('config,force', [('mip.yaml', 200.0), ('twsbt.yaml', 2000.0)])
def test_slip_detection_changes_nothing_on_the_ideal_robot(config, force):
    """A threshold of 5 m/s^2 is never reached by the ideal robot, in the demo or after
    the largest push it recovers from (``docs/running.md``), and then every command is the
    one without detection, bit for bit."""
    for steps, duration in ((DEFAULT_SCENARIO, 9.0), ([{'arm': True}, {'duration': 2.0},
                                                       {'push': [force, 0.0, 0.0]},
                                                       {'duration': 4.0}], 6.0)):
        runs = []
        for threshold in (5.0, 0.0):
            loop = make(config, balance={'compensation.slip_threshold': threshold})
            runs.append(loop.run(duration, Scenario(steps)).arrays())
            assert loop.balance.safety.armed
        assert np.array_equal(runs[0][3]['left'], runs[1][3]['left'])
        assert np.array_equal(runs[0][0]['phi'], runs[1][0]['phi'])


# --------------------------------------------------------------------------- a batch

@pytest.mark.parametrize('config', CONFIGS)
@pytest.mark.slow
def test_robot_k_of_a_batch_with_every_compensation_is_its_single_robot_loop(config):
    cfg = load_config(config)
    steps = [{'arm': True}, {'duration': 1.0}, {'duration': 1.5, 'linear': 0.5},
             {'duration': 0.5, 'angular': 1.0}]
    plant = [{'initial_state.phi': 0.01 * k, 'sensors.accel_bias': [0.2 * k, 0.0, 0.0]}
             for k in range(3)]
    batch = ClosedLoop.from_config(cfg, plant=plant, seed=[5, 6, 7],
                                   overrides={'balance_controller': ALL_ON})
    truth = batch.run(3.0, Scenario(steps)).arrays()[0]
    for k in (0, 2):
        loop = ClosedLoop.from_config(cfg, seed=5 + k, overrides={
            'plant_sim': plant[k], 'balance_controller': ALL_ON})
        one = loop.run(3.0, Scenario(steps)).arrays()[0]
        for key in ('v', 'phi', 'X'):
            assert np.array_equal(truth[key][:, k], one[key]), (k, key)
        assert batch.balance.compensation.trim[k] == loop.balance.compensation.trim
        assert batch.balance.compensation.input_offset[k] == \
            loop.balance.compensation.input_offset


# --------------------------------------------------------------------------- settings

def test_an_integral_time_that_destabilises_the_loop_is_refused():
    cfg = load_config('mip.yaml')
    model = cfg.model('balance_controller')
    p = {**cfg.node_params('balance_controller'), 'compensation.integral': True,
         'compensation.integral_time': 0.5}
    with pytest.raises(DesignError, match=r'compensation.integral_time 0.5 s does not leave a '
                                          r'stable balance loop \(spectral radius 1\.\d+'):
        balance_config(model, p)


def test_the_compensations_diagnostics_keys_are_the_interface_tables():
    from mip_control.conventions import interface
    ctrl, _ = controller('mip.yaml', **{**ALL_ON, 'compensation.battery_nominal': 12.0,
                                        'compensation.traction_grip': 0.1})
    keys = [d.key for d in interface.DIAGNOSTICS['balance_controller']
            if d.condition in interface.COMPENSATIONS]
    assert list(ctrl.compensation.diagnostics()) == keys
    off, _ = controller('mip.yaml')
    assert off.compensation.diagnostics() == {}


def test_the_balance_node_refuses_a_destabilising_integral_time_in_one_line(domain_id,
                                                                           repo_root):
    import os
    import shutil
    import subprocess
    import sys
    exe = shutil.which('balance_controller', path=os.path.dirname(sys.executable))
    assert exe
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    proc = subprocess.run([exe, '--ros-args', '--params-file',
                           str(repo_root / 'config' / 'mip.yaml'), '-p',
                           'compensation.integral:=true', '-p',
                           'compensation.integral_time:=0.5'],
                          env=env, capture_output=True, text=True, timeout=60)
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith('error:')]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and 'compensation.integral_time 0.5 s does not leave a stable' \
        in lines[0], proc.stderr
    assert 'Traceback' not in proc.stderr
