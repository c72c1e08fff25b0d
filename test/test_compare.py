"""``mip sweep compare``: the same sweep for several balance laws, and their tracking table.

Oracles: the plain sweep of one law (``mip sweep KIND --set balance.law=LAW``: a column of
the comparison is that sweep), the grid's rectangle (the recovered area), the LP bound of
:func:`~mip_control.analysis.steps.least_peak_lean` (the least step time), the one-robot
loop's trace (the recovery time), the PID design's own margins (``mip model``'s lines).
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mip_control.analysis.margins import pid_margins
from mip_control.analysis.steps import closed_loop_steps, least_peak_lean
from mip_control.cli.main import main
from mip_control.config import load_config
from mip_control.control.balance import balance_config
from mip_control.parameters.spec import ParameterError
from mip_control.scenario import Scenario
from mip_control.sweep.compare import parse_laws, unstable_mode_bound
from mip_control.sweep.plan import roa_plan
from mip_control.sweep.tracking import (
    RECOVERY_BAND,
    RECOVERY_PITCH,
    RECOVERY_SECONDS,
    least_settle_time,
    tracking_row,
)
from mip_sim.closed_loop import ClosedLoop

ROA = ['roa', '--grid', '3', '--rate-max', '0', '--pitch-max', '0.3', '--duration', '1.5',
       '--no-progress']


def run_json(capsys, *argv) -> dict:
    assert main(list(argv) + ['--json']) == 0
    return json.loads(capsys.readouterr().out)


def strip(summary: dict) -> dict:
    """A summary without what depends on the machine (wall time, rates)."""
    if isinstance(summary, dict):
        return {k: strip(v) for k, v in summary.items()
                if k not in ('wall_s', 'runs_per_s', 'robot_steps_per_s', 'files')}
    if isinstance(summary, list):
        return [strip(v) for v in summary]
    return summary


# --------------------------------------------------------------------------- maps

@pytest.mark.slow
def test_compare_roa_columns_are_each_laws_own_sweep_and_repeat(capsys, tmp_path):
    """Each column is the plain sweep with that law; the same seed gives the same numbers;
    the recovered area is the recovered share of the grid's rectangle."""
    argv = ['sweep', 'compare', '--laws', 'lqr,mpc', *ROA, '--seed', '3']
    a = run_json(capsys, *argv, '--out', str(tmp_path / 'a'))
    b = run_json(capsys, *argv)
    assert strip(a) == strip(b)
    assert a['compare'] == ['lqr', 'mpc'] and a['baseline'] == 'lqr'
    rows = {r['key']: r for r in a['rows']}
    assert a['linear_bound']['pitch_at_zero_rate_rad'] > 0.3     # the whole grid within it
    assert a['linear_bound']['share'] == 1.0 and a['linear_bound']['area'] == pytest.approx(0.6)
    for law in ('lqr', 'mpc'):
        own = run_json(capsys, 'sweep', *ROA, '--seed', '3', '--set', f'balance.law={law}')
        assert strip(a['laws'][law])['settings'] == {**strip(own)['settings'], 'law': law}
        for key in ('share_recovered', 'largest_recoverable_pitch_rad',
                    'largest_recoverable_pitch_forward_rad'):
            assert a['laws'][law][key] == own[key]
            assert rows[key]['values'][law] == own[key]
        # pitch axis alone: the "area" is the recovered length of [-0.3, 0.3] rad
        assert rows['recovered_area']['values'][law] == pytest.approx(
            own['share_recovered'] * 0.6, rel=1e-12)
    r = rows['share_recovered']
    assert r['ratio_to_lqr']['mpc'] == pytest.approx(r['values']['mpc'] / r['values']['lqr'])
    names = sorted(p.name for p in (tmp_path / 'a').iterdir())
    assert names == ['compare_roa.csv', 'compare_roa.png', 'compare_roa_summary.json', 'lqr',
                     'mpc']
    assert sorted(p.name for p in (tmp_path / 'a' / 'mpc').iterdir()) == [
        'roa.csv', 'roa.png', 'roa_summary.json']
    table = (tmp_path / 'a' / 'compare_roa.csv').read_text().splitlines()
    assert table[0] == 'key,unit,lqr,mpc,mpc/lqr' and len(table) == 1 + len(a['rows'])


