"""Closed-loop behaviour on the ROS-free loop (the nodes' own blocks, no DDS).

:class:`mip_sim.closed_loop.ClosedLoop` is the four nodes' blocks in lockstep; it
reproduces the ROS graph to 1e-9 (``test_closed_loop_pure.py``), so behaviour is tested
here, fast and exactly repeatable, and the ROS-specific parts (parameter services,
message handling, processes) in ``test_ros_graph.py`` and ``test_processes.py``.
Every scenario is driven like ``mip run``'s scripted teleop (cmd_vel at 20 Hz).
"""
import math

import numpy as np
import pytest

from mip_control.config import load_config
from mip_control.control.safety import SafetyState
from mip_control.scenario import DEFAULT_SCENARIO, Scenario
from mip_sim.closed_loop import ClosedLoop

CONFIGS = ['mip.yaml', 'twsbt.yaml']


def make(config, plant=(), balance=(), **_):
    overrides = {'plant_sim': {f'initial_state.{k}': float(v) for k, v in plant},
                 'balance_controller': dict(balance)}
    return ClosedLoop.from_config(load_config(config), overrides=overrides)


def run(loop, steps, duration, cmd_until=math.inf):
    return loop.run(duration, Scenario(steps), cmd_until=cmd_until).arrays()


def window(a, t0, t1):
    sel = (a['t'] >= t0) & (a['t'] < t1)
    assert sel.sum() > 10
    return sel


@pytest.mark.parametrize('config', CONFIGS)
def test_default_demo_leans_forward_to_accelerate_and_tracks_with_rep103_signs(config):
    loop = make(config)
    truth, est, cmd, _ = run(loop, DEFAULT_SCENARIO, 7.0)
    # default scenario: 0.5 m/s from t = 2 to 5 s, 1 rad/s from 5 to 7 s
    v = truth['v'][window(truth, 4.1, 5.0)]
    assert np.abs(v - 0.5).max() < 0.05 * 0.5
    # the motor reaction has the physical sign: to speed up forward the robot leans
    # forward (REP-103 pitch > 0) while it accelerates, and it leans a lot more than noise
    speeding_up = window(truth, 2.0, 4.0) & (np.gradient(truth['v'], truth['t']) > 0.1)
    assert speeding_up.sum() > 100
    assert truth['phi'][speeding_up].min() > 0.0
    assert np.median(truth['phi'][speeding_up]) > 0.02
    w = truth['yaw_rate'][window(truth, 6.0, 7.0)]
    assert np.abs(w - 1.0).max() < 0.05 * 1.0
    # REP-103: +linear.x moves +x in odom, +angular.z turns counter-clockwise
    at5 = np.searchsorted(est['t'], 5.0)
    assert est['X'][at5] > 0.75 and abs(est['Y'][at5]) < 0.05
    assert est['delta'][-1] > 1.5 and truth['delta'][-1] > 1.5
    assert abs(est['delta'][-1] - truth['delta'][-1]) < 0.02


# Push: 0.1 s horizontal force at the centre of mass, below the largest one each model
# recovered from (settled within 3 s) in a scan of this set-up (``docs/running.md``):
# 125 N for the MIP (9.6 kg body; 200 N still balances, 250 N tips it), 2000 N for the
# transporter (80 kg rider; 2200 N tips it).
@pytest.mark.parametrize('config,force', [('mip.yaml', 100.0), ('twsbt.yaml', 1100.0)])
def test_recovers_from_a_push(config, force):
    loop = make(config)
    truth, *_ = run(loop, [{'arm': True}, {'duration': 2.0}, {'push': [force, 0.0, 0.0]},
                           {'duration': 4.0}], 6.0)
    after = truth['t'] > 2.0
    assert np.abs(truth['phi'][after]).max() > 0.02            # the push was felt
    assert np.abs(truth['phi'][truth['t'] > 5.0]).max() < 0.01
    assert abs(truth['v'][-1]) < 0.05
    assert loop.balance.safety.state is SafetyState.ARMED


