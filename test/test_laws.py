"""The balance laws of ``balance.law``: LQR, cascaded PID and constrained MPC, side by side.

Oracles: python-control (closed-loop poles, margins, the Riccati solution), a forward
simulation of the error model (the MPC's prediction and cost), the finite-horizon Riccati
recursion (the MPC without active constraints), the LQR run itself (the MPC's fallback),
the one-robot loop (a batch), and the LP bound of
:func:`~mip_control.analysis.steps.least_peak_lean`.
"""
from __future__ import annotations

import os
import pickle
import shutil
import subprocess
import sys

import control as ct
import numpy as np
import pytest

from mip_control.analysis.margins import loop_margins, pid_margins
from mip_control.analysis.steps import closed_loop_steps, least_peak_lean
from mip_control.bench.mpc import PUSH, mpc_scenario
from mip_control.cli.main import main
from mip_control.config import load_config
from mip_control.control.balance import balance_config
from mip_control.control.design import DesignError
from mip_control.control.law_choice import make_law
from mip_control.control.pid import pid_loops
from mip_control.control.reference import Reference
from mip_control.control.safety import SafetyState
from mip_control.parameters.spec import ParameterError
from mip_control.scenario import DEFAULT_SCENARIO, Scenario
from mip_sim.closed_loop import ClosedLoop

CONFIGS = ['mip.yaml', 'twsbt.yaml']
LAWS = ['lqr', 'pid', 'mpc']
LEAN = {'mip.yaml': 0.15, 'twsbt.yaml': 0.06}          # rad, the peak-pitch bounds
ZERO = Reference(0.0, 0.0, 0.0, 0.0)


def setup(config, law, **params):
    cfg = load_config(config)
    model = cfg.model('balance_controller')
    p = {**cfg.node_params('balance_controller'), 'balance.law': law, **params}
    return cfg, model, balance_config(model, p)


def law_override(law, **params):
    return {'balance_controller': {'balance.law': law, **params}}


def one_step_map(bc):
    """The law block's one-period map of ``[x, x_dot, phi, phi_dot, p]`` on the ZOH model
    (``p`` the law's position error), measured column by column at a small state."""
    law, d, h = make_law(bc), bc.design, 1e-4
    F = np.zeros((5, 5))
    for j in range(5):
        z = np.zeros(5)
        z[j] = h
        law.reset()
        law.position_error = z[4]
        u = law.command(z[1], z[2], z[3], ZERO, d.dt)
        F[:4, j] = d.Ad @ z[:4] + d.Bd[:, 0] * u
        F[4, j] = law.position_error
    return F / h


def python_control_poles(design, K):
    """Poles of the plant ``[x_dot, phi, phi_dot, p]`` (``p+ = p + x_dot dt``) under ``u =
    -K [p + x_dot dt, x_dot, phi, phi_dot]``, closed by ``control.feedback``."""
    A3, B3, dt = design.Ad[1:, 1:], design.Bd[1:], design.dt
    A = np.zeros((4, 4))
    A[:3, :3], A[3] = A3, [dt, 0.0, 0.0, 1.0]
    B = np.vstack([B3, [[0.0]]])
    plant = ct.ss(A, B, np.eye(4), np.zeros((4, 1)), dt)
    gain = ct.ss([], [], [], [[K[0] * dt + K[1], K[2], K[3], K[0]]], dt)
    return ct.feedback(plant, gain).poles()


def match(a, b):
    """Largest distance from a pole of ``a`` to the nearest of ``b`` (and back)."""
    a, b = np.asarray(a, complex), np.asarray(b, complex)
    d = np.abs(a[:, None] - b[None, :])
    return max(d.min(1).max(), d.min(0).max())


# --------------------------------------------------------------------------- poles, margins

@pytest.mark.parametrize('law', LAWS)
@pytest.mark.parametrize('config', CONFIGS)
def test_each_laws_linear_closed_loop_has_the_poles_its_design_says(config, law):
    _, _, bc = setup(config, law)
    F = one_step_map(bc)
    poles = np.linalg.eigvals(F)
    x = np.argmin(np.abs(poles - 1.0))
    assert abs(poles[x] - 1.0) < 1e-9                 # the position x: nothing feeds it back
    poles = np.delete(poles, x)
    # the block as implemented is python-control's closed loop of its equivalent gain
    assert match(poles, python_control_poles(bc.design, bc.design.K)) < 1e-9
    if law == 'pid':
        assert match(poles, bc.pid.closed_loop_poles) < 1e-9
        assert bc.design.K == pytest.approx(bc.pid.K_eq)
    else:
        # the LQR's design poles are those of the ZOH position, the law sums the speed
        # error per sample: the rates s = log(z) / dt agree within 1 % of the fastest one
        s, design = (np.log(np.asarray(z, complex)) / bc.dt
                     for z in (poles, bc.design.closed_loop_poles))
        assert match(s, design) < 0.01 * np.abs(design).max()
        assert np.max(np.abs(poles)) < 1.0


