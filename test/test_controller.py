"""Control design and control-law maths, against independent oracles (no rclpy)."""
import math

import control as ct
import numpy as np
import pytest

from mip_control.control.design import (
    DesignError,
    design_balance,
    design_steering,
    steady_state_speed,
    zoh,
)
from mip_control.control.laws import BalanceLaw, CommandFilter, SteeringLaw, mix
from mip_control.control.reference import Reference
from mip_control.control.safety import SafetyMonitor, SafetyState
from mip_control.models.registry import make_model
from mip_control.parameters.files import read_params_file

DT = 0.005
AT_REST = Reference(0.0, 0.0, 0.0, 0.0)


@pytest.fixture(params=['mip.yaml', 'twsbt.yaml'])
def model(request, repo_root):
    return make_model(read_params_file(repo_root / 'config' / request.param))


def test_zoh_matches_python_control(model):
    bal, _, _ = model.subsystems()
    Ad, Bd = zoh(bal.A, bal.B, DT)
    n = bal.A.shape[0]
    sysd = ct.sample_system(ct.ss(bal.A, bal.B, np.eye(n), np.zeros((n, 1))), DT, method='zoh')
    np.testing.assert_allclose(Ad, sysd.A, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(Bd, sysd.B, rtol=1e-10, atol=1e-14)


def test_balance_gain_is_python_controls_dlqr(model):
    """The design's K and closed-loop poles are control.dlqr's on the same ZOH model."""
    Q, R = np.diag([10.0, 20.0, 10.0, 1.0]), np.array([[0.5]])
    d = design_balance(model, np.diag(Q), R[0, 0], DT)
    bal, _, _ = model.subsystems()
    Ad, Bd = zoh(bal.A, bal.B, DT)
    K, _, E = ct.dlqr(Ad, Bd, Q, R)
    np.testing.assert_allclose(d.K, np.ravel(K), rtol=1e-8)
    np.testing.assert_allclose(np.sort_complex(d.closed_loop_poles), np.sort_complex(E),
                               rtol=1e-9)
    assert d.spectral_radius == pytest.approx(np.max(np.abs(E)), rel=1e-9) and \
        d.spectral_radius < 1.0


def test_scalar_lqr_closed_form():
    """Scalar discrete LQR: P solves b^2 P^2 + (r (1 - a^2) - q b^2) P - q r = 0."""
    from mip_control.control.design import _dlqr
    a, b, q, r = 1.02, 0.3, 2.0, 0.5
    c = r * (1 - a * a) - q * b * b
    P = (-c + math.sqrt(c * c + 4 * b * b * q * r)) / (2 * b * b)
    K_expected = a * b * P / (r + b * b * P)
    K, _, rho = _dlqr(np.array([[a]]), np.array([[b]]), [q], r, 'scalar')
    assert K[0, 0] == pytest.approx(K_expected, rel=1e-9)
    assert rho == pytest.approx(abs(a - b * K_expected), rel=1e-9)


def test_undetectable_integrator_is_refused(repo_root):
    """Zero weight on the yaw integral of the undamped yaw (4.40): no stabilising DARE."""
    m = make_model(read_params_file(repo_root / 'config' / 'mip.yaml'))
    with pytest.raises(DesignError, match='steering design'):
        design_steering(m, [1.0, 0.0], 0.1, DT)
    assert design_steering(m, [1.0, 1.0], 0.1, DT).feedforward == 0.0


def test_steady_state_speed_holds_constant_velocity(model):
    bal, _, _ = model.subsystems()
    phi_v, u_v = steady_state_speed(bal)
    x = np.array([0.0, 1.0, phi_v, 0.0])
    xdot = bal.A @ x + bal.B[:, 0] * u_v
    np.testing.assert_allclose(xdot, [1.0, 0.0, 0.0, 0.0], atol=1e-9)


def test_mip_speed_needs_back_emf_voltage(repo_root):
    """Document 000: a constant speed costs the back-emf voltage, 2 K_g K_e / r per m/s."""
    m = make_model(read_params_file(repo_root / 'config' / 'mip.yaml'))
    bal, _, _ = m.subsystems()
    _, u_v = steady_state_speed(bal)
    p = m.params
    # x'' = 0 and phi'' = 0 with phi = 0 need C_sum = 0: kt u = 2 kb v / r
    expected = 2 * m.motor.damping / (m.motor.torque_per_volt * p['pendulum.r'])
    assert u_v == pytest.approx(expected, rel=1e-9)
    assert u_v == pytest.approx(16.471, abs=1e-3)


def test_bad_weights_are_refused(model):
    with pytest.raises(DesignError, match='positive'):
        design_balance(model, [1.0, 1.0, -5.0, 1.0], 1.0, DT)
    with pytest.raises(DesignError, match='positive'):
        design_steering(model, [1.0, 1.0], 0.0, DT)


def test_closed_loop_linear_balance_converges(model):
    d = design_balance(model, [10.0, 20.0, 10.0, 1.0], 1.0 if model.name == 'mip' else 0.01,
                       DT)
    law = BalanceLaw(d)
    bal, _, _ = model.subsystems()
    Ad, Bd = zoh(bal.A, bal.B, DT)
    x = np.array([0.0, 0.0, 0.05, 0.0])
    for _ in range(int(20 / DT)):
        u = law.command(x[1], x[2], x[3], AT_REST, DT)
        x = Ad @ x + Bd[:, 0] * u
    # the slowest closed-loop mode (spectral radius ~0.999 per step) sets the 20 s horizon
    assert abs(x[2]) < 1e-4 and abs(x[1]) < 5e-4 and abs(law.position_error) < 2e-3


def test_steering_integral_removes_constant_disturbance(model):
    d = design_steering(model, [1.0, 1.0], 0.1 if model.name == 'mip' else 0.01, DT)
    law = SteeringLaw(d, integral_limit=10.0)
    _, st, _ = model.subsystems()
    A = np.array([[st.A[1, 1]]])
    B = st.B[1:, :]
    Ad, Bd = zoh(A, B, DT)
    w = 0.0
    disturbance = 0.3 * model.input_limit      # a constant yaw torque/voltage bias
    for _ in range(int(20 / DT)):
        u = law.command(w, 1.0, DT)
        w = float(Ad[0, 0] * w + Bd[0, 0] * (u + disturbance))
    assert w == pytest.approx(1.0, abs=1e-3)


def test_mix_balance_priority():
    m = mix(10.0, 4.0, 12.0)                      # no saturation
    assert (m.left, m.right) == (3.0, 7.0)
    m = mix(20.0, 8.0, 12.0)                      # steering shrinks first
    assert (m.left, m.right) == (8.0, 12.0) and m.steering_limited and not m.balance_saturated
    m = mix(30.0, 8.0, 12.0)                      # balance saturates, no room for steering
    assert (m.left, m.right) == (12.0, 12.0) and m.balance_saturated
    m = mix(-4.0, -30.0, 12.0)
    assert (m.left, m.right) == (8.0, -12.0)


def test_command_filter_limits_ramp_timeout_and_nan():
    f = CommandFilter(max_value=1.0, max_rate=2.0, timeout=0.5)
    assert f.set_target(5.0, 0.0) and f.target == 1.0
    vals = [f.step(0.01 * k, 0.01) for k in range(1, 51)]
    assert vals[24] == pytest.approx(0.5) and vals[49] == pytest.approx(1.0)
    assert not f.set_target(math.nan, 0.4) and not f.set_target(math.inf, 0.4)
    assert f.target == 1.0
    # 0.5 s after the last good command the reference ramps down at max_rate
    v = [f.step(0.5 + 0.01 * k, 0.01) for k in range(1, 80)]
    assert f.timed_out
    assert v[0] == pytest.approx(0.98) and v[-1] == 0.0


def test_command_filter_timeout_disabled_holds_single_message():
    f = CommandFilter(max_value=1.0, max_rate=10.0, timeout=0.0)
    f.set_target(0.3, 0.0)
    assert [f.step(t, 0.1) for t in (1.0, 60.0)][-1] == pytest.approx(0.3)


def test_safety_monitor():
    s = SafetyMonitor(auto_arm=False)
    assert s.state is SafetyState.DISARMED and s.limit_scale(0.0) == 0.0
    ok, msg = s.request_arm(True, 0.6, 0.0)
    assert not ok and 'arm_max_angle' in msg
    assert s.request_arm(True, 0.2, 1.0)[0]
    assert s.limit_scale(1.35) == pytest.approx(0.5)          # soft start 0.7 s
    assert s.limit_scale(2.0) == 1.0
    assert s.limit_scale(1.35, phi=0.2) == 1.0                # falling: no soft start
    assert s.limit_scale(1.35, phi=0.08) == 1.0               # beyond arm_hold_angle 0.05
    s.configure({'soft_start_angle': 0.1})                    # its own band
    assert s.limit_scale(1.35, phi=0.08) == pytest.approx(0.5)
    assert s.limit_scale(1.35, phi=-0.11) == 1.0
    s.report_saturation(True, 2.0)
    s.report_saturation(True, 2.39)
    assert s.state is SafetyState.ARMED
    s.report_saturation(True, 2.41)
    assert s.state is SafetyState.DISARMED and 'saturated' in s.reason
    s.request_arm(True, 0.0, 3.0)
    assert s.update(0.86, 3.1, False) is SafetyState.TIPPED
    s.request_arm(True, 0.0, 4.0)
    assert s.update(0.0, 4.1, True) is SafetyState.DISARMED and 'stale' in s.reason


def test_safety_auto_arm_after_hold():
    s = SafetyMonitor(auto_arm=True, arm_hold_angle=0.05, arm_hold_time=1.0)
    s.update(0.01, 0.0, False)
    assert s.update(0.01, 0.99, False) is SafetyState.DISARMED
    assert s.update(0.01, 1.0, False) is SafetyState.ARMED
    s2 = SafetyMonitor(auto_arm=True)
    s2.update(0.01, 0.0, False)
    s2.update(0.2, 0.5, False)             # left the band: the hold restarts
    s2.update(0.01, 0.6, False)
    assert s2.update(0.01, 1.5, False) is SafetyState.DISARMED


def test_auto_arm_never_rearms_while_the_disarm_cause_persists():
    """A staleness disarm: while the estimate stays stale (or arrives but is not fresh on
    the node clock, e.g. a clock an hour ahead) the upright hold does not start; after the
    first fresh, converged, upright sample it takes the whole arm_hold_time again; an
    unconverged estimate (a re-initialised filter) holds it off too."""
    s = SafetyMonitor(auto_arm=True, arm_hold_angle=0.05, arm_hold_time=1.0,
                      arm_max_pitch_std=0.02)
    s.update(0.0, 0.0, False, pitch_std=0.001)
    assert s.update(0.0, 1.0, False, pitch_std=0.001) is SafetyState.ARMED
    assert s.update(0.0, 1.1, True, pitch_std=0.001) is SafetyState.DISARMED
    assert s.reason == 'state estimate stale'
    for k in range(1, 40):                          # 3.9 s of the cause persisting
        now = 1.1 + 0.1 * k
        stale = k < 20                              # stale, then arriving but not fresh
        assert s.update(0.0, now, stale, pitch_std=0.001, fresh=False) \
            is SafetyState.DISARMED
    t_fresh = 5.1
    assert s.update(0.0, t_fresh, False, pitch_std=0.05) is SafetyState.DISARMED
    assert s.update(0.0, t_fresh + 1.5, False, pitch_std=0.05) is SafetyState.DISARMED
    t_conv = t_fresh + 1.6                          # converged from here
    assert s.update(0.0, t_conv, False, pitch_std=0.01) is SafetyState.DISARMED
    assert s.update(0.0, t_conv + 0.99, False, pitch_std=0.01) is SafetyState.DISARMED
    assert s.update(0.0, t_conv + 1.0, False, pitch_std=0.01) is SafetyState.ARMED
    assert [e[1:] for e in s.events][-1] == (SafetyState.ARMED, 'armed: held upright for 1 s')


# --------------------------------------------------- reference and feed-forward maths

def test_bryson_weights_are_inverse_squares(model):
    from mip_control.control.design import bryson
    Q, R = bryson([0.5, 0.25, 0.1, 2.0], 2 * model.input_limit)
    np.testing.assert_allclose(Q, [4.0, 16.0, 100.0, 0.25])
    assert R == pytest.approx(1 / (2 * model.input_limit) ** 2)
    with pytest.raises(DesignError, match='positive'):
        bryson([0.5, 0.0, 0.1, 2.0], 1.0)


def test_flat_output_is_a_change_of_coordinates(model):
    """x = M Y, u = f Y + g y'''' solve x' = A x + B u for every motion: A M + B f = M S
    (S shifts Y one derivative up) and B g = M e_4."""
    from mip_control.control.design import flat_output
    bal, _, _ = model.subsystems()
    F = flat_output(bal.A, bal.B)
    S = np.eye(4, k=1)
    b = bal.B[:, 0]
    np.testing.assert_allclose(bal.A @ F.M + np.outer(b, F.f), F.M @ S, atol=1e-9)
    np.testing.assert_allclose(b * F.g, F.M[:, 3], atol=1e-12)
    assert F.M[0, 0] == 1.0


def test_lean_and_rollback_from_the_two_rows(model):
    """Closed form for these models, where the speed terms act through the input (A[:, 1]
    and A[:, 3] are multiples of B): phi = kappa a with kappa = B4 / (B4 A23 - B2 A43),
    and the wheel speed runs c = -kappa B2 / B4 times the jerk behind the motion."""
    bal, _, _ = model.subsystems()
    A, B = bal.A, bal.B[:, 0]
    d = design_balance(model, [1, 1, 1, 1], 1.0, DT)
    kappa = B[3] / (B[3] * A[1, 2] - B[1] * A[3, 2])
    assert d.lean_per_accel == pytest.approx(kappa, rel=1e-9)
    assert d.rollback == pytest.approx(-kappa * B[1] / B[3], rel=1e-9)
    assert d.rollback > 0                    # the non-minimum-phase zero 1/sqrt(c)
    zeros = np.roots([B[1], 0.0, B[3] * A[1, 2] - B[1] * A[3, 2]])    # of x / u_theta
    np.testing.assert_allclose(np.sort(np.abs(zeros)), [1 / math.sqrt(d.rollback)] * 2,
                               rtol=1e-9)


def test_lean_acceleration_is_the_nonlinear_steady_state(model):
    from mip_control.control.design import lean_acceleration
    d = design_balance(model, [1, 1, 1, 1], 1.0, DT)
    small = lean_acceleration(model, 1e-4)
    assert small == pytest.approx(1e-4 / d.lean_per_accel, rel=1e-6)   # linear limit
    phi = 0.15
    a = lean_acceleration(model, phi)
    state = np.zeros(6)
    state[2] = phi
    f0, f1 = model.derivative(state, np.zeros(2)), model.derivative(state, np.ones(2))
    u = -f0[3] / (f1[3] - f0[3])
    xdd, phidd = (model.derivative(state, np.full(2, u)))[[1, 3]]
    assert phidd == pytest.approx(0.0, abs=1e-9) and xdd == pytest.approx(a, rel=1e-12)
    assert abs(a - phi / d.lean_per_accel) < 0.01 * abs(a)


def test_steering_feedforward_tracks_a_ramp_exactly(repo_root):
    """On the linear yaw model the rate and acceleration feed-forward follow the ramp of
    the reference with the integral at rest: the error is the one-sample lag only."""
    from mip_control.analysis.steps import linear_yaw_step
    from mip_control.config import load_config
    from mip_control.control.steering import steering_config
    for config in ('mip.yaml', 'twsbt.yaml'):
        cfg = load_config(config)
        st = steering_config(cfg.model('steering_controller'),
                             cfg.node_params('steering_controller'))
        t, w, _ = linear_yaw_step(st)
        rate = st.params['max_yaw_accel']
        ramp = np.minimum(rate * t, 1.0)                # the reference, one sample later
        assert np.abs(w - ramp).max() <= rate * DT * 1.2