@pytest.mark.slow
def test_compare_push_and_montecarlo_tables(capsys):
    """The push table's rows are each law's summary; the largest push *kept balanced* is
    the one-robot loop's: balanced through it, not through the next grid force."""
    push = run_json(capsys, 'sweep', 'compare', '--laws', 'pid,lqr', 'push', '--forces', '3',
                    '--force-max', '400', '--durations', '2', '--duration-min', '0.05',
                    '--duration-max', '0.1', '--no-progress')
    rows = {r['key']: r for r in push['rows']}
    assert push['baseline'] == 'pid'
    for law in ('pid', 'lqr'):
        per = push['laws'][law]['largest_force_by_duration']
        assert [p['duration_s'] for p in per] == pytest.approx([0.05, 0.1])
        assert rows['largest_force_n@0.1']['values'][law] == per[1]['largest_force_n']
        assert rows['largest_force_n@0.1']['values'][law] in (0.0, 200.0, 400.0)
    assert rows['largest_held_force_n@0.1']['values']['pid'] == 200.0
    cfg = load_config('mip.yaml')
    fall = cfg.node_params('plant_sim')['fall_pitch_limit']
    for force, kept in ((200.0, True), (400.0, False)):
        loop = ClosedLoop.from_config(cfg, overrides={
            'balance_controller': {'balance.law': 'pid'},
            'plant_sim': {'disturbance_duration': 0.1}})
        steps = [{'arm': True}, {'duration': 1.5}, {'push': [force, 0.0, 0.0]},
                 {'duration': 3.1}]
        truth = loop.run(4.6, Scenario(steps)).arrays()[0]
        balanced = loop.balance.safety.armed and np.abs(truth['phi']).max() < fall
        assert bool(balanced) is kept, force
    mc = run_json(capsys, 'sweep', 'compare', 'montecarlo', '--laws', 'lqr,pid', '--runs', '2',
                  '--duration', '2', '--no-progress')
    rows = {r['key']: r for r in mc['rows']}
    assert mc['compare'] == ['lqr', 'pid']            # --laws after the kind as well
    for law in ('lqr', 'pid'):
        assert rows['share_balanced']['values'][law] == mc['laws'][law]['share_balanced'] == 1.0
        assert rows['share_ok']['values'][law] == mc['laws'][law]['share_ok']


@pytest.mark.parametrize('config', ['mip.yaml', 'twsbt.yaml'])
def test_the_unstable_mode_bound_is_where_full_input_stops_catching_the_fall(config):
    """From rest at a pitch just inside the bound, the whole input against the fall brings
    the linear model's unstable mode back (it crosses zero); just outside, the same input
    lets it run away: a simulation of the linear balance subsystem (scipy)."""
    from scipy.integrate import solve_ivp
    cfg = load_config(config)
    model = cfg.model('balance_controller')
    balance, _, _ = model.subsystems('upright')
    A, B = np.asarray(balance.A), np.asarray(balance.B)[:, 0]
    b = unstable_mode_bound(cfg)
    values, vectors = np.linalg.eig(A.T)
    w = vectors[:, np.argmax(values.real)].real
    u_max = 2.0 * model.input_limit
    for factor, back in ((0.99, True), (1.01, False)):
        x0 = np.array([0.0, 0.0, factor * b['pitch_at_zero_rate_rad'], 0.0])
        u = -np.sign(w @ B) * np.sign(w @ x0) * u_max
        # z = zc - (zc - z0) e^{p t} with zc the bound: zero at t = ln(100) / p from 0.99
        end = solve_ivp(lambda t, x: A @ x + B * u, (0.0, 2.5 * np.log(100) / b['unstable_pole']),
                        x0, rtol=1e-10, atol=1e-12).y[:, -1]
        assert bool(np.sign(w @ end) != np.sign(w @ x0)) is back, factor
    # a rate along the strip's edge: the same z, the same verdict
    x0 = np.array([0.0, 0.0, 0.0, 0.99 * b['pitch_at_zero_rate_rad'] / b['slope_s']])
    assert w @ x0 == pytest.approx(0.99 * b['pitch_at_zero_rate_rad'] * w[2], rel=1e-9)
    plan = roa_plan(cfg, pitch_max=1.0, rate_max=4.0, grid=5)
    share = unstable_mode_bound(cfg, plan)['share']
    inside = np.abs(plan.inputs['pitch'] + b['slope_s'] * plan.inputs['rate']) < \
        b['pitch_at_zero_rate_rad']
    assert share == inside.mean() and 0 < share < 1


# --------------------------------------------------------------------------- bad input

@pytest.mark.parametrize('laws, message', [
    ('lqr,mcp', "--laws: 'mcp' is not a balance law (one of lqr, pid, mpc); did you mean "
                "'mpc'"),
    ('lqr,,pid', 'give balance laws separated by commas'),
    ('lqr,lqr', '--laws: lqr given more than once'),
])
def test_bad_laws_are_one_line_and_rc_2(capsys, laws, message):
    with pytest.raises(ParameterError, match='--laws'):
        parse_laws(laws)
    assert main(['sweep', 'compare', '--laws', laws, *ROA]) == 2
    captured = capsys.readouterr()
    err = captured.err.splitlines()
    assert len(err) == 1 and message in err[0] and not captured.out