@pytest.mark.parametrize('config', CONFIGS)
def test_pid_rule_shapes_each_loop_where_it_says(config):
    """Each loop crosses over at the rule's frequency with the rule's phase margin
    (python-control on the loops of pid_loops), and both closed give >= 45 deg at the
    plant input: the margins pid_margins reports (and mip model prints)."""
    _, _, bc = setup(config, 'pid')
    d = bc.pid
    w_i, w_o, pm_i, pm_o = d.rule
    assert (pm_i, pm_o) == (75.0, 50.0) and w_i / w_o == pytest.approx(10.0)
    loops = pid_loops(d)
    report = pid_margins(d)
    for name, w, pm in (('inner', w_i, pm_i), ('outer', w_o, pm_o)):
        A, B, C = loops[name]
        L = ct.ss(A, B, C, 0, d.dt)
        assert abs(complex(L(np.exp(1j * w * d.dt)))) == pytest.approx(1.0, rel=1e-9)
        m = loop_margins(L)
        assert m['phase_margin_deg'] == pytest.approx(pm, abs=1e-3)
        assert m['crossover_rad_s'] == pytest.approx(w, rel=1e-4)
        assert report[name]['phase_margin_deg'] == pytest.approx(pm, abs=1e-3)
        assert report[name]['delay_margin_ms'] == pytest.approx(m['delay_margin_ms'], rel=1e-3)
    m = loop_margins(ct.ss(*loops['plant_input'], 0, d.dt))
    assert m['stable'] and report['plant_input']['stable']
    assert m['phase_margin_deg'] >= 45.0
    assert report['plant_input']['phase_margin_deg'] == pytest.approx(m['phase_margin_deg'],
                                                                       abs=1e-3)
    assert min(d.gains) > 0
    assert not report['inner']['stable']     # the pitch loop alone leaves the speed drifting


def test_pid_speed_loop_holds_its_integral_while_the_pitch_target_is_at_its_limit():
    """A speed error the pitch target cannot follow: the target sits at its limit and the
    integral does not wind up, so the target leaves the limit the period the error turns."""
    _, _, bc = setup('mip.yaml', 'pid')
    law, d = make_law(bc), bc.pid
    assert d.kp_v * 2.0 > d.max_pitch_target                 # 2 m/s saturates the target
    for _ in range(200):                                     # 1 s: unheld, p would reach 0.1 m
        u = law.command(2.0, 0.0, 0.0, ZERO, bc.dt)
    assert law.pitch_target == -d.max_pitch_target and law.position_error == 0.0
    assert u == pytest.approx(d.s_i * d.kp * d.max_pitch_target)
    u = law.command(-0.2, 0.0, 0.0, ZERO, bc.dt)
    p = -0.2 * bc.dt
    assert law.position_error == pytest.approx(p, rel=1e-12)
    assert law.pitch_target == pytest.approx(d.s_o * (0.2 * d.kp_v - d.ki_v * p), rel=1e-12)
    assert u == pytest.approx(-d.s_i * d.kp * law.pitch_target, rel=1e-12)


# --------------------------------------------------------------------------- the MPC's QP

