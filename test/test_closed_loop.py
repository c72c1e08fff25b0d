"""Launch-free closed-loop tests: the four nodes in one executor, lockstep on sim time.

Each test builds plant_sim, state_estimator, steering_controller and balance_controller
from a shipped params file on a private context and domain, drives them with the
scripted teleop of ``mip run`` and measures on ``ground_truth/odom``.
"""
import math

import numpy as np
import pytest
from rclpy.parameter import Parameter

from mip_control.control.design import design_balance
from mip_control.control.safety import SafetyState
from mip_control.ros.director import Director
from mip_control.ros.lifecycle import RosSession
from mip_control.tools.metrics import settling_time
from mip_control.tools.run import build_nodes, run_loop
from mip_control.tools.scenario import DEFAULT_SCENARIO, Scenario

pytestmark = pytest.mark.slow
CONFIGS = ['mip.yaml', 'twsbt.yaml']


class Loop:
    """The closed loop of one test, stepped by :meth:`run`."""

    def __init__(self, ctx, config, steps, plant=(), node_extra=None, cmd_until=math.inf):
        extra = {k: dict(v) for k, v in (node_extra or {}).items()}
        extra.setdefault('plant_sim', {}).update(
            {f'initial_state.{k}': float(v) for k, v in plant})
        self.ros = RosSession(context=ctx, signals=False).__enter__()
        self.nodes = build_nodes(config, context=ctx, lockstep=True, rtf=0.0, seed=0,
                                 node_extra=extra)
        self.director = Director(Scenario(steps), context=ctx, cmd_until=cmd_until)
        self.ros.add(*self.nodes, self.director)
        self.executor = self.ros.executor
        self.plant, self.estimator, self.steering, self.balance = self.nodes

    def run(self, duration):
        run_loop(self.ros, self.director, duration, wall_timeout=120)
        return self.director.arrays()

    def close(self):
        self.ros.__exit__(None, None, None)


@pytest.fixture
def loop(ros_context, repo_root):
    made = []

    def make(config, steps, **kw):
        made.append(Loop(ros_context, repo_root / 'config' / config, steps, **kw))
        return made[-1]
    yield make
    for lp in made:
        lp.close()


def window(a, t0, t1):
    sel = (a['t'] >= t0) & (a['t'] < t1)
    assert sel.sum() > 10
    return sel


@pytest.mark.parametrize('config', CONFIGS)
def test_balances_from_initial_pitch_and_settles(loop, config):
    lp = loop(config, [{'arm': True}, {'duration': 4.0}], plant=[('phi', 0.2)])
    truth, est, _, wheel = lp.run(4.0)
    assert truth['phi'][0] == pytest.approx(0.2, abs=1e-3)
    ts = settling_time(truth['t'], truth['phi'], 0.01)
    assert ts < 3.0, f'settled only after {ts:.2f} s'
    assert np.abs(truth['phi'][truth['t'] > 3.0]).max() < 0.01
    assert lp.balance.ctrl.safety.state is SafetyState.ARMED


@pytest.mark.parametrize('config', CONFIGS)
def test_tracks_speed_and_yaw_rate_with_rep103_signs(loop, config):
    lp = loop(config, DEFAULT_SCENARIO)
    truth, est, cmd, _ = lp.run(7.0)
    # default scenario: 0.5 m/s from t = 2 to 5 s, 1 rad/s from 5 to 7 s
    v = truth['v'][window(truth, 4.0, 5.0)]
    assert np.abs(v - 0.5).max() < 0.05 * 0.5
    w = truth['yaw_rate'][window(truth, 6.0, 7.0)]
    assert np.abs(w - 1.0).max() < 0.05 * 1.0
    # REP-103: +linear.x moves +x in odom, +angular.z turns counter-clockwise
    at5 = np.searchsorted(est['t'], 5.0)
    assert est['X'][at5] > 0.75 and abs(est['Y'][at5]) < 0.05
    assert est['delta'][-1] > 1.5 and truth['delta'][-1] > 1.5
    assert abs(est['delta'][-1] - truth['delta'][-1]) < 0.02


# Push: 0.1 s horizontal force at the centre of mass, half the largest one each model
# recovered from (settled within 3 s) in a scan of this set-up (README, "Measured"):
# 200 N for the MIP (9.6 kg body; 220 N tips it), 2200 N for the transporter (80 kg rider;
# 2300 N still balances but needs longer than 3 s).
@pytest.mark.parametrize('config,force', [('mip.yaml', 100.0), ('twsbt.yaml', 1100.0)])
def test_recovers_from_a_push(loop, config, force):
    lp = loop(config, [{'arm': True}, {'duration': 2.0}, {'push': [force, 0.0, 0.0]},
                       {'duration': 4.0}])
    truth, *_ = lp.run(6.0)
    after = truth['t'] > 2.0
    assert np.abs(truth['phi'][after]).max() > 0.02            # the push was felt
    assert np.abs(truth['phi'][truth['t'] > 5.0]).max() < 0.01
    assert abs(truth['v'][-1]) < 0.05
    assert lp.balance.ctrl.safety.state is SafetyState.ARMED


