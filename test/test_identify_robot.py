"""Whole-robot identification (issue 20, item 3): the stand, the fits, the hidden-truth robot.

The stand's reduced dynamics are checked against the model's own equations; each fit on
synthetic data of known parameters (closed forms; the friction on Karnopp's model simulated
here); the experiments end to end on a hidden-truth robot (every physical parameter of
mip.yaml drawn +-30 %, test/identify_truth.py) against what is drawn.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from mip_control.analysis.rig import run_rig
from mip_control.config import load_config
from mip_control.identify import body
from mip_control.identify.estimate import estimate, propagate
from mip_control.identify.experiments import (
    check_rig,
    fit_record,
    run_simulated,
)
from mip_control.identify.friction import fit_friction_ramp
from mip_control.identify.robot import GIVEN, GIVEN_TWSBT, format_params_file, torque_per_volt
from mip_control.models.registry import make_model
from mip_sim.simulator import Simulator

sys.path.insert(0, str(Path(__file__).parent))
from identify_truth import identify_truth, sets, truth_values  # noqa: E402

STEP = 2 * math.pi / 4096


@pytest.fixture(scope='module')
def nominal():
    return load_config(None).node_params('plant_sim')


# --------------------------------------------------------------------------- the stand

def _sim(params, **extra):
    p = dict(params)
    p.update({'command_timeout': 0.0, 'ground_pitch_limit': 10.0, **extra})
    return Simulator(p)


def test_axle_stand_is_the_reduced_pitch_equation(nominal):
    m = make_model(nominal)
    P = m.params
    psi = 0.2
    sim = _sim(nominal, stand='axle', **{'initial_state.phi': math.pi + psi})
    sim.plant.set_command((1.5, 1.5))
    sim.plant.step_control_period()
    # x and delta held exactly, the encoders read -phi (wheels locked in the world)
    x, x_dot, phi, phi_dot, delta, delta_dot, X, Y = sim.plant.state
    assert (x, x_dot, delta, delta_dot, X, Y) == (0.0,) * 6
    meas = sim.sample()
    np.testing.assert_allclose(meas.wheel_pos, -phi, atol=STEP)
    # (4.38) with x'' = 0: (J_P + M_P L^2) phi'' = M_P g L sin(phi) - kt u_sum - 2 kb phi'
    # (physical reaction: the stator's torque on the body is minus the wheels')
    Jt = P['pendulum.J_P'] + P['pendulum.M_P'] * P['pendulum.L'] ** 2
    MgL = P['pendulum.M_P'] * P['pendulum.g'] * P['pendulum.L']
    kt, kb = m.motor.torque_per_volt, m.motor.damping
    expected = (MgL * math.sin(phi) - kt * 3.0 - 2 * kb * phi_dot) / Jt
    assert sim.plant.accel[3] == pytest.approx(expected, rel=1e-12)
    # about hanging: omega_n^2 = M_P g L / Jt, 2 sigma = 2 kb / Jt (exact encoders; the
    # fit is of the pendulum, sin(psi): a linear one would be 0.5 % low at 0.2 rad)
    exact = {**nominal, 'sensors.encoder_ticks_per_rev': 0.0}
    rec = run_rig(exact, 'axle', lambda *a: (0.0, 0.0), 5.0, phi=math.pi + 0.2)
    fit = body.fit_swing(rec.t, rec.wheel_pos.mean(axis=1))
    assert fit.omega_n2.value == pytest.approx(MgL / Jt, rel=1e-6)
    assert fit.damping.value == pytest.approx(2 * kb / Jt, rel=1e-6)


def test_upright_stand_holds_the_pitch_and_leaves_yaw_and_travel(nominal):
    m = make_model(nominal)
    sim = _sim(nominal, stand='upright')
    sim.plant.set_command((-0.2, 0.6))
    sim.plant.step_control_period()
    x, x_dot, phi, phi_dot, delta, delta_dot, X, Y = sim.plant.state
    assert phi == 0.0 and phi_dot == 0.0
    a = sim.plant.accel
    # yaw: (4.40), delta'' = kt D / (2 J_Pdelta r^2) (V_R - V_L)
    assert a[5] == pytest.approx(m._kyaw * 0.8, rel=1e-12)
    # travel: M_11 x'' = f_1 (the pitch row dropped), f_1 = C / r
    C = m.wheel_torque_sum(x_dot, 0.0, 0.4)
    assert a[1] == pytest.approx(C / m.wheel_radius / m._Mx, rel=1e-12)


def test_held_and_stand_exclude_each_other(nominal):
    with pytest.raises(ValueError, match='exclude each other'):
        _sim(nominal, held=True, stand='axle')


def test_stand_is_off_by_default(nominal):
    assert nominal['stand'] == ''


# --------------------------------------------------------------------------- fits

def test_estimate_propagation_is_first_order():
    a, b = estimate(2.0, 0.1), estimate(4.0, 0.2)
    e = propagate(lambda x, y: x * y, a, b)
    assert e.value == 8.0
    assert e.se == pytest.approx(math.hypot(4.0 * 0.1, 2.0 * 0.2), rel=1e-6)
    assert e.ci == pytest.approx((8.0 - 1.959964 * e.se, 8.0 + 1.959964 * e.se), rel=1e-6)


def test_long_run_factor_of_white_correlated_and_duplicated_residuals():
    from mip_control.identify.experiments import long_run_factor
    rng = np.random.default_rng(0)
    white = rng.standard_normal(20000)
    assert long_run_factor(white) == pytest.approx(1.0, abs=0.25)     # 400 blocks: +-7 %
    ar = np.empty(20000)                            # AR(1), rho 0.8: (1 + rho)/(1 - rho) = 9
    ar[0] = 0.0
    for k in range(1, ar.size):
        ar[k] = 0.8 * ar[k - 1] + rng.standard_normal()
    assert long_run_factor(ar, block=200) == pytest.approx(9.0, rel=0.2)
    both = np.column_stack([white, white])          # two wheels erring alike: twice
    assert long_run_factor(both) == pytest.approx(2.0 * long_run_factor(white), rel=1e-9)


def _damped(t, w2, c, A=0.1, y0=-3.0):
    """The damped pendulum psi'' = -w2 sin(psi) - c psi' from psi = A at rest (scipy's
    adaptive integrator as the oracle), read as y0 + psi."""
    from scipy.integrate import solve_ivp
    sol = solve_ivp(lambda _, z: [z[1], -w2 * math.sin(z[0]) - c * z[1]], (t[0], t[-1]),
                    [A, 0.0], t_eval=t, rtol=1e-11, atol=1e-13, method='DOP853')
    return y0 + sol.y[0]


@pytest.mark.slow
def test_swing_fit_recovers_a_damped_oscillation_and_its_interval():
    rng = np.random.default_rng(4)
    t = np.arange(0, 4.0, 0.005)
    clean = body.fit_swing(t, _damped(t, 20.0, 1.5))
    assert clean.omega_n2.value == pytest.approx(20.0, rel=1e-7)      # the pendulum itself
    assert clean.damping.value == pytest.approx(1.5, rel=1e-7)
    inside = 0
    for k in range(20):
        y = _damped(t, 20.0, 1.5) + 5e-4 * rng.standard_normal(t.size)
        fit = body.fit_swing(t, y)
        assert fit.omega_n2.value == pytest.approx(20.0, rel=2e-3)    # se ~ 0.05 %
        assert fit.damping.value == pytest.approx(1.5, rel=5e-3)
        inside += fit.omega_n2.covers(20.0)
    assert inside >= 16                          # 95 % intervals: ~19 of 20


def test_swing_too_short_or_too_small_is_refused():
    t = np.arange(0, 0.3, 0.005)                  # a quarter of a period
    with pytest.raises(ValueError, match='swing too short to fit: .* periods seen'):
        body.fit_swing(t, _damped(t, 20.0, 1.5))
    t = np.arange(0, 4.0, 0.005)
    with pytest.raises(ValueError, match='swing too small'):
        body.fit_swing(t, _damped(t, 20.0, 1.5, A=1e-3), resolution=STEP)


def test_hold_fit_is_the_arcsine_of_the_stall_torque():
    k, y0 = 0.07, -3.1
    v = np.array([0.0, 1.0, 3.0, 6.0, -3.0, -6.0])
    fit = body.fit_hold(v, y0 + np.arcsin(k * v))
    assert fit.k.value == pytest.approx(k, rel=1e-9)
    assert fit.y0 == pytest.approx(y0, abs=1e-12)
    with pytest.raises(ValueError, match='at least 3 settled voltage levels'):
        body.fit_hold([1.0, 1.0, 2.0], [0.0, 0.0, 0.1])


def _karnopp(kt=0.84, J=0.28, c=0.64, Tc=0.08, Tb=0.12, T=40.0, peak=3.0, rate=200, sub=50,
             th0=0.0):
    """A wheel with Karnopp friction under the ramp 0 -> peak -> -peak -> 0, encoder 4096."""
    n = int(T * rate) + 1
    t = np.arange(n) / rate
    h = 1 / (rate * sub)
    s = t / T
    u = peak * np.where(s < 0.25, 4 * s, np.where(s < 0.75, 2 - 4 * s, 4 * s - 4))
    w, th = 0.0, th0
    y = np.empty(n)
    for k in range(n):
        y[k] = th
        tau = kt * u[k]
        for _ in range(sub):
            if w == 0.0 and abs(tau) <= Tb:
                continue                                   # stuck
            sg = math.copysign(1.0, w) if w != 0.0 else math.copysign(1.0, tau)
            w_new = w + h * (tau - c * w - Tc * sg) / J
            w = 0.0 if w != 0.0 and w_new * w < 0 else w_new  # through zero: sticks
            th += h * w
    return t, u, np.floor(y / STEP) * STEP


def test_friction_fit_recovers_karnopp_viscous_coulomb_breakaway():
    t, u, y = _karnopp()
    fit = fit_friction_ramp(t, u, y, 0.84)
    for est, truth in ((fit.viscous, 0.64), (fit.coulomb, 0.08), (fit.breakaway, 0.12),
                       (fit.inertia, 0.28)):
        assert est.value == pytest.approx(truth, rel=0.15)
        assert est.covers(truth), (est, truth)
    assert fit.starts == 2                         # from rest forward, then backward
    assert fit.breakaway.value == pytest.approx(0.12, rel=0.03)


@pytest.mark.slow
def test_friction_experiment_on_the_non_ideal_drive():
    """The ramp on the simulator's stick-slip drive (mip_sim.drive) of a hidden-truth robot:
    the three torques within 15 % and inside their intervals."""
    from mip_control.identify.robot import torque_per_volt
    truth = truth_values(7)
    rng = np.random.default_rng(7)
    coulomb = float(rng.uniform(0.03, 0.1))
    breakaway = coulomb * float(rng.uniform(1.2, 1.8))
    cfg = load_config(None, sets(truth) + [f'plant_sim.drive.coulomb_torque={coulomb}',
                                           f'plant_sim.drive.breakaway_torque={breakaway}'])
    plant = cfg.node_params('plant_sim')
    model = make_model(plant)
    rec = run_simulated('friction', plant)
    given = {**make_model(plant).params}
    res = fit_record('friction', rec, given)
    viscous = model.motor.damping + model.motor.B_eq          # back-emf and B_eq: one term
    for key, value in (('viscous', viscous), ('coulomb', coulomb), ('breakaway', breakaway)):
        assert res[key].value == pytest.approx(value, rel=0.15), key
    assert res['coulomb'].covers(coulomb) and res['breakaway'].covers(breakaway)
    assert res['viscous'].value == pytest.approx(viscous, rel=0.01)
    assert res['fit'].inertia.value == pytest.approx(model.motor.J_eq, rel=0.02)
    assert given and torque_per_volt(given) == pytest.approx(model.motor.torque_per_volt)


def test_the_stand_refuses_the_non_ideal_drive(nominal):
    from mip_control.parameters.spec import ParameterError
    with pytest.raises(ParameterError, match="the stand 'axle' with the non-ideal drive"):
        _sim(nominal, stand='axle', **{'drive.coulomb_torque': 0.05})


# --------------------------------------------------------------------------- rig checks

def test_swing_of_a_robot_not_on_the_stand_is_refused(nominal):
    # the free robot released near upright: it falls, its wheels roll
    rec = run_rig(nominal, 'free', lambda *a: (0.0, 0.0), 3.0, phi=0.1)
    with pytest.raises(ValueError, match='swing: the robot is not on the stand'):
        check_rig('swing', rec)
    with pytest.raises(ValueError, match='motor: the robot is not held'):
        check_rig('motor', rec)
    with pytest.raises(ValueError, match='spin: the robot is not held'):
        check_rig('spin', rec)


def test_each_experiment_passes_its_own_rig_check(nominal):
    for name in ('motor', 'swing', 'spin'):
        rec = run_simulated(name, nominal, duration=3.0)
        check_rig(name, rec)


# --------------------------------------------------------------------------- hidden truth

IDENTIFIED = {'mip.yaml': ('pendulum.J_P', 'pendulum.L', 'pendulum.J_P_delta'),
              'twsbt.yaml': ('rider.J_theta_P', 'rider.J_delta_P', 'drive.J_m')}


@pytest.fixture(scope='module', params=['mip.yaml', 'twsbt.yaml'])
def hidden(request):
    return request.param, identify_truth(7, config=request.param)


@pytest.mark.slow
def test_hidden_truth_robot_identified_within_tolerance(hidden):
    config, (truth, est, results) = hidden
    true_model = make_model(load_config(config, sets(truth)).node_params('plant_sim'))
    a, b = true_model.held_wheel_dynamics()
    assert results['motor']['a'].value == pytest.approx(a, rel=0.03)
    assert results['motor']['b'].value == pytest.approx(b, rel=0.03)
    for name in IDENTIFIED[config]:
        assert est[name].value == pytest.approx(truth[name], rel=0.05), name
        assert est[name].covers(truth[name]) or abs(est[name].value / truth[name] - 1) < 1e-3
    # the truth is not the nominal robot: identification had something to find
    nominal = load_config(config).node_params('plant_sim')
    assert max(abs(truth[n] / nominal[n] - 1) for n in IDENTIFIED[config]) > 0.05
    if config == 'mip.yaml':
        # the swing's damping agrees with the motor's back-emf (two experiments, one kb)
        assert est['check.swing_damping'].value == pytest.approx(1.0, abs=0.01)


@pytest.mark.slow
def test_identified_file_designs_a_loop_that_balances_the_true_robot(hidden, tmp_path):
    from mip_control.analysis.runs import design_delay_margins
    from mip_sim.closed_loop import ClosedLoop
    config, (truth, est, _) = hidden
    given = GIVEN_TWSBT if config == 'twsbt.yaml' else GIVEN
    user = load_config(config, sets({k: v for k, v in truth.items() if k in given}))
    design = user.node_params('balance_controller')
    physical = {k: v for k, v in design.items() if k in make_model(design).params}
    path = tmp_path / 'identified.yaml'
    path.write_text(format_params_file(user.sections, physical, est, config))
    text = path.read_text()
    assert '# identified, 95 % interval [' in text
    ident = load_config(path)                          # check_sections accepts it
    for name in IDENTIFIED[config]:
        value = ident.node_params('balance_controller')[name]
        assert value == pytest.approx(est[name].value)
    dm_ident = design_delay_margins(ident)
    dm_truth = design_delay_margins(load_config(config, sets(truth)))
    assert dm_ident['balance'] == pytest.approx(dm_truth['balance'], rel=0.10)
    assert dm_ident['loop'] == pytest.approx(dm_truth['loop'], rel=0.10)
    loop = ClosedLoop.from_config(ident, overrides={'plant_sim': truth}, metrics=True,
                                  record=False)
    loop.advance(3.0)
    loop.push((25.0, 0.0, 0.0) if config == 'mip.yaml' else (150.0, 0.0, 0.0))
    loop.advance(8.0)
    r = loop.metrics.results()
    assert bool(r['armed']) and not bool(r['lost'])
    assert float(r['tail_pitch']) < 0.02


def test_truth_draw_is_seeded_and_within_30_percent(nominal):
    a, b = truth_values(3), truth_values(3)
    assert a == b and a != truth_values(4)
    for k, v in a.items():
        assert 0.69 * nominal[k] <= v <= 1.31 * nominal[k]
    assert torque_per_volt(make_model(nominal).params) == pytest.approx(
        make_model(nominal).motor.torque_per_volt, rel=1e-12)


def test_record_fit_names_the_experiment(nominal):
    rec = run_simulated('swing', nominal, duration=0.2)
    with pytest.raises(ValueError, match='swing too short to fit'):
        fit_record('swing', rec, make_model(nominal).params)
