"""The ``mip`` tool as a user drives it: ``--set`` reaches every parameter of every node,
plant and design can differ, summaries say in words what a NaN would hide, ``--version``."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from mip_control.analysis.metrics import format_summary, summary
from mip_control.cli.main import main, version_text
from mip_control.config import load_config
from mip_control.parameters.spec import ParameterError
from mip_control.ros.graph import node_command, node_environment
from mip_control.scenario import Scenario
from mip_sim.closed_loop import ClosedLoop


@pytest.mark.parametrize('item, node, name, value', [
    # the refused examples, each in the file under its node's section
    ('initial_state.phi=0.3', 'plant_sim', 'initial_state.phi', 0.3),
    ('tip_over_angle=0.8', 'balance_controller', 'tip_over_angle', 0.8),
    ('plant_sim.initial_state.phi=0.3', 'plant_sim', 'initial_state.phi', 0.3),
    ('balance_controller.arm_max_angle=0.9', 'balance_controller', 'arm_max_angle', 0.9),
    ('balance_controller:arm_max_angle=0.9', 'balance_controller', 'arm_max_angle', 0.9),
    # integers for doubles, a list of integers for a double array
    ("balance.Q=[10,20,10,1]", 'balance_controller', 'balance.Q', [10.0, 20.0, 10.0, 1.0]),
    ('gear.K_g=23', 'plant_sim', 'gear.K_g', 23.0),
    ('seed=3', 'plant_sim', 'seed', 3),
])
def test_set_reaches_every_node_parameter(item, node, name, value):
    cfg = load_config('mip.yaml', [item])
    got = cfg.node_params(node)[name]
    assert got == value and type(got) is type(value)


def test_a_plain_robot_key_goes_to_every_node_a_qualified_one_to_its_node():
    cfg = load_config('mip.yaml', ['pendulum.J_P=0.61', 'plant_sim.pendulum.M_P=12'])
    for node in ('plant_sim', 'state_estimator', 'steering_controller', 'balance_controller'):
        p = cfg.node_params(node)
        assert p['pendulum.J_P'] == 0.61
        assert p['pendulum.M_P'] == (12.0 if node == 'plant_sim' else 9.6)
    assert cfg.plant_design_differences() == [('pendulum.M_P', 12.0, 9.6)]


@pytest.mark.parametrize('item, message', [
    ('tip_over_angel=0.8', r"unknown parameter 'tip_over_angel'.*did you mean "
                           r'tip_over_angle'),
    ('balance_controller.arm_max_angel=0.9', r"not a parameter of balance_controller.*"
                                             r'arm_max_angle'),
    ('planet_sim.seed=1', r"unknown parameter 'planet_sim.seed'.*did you mean plant_sim.seed"),
    ('stale_timeout=0.3', r"'stale_timeout' means different things in state_estimator, "
                          r'balance_controller; name the node'),
    ('balance.Q=[1,2]', r"'balance.Q' must have 4 entries, got 2"),
    ('balance.R=fast', r"'balance.R' must be a number, got 'fast' \(str\)"),
    ('auto_arm=1', r"'auto_arm' must be true or false"),
    ('seed=1.5', r"'seed' must be an integer"),
])
def test_bad_set_items_are_refused_naming_what_was_wrong(item, message):
    with pytest.raises(ParameterError, match=message):
        load_config('mip.yaml', [item])


def test_cli_refuses_with_one_line(capsys):
    assert main(['model', '--set', 'tip_over_angel=0.8']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'did you mean tip_over_angle' in err[0]


def test_plant_only_override_reaches_the_plant_process_only():
    cfg = load_config('mip.yaml', ['plant_sim.pendulum.M_P=12'])
    commands = {n: node_command(cfg, n, True, 0.0, 0) for n in
                ('plant_sim', 'balance_controller')}
    assert 'plant_sim:pendulum.M_P:=12.0' in commands['plant_sim']
    assert not any('M_P' in a for a in commands['balance_controller'])


def test_node_processes_run_blas_on_one_thread_unless_told_otherwise():
    assert node_environment({'PATH': '/bin'}) == {'PATH': '/bin', 'OPENBLAS_NUM_THREADS': '1'}
    assert node_environment({'OPENBLAS_NUM_THREADS': '4'})['OPENBLAS_NUM_THREADS'] == '4'


def test_a_heavier_plant_than_designed_is_simulated_as_heavier():
    """The controllers design on 9.6 kg; the simulated body is 20 % heavier."""
    cfg = load_config('mip.yaml', ['plant_sim.pendulum.M_P=11.52'])
    loop = ClosedLoop.from_config(cfg)
    assert loop.plant_model.params['pendulum.M_P'] == 11.52
    assert loop.design_model.params['pendulum.M_P'] == 9.6
    nominal = ClosedLoop.from_config(load_config('mip.yaml'))
    steps = [{'arm': True}, {'duration': 3.0, 'linear': 0.5}]
    a = loop.run(3.0, Scenario(steps)).arrays()[0]
    b = nominal.run(3.0, Scenario(steps)).arrays()[0]
    assert np.abs(a['phi'] - b['phi']).max() > 1e-3          # a different robot
    assert np.abs(a['phi']).max() < 0.5                       # and still balanced


def test_summary_says_in_words_what_a_nan_would_hide():
    t = np.arange(0, 3, 0.005)
    truth = {'t': t, 'v': 0 * t, 'phi': 0.05 * np.cos(3 * t), 'delta': 0 * t,
             'yaw_rate': 0 * t}
    command = {'t': np.array([0.0, 1.0]), 'v': np.array([0.0, 0.0]), 'w': np.array([0.0, 0.0])}
    m = summary(truth, None, command, None, 12.0)
    assert math.isnan(m['settling_time_s']) and math.isnan(m['speed_rms_mps'])
    text = format_summary(m)
    assert 'not settled within the run' in text
    assert 'no speed command in this run' in text and 'no yaw-rate command' in text
    assert 'nan' not in text
    text = format_summary(summary(truth, None, None, None, 12.0))
    assert 'no cmd_vel in this run' in text and 'nan' not in text


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(['--version'])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert re.match(r'mip_balance \d+\.\d+\.\d+', out)
    assert out.strip() == version_text() and 'git ' in out      # run from a checkout
