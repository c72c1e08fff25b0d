"""Tracking and stability targets on the ROS-free loop, both robots, defaults.

From rest at the default limits: the 0.5 m/s step (settled within 5 % in 1.5 s, overshoot
and backward excursion bounded, peak lean bounded), the 1 rad/s yaw-rate step, station
keeping with the config's sensor noise and gyro bias, recovery from 0.2 rad, and the
delay margin of the design against a measurement latency. The MIP cannot settle the
speed step in 1.5 s within its lean bound: the linear program of
:func:`~mip_control.analysis.steps.least_peak_lean` proves it, and the test checks the
proof and the 2.1 s it does settle in.
"""

import numpy as np
import pytest

from mip_control.analysis.margins import design_margins
from mip_control.analysis.steps import (
    TARGET_SETTLE,
    closed_loop_steps,
    least_peak_lean,
    linear_speed_step,
    step_metrics,
)
from mip_control.config import load_config
from mip_control.control.balance import balance_config
from mip_control.control.safety import SafetyState
from mip_control.control.steering import steering_config
from mip_control.scenario import Scenario
from mip_sim.closed_loop import ClosedLoop

CONFIGS = ['mip.yaml', 'twsbt.yaml']
LEAN = {'mip.yaml': 0.15, 'twsbt.yaml': 0.06}          # rad, the peak-pitch bounds


def designs(config):
    cfg = load_config(config)
    model = cfg.model('balance_controller')
    return (cfg, balance_config(model, cfg.node_params('balance_controller')),
            steering_config(model, cfg.node_params('steering_controller')))


@pytest.fixture(scope='module', params=CONFIGS)
def steps(request):
    return request.param, closed_loop_steps(load_config(request.param))


def test_speed_step_targets(steps):
    config, s = steps
    m = s['speed']
    assert m['overshoot'] <= 0.05
    assert m['backward'] <= 0.05
    assert m['peak_pitch_rad'] <= LEAN[config]
    if config == 'twsbt.yaml':
        assert m['settle_s'] <= TARGET_SETTLE
    else:          # the lean bound makes 1.5 s impossible (next test); it takes 2.02 s
        assert TARGET_SETTLE < m['settle_s'] <= 2.1


def test_yaw_rate_step_target(steps):
    _, s = steps
    assert s['yaw']['settle_s'] <= 0.5
    assert s['yaw']['overshoot'] <= 0.05


@pytest.mark.parametrize('config', CONFIGS)
def test_least_peak_lean_bounds_every_design(config):
    """The LP bound: no motion of the linear model settles in 1.5 s with less lean.

    MIP: more than its 0.15 rad (the target is infeasible); TWSBT: less than 0.06 rad.
    Consistency: at the settling time the design reaches, the bound is at most the
    design's own peak lean on the linear model (the design is one such motion).
    """
    _, bal, _ = designs(config)
    bound = least_peak_lean(bal.design, TARGET_SETTLE)
    if config == 'mip.yaml':
        assert bound > LEAN[config] + 0.02
    else:
        assert bound < LEAN[config] - 0.01
    t, v, phi, _ = linear_speed_step(bal)
    linear = step_metrics(t, v, 0.5, pitch=phi)
    assert least_peak_lean(bal.design, linear['settle_s'] + 0.01) <= linear['peak_pitch_rad']


def dense_least_peak_lean(design, settle, speed=0.5, band=0.05, backward=0.05, n=251,
                          dt=0.02):
    """The same linear program with ``y'`` eliminated: every row a dense sum over the
    accelerations' nodes (the trapezoid rule written out as a lower-triangular matrix)."""
    import scipy.optimize
    M = design.flat.M
    V = np.tril(np.full((n, n), dt))
    V[:, 0] = V[0, 0] = dt / 2
    V[np.arange(n), np.arange(n)] = dt / 2
    V[0] = 0.0
    J = (np.eye(n) - np.eye(n, k=-1)) / dt
    J[0] = 0.0
    X = M[1, 1] * V + M[1, 2] * np.eye(n) + M[1, 3] * J
    P = M[2, 1] * V + M[2, 2] * np.eye(n) + M[2, 3] * J
    late = np.arange(n) * dt >= settle
    zero = np.zeros((n, 1))
    A = np.vstack([np.hstack([-X, zero]), np.hstack([X, zero]),
                   np.hstack([-X[late], zero[late]]), np.hstack([X[late], zero[late]]),
                   np.hstack([P, -np.ones((n, 1))]), np.hstack([-P, -np.ones((n, 1))])])
    b = np.concatenate([np.full(n, backward), np.full(n, (1 + band) * speed),
                        np.full(late.sum(), -(1 - band) * speed),
                        np.full(late.sum(), (1 + band) * speed), np.zeros(2 * n)])
    eq = np.zeros((3, n + 1))
    eq[0, 0] = eq[1, n - 1] = 1.0
    eq[2, :n] = V[-1]
    res = scipy.optimize.linprog(np.r_[np.zeros(n), 1.0], A_ub=A, b_ub=b, A_eq=eq,
                                 b_eq=[0.0, 0.0, speed], bounds=[(None, None)] * (n + 1),
                                 method='highs')
    return res.x[-1] if res.status == 0 else np.nan