def test_a_law_that_cannot_be_designed_is_one_line(capsys):
    assert main(['sweep', 'compare', '--laws', 'lqr,mpc', *ROA, '--set',
                 'balance.mpc.horizon=0.001']) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and 'balance.law mpc' in err[0] and 'below one control period' in err[0]


# --------------------------------------------------------------------------- tracking

@pytest.mark.slow
def test_least_settle_time_is_where_the_lp_bound_meets_the_lean():
    cfg = load_config('mip.yaml')
    bal = balance_config(cfg.model('balance_controller'), cfg.node_params('balance_controller'))
    t = least_settle_time(bal.design, 0.15)
    assert least_peak_lean(bal.design, t) <= 0.15 < least_peak_lean(bal.design, t - 0.002)
    assert 1.75 < t < 1.85
    assert math.isnan(least_settle_time(bal.design, 0.01))


@pytest.fixture(scope='module')
def twsbt_lqr_row():
    return tracking_row(load_config('twsbt.yaml'), 'lqr')


@pytest.mark.slow
def test_tracking_row_is_the_one_robot_loops_numbers(twsbt_lqr_row):
    """The LQR's row: the steps of ``mip model``'s nonlinear column (no law override is
    the LQR), the recovery time where the trace enters the 0.01 rad band for good."""
    cfg = load_config('twsbt.yaml')
    row = twsbt_lqr_row
    steps = closed_loop_steps(cfg)
    assert row['speed_settle_s'] == steps['speed']['settle_s']
    assert row['speed_overshoot'] == steps['speed']['overshoot']
    assert row['speed_peak_pitch_rad'] == steps['speed']['peak_pitch_rad']
    assert row['yaw_settle_s'] == steps['yaw']['settle_s']
    assert row['demo_armed'] and 0 < row['demo_peak_pitch_rad'] < 0.12
    assert 0 < row['drift_m'] < 0.02
    loop = ClosedLoop.from_config(cfg, overrides={'plant_sim': {'initial_state.phi':
                                                                RECOVERY_PITCH}})
    truth, _, _, wheel = loop.run(RECOVERY_SECONDS, Scenario([{'arm': True}, {
        'duration': RECOVERY_SECONDS}])).arrays()
    armed = wheel['t'][np.argmax(wheel['left'] != 0.0)]
    t, phi = truth['t'] - armed, np.abs(truth['phi'])
    assert 0.5 < row['recovery_s'] < 2.0
    assert phi[t >= row['recovery_s'] - 1e-9].max() < RECOVERY_BAND
    assert phi[t < row['recovery_s'] - 1e-9][-1] >= RECOVERY_BAND


@pytest.mark.slow
def test_compare_tracking_command(capsys, tmp_path, twsbt_lqr_row):
    """The command runs the rows of each law and the bound, with the sensor noise of
    --seed (another seed: another drift); the CSV has a line per row."""
    t = run_json(capsys, 'sweep', 'compare', '--laws', 'lqr', 'tracking', '--config',
                 'twsbt.yaml', '--seed', '1', '--no-progress', '--out', str(tmp_path))
    row = t['rows']['lqr']
    assert t['seed'] == 1 and row['law'] == 'lqr' and row['demo_armed'] is True
    assert row['drift_m'] != twsbt_lqr_row['drift_m'] and 0 < row['drift_m'] < 0.02
    assert t['bound']['lean_bound_rad'] == 0.06
    assert t['settle_over_least']['lqr'] == pytest.approx(
        row['speed_settle_s'] / t['bound']['least_settle_s'])
    lines = (tmp_path / 'compare_tracking.csv').read_text().splitlines()
    assert lines[0] == 'key,unit,lqr' and lines[1].startswith('speed_settle_s,s,')
    assert len(lines) == 1 + len(t['labels'])


# --------------------------------------------------------------------------- mip model

