"""`mip model`: its JSON layout, the side-by-side with the documents, error exits."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import mip_control.cli.run
from mip_control.cli.main import build_parser, main
from mip_control.parameters.files import config_path

PRINT_SET = ['--set', 'pendulum.J_P=0.61', '--set', 'motor.J_m=7.195e-6']


def run_json(capsys, *argv) -> dict:
    """``mip model --json`` (step metrics on the linear loop only, unless ``argv`` asks)."""
    assert main(['model', '--json', '--linear-only', *argv]) == 0
    out = capsys.readouterr().out
    return json.loads(out)


def shape(a) -> tuple[int, ...]:
    return np.asarray(a, float).shape


def test_json_layout_and_shapes(capsys):
    r = run_json(capsys)
    assert r['model'] == 'mip'
    for key in ('upright', 'hanging'):
        assert shape(r[key]['A']) == (6, 6) and shape(r[key]['B']) == (6, 2)
        assert shape(r[key]['eigenvalues']) == (6, 2)
    assert shape(r['balance']['A']) == (4, 4) and shape(r['balance']['B']) == (4, 1)
    assert shape(r['balance']['eigenvalues']) == (4, 2)
    assert shape(r['steering']['A']) == (2, 2) and shape(r['steering']['B']) == (2, 1)
    assert r['controllable'] is True
    assert len(r['gains']['balance']) == 4 and len(r['gains']['steering']) == 2
    for key in ('upright', 'hanging'):
        d = r['document'][key]
        assert shape(d['A']) == (6, 6) and shape(d['B']) == (6, 2)
        assert shape(d['eigenvalues']) == (4, 2)
    # numbers, ours (tables verbatim, physical reaction) and the document's print
    assert r['reaction_torque'] == 'physical'
    assert r['upright']['A'][3][2] == pytest.approx(25.834, rel=1e-4)
    assert r['upright']['B'][3][0] == pytest.approx(-1.8254, rel=1e-4)  # pitches back
    assert r['document']['upright']['A'][3][2] == 20.63
    # the side by side is on the document's own equations, whatever the config says
    assert r['document']['equations'] == 'document'
    assert r['document']['upright']['computed']['B'][3][0] == pytest.approx(-1.2066,
                                                                            rel=1e-4)
    assert r['document']['reproduces_print'] is False
    assert r['document']['max_abs_difference'] > 20.0
    ev = np.array(r['balance']['eigenvalues'])
    assert ev[0, 0] == pytest.approx(4.068, rel=1e-3)                   # unstable pole
    assert r['gains']['dt'] == 1 / 200
    assert r['motor']['identified_4_2']['a'] == -368.9291
    assert r['motor']['tables']['a'] == pytest.approx(-2.29913, rel=1e-5)


@pytest.mark.slow
def test_gains_follow_weights(capsys):
    base = run_json(capsys)
    g = base['gains']
    assert g['balance_gain_mode'] == 'bryson'
    assert g['weights_from']['balance.max_deviation'] == 'params'      # from mip.yaml
    # Bryson: Q = 1/e^2, R = 1/(2 x 12 V)^2
    np.testing.assert_allclose(g['balance_Q'], 1 / np.array([0.5, 0.5, 0.15, 5.0]) ** 2)
    assert g['balance_R'] == pytest.approx(1 / 24 ** 2)
    loose = run_json(capsys, '--set', 'balance.max_deviation=[1, 1, 0.3, 10]')
    k0, k1 = np.array(g['balance']), np.array(loose['gains']['balance'])
    assert np.abs(k1).max() < np.abs(k0).max()            # larger deviations, smaller gains
    heavy = run_json(capsys, '--set', 'balance.gain_mode=lqr', '--set', 'balance.R=100')
    assert heavy['gains']['parameters']['balance.R'] == 100.0
    assert heavy['gains']['balance_R'] == 100.0 and heavy['gains']['balance_Q'] == [10, 20, 10, 1]
    assert heavy['gains']['weights_from'] == {'balance.Q': 'default', 'balance.R': 'params',
                                              'steering.max_deviation': 'params'}
    assert heavy['gains']['balance_spectral_radius'] < 1.0


def test_print_parameters_reproduce_the_document(capsys):
    r = run_json(capsys, *PRINT_SET)
    doc = r['document']
    assert doc['reproduces_print'] is True
    for key in ('upright', 'hanging'):
        d = doc[key]
        assert np.abs(d['difference']['A']).max() < 0.006
        assert np.abs(d['difference']['B']).max() < 0.006
        assert np.abs(d['difference']['eigenvalues']).max() < 0.006
    assert doc['max_abs_difference'] == pytest.approx(0.0040, abs=1e-4)
    assert doc['J_eq'] == pytest.approx(0.01414, rel=1e-3)


def test_text_says_which_equations_each_block_uses(capsys):
    assert main(['model', '--linear-only']) == 0
    text = capsys.readouterr().out
    assert ("Variants: this side by side computes (4.45)/(4.51) on the document's own "
            'equations') in text
    assert 'use reaction_torque: physical (not T A_doc T' in text
    assert main(['model', '--linear-only', '--set', 'reaction_torque=document']) == 0
    assert 'use reaction_torque: document (= T A_doc T, the same equations)' in \
        capsys.readouterr().out


def test_text_explains_the_print(capsys):
    assert main(['model', '--linear-only']) == 0
    text = capsys.readouterr().out
    assert '0.61' in text and '7.2e-6' in text
    assert 'mip model --set pendulum.J_P=0.61 --set motor.J_m=7.195e-6' in text
    assert 'do not follow from these parameters' in text
    assert 'T = diag(1, 1, -1, -1, -1, -1)' in text
    assert '-368.93' in text and '180.45' in text           # section 4.2 beside (4.14)
    assert 'r^2 in (4.40)' in text and 'reaction torque sign' in text


def test_text_says_print_parameters_reproduce(capsys):
    assert main(['model', '--linear-only', *PRINT_SET]) == 0
    text = capsys.readouterr().out
    assert 'reproduce the printed (4.46) and (4.52) to print precision' in text
    assert 'J_eq = 0.01414' in text


@pytest.mark.slow
def test_twsbt_report(capsys):
    cfg = str(config_path('twsbt.yaml'))
    r = run_json(capsys, '--config', cfg)
    assert r['model'] == 'twsbt'
    rows = r['document']['balance_poles_27']['comparison']
    assert [row['printed'][0] for row in rows] == [0.0, 2.3267, -2.3315, -0.0167]
    for row in rows[1:]:
        assert row['relative_error'] < 0.01
    s = r['document']['steering_tf_28']
    assert s['relative_error']['gain'] < 0.01 and s['relative_error']['pole'] < 0.01
    assert shape(r['document']['upright']['A']) == (6, 6)
    assert r['document']['balance_block_difference'] < 1e-12
    assert set(r['fit']['fitted']) == {'rider.J_theta_P', 'rider.J_delta_P', 'drive.J_m',
                                       'drive.psi', 'drive.rho'}
    assert all(f['relative_difference'] < 1e-4 for f in r['fit']['fitted'].values())
    assert main(['model', '--linear-only', '--config', cfg]) == 0
    text = capsys.readouterr().out
    for pole in ('2.3267', '-2.3315', '-0.0167', '0.09861', '7.2'):
        assert pole in text


def test_twsbt_impossible_fit_is_reported(capsys):
    r = run_json(capsys, '--config', 'twsbt.yaml', '--set', 'wheel.r=0.24')
    assert 'rider.J_delta_P' in r['fit']['error'] and r['fit']['fitted'] == {}


@pytest.mark.parametrize('argv, names', [
    (['--set', 'pendulum.M_P=-1'], "'pendulum.M_P'"),
    (['--set', 'pendulum.r=abc'], "'pendulum.r'"),
    (['--set', 'pendulum.JP=0.61'], "'pendulum.JP'"),           # a typo is not ignored
    (['--set', 'pendulum.J_P'], 'KEY=VALUE'),
    (['--set', 'balance.Q=[1, 2]'], "'balance.Q'"),
    (['--config', '/nonexistent/robot.yaml'], '/nonexistent/robot.yaml'),
])
def test_bad_parameter_exits_2_with_one_line(capsys, argv, names):
    assert main(['model', *argv]) == 2
    captured = capsys.readouterr()
    assert captured.out == ''
    lines = captured.err.splitlines()
    assert len(lines) == 1
    assert lines[0].startswith('mip: error: ') and names in lines[0]


def test_bad_value_names_where_it_came_from(capsys, tmp_path):
    assert main(['model', '--set', 'pendulum.M_P=-1']) == 2
    err = capsys.readouterr().err
    assert "--set pendulum.M_P: parameter 'pendulum.M_P' must be > 0, got -1" in err
    bad = tmp_path / 'bad.yaml'
    bad.write_text(config_path('mip.yaml').read_text().replace('M_P: 9.6 ', 'M_P: -9.6 '))
    assert main(['model', '--config', str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: parameter 'pendulum.M_P' must be > 0, got -9.6" in err


# --------------------------------------------------------------------------- run

def test_run_options_defaults():
    args = build_parser().parse_args(['run'])
    assert (args.duration, args.scenario, args.lockstep, args.rtf, args.processes,
            args.executor, args.out, args.no_record, args.seed, args.config, args.set) == \
        (None, None, True, None, False, 'events', None, False, 0, None, [])
    args = build_parser().parse_args(
        ['run', '--duration', '3.5', '--no-lockstep', '--rtf', '2', '--processes',
         '--executor', 'single', '--out', 'o', '--no-record', '--seed', '7',
         '--set', 'a=1', '--set', 'b=2'])
    assert (args.duration, args.lockstep, args.rtf, args.processes, args.executor,
            args.out, args.no_record, args.seed, args.set) == \
        (3.5, False, 2.0, True, 'single', 'o', True, 7, ['a=1', 'b=2'])


def test_run_rejects_unknown_executor(capsys):
    with pytest.raises(SystemExit) as exc:
        main(['run', '--executor', 'multi'])
    assert exc.value.code == 2


def test_run_calls_run_main_with_resolved_config(monkeypatch):
    seen = {}

    def fake(args, config):
        seen['args'], seen['config'] = args, config
        return 7

    monkeypatch.setattr(mip_control.cli.run, 'run_main', fake)
    assert main(['run', '--duration', '1', '--seed', '3']) == 7
    assert seen['config'].path == config_path('mip.yaml')
    assert seen['args'].duration == 1.0 and seen['args'].seed == 3


def test_missing_config_is_one_line_error(capsys):
    from mip_control.cli.main import main
    for cmd in (['model'], ['analyze', 'no_such_bag']):
        assert main(cmd + ['--config', 'no_such_config.yaml']) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and 'no_such_config.yaml' in err[0]


# ---------------------------------------------------------------- margins, steps, figures

def _delayed_loop_is_stable(Ad, Bd, K, n: int) -> bool:
    """The discrete state-feedback loop with an n-sample measurement delay (a shift
    register of the state), by its eigenvalues: an oracle independent of the margins."""
    N = Ad.shape[0]
    size = N * (n + 1)
    A = np.zeros((size, size))
    A[:N, :N] = Ad
    A[:N, n * N:] -= Bd @ np.atleast_2d(K)            # u_k = -K x_{k-n}
    for i in range(n):
        A[(i + 1) * N:(i + 2) * N, i * N:(i + 1) * N] = np.eye(N)
    return bool(np.max(np.abs(np.linalg.eigvals(A))) < 1.0)


@pytest.mark.parametrize('config', ['mip.yaml', 'twsbt.yaml'])
def test_margins_of_the_designed_loops(capsys, config):
    from mip_control.config import load_config
    from mip_control.control.balance import balance_config
    from mip_control.control.steering import steering_config
    r = run_json(capsys, '--config', config)
    cfg = load_config(config)
    model = cfg.model('balance_controller')
    designs = {'balance': balance_config(model, cfg.node_params('balance_controller')).design,
               'steering': steering_config(model, cfg.node_params('steering_controller')).design}
    for name, d in designs.items():
        m = r['margins'][name]
        assert m['stable'] and m['dt'] == 0.005
        # delay margin = PM / crossover, and it is the delay the linear loop tolerates
        assert m['delay_margin_ms'] == pytest.approx(
            1e3 * math.radians(m['phase_margin_deg']) / m['crossover_rad_s'], rel=1e-9)
        n = m['delay_margin_ms'] / 1e3 / d.dt
        assert _delayed_loop_is_stable(d.Ad, d.Bd, d.K, math.floor(n))
        assert not _delayed_loop_is_stable(d.Ad, d.Bd, d.K, math.ceil(n) + 1)
        # the upper gain margin: K scaled by it is at the edge of stability
        g = m['gain_margin_upper']
        for scale, stable in ((0.98 * g, True), (1.02 * g, False)):
            poles = np.linalg.eigvals(d.Ad - d.Bd @ (scale * d.K)[None, :])
            assert bool(np.max(np.abs(poles)) < 1.0) is stable
        np.testing.assert_allclose(m['closed_loop_poles'],
                                   r['gains'][f'{name}_closed_loop_poles'], atol=1e-12)
    # the balance loop is the one latency breaks first (test_tracking.py checks it)
    assert r['margins']['balance']['delay_margin_ms'] < r['margins']['steering']['delay_margin_ms']
    assert 40.0 < r['margins']['balance']['delay_margin_ms'] < 55.0


def test_step_metrics_linear_beside_nonlinear(capsys):
    assert main(['model', '--json', '--config', 'twsbt.yaml']) == 0
    s = json.loads(capsys.readouterr().out)['steps']
    lin, nl = s['linear'], s['nonlinear']
    for loop in ('speed', 'yaw'):
        assert abs(lin[loop]['settle_s'] - nl[loop]['settle_s']) < 0.05
    assert nl['speed']['settle_s'] <= 1.5 and nl['speed']['peak_pitch_rad'] <= 0.06
    assert abs(lin['speed']['peak_pitch_rad'] - nl['speed']['peak_pitch_rad']) < 0.002
    assert s['bound']['least_peak_lean_rad'] < 0.06


def _pole_markers(fig):
    """Every pole marker ('x') of the pole-zero axes of a figure, as complex numbers."""
    out = []
    for ax in fig.axes:
        for line in ax.get_lines():
            if line.get_marker() == 'x':
                out += [complex(x, y) for x, y in zip(*line.get_data())]
    return np.array(out)


@pytest.mark.parametrize('config', ['mip.yaml', 'twsbt.yaml'])
@pytest.mark.slow
def test_figures_show_the_reported_numbers(config):
    import re

    import matplotlib.pyplot as plt

    from mip_control.analysis.figures import draw_figures
    from mip_control.analysis.model_report import model_report
    from mip_control.config import load_config
    cfg = load_config(config)
    model = cfg.model('balance_controller')
    r = model_report(cfg, nonlinear=False)
    figures = {f['file']: f for f in r['figures']}
    drawn = dict(draw_figures(cfg, model, r))
    try:
        assert set(drawn) == set(figures)
        for name, fig in drawn.items():
            title = fig._suptitle.get_text() if fig._suptitle else fig.axes[0].get_title()
            assert ' '.join(title.split()) == figures[name]['title']
            assert re.match(r'document 00[03]', figures[name]['title'])
        for name in ('balance', 'steering'):               # Bode: python-control's margins
            m = r['margins'][name]
            fig = drawn[f'{name}_loop_bode.png']
            text = fig.axes[0].get_title()
            gm, pm, wp = re.search(r'Gm = (\S+) \(at \S+ rad/s\), Pm = ([\d.]+) deg '
                                   r'\(at ([\d.]+) rad/s\)', text).groups()
            assert float(pm) == pytest.approx(m['phase_margin_deg'], abs=0.006)
            assert float(wp) == pytest.approx(m['crossover_rad_s'], abs=0.006)
            if gm != 'inf':
                assert float(gm) == pytest.approx(m['gain_margin_lower'], abs=0.006)
            notes = ' '.join(t.get_text() for ax in fig.axes for t in ax.texts)
            upper = float(re.search(r'upper gain margin x([\d.]+)', notes).group(1))
            assert upper == pytest.approx(m['gain_margin_upper'], rel=1e-3)
            assert f"delay margin {m['delay_margin_ms']:.3g} ms" in notes
        cl = _pole_markers(drawn['closed_loop_poles.png'])
        want = [complex(*p) for n in ('balance', 'steering')
                for p in r['margins'][n]['closed_loop_poles']]
        np.testing.assert_allclose(np.sort_complex(cl), np.sort_complex(want), atol=1e-9)
        if config == 'twsbt.yaml':
            poles = _pole_markers(drawn['fig3_balance_poles_zeros.png'])
            printed = [0.0, 2.3267, -2.3315, -0.0167]           # eq. (27)
            for p in printed:
                assert np.min(np.abs(poles - p)) < 0.01 * max(abs(p), 1.0)
            n5 = figures['fig5_steering_root_locus_bode.png']['numbers']
            text = drawn['fig5_steering_root_locus_bode.png'].axes[-2].get_title()
            pm = float(re.search(r'Pm = ([\d.]+) deg', text).group(1))
            assert pm == pytest.approx(n5['phase_margin_deg'], abs=0.006)
            assert n5['gain'] == pytest.approx(7.2, rel=1e-4)        # eq. (28)
        else:
            poles = _pole_markers(drawn['balance_poles_zeros_upright_hanging.png'])
            for point in ('upright', 'hanging'):
                for p in r[point]['eigenvalues'][:4]:
                    assert np.min(np.abs(poles - complex(*p))) < 1e-6 or \
                        abs(complex(*p)) < 1e-9
    finally:
        for fig in drawn.values():
            plt.close(fig)


@pytest.mark.slow
def test_plot_writes_pngs_and_text_lists_them(capsys, tmp_path):
    out = tmp_path / 'figs'
    assert main(['model', '--linear-only', '--config', 'twsbt.yaml', '--plot', str(out)]) == 0
    text = capsys.readouterr().out
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(['fig3_balance_poles_zeros.png', 'fig4_free_evolution.png',
                            'fig5_steering_root_locus_bode.png', 'balance_loop_bode.png',
                            'steering_loop_bode.png', 'closed_loop_poles.png',
                            'step_responses.png'])
    for name in names:
        assert (out / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
        assert f'  {name}: document 003' in text and f'figure: {out / name}' in text
    assert 'Pm = 2.11 deg at 2.68 rad/s' in text       # (28): the same on the figure
