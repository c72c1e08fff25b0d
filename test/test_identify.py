"""Motor identification, document 000 section 4.2 (mip_control.identify, mip_control.ros.prbs_node).

Synthetic experiments with known ``a``, ``b``: the tables' (4.14) motor (``a = -2.2991``,
``b = 3.0019``) sampled at 5 ms, and section 4.2's identified motor (``a = -368.93``,
``b = 180.45``) sampled at 1 ms -- its pole is far beyond the Nyquist frequency of the
document's 0.04 s (78.5 rad/s), see the module docstring. Encoder quantisation 4096
ticks/rev and white measurement noise, seeded.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.linalg import expm

from mip_control.bags import writer
from mip_control.cli.identify import identify_main
from mip_control.cli.main import build_parser
from mip_control.conventions import WHEEL_JOINTS, stamp_ns
from mip_control.identify.data import load_experiment
from mip_control.identify.fit import (
    arx_motor,
    discretize_motor,
    fit_motor,
    nrmse_fit,
    simulate_motor,
)
from mip_control.identify.prbs import LfsrBits, prbs
from mip_control.identify.report import identify_bag
from mip_control.models.motor import IDENTIFIED_4_2, motor_constants, motor_state_space
from mip_control.models.registry import validate
from mip_control.parameters.files import config_path, read_params_file
from mip_control.ros.identify_experiment import run_experiment

TICKS = 4096
STEP = 2 * math.pi / TICKS
A_TAB, B_TAB = -2.2991324, 3.0018703        # (4.14) from config/mip.yaml (checked below)
A_42, B_42 = IDENTIFIED_4_2['a'], IDENTIFIED_4_2['b']


def _experiment(a, b, Ts, duration, seed, *, bit_time=0.04, amplitude=6.0, noise=1e-3,
                theta0=0.3, omega0=0.0):
    n = int(round(duration / Ts))
    u = prbs(n, seed=seed, amplitude=amplitude, hold=max(1, int(round(bit_time / Ts))))
    theta, _ = simulate_motor(a, b, u, Ts, theta0, omega0)
    rng = np.random.default_rng(1000 + seed)
    y = np.floor(theta / STEP) * STEP + noise * rng.standard_normal(n)
    return np.arange(n) * Ts, u, y


# --------------------------------------------------------------------------- signal and model

def test_prbs_is_maximum_length_balanced_and_held():
    for m in range(2, 13):
        g = LfsrBits(m, seed=5)
        s0, n = g.state, 0
        while True:
            g.next()
            n += 1
            if g.state == s0 or n > 1 << m:
                break
        assert n == 2 ** m - 1, f'order {m}: period {n}'
    x = prbs(2047, seed=0, amplitude=6.0, order=11)
    assert set(np.unique(x)) == {-6.0, 6.0}
    assert x.sum() == pytest.approx(6.0)                 # 1024 ones, 1023 zeros
    held = prbs(30, seed=3, amplitude=2.0, hold=3)
    assert np.all(held.reshape(10, 3) == held[::3, None])
    assert np.array_equal(held[::3], prbs(10, seed=3, amplitude=2.0, order=5))
    assert not np.array_equal(prbs(100, seed=1), prbs(100, seed=2))
    assert np.array_equal(prbs(100, seed=7), prbs(100, seed=7))
    # the default order covers the experiment: 1500 bits need m = 11 (m = 10 repeats)
    y = prbs(1500, seed=0)
    assert np.array_equal(y, prbs(1500, seed=0, order=11))
    short = prbs(1500, seed=0, order=10)
    assert np.array_equal(short[1023:], short[:1500 - 1023])


def test_discretization_is_the_matrix_exponential():
    for a, b, Ts in ((A_TAB, B_TAB, 0.005), (A_42, B_42, 0.04), (1e-9, 2.0, 0.1),
                     (0.5, -1.0, 0.2)):
        Ad, Bd = discretize_motor(a, b, Ts)
        M = np.zeros((3, 3))
        M[:2, :2] = [[0, 1], [0, a]]
        M[1, 2] = b
        E = expm(M * Ts)
        np.testing.assert_allclose(Ad, E[:2, :2], rtol=1e-10, atol=1e-15)
        np.testing.assert_allclose(Bd, E[:2, 2], rtol=1e-9, atol=1e-18)


def test_simulate_motor_step_response_is_exact():
    a, b, Ts, V = A_TAB, B_TAB, 0.01, 5.0
    u = np.full(300, V)
    th, om = simulate_motor(a, b, u, Ts, theta0=0.2, omega0=-1.0)
    t = np.arange(300) * Ts
    w_ss = -b / a * V
    om_exact = w_ss + (-1.0 - w_ss) * np.exp(a * t)
    th_exact = 0.2 + w_ss * t + (-1.0 - w_ss) * np.expm1(a * t) / a
    np.testing.assert_allclose(om, om_exact, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(th, th_exact, rtol=1e-11, atol=1e-12)
    # a -> 0: a pure double integrator
    th0, _ = simulate_motor(0.0, 2.0, np.ones(11), 0.1)
    np.testing.assert_allclose(th0, 0.5 * 2.0 * (0.1 * np.arange(11)) ** 2, atol=1e-14)


def test_fit_percent_is_matlab_compare_nrmse():
    y = np.array([0.0, 1.0, 2.0, 3.0])
    assert nrmse_fit(y, y) == pytest.approx(100.0)
    assert nrmse_fit(y, np.full(4, y.mean())) == pytest.approx(0.0)
    assert nrmse_fit(y, y + 0.5) == pytest.approx(100 * (1 - 1.0 / math.sqrt(5.0)))


def test_tables_motor_is_4_14():
    p = validate(read_params_file(config_path('mip.yaml')), 'mip.yaml')
    A, Bm = motor_state_space(motor_constants(p))
    assert A[1, 1] == pytest.approx(A_TAB, rel=1e-6)
    assert Bm[1, 0] == pytest.approx(B_TAB, rel=1e-6)


@pytest.mark.parametrize('a, b, Ts', [(A_TAB, B_TAB, 0.005), (A_42, B_42, 0.04),
                                      (A_42, B_42, 0.001)])
def test_arx_start_is_exact_without_noise(a, b, Ts):
    n = 2000
    u = prbs(n, seed=1, amplitude=6.0, hold=max(1, int(round(0.04 / Ts))))
    th, _ = simulate_motor(a, b, u, Ts, 0.1, 0.5)
    a0, b0 = arx_motor(th, u, Ts)
    assert a0 == pytest.approx(a, rel=1e-5)
    assert b0 == pytest.approx(b, rel=1e-5)


# --------------------------------------------------------------------------- PEM fit

def _coverage_run(a, b, Ts, duration, seeds=20):
    inside_a = inside_b = 0
    worst = 0.0
    for seed in range(seeds):
        t, u, y = _experiment(a, b, Ts, duration, seed)
        fit = fit_motor(t, u, y)
        assert fit.success, fit.message
        worst = max(worst, abs(fit.a / a - 1), abs(fit.b / b - 1))
        inside_a += fit.ci_a[0] <= a <= fit.ci_a[1]
        inside_b += fit.ci_b[0] <= b <= fit.ci_b[1]
        assert fit.ci_a[0] < fit.a < fit.ci_a[1]
        assert fit.fit_percent > 99.0
    return worst, inside_a / seeds, inside_b / seeds, fit


def test_fit_recovers_tables_motor_with_credible_intervals():
    worst, cov_a, cov_b, fit = _coverage_run(A_TAB, B_TAB, 0.005, 20.0)
    assert worst < 0.02
    assert worst < 2e-3                 # in fact: 20 s at 200 Hz pins it to ~0.01 %
    assert cov_a >= 0.8 and cov_b >= 0.8
    # the ARX start is biased by the output noise; PEM is not
    assert abs(fit.arx[0] / A_TAB - 1) > 0.1
    assert abs(fit.residual_lag1) < 0.1
    assert fit.residual_rms == pytest.approx(math.hypot(1e-3, STEP / math.sqrt(12)), rel=0.1)
    assert fit.tau == pytest.approx(-1 / A_TAB, rel=0.01)
    assert fit.gain == pytest.approx(-B_TAB / A_TAB, rel=0.01)


@pytest.mark.slow
def test_fit_recovers_4_2_motor_sampled_at_1ms():
    worst, cov_a, cov_b, fit = _coverage_run(A_42, B_42, 0.001, 10.0)
    assert worst < 0.02
    assert cov_a >= 0.8 and cov_b >= 0.8
    assert fit.corr_ab < -0.9           # a fast motor: mostly the gain -b/a is seen


@pytest.mark.slow
def test_4_2_motor_at_the_documents_0_04s_is_poorly_determined():
    """At Ts = 0.04 s the pole -369 rad/s is beyond Nyquist (78.5 rad/s): a is seen only
    through the first-interval share of the step response, so its interval is far wider
    (relative) than the gain's, and far wider than when sampled at 1 ms."""
    t, u, y = _experiment(A_42, B_42, 0.04, 60.0, seed=0)
    slow = fit_motor(t, u, y)
    t, u, y = _experiment(A_42, B_42, 0.001, 60.0, seed=0)
    fast = fit_motor(t, u, y)
    assert slow.se_a / abs(slow.a) > 5 * fast.se_a / abs(fast.a)
    assert slow.se_gain / slow.gain < 0.2 * slow.se_a / abs(slow.a)
    assert slow.a == pytest.approx(A_42, rel=0.05)