@pytest.mark.parametrize('config', CONFIGS)
def test_mpc_prediction_and_cost_are_the_error_models(config):
    """For corrections held over the blocks, the inputs and pitches the QP predicts are a
    forward simulation's, and the cost is ``e0' P e0 + sum move_cost c^2``."""
    _, _, bc = setup(config, 'mpc')
    d, m = bc.design, bc.mpc
    rng = np.random.default_rng(3)
    Q, R = np.diag(d.Q), d.R
    for _ in range(3):
        e0, c = rng.normal(size=4) * [0.05, 0.1, 0.05, 0.3], rng.normal(size=m.moves)
        block = np.repeat(np.arange(m.moves), np.diff((0,) + m.ends))
        e, cost, inputs, pitch = e0.copy(), 0.0, [], {}
        for k in range(m.periods):
            du = -m.K @ e + c[block[k]]
            inputs.append(du)
            cost += e @ Q @ e + R * du * du
            e = d.Ad @ e + d.Bd[:, 0] * du
            pitch[k + 1] = e[2]
        cost += e @ m.P @ e
        starts = (0,) + m.ends[:-1]
        np.testing.assert_allclose(m.Ue @ e0 + m.Uc @ c, [inputs[k] for k in starts],
                                   rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(m.Pe @ e0 + m.Pc @ c, [pitch[k] for k in m.ends],
                                   rtol=1e-9, atol=1e-12)
        assert cost == pytest.approx(e0 @ m.P @ e0 + m.move_cost @ c ** 2, rel=1e-9)
    # the terminal cost is python-control's Riccati solution of the LQR's weights
    P = ct.dare(d.Ad, d.Bd, Q, R)[0]
    np.testing.assert_allclose(m.P, P, rtol=1e-8)


@pytest.mark.parametrize('config', CONFIGS)
def test_mpc_with_inactive_constraints_is_the_finite_horizon_lqr(config):
    _, _, bc = setup(config, 'mpc')
    d, m = bc.design, bc.mpc
    Q, R = np.diag(d.Q), np.array([[d.R]])
    P = ct.dare(d.Ad, d.Bd, Q, R)[0]
    A, B = d.Ad, d.Bd
    for _ in range(m.periods):                    # Riccati recursion from the terminal cost
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ K)
    law = make_law(bc)
    e0 = np.array([0.01, 0.02, 0.01, 0.05])
    assert not law._binds(tuple(e0), 0.0, 0.0)
    expected = float((-K @ e0)[0])
    # forced through OSQP (the law would skip the solver: the LQR is the optimum here)
    c0, status, _, _ = law._problem.solve(e0, 0.0, 0.0, np.zeros(2 * m.moves),
                                          np.zeros(4 * m.moves))
    assert status == 'solved'
    assert float(-m.K @ e0) + c0 == pytest.approx(expected, abs=1e-6)
    law.position_error = e0[0] - e0[1] * d.dt      # the law adds this period's speed error
    u = law.command(e0[1], e0[2], e0[3], ZERO, d.dt)
    assert u == pytest.approx(expected, abs=1e-9) and law.solves == 0


@pytest.mark.parametrize('config', CONFIGS)
def test_mpc_at_the_input_limit_never_commands_beyond_it(config):
    """A pitch at which the LQR asks for more than the actuators give: the MPC commands the
    limit itself; in the closed loop under pushes every command is within the limit, the
    limit is used, and the lean stays near the soft bound where the LQR's does not."""
    cfg, model, bc = setup(config, 'mpc')
    limit = 2.0 * model.input_limit
    law = make_law(bc)
    phi = 0.5 * LEAN[config] + limit / abs(bc.design.K[2])
    lqr = make_law(setup(config, 'lqr')[2]).command(0.0, phi, 0.0, ZERO, bc.dt)
    assert abs(lqr) > 1.2 * limit
    u = law.command(0.0, phi, 0.0, ZERO, bc.dt)
    assert law.solves == 1 and law.fallbacks == 0
    assert abs(u) == pytest.approx(limit, abs=1e-6) and abs(u) <= limit

    peaks = {}
    for name in ('mpc', 'lqr'):
        loop = ClosedLoop.from_config(cfg, overrides=law_override(name))
        commands = []
        block = loop.balance.law
        command = block.command
        block.command = lambda *a: commands.append(command(*a)) or commands[-1]
        force = PUSH[cfg.model_name('plant_sim')]
        truth, *_ = loop.run(9.0, Scenario(mpc_scenario(force))).arrays()
        assert loop.balance.safety.state is SafetyState.ARMED
        peaks[name] = np.abs(truth['phi'][truth['t'] > 2.0]).max()
        if name == 'mpc':
            assert np.max(np.abs(commands)) <= limit
            assert np.max(np.abs(commands)) == pytest.approx(limit, abs=1e-9)
            # (a period at the iteration limit takes the LQR command: at most 1 %)
            assert block.solves > 50 and block.fallbacks <= 0.01 * block.solves
    lean = bc.mpc.lean_limit
    assert peaks['mpc'] < lean + 0.1 * lean < peaks['lqr'] - 0.2 * lean


def test_a_solver_failure_takes_the_lqr_command_and_is_counted():
    """One OSQP iteration per period: every solve stops short, so the run is the LQR's to
    the last bit, and each of those periods is counted (diagnostics too)."""
    cfg = load_config('mip.yaml')
    runs = {}
    for name, extra in (('lqr', {}), ('mpc', {'balance.mpc.max_iter': 1})):
        loop = ClosedLoop.from_config(cfg, overrides={
            **law_override(name, **extra), 'plant_sim': {'initial_state.phi': 0.2}})
        runs[name] = loop.run(3.0, Scenario(mpc_scenario(PUSH['mip'])[:3])).arrays()[0]
        law = loop.balance.law
    assert law.solves > 10 and law.fallbacks == law.solves
    assert 'max' in law.status.lower()
    diag = law.diagnostics()
    assert (diag['law'], diag['mpc_fallbacks'], diag['mpc_solves']) == ('mpc', law.solves,
                                                                        law.solves)
    for key in ('phi', 'v', 'X'):
        np.testing.assert_array_equal(runs['mpc'][key], runs['lqr'][key])


