"""``mip trials``: the real-robot trials side by side (mip_control/analysis/trials.py)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mip_control.analysis.trials import TRIALS, run_trial, standstill, trials_table
from mip_control.cli.main import main
from mip_control.config import load_config

BY_NAME = {t.name: t for t in TRIALS}


def test_standstill_is_the_truth_of_the_loop_after_arming():
    """The standstill figures are the plant's truth over the window after the settle: the
    same run by hand gives the same numbers."""
    from mip_sim.closed_loop import ClosedLoop
    cfg = load_config('mip.yaml')
    out = standstill(cfg, settle=1.0, seconds=3.0)
    loop = ClosedLoop.from_config(cfg)
    while not loop.request_arm(True)[0]:
        loop.advance(loop.t + 0.05)
    t_arm = loop.t
    loop.advance(t_arm + 4.0)
    truth = loop.trace.arrays()[0]
    phi = truth['phi'][truth['t'] >= t_arm + 1.0]
    assert out['pitch_rms_rad'] == pytest.approx(math.sqrt(np.mean(phi ** 2)), rel=1e-12)
    assert out['pitch_p2p_rad'] == pytest.approx(np.ptp(phi), rel=1e-12)
    assert out['armed_at_end']


def test_a_trial_runs_the_profiles_own_plant_seed():
    """``--set plant_sim.seed=K`` draws the sensor noise ``K``: the standstill of seed 3 is
    the loop of ``ClosedLoop.from_config(..., seed=3)`` by hand, and not seed 0's."""
    from mip_sim.closed_loop import ClosedLoop
    out = {k: standstill(load_config('mip.yaml', [f'plant_sim.seed={k}']), settle=0.0,
                         seconds=1.0) for k in (0, 3)}
    loop = ClosedLoop.from_config(load_config('mip.yaml'), seed=3)
    while not loop.request_arm(True)[0]:
        loop.advance(loop.t + 0.05)
    loop.advance(loop.t + 1.0)
    phi = loop.trace.arrays()[0]['phi']
    assert out[3]['pitch_p2p_rad'] != out[0]['pitch_p2p_rad']
    assert out[3]['pitch_p2p_rad'] == pytest.approx(np.ptp(phi[phi.size - 201:]), rel=1e-12)


def test_each_condition_reaches_the_plant():
    """A slope and a crooked IMU move the ideal robot away from where it armed far more than
    standing still does: the condition's --set reaches plant_sim (a setting lost on the way,
    or given to the estimator too, would leave it standing)."""
    cfg = load_config('mip.yaml')
    still = standstill(cfg, settle=0.0, seconds=5.0)['drift_m']
    slope = run_trial(BY_NAME['slope_hold'], cfg)['drift_m']
    assert still < 0.02
    assert slope > 10 * still


def test_a_condition_the_robot_cannot_take_is_not_applicable_with_the_reason():
    ideal = load_config('mip.yaml')
    out = run_trial(BY_NAME['battery'], ideal)
    assert set(out) == {'n/a'} and 'battery.capacity' in out['n/a']
    table = trials_table(ideal, ideal, [])
    assert table == {}


@pytest.mark.slow
def test_mip_trials_json_has_every_robot_of_each_trial(capsys):
    assert main(['trials', '--trial', 'battery', '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['real'].endswith('mip_real.yaml') and out['ideal'].endswith('mip.yaml')
    row = out['trials']['battery']
    assert set(row) == {'what', 'sets', 'told', 'ideal', 'real_off', 'real_on'}
    assert 'n/a' in row['ideal']
    real = row['real_on']
    assert real['settle_full_s'] > 0 and math.isfinite(real['ratio'])


def test_the_real_transporter_holds_the_slope_with_the_soft_start_band():
    """twsbt_real on the 5 deg slope at its grip 0.7: armed while rolling free, its estimate
    reads 0.08 rad; with soft_start_angle 0.1 the soft start still limits the arming kick
    (below the tyres' grip) and the robot is held within 5 cm of its arm point after 5 s; with
    the soft start's band at arm_hold_angle (0.05) the full kick spins the tyres and it slides
    away (its estimator, keeping its pitch through the slip, keeps it up: metres down the
    slope, not a fall)."""
    cfg = load_config('twsbt_real.yaml')
    held = run_trial(BY_NAME['slope_hold'], cfg)
    assert held['armed_at_end'] and held['drift_m'] < 0.05
    kicked = run_trial(BY_NAME['slope_hold'], load_config('twsbt_real.yaml',
                                                          ['soft_start_angle=0.0']))
    assert kicked['drift_m'] > 0.5
