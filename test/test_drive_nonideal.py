"""The non-ideal drive (mip_sim/drive.py): stick-slip friction, battery, PWM (ROS-free).

Oracles: the held wheel's own first-order model (document 000 eq. 4.14, document 003
eqs. 6 and 12) with the Coulomb torque, integrated by scipy; the energy of the model
(:meth:`PlantModel.energy`) plus the friction work; the battery's circuit equations
evaluated on the plant's published readings; the ideal plant bit for bit when off.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mip_control.config import load_config
from mip_control.models.mip import MipModel
from mip_control.models.registry import make_model
from mip_control.parameters.files import read_params_file
from mip_control.parameters.spec import ParameterError, by_name, coerce, defaults
from mip_control.parameters.tables import DRIVE
from mip_sim.closed_loop import ClosedLoop
from mip_sim.drive import drive_config, wheel_torque_per_input
from mip_sim.integrator import Plant

RATE, PHYSICS = 200.0, 1000.0


def _model(repo_root, name):
    return make_model(read_params_file(repo_root / 'config' / name))


def _drive(model, **values):
    d = defaults(DRIVE)
    d.update({k.replace('__', '.'): v for k, v in values.items()})
    return drive_config(d, model)


def _held(model, cfg):
    return Plant(model, PHYSICS, RATE, command_timeout=0.0, held=True, drive=cfg)


def _wheel_speeds(model, state):
    r, h = model.wheel_radius, model.track / 2
    return (state[1] - h * state[5]) / r, (state[1] + h * state[5]) / r


def _ramp(plant, u_of_t, periods):
    """Run the held plant with the same command on both wheels; ``(u, w_left)`` per period
    (the command of the period and the wheel speed at its end)."""
    out = []
    for _ in range(periods):
        u = u_of_t(plant.t)
        plant.set_command((u, u))
        plant.step_control_period()
        out.append((u, _wheel_speeds(plant.model, plant.state)[0]))
    return np.array(out)


@pytest.mark.parametrize('name', ['mip.yaml', 'twsbt.yaml'])
def test_held_wheel_breaks_away_at_static_torque_and_stops_at_coulomb(repo_root, name):
    model = _model(repo_root, name)
    k = wheel_torque_per_input(model)
    lim = model.input_limit
    ts, tc = 0.3 * k * lim, 0.15 * k * lim
    plant = _held(model, _drive(model, drive__coulomb_torque=tc, drive__breakaway_torque=ts))
    T = 10.0                                 # 0 -> lim/2 in T, back to 0 in T
    peak = 0.5 * lim

    def u_of_t(t):
        return peak * (t / T if t < T else max(0.0, 2.0 - t / T))
    run = _ramp(plant, u_of_t, int(2 * T * RATE))
    u, w = run[:, 0], run[:, 1]
    moving = np.flatnonzero(w != 0.0)
    start = u[moving[0]]
    assert start == pytest.approx(ts / k, rel=0.01)          # break-away / torque per input
    assert np.all(w[:moving[0]] == 0.0)                       # exactly stuck before
    assert np.all(np.abs(u[:moving[0]]) * k <= ts * (1 + 1e-12))
    stop_i = moving[-1] + 1
    assert np.all(w[stop_i:] == 0.0)                           # stays stuck, exactly 0.0
    u_stop = u[stop_i]
    # oracle: the held wheel w' = a w + b (u(t) - T_c / k) from the break-away instant
    a, b = model.held_wheel_dynamics()
    t_break = T * (ts / k) / peak

    def rhs(t, y):
        return [a * y[0] + b * (u_of_t(t) - tc / k)]

    def stopped(t, y):
        return y[0]
    stopped.terminal, stopped.direction = True, -1
    sol = solve_ivp(rhs, (t_break, 2 * T), [1e-12], events=stopped, rtol=1e-10, atol=1e-12,
                    max_step=0.01)
    u_ref = u_of_t(sol.t_events[0][0])
    assert u_stop == pytest.approx(u_ref, rel=0.01)
    assert u_stop <= tc / k * (1 + 1e-9)          # below Coulomb: the wheel's lag on the ramp


def test_mip_slow_descent_stops_at_coulomb_value(repo_root):
    """The voltage-driven wheel (time constant 1/2.3 s) on a slow descent: it stops where
    the drive torque falls to the Coulomb torque, within 1 %."""
    model = _model(repo_root, 'mip.yaml')
    k = wheel_torque_per_input(model)
    tc, ts = 1.5 * k, 3.0 * k                             # 1.5 V and 3 V equivalents
    plant = _held(model, _drive(model, drive__coulomb_torque=tc, drive__breakaway_torque=ts))
    plant.set_command((3.5, 3.5))
    for _ in range(int(3 * RATE)):
        plant.step_control_period()
    assert _wheel_speeds(model, plant.state)[0] > 0
    t0, slope = plant.t, 0.02                             # V/s from 2 V down
    run = _ramp(plant, lambda t: 2.0 - slope * (t - t0), int(30 * RATE))
    stop_i = np.flatnonzero(run[:, 1] == 0.0)[0]
    assert run[stop_i, 0] == pytest.approx(tc / k, rel=0.01)
    assert np.all(run[stop_i:, 1] == 0.0)


def test_friction_never_adds_energy(repo_root):
    """A passive pendulum (no back-emf, no input) swinging down from 0.3 rad with Coulomb
    and break-away friction: the model's energy never increases, and the energy plus
    what friction took is the initial energy (RK4 to 1e-6 relative)."""
    params = _model(repo_root, 'mip.yaml').params
    model = MipModel(params, back_emf=False)
    cfg = _drive(model, drive__coulomb_torque=0.02, drive__breakaway_torque=0.03)
    x0 = np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0])
    plant = Plant(model, PHYSICS, RATE, command_timeout=0.0, ground_pitch_limit=None,
                  initial_state=x0, drive=cfg)
    E0 = float(model.energy(x0[:6]))
    energy, work, stuck = [E0], [0.0], 0
    for _ in range(int(10 * RATE)):
        plant.step_control_period()
        energy.append(float(model.energy(plant.state[:6])))
        work.append(plant.drive.friction_work)
        stuck += bool(plant.drive.stuck[0])
    energy, work = np.array(energy), np.array(work)
    assert np.all(np.diff(energy) <= 1e-9 * E0)
    assert np.all(np.diff(work) <= 1e-12)
    np.testing.assert_allclose(energy - work, E0, rtol=1e-6)
    assert work[-1] < -0.1 * E0                  # friction did take energy


def test_free_robot_with_both_wheels_stuck_rolls_as_one_body(repo_root):
    """Break-away far above what gravity can exert: the wheels stay locked to the body
    (relative speed 0 to rounding), the robot a rigid rolling pendulum."""
    model = _model(repo_root, 'mip.yaml')
    cfg = _drive(model, drive__coulomb_torque=50.0, drive__breakaway_torque=60.0)
    x0 = np.array([0.0, 0.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0])
    plant = Plant(model, PHYSICS, RATE, command_timeout=0.0, initial_state=x0, drive=cfg)
    for _ in range(int(0.5 * RATE)):
        plant.step_control_period()
        x_dot, phi_dot = plant.state[1], plant.state[3]
        assert abs(x_dot / model.wheel_radius - phi_dot) <= 1e-12 * (1 + abs(phi_dot))
        assert plant.state[5] == 0.0
    assert plant.state[2] > 0.1                  # it falls, as one body


def _batch_runs(model_names, repo_root, plants):
    """Robot k of a batch of free robots (each its drive) equals its one-robot run."""
    cfg = load_config(repo_root / 'config' / model_names)
    one = [ClosedLoop.from_config(cfg, overrides={'plant_sim': p}) for p in plants]
    batch = ClosedLoop.from_config(cfg, plant=plants, seed=[0] * len(plants))
    for loop in [*one, batch]:
        loop.request_arm(True)
        loop.set_cmd_vel(0.3, 0.0)
        for _ in range(int(1.5 * RATE)):
            loop.step()
    return one, batch


@pytest.mark.slow
@pytest.mark.parametrize('name', ['mip.yaml', 'twsbt.yaml'])
def test_off_is_the_ideal_plant_and_robot_k_is_its_own_run(repo_root, name):
    volts = name == 'mip.yaml'
    drive = {'drive.coulomb_torque': 0.004, 'drive.breakaway_torque': 0.006,
             'drive.backlash': 0.02}
    if volts:
        drive.update({'battery.capacity': 0.5, 'battery.internal_resistance': 0.4,
                      'battery.initial_charge': 0.6, 'driver.pwm_bits': 8})
    plants = [{}, drive, {'drive.coulomb_torque': 0.004}]
    one, batch = _batch_runs(name, repo_root, plants)
    ideal = ClosedLoop.from_config(load_config(repo_root / 'config' / name))
    ideal.request_arm(True)
    ideal.set_cmd_vel(0.3, 0.0)
    for _ in range(int(1.5 * RATE)):
        ideal.step()
    assert one[0].plant.drive is None
    assert np.array_equal(one[0].plant.state, ideal.plant.state)
    for k, loop in enumerate(one):
        assert np.array_equal(batch.plant.state[k], loop.plant.state), k
    assert not np.array_equal(one[1].plant.state, ideal.plant.state)
    if volts:
        assert batch.plant.drive.charge_drawn[1] == one[1].plant.drive.charge_drawn
        assert batch.plant.drive.charge_drawn[0] == 0.0


@pytest.mark.parametrize('name', ['mip.yaml', 'twsbt.yaml'])
def test_backlash_the_wheel_does_not_move_over_the_free_play(repo_root, name):
    """Held body with friction, the motor driven forward, then reversed slowly: from the
    last sample in contact at one wall to the first at the other the motor turns by the
    free play relative to the wheel (within 2 %), the wheel by less than 2 % of it."""
    model = _model(repo_root, name)
    k = wheel_torque_per_input(model)
    lim, b = model.input_limit, 0.05
    cfg = _drive(model, drive__coulomb_torque=0.1 * k * lim,
                 drive__breakaway_torque=0.15 * k * lim, drive__backlash=b)
    plant = _held(model, cfg)
    T = 8.0
    r, h = model.wheel_radius, model.track / 2
    rows = []
    for _ in range(int(2 * T * RATE)):
        t = plant.t
        u = 0.3 * lim * max(1 - 2 * t / T, -1.0)
        plant.set_command((u, u))
        plant.step_control_period()
        bk = plant.drive.bk
        wheel = (plant.state[0] - h * plant.state[4]) / r
        rows.append((wheel, bk.motor_angle[0], bool(bk.free[0])))
    wheel, motor, free = np.array(rows).T
    changes = np.flatnonzero(np.diff(free) != 0)
    assert len(changes) == 3                        # engaged, apart at u ~ 0, engaged again
    j0, j1 = changes[1], changes[2] + 1             # in contact before / after the gap
    assert not free[j0] and not free[j1]
    relative = (motor[j1] - wheel[j1]) - (motor[j0] - wheel[j0])
    assert relative == pytest.approx(-b, rel=0.02)
    assert abs(wheel[j1] - wheel[j0]) < 0.02 * b


def test_backlash_contact_conserves_momentum_and_loses_energy(repo_root):
    """Held transporter wheels without viscous friction: a torque pulse spins the motors
    through the gap, they hit the wheels with no torque applied; the angular momentum of
    wheel side plus motor side (referred to the wheel) is the same after the impact, the
    kinetic energy less."""
    params = dict(_model(repo_root, 'twsbt.yaml').params)
    params['drive.psi'] = 0.0
    model = make_model({'model': 'twsbt', **params})
    b = 0.05
    plant = _held(model, _drive(model, drive__backlash=b))
    bk = plant.drive.bk
    J = bk.J
    a, bb = model.held_wheel_dynamics()
    J_wheel = 1.0 / (params['drive.rho'] * bb) - J      # the wheel side alone

    def momentum_energy():
        w = plant.state[1] / model.wheel_radius
        m = bk.motor_speed[0]
        return J_wheel * w + J * m, 0.5 * J_wheel * w * w + 0.5 * J * m * m
    plant.set_command((1.0, 1.0))
    plant.step_control_period()
    plant.set_command((0.0, 0.0))
    before = None
    for _ in range(int(0.2 * RATE)):
        was_free = bool(bk.free[0])
        p0, e0 = momentum_energy()
        plant.step_control_period()
        if was_free and not bk.free[0]:
            before = (p0, e0)
            break
    assert before is not None                      # the impact happened
    p1, e1 = momentum_energy()
    assert p1 == pytest.approx(before[0], rel=1e-9)
    assert e1 < before[1] * (1 - 1e-3)
    assert bk.motor_speed[0] == pytest.approx(plant.state[1] / model.wheel_radius, rel=1e-12)


def test_battery_sag_charge_and_delivered_volts(repo_root):
    """Held wheels against Coulomb friction at a constant request on a battery: each motor
    carries the current whose torque balances the friction, the terminal voltage is the
    open-circuit one less I R, the charge drawn the integral of the current, the volts
    delivered (read back from the wheel's steady speed, eq. 4.14) duty x terminal."""
    model = _model(repo_root, 'mip.yaml')
    p = model.params
    k = wheel_torque_per_input(model)
    full, empty, R, cap, s0, tc = 12.6, 9.9, 0.5, 1.0, 0.8, 2.0 * k
    cfg = _drive(model, battery__capacity=cap, battery__full_voltage=full,
                 battery__empty_voltage=empty, battery__internal_resistance=R,
                 battery__initial_charge=s0, drive__coulomb_torque=tc)
    plant = _held(model, cfg)
    u = 0.6 * model.input_limit
    duty = u / model.input_limit
    plant.set_command((u, u))
    volts, amps, drawn, ocv, speed = [], [], [], [], []
    for _ in range(int(8 * RATE)):          # 12 time constants (the battery's R adds lag)
        plant.step_control_period()
        d = plant.drive
        soc = s0 - d.charge_drawn / (cap * 3600)
        volts.append(d.voltage)
        amps.append(d.current)
        drawn.append(d.charge_drawn)
        ocv.append(empty + (full - empty) * soc)
        speed.append(_wheel_speeds(model, plant.state)[0])
    volts, amps, ocv = np.array(volts), np.array(amps), np.array(ocv)
    # steady: each motor's torque eta_g eta_m K_m K_g I balances the Coulomb torque, and
    # the battery gives duty x (sum of the motor currents)
    i_motor = tc / (p['gear.eta_g'] * p['motor.eta_m'] * p['motor.K_m'] * p['gear.K_g'])
    assert amps[-1] == pytest.approx(2 * duty * i_motor, rel=1e-3)
    # sag = I R (against the open-circuit voltage at the charge of the last step)
    assert ocv[-1] - volts[-1] == pytest.approx(amps[-1] * R, rel=1e-3)
    # charge drawn = integral of the current (trapezoid of the per-period readings)
    integral = np.trapezoid(np.concatenate([[amps[0]], amps]), dx=1 / RATE)
    assert drawn[-1] == pytest.approx(integral, rel=2e-3)
    assert ocv[-1] < ocv[0]                               # the battery runs down
    # delivered: the held wheel's steady speed w = -b (V - T_c / k) / a of (4.14)
    a, b = model.held_wheel_dynamics()
    w = speed[-1]
    assert -a * w / b + tc / k == pytest.approx(duty * volts[-1], rel=1e-3)
    assert duty * volts[-1] < u                           # sagging: less than asked


def test_pwm_quantises_the_duty(repo_root):
    model = _model(repo_root, 'mip.yaml')
    bits = 4
    plant = _held(model, _drive(model, driver__pwm_bits=bits))
    u = 0.37 * model.input_limit
    plant.set_command((u, u))
    plant.step_control_period()
    n = 2 ** bits - 1
    expected = round(0.37 * n) / n * model.input_limit            # 6/15 of the supply
    assert plant.drive.applied[0] == pytest.approx(expected, rel=1e-12)
    assert expected != pytest.approx(u, rel=0.01)


@pytest.mark.parametrize('values, message', [
    ({'drive.coulomb_torque': 0.2, 'drive.breakaway_torque': 0.1}, "'drive.breakaway_torque'"),
    ({'battery.capacity': 1.0, 'battery.full_voltage': 9.0, 'battery.empty_voltage': 9.5},
     "'battery.empty_voltage'"),
])
def test_bad_drive_values_refused_in_one_line(repo_root, values, message):
    model = _model(repo_root, 'mip.yaml')
    d = {**defaults(DRIVE), **values}
    with pytest.raises(ParameterError, match=message) as info:
        drive_config(d, model)
    assert '\n' not in str(info.value)
    cfg = load_config(repo_root / 'config' / 'mip.yaml')
    with pytest.raises(ParameterError, match=message):
        ClosedLoop.from_config(cfg, overrides={'plant_sim': values})


def test_battery_refused_on_the_torque_driven_model(repo_root):
    model = _model(repo_root, 'twsbt.yaml')
    with pytest.raises(ParameterError, match='voltage-driven'):
        drive_config({**defaults(DRIVE), 'battery.capacity': 1.0}, model)


@pytest.mark.parametrize('name', [s.name for s in DRIVE])
def test_negative_drive_values_refused(name):
    spec = by_name(DRIVE)[name]
    with pytest.raises(ParameterError, match=name.replace('.', r'\.')):
        coerce(spec, -1 if spec.kind == 'integer' else -1.0, 'plant_sim')


def test_drive_defaults_are_off(repo_root):
    for name in ('mip.yaml', 'twsbt.yaml'):
        assert drive_config(defaults(DRIVE), _model(repo_root, name)) is None
    assert math.isfinite(defaults(DRIVE)['battery.full_voltage'])