def test_pooled_wheels_share_a_b_and_shrink_the_interval():
    t, uL, yL = _experiment(A_TAB, B_TAB, 0.005, 20.0, seed=3, theta0=0.1)
    _, uR, yR = _experiment(A_TAB, B_TAB, 0.005, 20.0, seed=4, theta0=-2.0, omega0=1.5)
    left = fit_motor(t, uL, yL)
    both = fit_motor(t, np.column_stack([uL, uR]), np.column_stack([yL, yR]))
    assert both.a == pytest.approx(A_TAB, rel=1e-3)
    assert both.b == pytest.approx(B_TAB, rel=1e-3)
    np.testing.assert_allclose(both.theta0, [0.1, -2.0], atol=2e-3)
    np.testing.assert_allclose(both.omega0, [0.0, 1.5], atol=0.05)
    assert both.se_a < 0.85 * left.se_a                  # ~ 1/sqrt(2) with twice the data
    assert both.theta_hat.shape == (t.size, 2)


def test_fit_tolerates_lost_samples_and_refuses_irregular_time():
    t, u, y = _experiment(A_TAB, B_TAB, 0.005, 10.0, seed=2)
    keep = np.ones(t.size, bool)
    keep[[100, 101, 555, 1500]] = False
    fit = fit_motor(t[keep], u[keep], y[keep])
    assert fit.n == keep.sum()
    assert fit.a == pytest.approx(A_TAB, rel=5e-3)
    assert np.isnan(fit.theta[100, 0]) and np.isfinite(fit.theta_hat[100, 0])
    t_bad = t.copy()
    t_bad[50:] += 0.002
    with pytest.raises(ValueError, match='uniform grid'):
        fit_motor(t_bad, u, y)


