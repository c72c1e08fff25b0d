"""Document 003 (TWSBT): poles (27), steering (28), the fit, decoupling and physics."""
from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
from oracle import reference

from mip_control.models.base import numerical_jacobian
from mip_control.models.registry import make_model, validate
from mip_control.models.twsbt import PRINTED, TwsbtModel, document_decoupling
from mip_control.models.twsbt_fit import fit_twsbt
from mip_control.parameters.files import config_path, read_params_file

ASSUMED = ('g', 'rider.m_P', 'rider.height', 'wheel.r', 'wheel.m_w', 'wheel.J_w', 'wheel.D')
FITTED = ('rider.J_theta_P', 'rider.J_delta_P', 'drive.J_m', 'drive.psi', 'drive.rho')


@pytest.fixture(scope='module')
def params():
    return validate(read_params_file(config_path('twsbt.yaml')), 'twsbt.yaml')


@pytest.fixture(scope='module')
def model(params):
    return TwsbtModel(params)


# --------------------------------------------------------------------------- (27), (28)

def test_balance_poles_match_27(model):
    balance, _, coupling = model.subsystems('upright')
    assert coupling == 0.0
    computed = list(balance.eigenvalues)
    for p in PRINTED['balance_poles']:            # 0, 2.3267, -2.3315, -0.0167
        c = min(computed, key=lambda z: abs(z - p))
        computed.remove(c)
        assert abs(c.imag) < 1e-9
        if p == 0:
            assert abs(c) < 1e-9
        else:
            assert c.real == pytest.approx(p, rel=0.01)
    assert PRINTED['balance_poles'] == [0.0, 2.3267, -2.3315, -0.0167]


def test_steering_transfer_function_matches_28(model):
    _, steering, _ = model.subsystems('upright')
    tf = ct.ss2tf(steering.A, steering.B, [[1.0, 0.0]], [[0.0]])
    num = np.trim_zeros(np.ravel(tf.num[0][0]), 'f')
    den = np.ravel(tf.den[0][0])
    # delta / u_delta = 7.2 / (s (s + 0.09861))
    assert num[-1] / den[0] == pytest.approx(7.2, rel=0.01)
    np.testing.assert_allclose(den / den[0], [1.0, 0.09861, 0.0], rtol=0.01, atol=1e-12)
    assert PRINTED['steering_tf'] == {'gain': 7.2, 'pole': -0.09861}


# --------------------------------------------------------------------------- fit

def test_fit_reproduces_yaml_fitted_values(params):
    fit = fit_twsbt({k: params[k] for k in ASSUMED})
    assert set(fit) == set(FITTED)
    for key in FITTED:
        assert fit[key] == pytest.approx(params[key], rel=1e-4), key
    # eq. (9): a 1.80 m cylinder of 80 kg, m h^2 / 3 = 86.4 kg m^2, within 3 %
    assert fit['rider.J_theta_P'] == pytest.approx(80 * 1.8 ** 2 / 3, rel=0.035)


def test_fit_with_assumed_yaw_inertia_keeps_it(params):
    assumed = {k: params[k] for k in ASSUMED}
    fit = fit_twsbt(assumed, J_delta_P=1.6)
    assert fit['rider.J_delta_P'] == 1.6
    p = dict(params, **fit)
    _, steering, _ = TwsbtModel(p).subsystems()
    assert steering.B[1, 0] == pytest.approx(7.2, rel=1e-9)       # gain still fitted
    assert -steering.A[1, 1] > 0.09861                            # the pole is a result


def test_fit_impossible_for_segway_wheel(params):
    assumed = {k: params[k] for k in ASSUMED}
    assumed['wheel.r'] = 0.24
    with pytest.raises(ValueError, match=r'rider\.J_delta_P = -?\d.* <= 0'):
        fit_twsbt(assumed)


# --------------------------------------------------------------------------- linearisation

@pytest.mark.parametrize('point', ['upright', 'hanging'])
def test_numerical_jacobian_equals_linearize(model, point):
    A, B = model.linearize(point)
    Aj, Bj = numerical_jacobian(model.derivative, model.operating_point(point), np.zeros(2))
    np.testing.assert_allclose(Aj, A, rtol=1e-6, atol=1e-6 * np.abs(A).max())
    np.testing.assert_allclose(Bj, B, rtol=1e-6, atol=1e-6 * np.abs(B).max())