@pytest.mark.parametrize('config', CONFIGS)
def test_the_sparse_linear_program_is_the_dense_one(config):
    """:func:`least_peak_lean` (``y'`` a variable of its own, every row sparse) against the
    same bound with ``y'`` eliminated (dense rows): the same optimum to the solver's
    tolerance, at the target settling time, a longer one and an infeasible one."""
    _, bal, _ = designs(config)
    for settle in (TARGET_SETTLE, 2.5, 0.3):
        ours, dense = least_peak_lean(bal.design, settle), dense_least_peak_lean(bal.design,
                                                                                 settle)
        assert np.isnan(ours) == np.isnan(dense), settle
        if not np.isnan(dense):
            assert ours == pytest.approx(dense, rel=1e-6), settle
    assert np.isnan(least_peak_lean(bal.design, 0.3))


@pytest.mark.parametrize('config', CONFIGS)
def test_station_keeping_with_noise_and_gyro_bias(config):
    """Auto-armed (held upright 1 s, the default), then 10 s at zero cmd_vel: < 2 cm."""
    cfg = load_config(config)
    plant = cfg.node_params('plant_sim')
    assert plant['sensors.gyro_noise_std'] > 0 and np.abs(plant['sensors.gyro_bias']).max() > 0
    loop = ClosedLoop.from_config(cfg)
    truth, _, _, wheel = loop.run(11.5, Scenario([{'duration': 11.5}])).arrays()
    armed = wheel['t'][np.argmax(wheel['left'] != 0.0)]
    assert 0.9 < armed < 1.2
    sel = (truth['t'] >= armed) & (truth['t'] <= armed + 10.0)
    drift = np.abs(truth['X'][sel] - truth['X'][sel][0]).max()
    assert drift <= 0.02
    assert loop.balance.safety.state is SafetyState.ARMED


@pytest.mark.parametrize('config', CONFIGS)
def test_recovers_from_0_2_rad_within_2_s(config):
    loop = ClosedLoop.from_config(load_config(config),
                                  overrides={'plant_sim': {'initial_state.phi': 0.2}})
    truth, *_ = loop.run(4.0, Scenario([{'arm': True}, {'duration': 4.0}])).arrays()
    assert truth['phi'][0] == pytest.approx(0.2, abs=1e-12)
    # armed at the first scripted tick (0.05 s): below 0.01 rad from 2 s later on
    assert np.abs(truth['phi'][truth['t'] >= 2.05]).max() < 0.01
    assert np.abs(truth['phi'][truth['t'] < 1.0]).max() > 0.1      # it did start far out
    assert loop.balance.safety.state is SafetyState.ARMED


@pytest.mark.parametrize('config', CONFIGS)
def test_delay_margin_predicts_the_latency_that_breaks_balance(config):
    """sensors.latency at 0.7x the designed delay margin: balanced for 10 s without
    saturating; at 1.5x: it falls, or limit-cycles against the actuator limit.

    The plant rounds the latency to whole sample periods; the rounded delays are on the
    right sides of the margin (checked first), so the test is about the margin, not the
    rounding.
    """
    cfg, bal, st = designs(config)
    dm = design_margins(bal.design, st.design)['balance']['delay_margin_ms'] * 1e-3
    dt = bal.dt
    outcome = {}
    for factor in (0.7, 1.5):
        latency = factor * dm
        delay = round(latency / dt) * dt
        assert (delay < dm) if factor < 1 else (delay > dm)
        loop = ClosedLoop.from_config(cfg, overrides={
            'plant_sim': {'sensors.latency': latency},
            'state_estimator': {'sensors.latency': latency}})
        assert loop.sensors.delay == round(latency / dt)
        truth, _, _, wheel = loop.run(10.0, Scenario([{'arm': True}, {'duration': 10.0}])
                                      ).arrays()
        late = wheel['t'] > 5.0
        limit = loop.design_model.input_limit
        saturated = float(np.mean(np.abs(wheel['left'][late]) >= 0.999 * limit))
        outcome[factor] = (loop.balance.safety.state, saturated,
                           float(np.abs(truth['phi'][truth['t'] > 8.0]).max()))
    state, saturated, late_pitch = outcome[0.7]
    assert state is SafetyState.ARMED and saturated == 0.0 and late_pitch < 0.02
    state, saturated, late_pitch = outcome[1.5]
    assert state is not SafetyState.ARMED or saturated > 0.2