def test_cmd_vel_timeout_brings_robot_to_rest(loop):
    lp = loop('mip.yaml', [{'arm': True}, {'duration': 1.0}, {'duration': 8.0, 'linear': 0.5}],
              cmd_until=2.5)
    truth, *_ = lp.run(6.0)
    assert truth['v'][np.searchsorted(truth['t'], 2.5)] > 0.3      # it was driving
    assert np.abs(truth['v'][truth['t'] > 5.0]).max() < 0.02       # and stopped
    assert lp.balance.ctrl.speed.timed_out


def test_nan_cmd_vel_changes_nothing(ros_context, repo_root):
    """Lockstep runs are deterministic: NaN commands leave the trajectory bit-identical."""
    nan = float('nan')
    runs = []
    for steps, until in (([{'arm': True}, {'duration': 3.0, 'linear': nan, 'angular': nan}],
                          math.inf), ([{'arm': True}, {'duration': 3.0}], 0.0)):
        lp = Loop(ros_context, repo_root / 'config' / 'mip.yaml', steps, cmd_until=until,
                  plant=[('phi', 0.05)])
        try:
            truth, *_ = lp.run(3.0)
            runs.append((truth, lp.balance.warn.count, lp.steering.warn.count))
        finally:
            lp.close()
    (nan_run, bal_warn, st_warn), (quiet, _, _) = runs
    assert bal_warn > 0 and st_warn > 0                      # the NaNs arrived, were dropped
    n = min(len(nan_run['t']), len(quiet['t']))
    assert n > 500
    for key in ('phi', 'v', 'yaw_rate', 'X', 'Y'):
        np.testing.assert_array_equal(nan_run[key][:n], quiet[key][:n])


def test_tip_over_disarms_and_stops_wheels(loop):
    # armed at 0.84 rad (arm_max_angle raised for the test): beyond recovery at 12 V
    extra = {'balance_controller': {'arm_max_angle': 1.0}}
    lp = loop('mip.yaml', [{'arm': True}, {'duration': 3.0}], plant=[('phi', 0.84)],
              node_extra=extra)
    truth, est, _, wheel = lp.run(3.0)
    assert lp.balance.ctrl.safety.state is SafetyState.TIPPED
    assert lp.director.arm.result.success
    t_arm = wheel['t'][np.argmax(wheel['left'] != 0.0)]         # first command when armed
    over = (est['t'] >= t_arm) & (np.abs(est['phi']) > 0.85)   # what the controller sees
    tipped = est['t'][np.argmax(over)]
    late = wheel['t'] > tipped + 0.01
    assert late.sum() > 100
    assert np.all(wheel['left'][late] == 0.0) and np.all(wheel['right'][late] == 0.0)
    assert np.abs(truth['phi'][-1]) > 1.5                    # lying on the ground


def test_gain_change_through_parameter_service(loop):
    from rclpy.parameter_client import AsyncParameterClient
    lp = loop('mip.yaml', [{'arm': True}, {'duration': 30.0}])
    lp.run(0.5)
    client = AsyncParameterClient(lp.director, 'balance_controller')
    assert client.wait_for_services(timeout_sec=10.0)

    def set_params(params, atomic=False):
        fut = (client.set_parameters_atomically if atomic else client.set_parameters)(params)
        lp.executor.spin_until_future_complete(fut, timeout_sec=10.0)
        assert fut.done()
        res = fut.result()
        return [res.result] if atomic else res.results

    Q = [50.0, 20.0, 10.0, 1.0]
    (res,) = set_params([Parameter('balance.Q', value=Q)])
    assert res.successful
    expected = design_balance(lp.balance.model, Q, 1.0, 0.005).K
    np.testing.assert_allclose(lp.balance.ctrl.law.design.K, expected, rtol=1e-9)
    # a destabilising manual gain (pitch feedback of the wrong sign) is refused
    before = lp.balance.ctrl.law.design.K.copy()
    res = set_params([Parameter('balance.gain_mode', value='manual'),
                      Parameter('balance.K', value=[0.0, 0.0, -10.0, 0.0])], atomic=True)
    assert not res[0].successful
    assert 'does not stabilise' in res[0].reason
    np.testing.assert_array_equal(lp.balance.ctrl.law.design.K, before)
    # command shaping follows run-time changes too
    (res,) = set_params([Parameter('max_speed', value=0.7), Parameter('cmd_vel_timeout',
                                                                       value=0.0)],
                        atomic=True)
    assert res.successful
    assert (lp.balance.ctrl.speed.max_value, lp.balance.ctrl.speed.timeout) == (0.7, 0.0)
    lp.director.scenario = Scenario([{'duration': 30.0}])
    truth, *_ = lp.run(2.5)
    assert np.abs(truth['phi'][truth['t'] > 2.0]).max() < 0.01    # still balancing
