"""The ROS side of the closed loop: what only the graph does (no behaviour tests here).

The four nodes in one executor, lockstep on sim time, on a private context and domain:
messages that must be dropped with a throttled warning, and run-time parameter changes
through the parameter services (validate, rebuild, refuse with the reason). Closed-loop
behaviour is tested on the ROS-free loop (``test_closed_loop.py``), which reproduces this
graph to 1e-9 (``test_closed_loop_pure.py``).
"""

import numpy as np
import pytest
from rclpy.parameter import Parameter

from mip_control.control.design import design_balance
from mip_control.scenario import Scenario

pytestmark = pytest.mark.slow


def window(a, t0, t1):
    sel = (a['t'] >= t0) & (a['t'] < t1)
    assert sel.sum() > 10
    return sel


def test_nan_cmd_vel_is_dropped_with_a_warning(loop):
    nan = float('nan')
    lp = loop('mip.yaml', [{'arm': True}, {'duration': 3.0, 'linear': nan, 'angular': nan}])
    truth, *_ = lp.run(1.0)
    assert lp.balance.warn.count > 10 and lp.steering.warn.count > 10   # ~20 per second
    assert np.abs(truth['phi']).max() < 0.01 and np.abs(truth['v']).max() < 0.01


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
    (res,) = set_params([Parameter('balance.gain_mode', value='lqr'),
                         Parameter('balance.Q', value=Q)], atomic=True)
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
    # an integer for a double is taken as the double (ros2 param set ... balance.R 2)
    (res,) = set_params([Parameter('balance.R', value=2)])
    assert res.successful and lp.balance.get_parameter('balance.R').value == 2.0
    np.testing.assert_allclose(lp.balance.ctrl.law.design.K,
                               design_balance(lp.balance.model, Q, 2.0, 0.005).K, rtol=1e-9)
    # out of range: refused with the reason, nothing changes
    (res,) = set_params([Parameter('tip_over_angle', value=-1.0)])
    assert not res.successful and 'tip_over_angle' in res.reason
    # read at start-up only: refused
    (res,) = set_params([Parameter('sensor_rate', value=100.0)])
    assert not res.successful and 'read-only' in res.reason
    lp.director.scenario = Scenario([{'duration': 30.0}])
    truth, *_ = lp.run(2.5)
    assert np.abs(truth['phi'][truth['t'] > 2.0]).max() < 0.01    # still balancing


def test_law_switch_is_refused_while_armed_and_the_mpc_fallbacks_are_on_diagnostics(loop):
    """balance.law through the parameter service: refused armed (with the reason), taken
    disarmed; the MPC's fallbacks (one OSQP iteration a period: every solve stops short)
    are counted on the balance controller's diagnostics, and it balances on the LQR command
    through a push meanwhile."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter_client import AsyncParameterClient
    from std_srvs.srv import SetBool

    from mip_control.ros.diagnostics import status_values

    lp = loop('mip.yaml', [{'arm': True}, {'duration': 1.5}, {'push': [120.0, 0.0, 0.0]},
                           {'duration': 30.0}])
    seen = []
    lp.director.create_subscription(DiagnosticArray, 'diagnostics', seen.append, 10)
    lp.run(0.5)
    ctrl = lp.balance.ctrl
    assert ctrl.safety.armed and ctrl.law.name == 'lqr'
    client = AsyncParameterClient(lp.director, 'balance_controller')
    assert client.wait_for_services(timeout_sec=10.0)

    def set_params(params):
        fut = client.set_parameters_atomically(params)
        lp.executor.spin_until_future_complete(fut, timeout_sec=10.0)
        return fut.result().result

    switch = [Parameter('balance.law', value='mpc'), Parameter('balance.mpc.max_iter', value=1)]
    res = set_params(switch)
    assert not res.successful and 'refused while armed' in res.reason
    assert ctrl.law.name == 'lqr' and lp.balance.get_parameter('balance.law').value == 'lqr'
    assert lp.balance._on_arm(SetBool.Request(data=False), SetBool.Response()).success
    res = set_params([Parameter('balance.law', value='mcp')])
    assert not res.successful and "did you mean 'mpc'" in res.reason
    res = set_params(switch)
    assert res.successful, res.reason
    assert ctrl.law.name == 'mpc' and ctrl.law.mpc.max_iter == 1
    assert lp.balance._on_arm(SetBool.Request(data=True), SetBool.Response()).success
    truth, *_ = lp.run(5.0)
    assert ctrl.safety.armed and np.abs(truth['phi'][truth['t'] > 4.5]).max() < 0.02
    assert ctrl.law.solves > 10 and ctrl.law.fallbacks == ctrl.law.solves
    seen.clear()
    lp.balance._publish_diagnostics()
    for _ in range(50):
        values = [v for v in (status_values(m, 'balance_controller') for m in seen) if v]
        if values:
            break
        lp.executor.spin_once(timeout_sec=0.1)
    assert values[-1]['law'] == 'mpc'
    assert int(values[-1]['mpc_fallbacks']) == ctrl.law.fallbacks
    assert int(values[-1]['mpc_solves']) == ctrl.law.solves


def test_mip_run_with_stamped_cmd_vel_drives(domain_id, monkeypatch):
    """``cmd_vel_stamped: true`` in one process: the scripted teleop publishes TwistStamped
    (one participant cannot hold a Twist and a TwistStamped endpoint on one topic), stamped
    with the sample's sim time, and the controllers obey it."""
    from mip_control.config import load_config
    from mip_control.ros.graph import RunOptions, run_graph
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    config = load_config('mip.yaml', ['cmd_vel_stamped=true'])
    steps = [{'arm': True}, {'duration': 1.0}, {'duration': 4.0, 'linear': 0.3}]
    result = run_graph(config, Scenario(steps), RunOptions(5.0, record_dir=None))
    truth = result.truth
    late = truth['t'] > 4.0
    assert late.sum() > 100
    assert truth['v'][late].mean() == pytest.approx(0.3, abs=0.02)