# --------------------------------------------------------------------------- bags and CLI

def _js(t_ns, position=(), effort=()):
    from sensor_msgs.msg import JointState
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
    m.name = list(WHEEL_JOINTS)
    m.position = [float(v) for v in position]
    m.effort = [float(v) for v in effort]
    return m


def _write_experiment_bag(path, *, a=A_TAB, b=B_TAB, duration=20.0, Ts=0.005, bit=0.04,
                          seed=0, t0=3.0, storage='mcap'):
    """plant_sim-like bag: joint_states at 200 Hz, a PRBS wheel_cmd every 0.04 s."""
    n = int(round(duration / Ts))
    hold = int(round(bit / Ts))
    uL = prbs(n, seed=seed, amplitude=6.0, hold=hold)
    uR = -uL
    rng = np.random.default_rng(seed)
    thL, _ = simulate_motor(a, b, uL, Ts, 0.0, 0.0)
    thR, _ = simulate_motor(a, b, uR, Ts, 1.0, 0.0)
    yL = np.floor(thL / STEP) * STEP + 5e-4 * rng.standard_normal(n)
    yR = np.floor(thR / STEP) * STEP + 5e-4 * rng.standard_normal(n)
    stamps = int(t0 * 1e9) + np.arange(n) * int(round(Ts * 1e9))
    qos = writer.make_qos('best_effort', depth=5)
    with writer.BagWriter(path, storage) as bag:
        bag.add_topic('/joint_states', 'sensor_msgs/msg/JointState', [qos])
        bag.add_topic('/wheel_cmd', 'sensor_msgs/msg/JointState', [{'depth': 10}])
        for k in range(n):
            if k % hold == 0:
                bag.write('/wheel_cmd', stamps[k] + 1000,
                          writer.serialize(_js(stamps[k], effort=(uL[k], uR[k]))))
            if k == 777:
                continue                      # one lost sample
            applied = (uL[k - 1], uR[k - 1]) if k else (0.0, 0.0)
            msg = writer.serialize(_js(stamps[k], position=(yL[k], yR[k]), effort=applied))
            bag.write('/joint_states', stamps[k] + 500, msg)
            if k == 0:
                bag.write('/joint_states', stamps[k] + 900, msg)    # a lockstep re-send
    return uL, uR