@pytest.mark.slow
def test_mip_model_prints_the_pid_gains_and_each_loops_margins(capsys):
    """``mip model --set balance.law=pid``: the four gains, the rule, and gain, phase and
    delay margins of each loop as pid_margins computes them."""
    assert main(['model', '--linear-only', '--set', 'balance.law=pid']) == 0
    text = capsys.readouterr().out
    cfg = load_config(None, ['balance.law=pid'])
    bc = balance_config(cfg.model('balance_controller'), cfg.node_params('balance_controller'))
    m = pid_margins(bc.pid)
    line = next(ln for ln in text.splitlines() if 'balance.law pid:' in ln)
    for name, value in m['gains'].items():
        assert f'{name} = ' in line
        shown = float(line.split(f'{name} = ')[1].split()[0].rstrip(','))
        assert shown == pytest.approx(value, rel=1e-3)
    assert f"inner crossover {m['rule'][0]:.4g} rad/s at 75 deg" in line
    for name, label in (('inner', 'pitch loop'), ('outer', 'speed loop'),
                        ('plant_input', 'both closed')):
        loop = next(ln for ln in text.splitlines() if ln.strip().startswith(label))
        assert f"phase margin {m[name]['phase_margin_deg']:.4g} deg" in loop
        assert f"delay margin {m[name]['delay_margin_ms']:.4g} ms" in loop
        assert 'gain ' in loop and ('up to x' in loop or 'no upper limit' in loop)
    r = run_json(capsys, 'model', '--linear-only', '--set', 'balance.law=pid')
    assert r['gains']['pid']['gains'] == pytest.approx(m['gains'])
    assert r['gains']['pid']['plant_input']['phase_margin_deg'] >= 45.0


@pytest.mark.slow
def test_ctrl_c_keeps_the_laws_that_finished(capsys, monkeypatch):
    """A Ctrl-C during the second law's sweep (its runner returns what finished, as
    run_plan does): the table has the first law whole and the second's finished runs, one
    line on stderr says so, status 130."""
    import mip_control.sweep.runner as runner
    real = runner.run_plan
    calls = []

    def interrupted_second(plan, client, **kw):
        run = real(plan, client, **kw)
        calls.append(plan.settings['law'])
        if len(calls) == 2:
            run.done[1:] = False
            run.interrupted = True
        return run
    monkeypatch.setattr(runner, 'run_plan', interrupted_second)
    assert main(['sweep', 'compare', '--laws', 'lqr,pid,mpc', *ROA, '--json']) == 130
    captured = capsys.readouterr()
    c = json.loads(captured.out)
    assert calls == ['lqr', 'pid'] and c['compare'] == ['lqr', 'pid'] and c['interrupted']
    assert c['laws']['lqr']['finished'] == 3 and c['laws']['pid']['finished'] == 1
    err = captured.err.splitlines()
    assert err == ['mip sweep compare roa: interrupted; kept lqr, pid']


def test_compare_figure_overlays_each_laws_boundary_and_the_linear_bound():
    from types import SimpleNamespace

    from matplotlib.colors import to_rgb

    from mip_control.sweep.compare import compare_summary, law_plan
    from mip_control.sweep.figures import LAW_COLOURS, compare_figure
    cfg = load_config('mip.yaml')
    base = roa_plan(cfg, pitch_max=1.5, rate_max=4.0, grid=5)
    plans = {law: law_plan(base, law) for law in ('lqr', 'mpc')}
    pitch = base.inputs['pitch']
    ok = {'lqr': np.abs(pitch) < 0.5, 'mpc': np.abs(pitch) < 1.0}
    runs = {law: SimpleNamespace(done=np.ones(base.runs, bool)) for law in plans}
    summaries = {law: {'share_recovered': float(ok[law].mean()),
                       'largest_recoverable_pitch_rad': 0.0,
                       'largest_recoverable_pitch_forward_rad': 0.0,
                       'largest_recoverable_pitch_backward_rad': 0.0} for law in plans}
    c = compare_summary('roa', base, summaries)
    fig = compare_figure('roa', plans, runs, {law: {'recovered': ok[law]} for law in plans}, c)
    ax = fig.axes[0]
    assert [t.get_text() for t in fig.legends[0].get_texts()] == [
        'lqr', 'mpc', 'linear model: the most any law can recover']
    colours = [tuple(np.round(cs.get_edgecolor()[0][:3], 3)) for cs in ax.collections]
    assert colours == [tuple(np.round(to_rgb(LAW_COLOURS[law]), 3)) for law in ('lqr', 'mpc')]
    b = c['linear_bound']
    for line, side in zip(ax.lines, (1.0, -1.0)):
        (x0, x1), (y0, y1) = line.get_xdata(), line.get_ydata()
        # through (+-pitch_at_zero_rate, 0) with pitch + slope * rate constant
        assert x0 + b['slope_s'] * y0 == pytest.approx(side * b['pitch_at_zero_rate_rad'])
        assert x1 + b['slope_s'] * y1 == pytest.approx(side * b['pitch_at_zero_rate_rad'])