def test_cmd_vel_timeout_brings_robot_to_rest():
    loop = make('mip.yaml')
    truth, *_ = run(loop, [{'arm': True}, {'duration': 1.0}, {'duration': 8.0, 'linear': 0.5}],
                    6.5, cmd_until=2.8)
    assert truth['v'][np.searchsorted(truth['t'], 2.8)] > 0.3      # it was driving
    # timed out at 3.3 s, then braked within the lean bound (about 0.24 m/s^2: 2 s)
    assert np.abs(truth['v'][truth['t'] > 5.8]).max() < 0.02       # and stopped
    assert loop.balance.speed.timed_out


def test_nan_cmd_vel_changes_nothing():
    """NaN commands are dropped: the trajectory is bit-identical to a run without them."""
    nan = float('nan')
    runs = []
    for steps, until in (([{'arm': True}, {'duration': 3.0, 'linear': nan, 'angular': nan}],
                          math.inf), ([{'arm': True}, {'duration': 3.0}], 0.0)):
        loop = make('mip.yaml', plant=[('phi', 0.05)])
        truth, _, cmd, _ = run(loop, steps, 3.0, cmd_until=until)
        runs.append((truth, len(cmd['t'])))
    (nan_run, n_nan), (quiet, n_quiet) = runs
    assert n_nan > 50 and n_quiet == 0                  # the NaNs were sent, 20 per second
    assert len(nan_run['t']) == len(quiet['t']) > 500
    for key in ('phi', 'v', 'yaw_rate', 'X', 'Y'):
        np.testing.assert_array_equal(nan_run[key], quiet[key])


def test_tip_over_disarms_and_stops_wheels():
    # armed at 0.84 rad (arm_max_angle raised for the test) with a 3 V supply: beyond
    # recovery (at 12 V the physical motor reaction would lift it back)
    loop = ClosedLoop.from_config(load_config('mip.yaml', ['actuator.limit=3.0']), overrides={
        'plant_sim': {'initial_state.phi': 0.84}, 'balance_controller': {'arm_max_angle': 1.0}})
    truth, est, _, wheel = run(loop, [{'arm': True}, {'duration': 3.0}], 3.0)
    assert loop.balance.safety.state is SafetyState.TIPPED
    t_arm = wheel['t'][np.argmax(wheel['left'] != 0.0)]         # first command when armed
    over = (est['t'] >= t_arm) & (np.abs(est['phi']) > 0.85)   # what the controller sees
    tipped = est['t'][np.argmax(over)]
    late = wheel['t'] > tipped + 0.01
    assert late.sum() > 100
    assert np.all(wheel['left'][late] == 0.0) and np.all(wheel['right'][late] == 0.0)
    assert np.abs(truth['phi'][-1]) > 1.5                    # lying on the ground


def test_same_seed_same_run_other_seed_other_noise():
    a = run(make('mip.yaml'), DEFAULT_SCENARIO[:3], 3.0)[1]
    b = run(make('mip.yaml'), DEFAULT_SCENARIO[:3], 3.0)[1]
    np.testing.assert_array_equal(a['phi'], b['phi'])
    other = ClosedLoop.from_config(load_config('mip.yaml'), seed=1)
    c = other.run(3.0, Scenario(DEFAULT_SCENARIO[:3])).arrays()[1]
    assert np.abs(c['phi'] - a['phi']).max() > 1e-5


def test_arm_at_rest_waits_for_the_estimate_and_names_a_robot_that_never_arms():
    """Armed at rest: taken at the first request the estimate allows (a converged pitch
    std, a few tenths of a second), every 0.05 s of sim time; a robot lying beyond
    ``arm_max_angle`` never arms, and the wait ends in one error after ``within`` s."""
    loop = ClosedLoop.from_config(load_config('mip.yaml'), record=False)
    t = loop.arm_at_rest()
    assert loop.balance.safety.armed and 0.0 < t < 1.0
    assert round(t / 0.05, 9) == round(t / 0.05)           # on the request grid
    fallen = ClosedLoop.from_config(load_config('mip.yaml'), robots=2, record=False,
                                    plant=[{}, {'initial_state.phi': 1.2}])
    with pytest.raises(RuntimeError, match='did not arm within 0.5 s'):
        fallen.arm_at_rest(within=0.5)