def test_load_experiment_aligns_the_held_command(tmp_path):
    uL, uR = _write_experiment_bag(tmp_path / 'bag')
    t, ul, ur, thl, thr = load_experiment(tmp_path / 'bag')
    assert t.size == uL.size - 1                       # duplicate dropped, one lost
    assert t[0] == pytest.approx(3.0) and np.all(np.diff(t) > 0)
    full = np.delete(np.arange(uL.size), 777)
    np.testing.assert_array_equal(ul, uL[full])
    np.testing.assert_array_equal(ur, uR[full])
    ta, al, ar, _, _ = load_experiment(tmp_path / 'bag', input='applied')
    np.testing.assert_array_equal(ta, t)
    # effort of sample k+1 is the input of [t_k, t_k+1): equal to the command except
    # around the lost sample (the shift skips it) and at the end
    same = np.ones(t.size, bool)
    same[[776, t.size - 1]] = False
    np.testing.assert_array_equal(al[same], ul[same])
    assert np.all(np.abs(thr - 1.0) < 200)


@pytest.mark.parametrize('storage', writer.STORAGES)
def test_bag_round_trip_fit(tmp_path, storage):
    _write_experiment_bag(tmp_path / 'bag', storage=storage)
    params = read_params_file(config_path('mip.yaml'))
    result = identify_bag(tmp_path / 'bag', params)
    assert set(result['fits']) == {'left', 'right', 'both'}
    for fit in result['fits'].values():
        assert fit.a == pytest.approx(A_TAB, rel=0.02)
        assert fit.b == pytest.approx(B_TAB, rel=0.02)
        assert fit.ci_a[0] < A_TAB < fit.ci_a[1] or abs(fit.a / A_TAB - 1) < 1e-3
    assert result['sample_time'] == pytest.approx(0.005)
    ref = result['reference']
    assert ref['tables_4_14']['a'] == pytest.approx(A_TAB, rel=1e-6)
    assert ref['tables_4_14']['fit_percent']['both'] > 99.0    # the data follow (4.14)
    assert ref['identified_4_2']['fit_percent']['both'] < 90.0   # and not section 4.2


def _args(argv):
    """``mip identify ARGV`` as the mip command parses it."""
    return build_parser().parse_args(['identify', *argv])