# --------------------------------------------------------------------------- closed loop

@pytest.mark.parametrize('law', LAWS)
@pytest.mark.parametrize('config', CONFIGS)
def test_each_law_balances_the_demo_scenario(config, law):
    cfg = load_config(config)
    loop = ClosedLoop.from_config(cfg, overrides=law_override(law))
    assert loop.balance.law.name == law
    truth, *_ = loop.run(9.0, Scenario(DEFAULT_SCENARIO)).arrays()
    t = truth['t']
    assert loop.balance.safety.state is SafetyState.ARMED
    assert np.abs(truth['phi']).max() < 2 * LEAN[config]
    # 0.5 m/s from 2 s to 5 s (MIP: settled after 2.02 s), 1 rad/s from 5 s to 7 s
    sel = (t > 4.6) & (t < 5.0)
    assert np.abs(truth['v'][sel] - 0.5).max() < 0.05 * 0.5
    sel = (t > 6.5) & (t < 7.0)
    assert np.abs(truth['yaw_rate'][sel] - 1.0).max() < 0.05
    assert abs(truth['v'][-1]) < 0.05 * 0.5 and abs(truth['yaw_rate'][-1]) < 0.05


@pytest.mark.slow
def test_mip_speed_step_against_the_least_peak_lean_bound():
    """The MIP's 0.5 m/s step at 12 V. The LP bound: no controller settles it sooner with a
    peak lean of 0.15 rad (1.80 s). With the reference at that lean (max_lean 0.15, the
    shipped 0.145 leaves the LQR a margin for its tracking error) the MPC and the LQR settle
    within 10 % of the bound; the MPC's soft bound keeps the peak lower than the LQR's."""
    cfg, _, bc = setup('mip.yaml', 'mpc')
    lo, hi = 1.5, 3.0
    for _ in range(14):                   # least_peak_lean falls with the settling time
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if least_peak_lean(bc.design, mid) <= LEAN['mip.yaml'] else (mid, hi)
    bound = hi
    assert 1.75 < bound < 1.85
    steps = {law: closed_loop_steps(cfg, overrides=law_override(law, max_lean=0.15))['speed']
             for law in ('mpc', 'lqr')}
    for law, m in steps.items():
        assert bound < m['settle_s'] <= 1.1 * bound, (law, m, bound)
        assert m['overshoot'] <= 0.05 and m['backward'] <= 0.05
    assert steps['mpc']['peak_pitch_rad'] < steps['lqr']['peak_pitch_rad']
    assert steps['mpc']['peak_pitch_rad'] < LEAN['mip.yaml'] + 0.001


# --------------------------------------------------------------------------- batches

@pytest.mark.parametrize('law', ['pid', 'mpc'])
@pytest.mark.slow
def test_robot_k_of_a_batch_is_its_single_robot_loop_for_every_law(law):
    cfg = load_config('mip.yaml')
    plant = [{'initial_state.phi': phi} for phi in (0.0, 0.1, 0.2)]
    pushes = [(0.0, 0.0, 0.0), (60.0, 0.0, 0.0), (130.0, 0.0, 0.0)]
    steps = [{'arm': True}, {'duration': 1.0}, {'push': [0.0, 0.0, 0.0]}, {'duration': 1.5}]
    batch = ClosedLoop.from_config(cfg, plant=plant, seed=[1, 2, 3],
                                   overrides=law_override(law))
    truth = batch.run(2.5, Scenario(steps), pushes=pushes).arrays()[0]
    if law == 'mpc':
        assert batch.balance.law.solves.min() == 0 and batch.balance.law.solves.max() > 20
    for k in range(3):
        single = [dict(s) for s in steps]
        single[2] = {'push': list(pushes[k])}
        loop = ClosedLoop.from_config(cfg, seed=k + 1, overrides={**law_override(law),
                                                                  'plant_sim': plant[k]})
        one = loop.run(2.5, Scenario(single)).arrays()[0]
        for name in ('phi', 'v', 'X'):
            np.testing.assert_allclose(truth[name][:, k], one[name], rtol=0, atol=1e-9,
                                       err_msg=f'robot {k}: {name}')
        if law == 'mpc':
            assert batch.balance.law.solves[k] == loop.balance.law.solves


