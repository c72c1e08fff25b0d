"""The drive's friction and backlash composed with the ground's traction (ROS-free).

Under a finite ``ground.grip`` the wheel has its own speed ``s'`` (the tyre may slip), and
the drive's stick-slip acts on ``s' / r - phi'``, the wheel relative to the body
(:meth:`mip_sim.drive.Drive.free_step`). Oracles: a grip that never gives is the drive-only
plant bit for bit; on ice the stuck wheel breaks away at ``T_s / k`` (the ice takes no
torque, so a body at rest feels the motor's torque alone) while the centre of mass keeps
its horizontal momentum; the energy with what the two frictions took never increases; the
slope's statics (document 003 eq. 14) with a finite grip and friction.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mip_control.config import load_config
from mip_control.models.mip import MipModel
from mip_control.parameters.spec import defaults
from mip_control.parameters.tables import DRIVE
from mip_control.scenario import DEFAULT_SCENARIO, Scenario
from mip_sim.closed_loop import ClosedLoop
from mip_sim.drive import drive_config, wheel_torque_per_input
from mip_sim.ground import attach_ground, standing_lean
from mip_sim.integrator import Plant

RATE, PHYSICS = 200.0, 1000.0
MODELS = ['mip.yaml', 'twsbt.yaml']


def _model(name):
    return load_config(name).model('plant_sim')


def _drive(model, **values):
    d = defaults(DRIVE)
    d.update({k.replace('__', '.'): v for k, v in values.items()})
    return drive_config(d, model)


@pytest.mark.parametrize('name', ['mip_real.yaml', 'twsbt_real.yaml'])
def test_a_grip_that_never_gives_is_the_drive_only_plant_bit_for_bit(name):
    """The real profiles (friction, and for the transporter backlash) in the demo with a
    push: a grip of 1e6 (traction on, the wheel integrated apart, never slipping) against
    ``.inf`` (no ground model): every state of the trace identical."""
    runs = []
    for grip in ('.inf', '1000000.0'):
        loop = ClosedLoop.from_config(load_config(name, [f'ground.grip={grip}']))
        loop.drive(Scenario(DEFAULT_SCENARIO), end=6.0)
        loop.advance(3.0)
        loop.push(force=(20.0, 0.0, 0.0))
        loop.advance(6.0)
        truth, _, _, wheel = loop.trace.arrays()
        runs.append({**truth, **wheel})
        assert loop.plant.drive is not None and loop.plant.drive.friction
        if grip != '.inf':
            g = loop.plant.ground
            assert g.traction and not g.slipping and g.slip_work == 0.0
            assert np.array_equal(g.wheel[1], loop.plant.state[1])
    for key in ('X', 'Y', 'v', 'phi', 'delta', 'left', 'right'):
        assert np.array_equal(runs[0][key], runs[1][key]), key


def test_robot_k_of_n_is_its_one_robot_run_with_friction_and_traction():
    """A batch with friction on every robot and grips ``inf, 0.06, 0.02, 0``: each robot is
    its own one-robot plant exactly (robot 0, gripping in a batch that integrates the
    wheel apart, is the drive-only plant)."""
    model = _model('mip.yaml')
    k = wheel_torque_per_input(model)
    grips = [math.inf, 0.06, 0.02, 0.0]
    one = {'drive.coulomb_torque': 0.03 * k, 'drive.breakaway_torque': 0.05 * k}
    snaps = [{**defaults(DRIVE), **one} for _ in grips]
    x0 = np.array([0.0, 0.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0])
    batch = attach_ground(Plant([model] * len(grips), PHYSICS, RATE, 0.0, 1.55,
                                initial_state=np.tile(x0, (len(grips), 1)),
                                drive=drive_config(snaps, model)), 0.0, grips)
    singles = [attach_ground(Plant(model, PHYSICS, RATE, 0.0, 1.55, initial_state=x0,
                                   drive=drive_config(s, model)), 0.0, g)
               for s, g in zip(snaps, grips)]
    assert singles[0].ground is None
    rng = np.random.default_rng(5)
    slipped = np.zeros(len(grips), bool)
    stuck = np.zeros(len(grips), bool)
    for u in rng.uniform(-6, 6, size=120):
        batch.set_command((u, u))
        batch.step_control_period()
        slipped |= batch.ground.slipping
        stuck |= batch.drive.stuck[0]
        for i, p in enumerate(singles):
            p.set_command((u, u))
            p.step_control_period()
            assert np.array_equal(batch.state[i], p.state), i
            assert batch.drive.friction_work[i] == p.drive.friction_work
    assert list(slipped) == [False, True, True, True] and stuck.all()


def _robot(model):
    """A strategy of one robot's non-idealities on ``model``: the drive's (friction, gears,
    and for the voltage-driven model a battery, PWM and a deadzone) and the ground's (a
    grip, a slope), each on or off."""
    k, volts = wheel_torque_per_input(model), model.input_unit == 'V'
    lim = model.input_limit
    drive = {'drive.coulomb_torque': st.sampled_from([0.0, 0.02 * k * lim]),
             'drive.breakaway_torque': st.sampled_from([0.0, 0.04 * k * lim]),
             'drive.backlash': st.sampled_from([0.0, 0.01, 0.03])}
    if volts:
        drive.update({'battery.capacity': st.sampled_from([0.0, 0.01]),
                      'battery.internal_resistance': st.sampled_from([0.0, 0.5]),
                      'driver.pwm_bits': st.sampled_from([0, 6]),
                      'driver.deadzone': st.sampled_from([0.0, 0.1 * lim])})
    ground = st.tuples(st.sampled_from([0.0, 0.03]),
                       st.sampled_from([math.inf, 0.3, 0.05, 0.0]))
    return st.tuples(st.fixed_dictionaries(drive), ground).filter(
        lambda r: r[0]['drive.breakaway_torque'] >= r[0]['drive.coulomb_torque']
        and math.tan(r[1][0]) <= r[1][1])


@st.composite
def _mixed_batch(draw):
    name = draw(st.sampled_from(MODELS))
    model = _model(name)
    robots = draw(st.lists(_robot(model), min_size=2, max_size=4))
    return name, robots, draw(st.integers(0, 2 ** 16))


@settings(max_examples=12, deadline=None, derandomize=True)
@given(_mixed_batch())
@pytest.mark.slow
def test_robot_k_of_a_generated_mix_of_every_feature_is_its_one_robot_plant(case):
    """Generated batches of 2-4 robots, each with its own mix of friction, gears, battery,
    PWM, deadzone, slope and grip (off or on), driven by the same seeded random inputs per
    wheel (a period's command held, the timeout off) from a lean of 0.05 rad: each robot's
    state, friction work and slip work are its one-robot plant's bit for bit every
    period."""
    name, robots, seed = case
    model = _model(name)
    lim = model.input_limit
    x0 = np.array([0.0, 0.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0])
    snaps = [{**defaults(DRIVE), **d} for d, _ in robots]
    slope = [g[0] for _, g in robots]
    grip = [g[1] for _, g in robots]
    batch = attach_ground(Plant([model] * len(robots), PHYSICS, RATE, 0.0, 1.55,
                                initial_state=np.tile(x0, (len(robots), 1)),
                                drive=drive_config(snaps, model)), slope, grip)
    singles = [attach_ground(Plant(model, PHYSICS, RATE, 0.0, 1.55, initial_state=x0,
                                   drive=drive_config(s, model)), a, g)
               for s, a, g in zip(snaps, slope, grip)]
    rng = np.random.default_rng(seed)
    for u in rng.uniform(-lim, lim, size=(60, 2)):
        for p in [batch, *singles]:
            p.set_command(tuple(u))
            p.step_control_period()
        for i, p in enumerate(singles):
            assert np.array_equal(batch.state[i], p.state), i
            if p.drive is not None:
                assert batch.drive.friction_work[i] == p.drive.friction_work, i
            if p.ground is not None and batch.ground is not None:
                assert batch.ground.slip_work[i] == p.ground.slip_work, i


@pytest.mark.parametrize('name', MODELS)
def test_on_ice_the_wheel_breaks_away_at_the_static_torque_and_momentum_is_kept(name):
    """Grip 0, the body hanging at rest (``phi = pi``, no ground contact), a slow ramp of
    the input: the stuck wheel and the body move as one only through the motor's internal
    torque, which the ice cannot take, so the wheel breaks away at ``T_s / k`` (within 1 %);
    then it spins against the body while the whole robot's horizontal momentum stays 0
    (1e-9 of 0.1 m/s of the robot)."""
    model = _model(name)
    k = wheel_torque_per_input(model)
    lim = model.input_limit
    ts, tc = 0.3 * k * lim, 0.15 * k * lim
    x0 = np.array([0.0, 0.0, math.pi, 0.0, 0.0, 0.0, 0.0, 0.0])
    plant = attach_ground(Plant(model, PHYSICS, RATE, 0.0, None, initial_state=x0,
                                drive=_drive(model, drive__coulomb_torque=tc,
                                             drive__breakaway_torque=ts)), 0.0, 0.0)
    g, xp, r = plant.ground, plant.xp, model.wheel_radius
    T, peak = 10.0, 0.5 * lim
    scale = g.m_t * 0.1
    rel, inputs, held = [], [], True
    for _ in range(int(T * RATE)):
        u = peak * plant.t / T
        plant.set_command((u, u))
        plant.step_control_period()
        z = g.components(xp, plant.state)
        assert abs(g.momentum(xp, z)) < 1e-9 * scale
        rel.append(z[9] / r - z[3])
        inputs.append(u)
        held = held and plant.drive.stuck[0]
    rel = np.array(rel)
    moving = np.flatnonzero(np.abs(rel) > 1e-9)
    assert inputs[moving[0]] == pytest.approx(ts / k, rel=0.01)
    assert np.all(np.abs(rel[:moving[0]]) <= 1e-12)     # stuck: relative speed 0 (rounding)
    assert abs(rel[-1]) > 1.0 and not held               # spinning against the body
    assert abs(plant.state[1]) < 0.05 * abs(g.wheel[1])  # the tyre spins, the robot stays


@pytest.mark.parametrize('name', MODELS)
def test_energy_with_what_both_frictions_took_never_increases(name):
    """A passive robot (no input; document 000's without back-emf, document 003's with its
    viscous drive friction) swinging as a pendulum from 0.5 rad below the horizontal axle
    (no ground contact) with its tyre spinning at 0.2 m/s, grip 0.3, Coulomb and
    break-away friction in the drive: both stick-slip models engage (the tyre slips and
    grips again, the wheel sticks to the body and breaks away). The energy of the robot
    with the wheel apart (:meth:`Ground.energy`) never increases (1e-9 of ``m g L`` a
    period), nor does it with what the drive's and the contact's friction took (the budget;
    1e-8: their work is a trapezoid of each step); for document 000, without other losses,
    the budget is the initial energy (1e-6)."""
    model = _model(f'{name}')
    mip = name == 'mip.yaml'
    if mip:
        model = MipModel(model.params, back_emf=False)
    tc, ts = (0.03, 0.05) if mip else (5.0, 8.0)
    x0 = np.array([0.0, 0.0, math.pi - 0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    plant = attach_ground(Plant(model, PHYSICS, RATE, 0.0, None, initial_state=x0,
                                drive=_drive(model, drive__coulomb_torque=tc,
                                             drive__breakaway_torque=ts)), 0.0, 0.3)
    g, xp = plant.ground, plant.xp
    g.wheel = [0.0, 0.2]
    g.slipping, g.direction = True, 1.0
    plant.drive.reset(g.components(xp, plant.state))

    def energy():
        return float(g.energy(model, g.components(xp, plant.state)))
    mech, budget, slips, sticks = [energy()], [energy()], [], []
    for _ in range(int(3 * RATE)):
        plant.step_control_period()
        mech.append(energy())
        budget.append(mech[-1] - plant.drive.friction_work - g.slip_work)
        slips.append(bool(g.slipping))
        sticks.append(bool(plant.drive.stuck[0]))
    scale = g.mgl
    assert np.diff(mech).max() <= 1e-9 * scale
    assert np.diff(budget).max() <= 1e-8 * scale
    assert g.slip_work < 0 and plant.drive.friction_work < 0
    assert True in slips and False in slips and True in sticks and False in sticks
    if mip:
        np.testing.assert_allclose(budget, budget[0], rtol=0, atol=1e-6 * scale)


def test_a_slope_with_friction_and_a_finite_grip_holds():
    """document 000's real profile (its drive's friction, battery and PWM) on a 3 deg slope
    with grip 0.6: armed, it balances 10 s without falling, at the standing lean of the
    statics (within 15 %), and its tyres never slip (the holding force ``m_t g sin(alpha)``
    is 5 % of ``mu N``)."""
    alpha = math.radians(3.0)
    loop = ClosedLoop.from_config(load_config('mip_real.yaml', [f'ground.slope={alpha!r}',
                                                                'ground.grip=0.6']),
                                  metrics=True)
    truth = loop.run(10.0, Scenario([{'arm': True}, {'duration': 10.0}])).arrays()[0]
    r = loop.metrics.results()
    assert r['armed'] and not r['lost']
    g = loop.plant.ground
    assert g.traction and loop.plant.drive.friction and g.slip_work == 0.0
    lean, _ = standing_lean(loop.plant.model, alpha)
    late = truth['t'] > 5.0
    assert np.mean(truth['phi'][late]) == pytest.approx(lean, rel=0.15)
    assert np.max(np.abs(truth['phi'])) < 0.3


@pytest.mark.slow
def test_the_closed_loop_batch_of_the_transporter_profile_is_its_one_robot_loops():
    """``twsbt_real.yaml`` (friction and backlash; its lost IMU samples off, a batch cannot
    coast) in a ROS-free batch with the profile's grip, ice-like 0.05 and a slope: each
    robot's state after 2 s driving and turning is its one-robot loop's, bit for bit."""
    cfg = load_config('twsbt_real.yaml', ['plant_sim.sensors.drop_rate=0'])
    plants = [{}, {'ground.grip': 0.05}, {'ground.grip': 0.7, 'ground.slope': 0.03}]
    one = [ClosedLoop.from_config(cfg, overrides={'plant_sim': p}) for p in plants]
    batch = ClosedLoop.from_config(cfg, plant=plants, seed=[0] * len(plants))
    for loop in [*one, batch]:
        loop.request_arm(True)
        loop.set_cmd_vel(0.3, 0.2)
        for _ in range(int(2 * RATE)):
            loop.step()
    for k, loop in enumerate(one):
        assert np.array_equal(batch.plant.state[k], loop.plant.state), k
        assert batch.plant.ground.slip_work[k] == loop.plant.ground.slip_work
    assert batch.plant.ground.slip_work[1] < 0 and batch.plant.drive.bk is not None



@pytest.mark.parametrize('plants, demo', [
    ([{}, {'ground.grip': 0.005}], False),              # the profile's grip, and sliding
    # without gears, with, and with gears on a tyre that slips: the one that slips makes
    # the batch's drive decide again in the new contact, the others must decide as once
    ([{'drive.backlash': 0.0}, {'drive.backlash': 0.02},
      {'drive.backlash': 0.02, 'ground.grip': 0.02}], True),
])
@pytest.mark.slow
def test_the_closed_loop_batch_of_the_mip_profile_is_its_one_robot_loops(plants, demo):
    """``mip_real.yaml`` (friction, a battery through an 8-bit driver, the profile's grip)
    in a ROS-free batch: each robot is its one-robot loop bit for bit, the battery's charge
    and the friction's work too (the one-robot path has shortcuts of its own: the battery's
    driver on floats, the gears' response evaluated only where it is used). Driving 2 s
    at 0.4 m/s turning, or the demo scenario to 2.5 s (past the sliding tyre's break-aways
    while the gears of the others separate)."""
    # (the trim from 0 at arming, not learnt at rest: its arming kick slides the tyre of grip
    # 0.005, which armed on the trim learnt at rest stays put for these 2 s)
    cfg = load_config('mip_real.yaml', ['plant_sim.sensors.drop_rate=0',
                                        'compensation.trim_at_rest=false'])
    one = [ClosedLoop.from_config(cfg, overrides={'plant_sim': p}) for p in plants]
    batch = ClosedLoop.from_config(cfg, plant=plants, seed=[0] * len(plants))
    for loop in [*one, batch]:
        if demo:
            loop.run(2.5, Scenario(DEFAULT_SCENARIO))
            continue
        loop.request_arm(True)
        loop.set_cmd_vel(0.4, 0.5)
        for _ in range(int(2 * RATE)):
            loop.step()
    d = batch.plant.drive
    for k, loop in enumerate(one):
        assert np.array_equal(batch.plant.state[k], loop.plant.state), k
        assert d.charge_drawn[k] == loop.plant.drive.charge_drawn > 0
        assert d.friction_work[k] == loop.plant.drive.friction_work < 0
    slip = batch.plant.ground.slip_work
    if demo:
        assert slip[2] < 0 == slip[0] == slip[1] and d.bk.on.tolist() == [False, True, True]
    else:
        assert slip[1] < 0 == slip[0]