@pytest.mark.slow
def test_cli_handler_prints_fit_beside_4_14_and_4_2(tmp_path, capsys):
    _write_experiment_bag(tmp_path / 'bag')
    args = _args([str(tmp_path / 'bag')])
    assert identify_main(args) == 0
    out = capsys.readouterr().out
    fit = fit_motor(*_cols(tmp_path / 'bag'))
    assert f'{fit.a:.4f}' in out and f'{fit.b:.4f}' in out
    assert '-2.2991' in out and '3.0019' in out                 # (4.14) from the tables
    assert '-368.9291' in out and '180.4475' in out             # section 4.2
    assert 'pooled' in out and 'left wheel' in out and 'right wheel' in out


def _cols(path):
    t, ul, ur, thl, thr = load_experiment(path)
    return t, np.column_stack([ul, ur]), np.column_stack([thl, thr])


def test_cli_json_keys_plot_and_overrides(tmp_path, capsys):
    _write_experiment_bag(tmp_path / 'bag')
    png = tmp_path / 'fig' / 'identify.png'
    args = _args([str(tmp_path / 'bag'), '--json', '--wheel', 'left',
                                 '--plot', str(png), '--set', 'pendulum.J_W=0.2'])
    assert identify_main(args) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {'bag', 'samples', 'sample_time', 'duration', 'method', 'fits', 'reference',
            'plot'} <= set(doc)
    assert list(doc['fits']) == ['left']
    left = doc['fits']['left']
    assert {'a', 'b', 'se_a', 'se_b', 'ci95_a', 'ci95_b', 'fit_percent', 'fit_percent_speed',
            'residual_rms', 'tau', 'gain'} <= set(left)
    assert left['ci95_a'][0] < left['a'] < left['ci95_a'][1]
    assert left['a'] == pytest.approx(A_TAB, rel=0.02)
    # --set reaches (4.14): a heavier wheel, J_eq = J_W + eta_g K_g^2 J_m
    p = validate(read_params_file(config_path('mip.yaml')), 'x')
    J_eq = 0.2 + p['gear.eta_g'] * p['gear.K_g'] ** 2 * p['motor.J_m']
    tab = doc['reference']['tables_4_14']
    assert tab['a'] == pytest.approx(A_TAB * 0.279832 / J_eq, rel=1e-6)
    assert doc['reference']['identified_4_2']['a'] == A_42
    data = png.read_bytes()
    assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 20_000


def test_cli_errors(tmp_path, capsys):
    assert identify_main(_args([])) == 2
    assert 'give a BAG' in capsys.readouterr().err
    with writer.BagWriter(tmp_path / 'empty') as bag:
        bag.add_topic('/wheel_cmd', 'sensor_msgs/msg/JointState')
        bag.write('/wheel_cmd', 1, writer.serialize(_js(1, effort=(1.0, 1.0))))
    assert identify_main(_args([str(tmp_path / 'empty')])) == 2
    assert 'no joint_states' in capsys.readouterr().err


def test_mip_cli_registration(tmp_path, capsys):
    from mip_control.cli import main as cli
    assert 'identify' in cli.SUBCOMMANDS
    _write_experiment_bag(tmp_path / 'bag')
    assert cli.main(['identify', str(tmp_path / 'bag'), '--json']) == 0
    assert json.loads(capsys.readouterr().out)['fits']['both']['a'] == pytest.approx(
        A_TAB, rel=0.02)


# --------------------------------------------------------------------------- nodes

def _spin_until(executor, cond, bound_s=10.0):
    import time
    end = time.monotonic() + bound_s
    while not cond() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)
    return cond()


