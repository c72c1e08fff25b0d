"""A pushed robot's written-out step on floats (:func:`mip_sim.rk4_floats.pushed`) is the
generic step of :func:`mip_sim.integrator.rates` bit for bit (ROS-free).

Oracle: the generic lines themselves on Python floats -- :func:`mip_sim.integrator.rates`
(and :meth:`Ground.rates`) with :data:`GENERIC`, the float namespace marked as a batch so
that no written-out dispatch is taken (``math``'s functions, the same conditionals) -- in
the classical step :func:`mip_sim.integrator._rk4`: from random states including ones
resting on the ground (the contact branch) and pressing into it, forces and torques
alone and together, both models, every component equal. Then the plant: a pushed robot's
periods against the same plant stepping through the generic lines, and the non-ideal
drive's written-out steps against its generic step (:attr:`Drive.written_out` off).
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from float_paths import LIMIT, assert_same_run, random_states

from mip_control.config import load_config
from mip_control.control.ops import FLOAT
from mip_control.scenario import Scenario
from mip_sim import drive, drive_floats, gears_floats, ground, integrator
from mip_sim.closed_loop import ClosedLoop
from mip_sim.ground import Ground
from mip_sim.integrator import MassMatrix, Plant, Wrench, _clamp, _rk4, rates, rk4_step_components
from mip_sim.rk4_floats import pushed, rk4_floats, stage_accel

DT = 1e-3
#: the float namespace that takes the generic lines (no written-out dispatch)
GENERIC = SimpleNamespace(**{**vars(FLOAT), 'batch': True})
WRENCHES = [Wrench(np.array([7.0, 0.3, -2.0]), np.zeros(3)),          # a force
            Wrench(np.zeros(3), np.array([0.4, -1.5, 0.8])),          # a torque
            Wrench(np.array([-30.0, 0.0, 4.0]), np.array([-0.2, 2.0, -0.6]))]


@pytest.mark.parametrize('name', ['mip.yaml', 'twsbt.yaml'])
def test_the_pushed_written_out_step_is_the_generic_one_bit_for_bit(name):
    """The documents' ground, 8 components: the step, the integrator's step (and its
    clamp), the derivative and the drive's accelerations, each with the ground contact and
    without; a wrench that moves the contact decision (the pitch acceleration's sign on
    the ground) is among them."""
    model = load_config(name).model('plant_sim')
    mass, L = MassMatrix(model), model.center_of_mass_height
    contact = 0
    for w in WRENCHES:
        acc = pushed(FLOAT, model.accelerations, mass, L, w)
        for z, (ul, ur) in zip(*random_states(model)):
            for limit in (None, LIMIT):     # (the last: the integrator's step's below)
                ref = _rk4(lambda s: rates(GENERIC, model, s, ul, ur, w, mass, L, limit), z,
                           DT)
                assert rk4_floats(model, mass, z, ul, ur, DT, limit, None, acc) == ref
                d = rates(GENERIC, model, z, ul, ur, w, mass, L, limit)
                assert rates(FLOAT, model, z, ul, ur, w, mass, L, limit) == tuple(d)
                assert stage_accel(model, mass, L, limit, acc)(z, ul, ur) == [d[1], d[3],
                                                                              d[5]]
            ref[2], ref[3] = _clamp(FLOAT, ref[2], ref[3], LIMIT)
            assert rk4_step_components(FLOAT, model, z, ul, ur, DT, w, mass, L, LIMIT) == ref
            contact += abs(z[2]) >= LIMIT
    assert contact >= 30
    # on the ground, falling further: a torque that lifts it takes it off the contact
    z, ul, ur = [0.0, 0.2, LIMIT, 0.1, 0.0, 0.3, 0.0, 0.0], 0.0, 0.0
    free = rates(GENERIC, model, z, ul, ur, None, mass, L, None)
    unit = rates(GENERIC, model, z, ul, ur, Wrench(torque=np.array([0.0, 1.0, 0.0])), mass,
                 L, None)
    lift = Wrench(torque=np.array([0.0, -2.0 * free[3] / (unit[3] - free[3]), 0.0]))
    assert rates(GENERIC, model, z, ul, ur, None, mass, L, LIMIT)[2] == 0.0    # resting
    d = rates(GENERIC, model, z, ul, ur, lift, mass, L, LIMIT)
    assert d[2] == 0.1 and d[3] < 0.0                                      # lifted off
    acc = pushed(FLOAT, model.accelerations, mass, L, lift)
    ref = _rk4(lambda s: rates(GENERIC, model, s, ul, ur, lift, mass, L, LIMIT), z, DT)
    assert rk4_floats(model, mass, z, ul, ur, DT, LIMIT, None, acc) == ref
    assert rates(FLOAT, model, z, ul, ur, lift, mass, L, LIMIT) == d
    # the wrench did something: the pushed step is not the free one
    states, inputs = random_states(model)
    z, (ul, ur) = states[-1], inputs[-1]
    assert (rk4_floats(model, mass, z, ul, ur, DT, LIMIT, None, acc)
            != rk4_floats(model, mass, z, ul, ur, DT, LIMIT))


@pytest.mark.parametrize('name', ['mip.yaml', 'twsbt.yaml'])
def test_the_pushed_step_of_a_gripping_tyre_is_the_grounds_one_bit_for_bit(name):
    """A finite grip, the tyre gripping, 10 components: the ground's generic lines with the
    wrench, with the first stage computed or the one the contact decision evaluated
    (:meth:`Ground.settle`, whose no-slip contact force leaves the wrench's ``Q_x`` out);
    the derivative and the drive's accelerations (``accel=True``) of the gripping robot."""
    model = load_config(name).model('plant_sim')
    mass, L = MassMatrix(model), model.center_of_mass_height
    g = Ground(model, mass, 0.0, 0.5)
    rng = np.random.default_rng(2)
    for w in WRENCHES:
        acc = pushed(FLOAT, model.accelerations, g.mass, L, w)
        for z, (ul, ur) in zip(*random_states(model)):
            z = z + [float(rng.normal()), z[1] + float(rng.normal(0.0, 0.1))]
            assert g.grips_flat

            def f(s):       # the general lines (want_need: the contact force too)
                g.want_need = True
                out = g.rates(GENERIC, model, s, ul, ur, w, mass, L, LIMIT)
                g.want_need = False
                return out
            ref = _rk4(f, z, DT)
            need = (f(z), g.need)
            assert rk4_floats(model, g.mass, z, ul, ur, DT, LIMIT, None, acc) == ref
            assert rk4_floats(model, g.mass, z, ul, ur, DT, LIMIT, need[0], acc) == ref
            assert list(g.rates(FLOAT, model, z, ul, ur, w, mass, L, LIMIT)) == list(need[0])
            d = need[0]
            assert g.rates(FLOAT, model, z, ul, ur, w, mass, L, LIMIT, accel=True) == [
                d[9], d[3], d[5], d[1]]
            g.need, friction = math.nan, g.friction
            g.friction = math.inf           # (the decision itself: the need it compares)
            assert not g.settle(FLOAT, model, z, ul, ur, w, mass, L, LIMIT)
            g.friction = friction
            assert g.need == need[1]
            assert list(g.first_rates(z, ul, ur)) == list(d)


def _plant(name, **kw):
    model = load_config(name).model('plant_sim')
    return Plant(model, disturbance_duration=0.4, initial_state=[0.0, 0.1, 0.2, -0.3, 0.0,
                                                                  0.5, 0.0, 0.0], **kw)


def _generic(monkeypatch):
    """The steps' generic lines on floats, as without :func:`pushed`: it gives none."""
    for module in (integrator, ground, drive, gears_floats, drive_floats):
        if hasattr(module, 'pushed'):
            monkeypatch.setattr(module, 'pushed', lambda *args: None)


@pytest.mark.parametrize('name', ['mip.yaml', 'twsbt.yaml'])
def test_a_pushed_plant_is_the_generic_one_bit_for_bit(name, monkeypatch):
    """2.5 s of the plant: a push of force and torque, another of a torque alone, a fall,
    a push while it lies on the ground; every period's state and accelerometer reading equal
    to the plant that takes the generic lines (:func:`_generic`)."""
    runs = []
    for generic in (False, True):
        with monkeypatch.context() as m:
            if generic:
                _generic(m)
            runs.append(_pushed_run(name))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.sum(np.abs(runs[0][:, 2]) >= LIMIT - 1e-12) >= 20      # it lay on the ground
    # and the written-out lines were the ones taken: the generic step is not called
    calls = []
    monkeypatch.setattr(integrator, '_rk4', lambda *a, **k: calls.append(1))
    p = _plant(name)
    p.apply_disturbance([40.0, 0.0, 5.0], [0.0, 1.0, 0.5])
    for _ in range(20):
        p.step_control_period()
    assert calls == [] and p.state[1] != 0.1


def _pushed_run(name):
    """500 periods of a pushed plant: its states and accelerometer readings."""
    p = _plant(name)
    lim = p.model.input_limit
    p.set_command([0.3 * lim, 0.1 * lim])
    states = []
    for k in range(500):
        if k == 20:
            p.apply_disturbance([40.0, 0.0, 5.0], [0.0, 1.0, 0.5])
        if k == 150:
            p.apply_disturbance([0.0, 0.0, 0.0], [0.3, -2.0, 0.0])
        if k == 420:        # lying on the ground
            p.apply_disturbance([-20.0, 0.0, 0.0], [0.0, -3.0, 1.0])
        if k == 200:
            p.set_command([0.0, 0.0])
        p.step_control_period()
        states.append(np.concatenate([p.state, p.accel]))
    return np.array(states)


# ------------------------------------------------------------------ the drive's steps, pushed

PUSHES = [{'arm': True}, {'duration': 0.4}, {'push': [40.0, 2.0, 1.0]}, {'duration': 0.6},
          {'push': [-60.0, 0.0, -2.0]}, {'duration': 0.4, 'linear': 0.4},
          {'push': [0.0, -3.0, 0.0]}, {'duration': 0.6}]
LONG = {'disturbance_duration': 0.3}
DRIVES = [
    ('mip_real.yaml', LONG, PUSHES),                                    # gears, a tyre
    ('twsbt_real.yaml', LONG, PUSHES),
    ('mip_real.yaml', {**LONG, 'ground.grip': math.inf}, PUSHES),       # documents' ground
    ('mip_real.yaml', {**LONG, 'drive.backlash': 0.0}, PUSHES),         # Coulomb, a tyre
    ('twsbt_real.yaml', {**LONG, 'drive.backlash': 0.0, 'ground.grip': math.inf}, PUSHES),
    # pushes that break the tyre away (the written-out step hands back to the generic one)
    ('twsbt_real.yaml', {**LONG, 'ground.grip': 0.1}, PUSHES),
    ('mip_real.yaml', {**LONG, 'ground.grip': 0.3}, PUSHES),
    ('mip_real.yaml', {**LONG, 'ground.grip': 0.3, 'drive.backlash': 0.0}, PUSHES),
    # lying on the ground, pushed (its contact's branch and clamp)
    ('mip_real.yaml', {**LONG, 'initial_state.phi': 1.0},
     [{'duration': 0.5}, {'push': [5.0, 0.05, 0.2]}, {'duration': 0.5}]),
    ('twsbt_real.yaml', {**LONG, 'initial_state.phi': -1.0, 'drive.backlash': 0.0},
     [{'duration': 0.5}, {'push': [-20.0, -1.0, 1.0]}, {'duration': 0.5}]),
]


def _drive_run(name, plant, steps, generic, monkeypatch):
    """The closed loop's trace and end state; ``generic``: the drive's generic step
    (:attr:`Drive.written_out` off) on the generic lines (:func:`_generic`), else the
    written-out steps, counted."""
    counts = {'written': 0, 'pushed': 0, 'wrench': 0}
    with monkeypatch.context() as m:
        free_step = drive.Drive.free_step

        def wrenched(self, z, u_l, u_r, dt, wrench, args):
            counts['wrench'] += wrench is not None
            return free_step(self, z, u_l, u_r, dt, wrench, args)
        m.setattr(drive.Drive, 'free_step', wrenched)
        if generic:
            _generic(m)
        else:
            def counted(step):
                def counting(*args):
                    out = step(*args)
                    counts['written'] += out is not None
                    counts['pushed'] += out is not None and args[-1] is not None
                    return out
                return counting
            m.setattr(drive, 'coulomb_step', counted(drive.coulomb_step))
            stepper = gears_floats._stepper
            m.setattr(gears_floats, '_stepper', lambda *a: counted(stepper(*a)))
        loop = ClosedLoop.from_config(load_config(name), seed=3,
                                      overrides={'plant_sim': plant})
        d = loop.plant.drive
        d.written_out = not generic
        trace = loop.run(sum(s.get('duration', 0.0) for s in steps) + 0.05, Scenario(steps))
        g = loop.plant.ground
        ends = [loop.plant.state, d.stuck, d.friction_work, d.charge_drawn, d.applied,
                loop.plant.accel]
        if d.bk is not None:
            ends += [d.bk.gap, d.bk.motor_speed, d.bk.motor_angle, d.bk.free]
        if g is not None:
            ends += [g.slip_work, g.slipping, g.wheel]
    counts['ground'] = int(np.sum(np.abs(trace.arrays()[0]['phi']) >= LIMIT - 1e-9))
    return trace.arrays(), [np.asarray(e, float) for e in ends], counts


@pytest.mark.parametrize('name, plant, steps', DRIVES)
def test_the_drives_written_out_steps_pushed_are_its_generic_step_bit_for_bit(
        name, plant, steps, monkeypatch):
    """The non-ideal drive (friction, gears or not, battery, PWM; a gripping tyre or the
    documents' ground) pushed: the written-out steps (:func:`coulomb_step`,
    :func:`gear_step` with the wrench's accelerations) against the drive's generic step on
    the generic lines, from the same seed: every trace array and the drive's, gears' and
    tyre's end state equal; the written-out steps took the pushed ones."""
    fast, fast_end, counts = _drive_run(name, plant, steps, False, monkeypatch)
    ref, ref_end, _ = _drive_run(name, plant, steps, True, monkeypatch)
    assert_same_run(fast, fast_end, ref, ref_end)
    assert counts['wrench'] >= round(1000 * LONG['disturbance_duration'])
    if plant.get('ground.grip', 1.0) < 0.5:     # the tyre broke away: handed back
        assert 0 < counts['pushed'] < counts['wrench']
        assert float(ref_end[-3]) < 0.0         # (the tyre's work: it slipped)
    else:
        assert counts['pushed'] == counts['wrench']
    if 'initial_state.phi' in plant:
        assert counts['ground'] >= 50
