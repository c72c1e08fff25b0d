"""``mip sweep grid``: two plant parameters on a grid, a standstill per point.

Oracles: each point is the one-robot :class:`~mip_sim.closed_loop.ClosedLoop` with that
point's plant values and seed (its tail pitch peak-to-peak, computed from the one-robot
trace, bit for bit); the same seed gives the same numbers; a ``--set`` reaches every point.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from mip_control.cli.main import main
from mip_control.config import load_config
from mip_control.scenario import Scenario
from mip_control.sweep.grid import grid_plan, parse_axis
from mip_control.sweep.report import summarise
from mip_control.sweep.runner import open_client, run_plan
from mip_sim.closed_loop import ClosedLoop


@pytest.fixture(scope='module')
def client():
    with open_client(0) as c:
        yield c


def _plan(sets=(), seed=3, x='drive.backlash=0:0.04:2', y='driver.deadzone=0:0.5:2'):
    return grid_plan(load_config('mip.yaml', list(sets)), parse_axis(x), parse_axis(y, '--y'),
                     duration=1.5, tail=0.75, seed=seed)


def _run(client, plan):
    return run_plan(plan, client, progress=False, batch=4, chunk_seconds=0.2)


@pytest.mark.slow
def test_each_point_is_its_one_robot_loop_and_same_seed_same_numbers(client):
    plan = _plan()
    assert plan.runs == 4 and plan.plant[3] == {'drive.backlash': 0.04, 'driver.deadzone': 0.5,
                                                'initial_state.phi': 0.01}
    a, b = _run(client, plan), _run(client, _plan())
    for k in a.results:
        np.testing.assert_array_equal(a.results[k], b.results[k], err_msg=k)
    other = _run(client, _plan(seed=4))
    assert not np.array_equal(other.results['tail_pitch_p2p'], a.results['tail_pitch_p2p'])
    k = 3                                        # the largest backlash and deadzone
    loop = ClosedLoop.from_config(plan.config, seed=plan.seeds[k],
                                  overrides={'plant_sim': plan.plant[k]})
    loop.run(plan.duration, Scenario(plan.steps), cmd_rate=plan.cmd_rate)
    truth = loop.trace.arrays()[0]
    tail = truth['phi'][truth['t'] >= plan.duration - plan.tail + 1e-9]
    assert a.results['tail_pitch_p2p'][k] == np.ptp(tail)
    assert a.results['tail_pitch_p2p'][k] > a.results['tail_pitch_p2p'][0]  # the free play shows
    s = summarise(plan, a)
    assert s['kind'] == 'grid' and s['share_balanced'] == 1.0
    assert s['p2p_rad'][1][1] == a.results['tail_pitch_p2p'][3]


@pytest.mark.slow
def test_a_set_reaches_every_point_and_a_vector_entry_is_an_axis(client):
    plan = _plan(['plant_sim.drive.coulomb_torque=0.15'], x='drive.backlash=0:0:1',
                 y='sensors.imu_misalignment[1]=0:0.05:2')
    assert plan.plant[1] == {'drive.backlash': 0.0, 'sensors.imu_misalignment': [0.0, 0.05],
                             'initial_state.phi': 0.01}
    with_friction = _run(client, plan)
    plain = _run(client, _plan(x='drive.backlash=0:0:1',
                               y='sensors.imu_misalignment[1]=0:0.05:2'))
    assert np.all(with_friction.results['tail_pitch_p2p'] != plain.results['tail_pitch_p2p'])


@pytest.mark.slow
def test_the_command_writes_table_summary_figure(tmp_path, capsys):
    out = tmp_path / 'g'
    assert main(['sweep', 'grid', '--x', 'drive.backlash=0:0.02:2', '--y',
                 'driver.deadzone=0:0.5:1', '--duration', '1', '--out', str(out), '--json',
                 '--no-progress']) == 0
    s = json.loads(capsys.readouterr().out)
    assert s['finished'] == 2 and s['x'] == 'drive.backlash' and s['tail_s'] == 0.5
    assert sorted(p.name for p in out.iterdir()) == ['grid.csv', 'grid.png',
                                                     'grid_summary.json']
    header = (out / 'grid.csv').read_text().splitlines()[0]
    assert header.startswith('run,seed,drive.backlash,driver.deadzone,') and 'steady' in header


@pytest.mark.parametrize('argv, message', [
    (['--x', 'drive.backlash=0:0.04', '--y', 'driver.deadzone=0:1:2'], 'NAME=LOW:HIGH:COUNT'),
    (['--x', 'drive.nothing=0:1:2', '--y', 'driver.deadzone=0:1:2'], "no parameter 'drive."),
    (['--x', 'drive.backlash=0:0.04:2', '--y', 'sensors.imu_misalignment[2]=0:1:2'],
     'no entry [2]'),
    (['--x', 'drive.backlash=0:2:2', '--y', 'driver.deadzone=0:1:2'], "'drive.backlash'"),
    (['--x', 'drive.backlash=0:0.04:2', '--y', 'driver.deadzone=0:1:2', '--config',
      'twsbt.yaml'], 'voltage-driven'),
])
def test_bad_axes_are_one_line_errors(argv, message, capsys):
    assert main(['sweep', 'grid', *argv, '--no-progress']) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
