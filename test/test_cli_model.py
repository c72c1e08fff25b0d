"""`mip model`: JSON layout of SPEC.md, the side-by-side with the documents, error exits."""
from __future__ import annotations

import json

import numpy as np
import pytest

import mip_control.tools.run
from mip_control.tools.cli import build_parser, main
from mip_control.parameters.files import config_path

PRINT_SET = ['--set', 'pendulum.J_P=0.61', '--set', 'motor.J_m=7.195e-6']


def run_json(capsys, *argv) -> dict:
    assert main(['model', '--json', *argv]) == 0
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
    # numbers, ours (tables verbatim) and the document's print
    assert r['upright']['A'][3][2] == pytest.approx(25.834, rel=1e-4)
    assert r['upright']['B'][3][0] == pytest.approx(1.2066, rel=1e-4)   # T flips B4
    assert r['document']['upright']['A'][3][2] == 20.63
    assert r['document']['upright']['computed']['B'][3][0] == pytest.approx(-1.2066,
                                                                            rel=1e-4)
    assert r['document']['reproduces_print'] is False
    assert r['document']['max_abs_difference'] > 20.0
    ev = np.array(r['balance']['eigenvalues'])
    assert ev[0, 0] == pytest.approx(5.222, rel=1e-3)                   # unstable pole
    assert r['gains']['dt'] == 1 / 200
    assert r['motor']['identified_4_2']['a'] == -368.9291
    assert r['motor']['tables']['a'] == pytest.approx(-2.29913, rel=1e-5)


def test_gains_follow_weights(capsys):
    base = run_json(capsys)
    assert base['gains']['weights_from']['balance.R'] == 'params'      # from mip.yaml
    heavy = run_json(capsys, '--set', 'balance.R=100')
    assert heavy['gains']['weights']['balance.R'] == 100.0
    k0, k1 = np.array(base['gains']['balance']), np.array(heavy['gains']['balance'])
    assert np.abs(k1).max() < np.abs(k0).max()            # costlier input, smaller gains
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


def test_text_explains_the_print(capsys):
    assert main(['model']) == 0
    text = capsys.readouterr().out
    assert '0.61' in text and '7.2e-6' in text
    assert 'mip model --set pendulum.J_P=0.61 --set motor.J_m=7.195e-6' in text
    assert 'do not follow from these parameters' in text
    assert 'T = diag(1, 1, -1, -1, -1, -1)' in text
    assert '-368.93' in text and '180.45' in text           # section 4.2 beside (4.14)
    assert 'r^2 in (4.40)' in text and 'reaction torque sign' in text


def test_text_says_print_parameters_reproduce(capsys):
    assert main(['model', *PRINT_SET]) == 0
    text = capsys.readouterr().out
    assert 'reproduce the printed (4.46) and (4.52) to print precision' in text
    assert 'J_eq = 0.01414' in text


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
    assert main(['model', '--config', cfg]) == 0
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

    monkeypatch.setattr(mip_control.tools.run, 'run_main', fake)
    assert main(['run', '--duration', '1', '--seed', '3']) == 7
    assert seen['config'].path == config_path('mip.yaml')
    assert seen['args'].duration == 1.0 and seen['args'].seed == 3


def test_missing_config_is_one_line_error(capsys):
    from mip_control.tools.cli import main
    for cmd in (['model'], ['analyze', 'no_such_bag']):
        assert main(cmd + ['--config', 'no_such_config.yaml']) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and 'no_such_config.yaml' in err[0]