def test_prbs_node_lockstep_answers_each_sample(ros_context):
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from mip_control.ros.lifecycle import make_executor
    from mip_control.ros.prbs_node import PrbsNode
    from mip_control.ros.qos import COMMAND_QOS, SENSOR_QOS
    node = PrbsNode(context=ros_context, parameter_overrides=[
        Parameter('lockstep', value=True), Parameter('seed', value=4),
        Parameter('amplitude', value=2.5), Parameter('sample_time', value=0.04)])
    from rclpy.node import Node
    probe = Node('probe', context=ros_context)
    got = []
    probe.create_subscription(JointState, 'wheel_cmd', got.append, COMMAND_QOS)
    pub = probe.create_publisher(JointState, 'joint_states', SENSOR_QOS)
    ex = make_executor('single', ros_context)
    ex.add_node(node)
    ex.add_node(probe)
    try:
        assert _spin_until(ex, lambda: pub.get_subscription_count() > 0
                           and probe.count_publishers('wheel_cmd') > 0)
        t0 = 2_000_000_000
        for k in range(40):                           # 40 samples at 5 ms = 25 bits
            pub.publish(_js(t0 + 5_000_000 * k, position=(0.0, 0.0)))
            assert _spin_until(ex, lambda: len(got) == k + 1), k
        stamps = [stamp_ns(m.header.stamp) for m in got]
        assert stamps == [t0 + 5_000_000 * k for k in range(40)]
        levels = np.array([m.effort[0] for m in got])
        assert all(list(m.effort)[0] == list(m.effort)[1] for m in got)
        assert list(got[0].name) == ['left_wheel_joint', 'right_wheel_joint']
        expected = prbs(40, seed=4, amplitude=2.5, hold=8, order=11)
        np.testing.assert_array_equal(levels, expected)
    finally:
        ex.shutdown()
        node.destroy_node()
        probe.destroy_node()


def test_prbs_node_timer_on_sim_time(ros_context):
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from mip_control.ros.lifecycle import make_executor
    from mip_control.ros.prbs_node import PrbsNode
    from mip_control.ros.qos import COMMAND_QOS
    node = PrbsNode(context=ros_context, parameter_overrides=[
        Parameter('use_sim_time', value=True), Parameter('seed', value=1)])
    probe = Node('probe', context=ros_context)
    got = []
    probe.create_subscription(JointState, 'wheel_cmd', got.append, COMMAND_QOS)
    clock = probe.create_publisher(Clock, 'clock', 10)
    ex = make_executor('single', ros_context)
    ex.add_node(node)
    ex.add_node(probe)
    try:
        assert _spin_until(ex, lambda: clock.get_subscription_count() > 0
                           and probe.count_publishers('wheel_cmd') > 0)
        t_ns = 1_000_000_000
        for _ in range(200):                          # 1 s of sim time in 5 ms steps
            t_ns += 5_000_000
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
            clock.publish(msg)
            ex.spin_once(timeout_sec=0.01)
        _spin_until(ex, lambda: False, bound_s=0.2)
        assert 20 <= len(got) <= 26                  # one per 0.04 s of sim time
        stamps = np.array([stamp_ns(m.header.stamp) for m in got]) * 1e-9
        assert np.all((stamps > 0.9) & (stamps <= 2.0 + 1e-9))
        assert np.median(np.diff(stamps)) == pytest.approx(0.04, abs=0.006)
        levels = [m.effort[0] for m in got]
        np.testing.assert_array_equal(levels, prbs(len(levels), seed=1, amplitude=6.0,
                                                     order=11))
    finally:
        ex.shutdown()
        node.destroy_node()
        probe.destroy_node()


def _plant_has_held(ctx) -> bool:
    from rclpy.parameter import Parameter

    from mip_sim.plant_sim import PlantSimNode as PlantSim
    plant = PlantSim(context=ctx, cli_args=['--ros-args', '--params-file',
                                            str(config_path('mip.yaml'))],
                     parameter_overrides=[Parameter('held', value=True),
                                          Parameter('use_sim_time', value=False)])
    try:
        return plant.has_parameter('held')
    finally:
        plant.destroy_node()


@pytest.mark.slow
def test_experiment_with_held_plant_recovers_4_14(ros_context, tmp_path):
    assert _plant_has_held(ros_context)
    bag = run_experiment(config_path('mip.yaml'), duration=20.0, out=tmp_path,
                           context=ros_context, wall_timeout=120.0)
    params = read_params_file(config_path('mip.yaml'))
    result = identify_bag(bag, params)
    assert result['duration'] >= 19.9
    for name, fit in result['fits'].items():
        assert fit.a == pytest.approx(A_TAB, rel=0.02), name
        assert fit.b == pytest.approx(B_TAB, rel=0.02), name
        assert fit.fit_percent > 99.0