def test_document_decoupling_equals_our_subsystems(model, params):
    A_N, B_N = document_decoupling(params)
    # (25) is decoupled: no balance <-> steering terms
    assert np.abs(A_N[:4, 4:]).max() < 1e-12 and np.abs(A_N[4:, :4]).max() < 1e-12
    assert np.abs(B_N[:4, 1]).max() < 1e-12 and np.abs(B_N[4:, 0]).max() < 1e-12
    balance, steering, _ = model.subsystems('upright')
    order = [0, 2, 1, 3]                        # [X, th, X', th'] -> [x, x', phi, phi']
    np.testing.assert_allclose(A_N[np.ix_(order, order)], balance.A, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(B_N[order, 0], balance.B[:, 0], rtol=1e-9, atol=1e-12)
    # delta = -delta_doc and u_delta = u_R - u_L = -tau_delta
    S = np.diag([-1.0, -1.0])
    np.testing.assert_allclose(S @ A_N[4:, 4:] @ S, steering.A, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(-(S @ B_N[4:, 1]), steering.B[:, 0], rtol=1e-9, atol=1e-12)
    assert balance.B[1, 0] == pytest.approx(0.37461, rel=1e-4)


def test_document_decoupling_hanging_matches_linearize(model, params):
    A_N, B_N = document_decoupling(params, cos_theta=-1.0)
    A, B = model.linearize('hanging')
    order = [0, 2, 1, 3]
    np.testing.assert_allclose(A_N[np.ix_(order, order)], A[:4, :4], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(B_N[order, 0], (B[:4, 0] + B[:4, 1]) / 2, rtol=1e-9,
                               atol=1e-12)


# --------------------------------------------------------------------------- physics

def test_energy_and_yaw_momentum_conserved_without_friction(params):
    """psi = 0, zero torque: 10 s from 0.5 rad about the hanging point, spinning at 0.5 rad/s."""
    p = dict(params)
    p['drive.psi'] = 0.0
    model = TwsbtModel(p)
    x0 = np.array([0.0, 0.0, math.pi - 0.5, 0.0, 0.0, 0.5])
    traj = reference(model.derivative, x0, 10.0, np.zeros(2))
    E = model.energy(traj)
    assert np.abs(E - E[0]).max() / abs(E[0]) < 1e-6
    # yaw angular momentum J_y(phi) delta' is conserved (no yaw torque, eq. 10 + motors)
    phi = traj[:, 2]
    r, D, rho, J_m = p['wheel.r'], p['wheel.D'], p['drive.rho'], p['drive.J_m']
    J_y = (np.sin(phi) ** 2 * p['rider.J_theta_P'] + np.cos(phi) ** 2 * p['rider.J_delta_P']
           + J_m / rho ** 2 * D ** 2 / (2 * r ** 2))
    h = J_y * traj[:, 5]
    assert np.abs(h - h[0]).max() / abs(h[0]) < 1e-8
    # the coupling was exercised: the rider swung through the hanging point, where J_y is
    # smallest, and the yaw rate rose several-fold there
    assert traj[:, 2].max() > math.pi + 0.3
    assert traj[:, 5].max() > 3 * 0.5


def test_friction_dissipates(model):
    x0 = np.array([0.0, 0.3, 0.0, 0.5, 0.0, 0.5])
    f = model.derivative(x0, np.zeros(2))
    h = 1e-6
    dE = (model.energy(x0 + h * f) - model.energy(x0 - h * f)) / (2 * h)
    c = model.params['drive.psi'] / model.params['drive.rho'] ** 2
    r, D = model.wheel_radius, model.track
    # -(psi/rho^2) [2 (x'/r - phi')^2 + D^2 delta'^2 / (2 r^2)]: the motors' relative speeds
    expected = -c * (2 * (0.3 / r - 0.5) ** 2 + D ** 2 * 0.5 ** 2 / (2 * r ** 2))
    assert dE == pytest.approx(expected, rel=1e-6)


def test_signs_forward_torque_and_turn(model):
    rest = np.zeros(6)
    fwd = model.derivative(rest, np.array([1.0, 1.0]))
    assert fwd[1] > 0                       # rolls forward
    assert fwd[3] < 0                       # the reaction pitches the rider back (eq. 16)
    np.testing.assert_allclose(fwd[[1, 3]], [2 * 0.37461, 2 * -0.20996], rtol=1e-4)
    right = model.derivative(rest, np.array([0.0, 1.0]))
    assert right[5] > 0                     # right harder: left turn, counter-clockwise
    assert right[5] == pytest.approx(7.2, rel=1e-4)       # u_delta = u_R - u_L = 1, (28)
    assert fwd[5] == 0.0


def test_signs_gravity(model):
    lean = model.derivative(np.array([0, 0, 0.05, 0, 0, 0.0]), np.zeros(2))
    assert lean[3] > 0
    assert lean[1] < 0                      # the base runs backwards under a falling rider


def test_make_model_builds_twsbt():
    m = make_model(read_params_file(config_path('twsbt.yaml')), 'twsbt.yaml')
    assert m.name == 'twsbt' and m.input_unit == 'N m'
    assert m.wheel_radius == 0.085 and m.track == 0.5