@pytest.mark.slow
def test_an_mpc_batch_pickled_between_slices_runs_on_identically():
    cfg = load_config('mip.yaml')
    steps = Scenario([{'arm': True}, {'duration': 0.5}, {'push': [0.0, 0.0, 0.0]},
                      {'duration': 1.5}])
    pushes = [(100.0 * k, 0.0, 0.0) for k in range(3)]

    def batch():
        b = ClosedLoop.from_config(cfg, 3, overrides=law_override('mpc'), record=False)
        b.drive(steps, end=2.0, pushes=pushes)
        return b
    whole, sliced = batch(), batch()
    whole.advance(2.0)
    for t in (0.7, 1.0, 1.5, 2.0):
        sliced = pickle.loads(pickle.dumps(sliced))
        sliced.advance(t)
    assert whole.balance.law.solves.sum() > 20
    np.testing.assert_array_equal(sliced.plant.state, whole.plant.state)
    np.testing.assert_array_equal(sliced.balance.law.solves, whole.balance.law.solves)


# --------------------------------------------------------------------------- bad input

def test_an_unknown_law_is_refused_with_the_nearest_names(capsys):
    with pytest.raises(ParameterError, match=r"'lqe' is not a balance law .*did you mean 'lqr'"):
        setup('mip.yaml', 'lqe')
    assert main(['model', '--linear-only', '--set', 'balance.law=MPC']) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "did you mean 'mpc'" in err[0] and 'balance.law' in err[0]


@pytest.mark.parametrize('params, message', [
    ({'balance.law': 'mpc', 'balance.mpc.horizon': 0.004}, 'below one control period'),
    ({'balance.law': 'mpc', 'balance.mpc.moves': 61}, 'exceeds the 60 periods'),
    ({'balance.law': 'mpc', 'balance.gain_mode': 'manual',
      'balance.K': [-45.0, -125.0, -189.0, -23.0]}, "needs the LQR's weights"),
    ({'balance.law': 'pid', 'balance.pid.crossover': [0.5, 10.0]}, 'PID rule'),
    ({'balance.law': 'pid', 'balance.pid.gain_mode': 'manual',
      'balance.pid.gains': [58.6, 6.9, 0.0, 0.0]}, 'do not stabilise'),
])
def test_impossible_law_designs_are_refused(params, message):
    law = params.pop('balance.law')
    with pytest.raises(DesignError, match=message):
        setup('mip.yaml', law, **params)


def _exe(name):
    found = shutil.which(name, path=os.path.dirname(sys.executable))
    assert found, name
    return found


@pytest.mark.slow
def test_bad_law_parameters_stop_the_controller_with_one_line(tmp_path, repo_root,
                                                             domain_id):
    source = (repo_root / 'config' / 'mip.yaml').read_text()
    law, mpc = 'law: lqr                   #', '      mpc:\n        lean_limit: 0.15'
    assert law in source and mpc in source
    pid = '\n      pid:\n        gain_mode: manual\n        gains: '
    cases = [('lqe', '', "error: parameter 'balance.law' = 'lqe' is not "
                         "a balance law (one of lqr, pid, mpc); did you mean 'lqr'?"),
             ('mpc', '\n      mpc:\n        horizon: 0.001',
              'balance.mpc.horizon = 0.001 s is below one control period (0.005 s)'),
             ('pid', pid + '[-1.0, 1.0, 1.0, 1.0]',
              "parameter 'balance.pid.gains' entry 0 must be >= 0, got -1"),
             ('pid', pid + '[1.0, 1.0]', "parameter 'balance.pid.gains' must have 4 entries, "
                                         'got 2')]
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    procs = []
    for i, (name, lines, expect) in enumerate(cases):
        text = source.replace(law, f'law: {name}{lines} #')
        if 'mpc:' in lines:                            # one mpc: section
            text = text.replace(mpc, '        lean_limit: 0.15')
        bad = tmp_path / f'bad{i}.yaml'
        bad.write_text(text)
        procs.append((subprocess.Popen([_exe('balance_controller'), '--ros-args',
                                        '--params-file', str(bad)], env=env,
                                       stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                       text=True), expect))
    for p, expect in procs:
        out, err = p.communicate(timeout=60)
        assert p.returncode == 2, (expect, out, err)
        lines = [ln for ln in err.splitlines() if ln.startswith('error:')]
        assert len(lines) == 1 and expect in lines[0], (expect, err)
        assert 'Traceback' not in err
