"""Document 000 (MIP): the model reproduces the printed matrices, its signs and its physics."""
from __future__ import annotations

import math

import numpy as np
import pytest
from oracle import energy_rates, reference, rk4

from mip_control.models.base import numerical_jacobian
from mip_control.models.mip import PRINTED, REP103_FROM_DOC, MipModel, document_linearization
from mip_control.models.motor import IDENTIFIED_4_2, motor_constants, motor_state_space
from mip_control.models.registry import make_model, validate
from mip_control.parameters.files import config_path, read_params_file

T = REP103_FROM_DOC


@pytest.fixture(scope='module')
def tables():
    """config/mip.yaml: Tables 4.1-4.3 verbatim, validated, with the document's equations
    as printed (``reaction_torque: document``; the config's default is 'physical')."""
    p = validate(read_params_file(config_path('mip.yaml')), 'mip.yaml')
    assert p['reaction_torque'] == 'physical'
    return dict(p, reaction_torque='document')


@pytest.fixture(scope='module')
def print_params(tables):
    """The effective inertias that explain the printed (4.46)/(4.52) (DESIGN.md)."""
    p = dict(tables)
    p['pendulum.J_P'] = 0.61
    p['motor.J_m'] = 7.195e-6
    return p


def sig3(z: complex) -> tuple[float, float]:
    return float(f'{z.real:.3g}'), float(f'{z.imag:.3g}')


# --------------------------------------------------------------------------- printed matrices

@pytest.mark.parametrize('point', ['upright', 'hanging'])
def test_effective_inertias_reproduce_every_printed_entry(print_params, point):
    A, B = document_linearization(print_params, point)
    printed = PRINTED[point]
    # every entry of (4.46)/(4.52), rounded to the printed two decimals, is the print
    np.testing.assert_allclose(np.round(A, 2), printed['A'], rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.round(B, 2), printed['B'], rtol=0, atol=1e-9)
    assert abs(A[3, 2]) == pytest.approx(20.63, abs=0.005)


@pytest.mark.parametrize('point', ['upright', 'hanging'])
def test_effective_inertias_reproduce_printed_eigenvalues(print_params, point):
    A, _ = document_linearization(print_params, point)
    computed = list(np.linalg.eigvals(A[:4, :4]))       # the "balancing model"
    for p in PRINTED[point]['eigenvalues']:
        p = complex(p)
        c = min(computed, key=lambda z: abs(z - p))
        computed.remove(c)
        if p == 0:
            assert abs(c) < 1e-9
        else:
            assert sig3(c) == sig3(p), (point, p, c)


def test_tables_verbatim_upright_block(tables):
    """DESIGN.md: the tables give a very different (4.46); only B6 = 30.19 matches."""
    A, B = document_linearization(tables, 'upright')
    got = [A[1, 1], A[1, 2], A[3, 1], A[3, 2], B[1, 0], B[3, 0], B[5, 0]]
    want = [-1.558, 0.490, 19.87, 25.83, 0.095, -1.207, 30.19]
    np.testing.assert_allclose(got, want, rtol=5e-3)
    assert motor_constants(tables).J_eq == pytest.approx(0.2798, rel=1e-3)
    # and the print is NOT what the tables give
    assert abs(A[1, 1] - PRINTED['upright']['A'][1][1]) > 8.0


def test_tables_hanging_matches_upright_symmetry(tables):
    """(4.51) vs (4.45): the coupling A23 is the same, A43 flips sign."""
    Au, _ = document_linearization(tables, 'upright')
    Ah, _ = document_linearization(tables, 'hanging')
    assert Ah[1, 2] == pytest.approx(Au[1, 2], rel=1e-12)
    assert Ah[3, 2] == pytest.approx(-Au[3, 2], rel=1e-12)
    assert Au[3, 2] == pytest.approx(25.834, rel=1e-4)


# --------------------------------------------------------------------------- linearisation

@pytest.mark.parametrize('which', ['tables', 'print_params'])
@pytest.mark.parametrize('point', ['upright', 'hanging'])
def test_numerical_jacobian_equals_linearize_and_document(request, which, point):
    p = request.getfixturevalue(which)
    model = MipModel(p)
    A, B = model.linearize(point)
    Aj, Bj = numerical_jacobian(model.derivative, model.operating_point(point), np.zeros(2))
    np.testing.assert_allclose(Aj, A, rtol=1e-6, atol=1e-6 * np.abs(A).max())
    np.testing.assert_allclose(Bj, B, rtol=1e-6, atol=1e-6 * np.abs(B).max())
    Ad, Bd = document_linearization(p, point)
    np.testing.assert_allclose(A, T @ Ad @ T, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(B, T @ Bd, rtol=1e-9, atol=1e-12)


def test_operating_points_are_equilibria(tables):
    model = MipModel(tables)
    for point in ('upright', 'hanging'):
        d = model.derivative(model.operating_point(point), np.zeros(2))
        assert np.abs(d).max() < 1e-12


def test_derivative_is_vectorised(tables):
    model = MipModel(tables)
    rng = np.random.default_rng(1)
    X = rng.normal(size=(5, 3, 6))
    U = rng.normal(size=(5, 3, 2))
    D = model.derivative(X, U)
    assert D.shape == (5, 3, 6)
    np.testing.assert_allclose(D[2, 1], model.derivative(X[2, 1], U[2, 1]), rtol=1e-14)


# --------------------------------------------------------------------------- physics

def test_energy_conserved_without_back_emf(tables):
    """Zero input, no back-emf: 10 s from 0.5 rad about the hanging point (DOP853)."""
    model = MipModel(tables, back_emf=False)
    x0 = np.array([0.0, 0.0, math.pi - 0.5, 0.0, 0.0, 0.3])
    traj = reference(model.derivative, x0, 10.0, np.zeros(2))
    E = model.energy(traj)
    drift = np.abs(E - E[0]).max() / abs(E[0])
    assert drift < 1e-6
    # it really swung through the hanging point and back
    assert traj[:, 2].min() < math.pi - 0.4 and traj[:, 2].max() > math.pi + 0.4
    # yaw is decoupled and undamped: the yaw rate stays 0.3 rad/s
    assert np.abs(traj[:, 5] - 0.3).max() < 1e-12


def test_back_emf_dissipates_overall(tables):
    model = MipModel(tables)
    x0 = np.array([0.0, 0.0, math.pi - 0.5, 0.0, 0.0, 0.0])
    traj = rk4(model.derivative, x0, 1e-3, 5000, np.zeros(2))
    E = model.energy(traj)
    assert E.max() <= E[0] + 1e-12
    assert E[-1] - E[0] < -1.0                 # J: 1.59 J of the 12.6 J swing gone in 5 s


def test_power_of_the_document_generalised_forces(tables):
    """dE/dt = Q . q' with the document's forces: Q_x = C/r, Q_phi = +C (its reaction sign),
    C = C_WL + C_WR = -2 kb x'/r at zero voltage (4.33). Not negative definite: the
    document's model is not passive (energy rises briefly when x' (x'/r + phi') < 0)."""
    model = MipModel(tables)
    kb, r = 0.643371, 0.093                       # eta_g eta_m K_m K_g^2 K_e / R_a; Table 4.1
    for x, dE in energy_rates(model, [1, 1, 1.5, 2, 1, 1], seed=3):
        C = -2 * kb * x[1] / r
        assert dE == pytest.approx(C * (x[1] / r + x[3]), rel=1e-6, abs=1e-8)


def test_physical_reaction_is_passive_and_pitches_back(tables):
    """reaction_torque: physical: Q_phi = -C, back-emf on x'/r - phi' (document 003 eq. 6)."""
    model = MipModel(dict(tables, reaction_torque='physical'))
    kb, r = 0.643371, 0.093
    for x, dE in energy_rates(model, [1, 1, 1.5, 2, 1, 1], seed=4):
        assert dE == pytest.approx(-2 * kb * (x[1] / r - x[3]) ** 2, rel=1e-6, abs=1e-8)
    fwd = model.derivative(np.zeros(6), np.array([1.0, 1.0]))
    assert fwd[1] > 0 and fwd[3] < 0
    np.testing.assert_allclose(fwd[[1, 3]], [2 * 0.15215, 2 * -1.82544], rtol=1e-4)
    for point in ('upright', 'hanging'):
        A, B = model.linearize(point)
        Aj, Bj = numerical_jacobian(model.derivative, model.operating_point(point),
                                    np.zeros(2))
        np.testing.assert_allclose(Aj, A, rtol=1e-6, atol=1e-6 * np.abs(A).max())
        np.testing.assert_allclose(Bj, B, rtol=1e-6, atol=1e-6 * np.abs(B).max())


def test_signs_forward_voltage_and_turn(tables):
    model = MipModel(tables)
    rest = np.zeros(6)
    fwd = model.derivative(rest, np.array([1.0, 1.0]))
    assert fwd[1] > 0                           # x'' > 0: rolls forward
    # the document's reaction-torque sign (mip_model docstring): the body pitches forward
    assert fwd[3] == pytest.approx(2 * 1.2066, rel=1e-3)
    assert fwd[5] == 0.0
    right = model.derivative(rest, np.array([0.0, 1.0]))
    assert right[5] > 0                          # right wheel harder: left turn, CCW
    assert right[5] == pytest.approx(30.189, rel=1e-4)
    left = model.derivative(rest, np.array([1.0, 0.0]))
    assert left[5] == pytest.approx(-right[5], rel=1e-12)


def test_signs_gravity(tables):
    model = MipModel(tables)
    lean = model.derivative(np.array([0, 0, 0.1, 0, 0, 0.0]), np.zeros(2))
    assert lean[3] > 0                           # leaning forward falls forward
    hang = model.derivative(np.array([0, 0, math.pi - 0.1, 0, 0, 0.0]), np.zeros(2))
    assert hang[3] > 0                           # hanging: restoring towards pi


@pytest.mark.parametrize('which, imag', [('tables', 4.978), ('print_params', 3.9014)])
def test_hanging_linear_oscillation_period(request, which, imag):
    """Zero input, small pitch offset about the hanging point (section 4.5)."""
    model = MipModel(request.getfixturevalue(which))
    A, B = model.linearize('hanging')
    ev = np.linalg.eigvals(A)
    w = np.abs(ev.imag).max()
    assert w == pytest.approx(imag, rel=1e-3)
    dt = 1e-3
    traj = rk4(lambda x, u: A @ x + B @ u, np.array([0, 0, 0.01, 0, 0, 0.0]), dt, 12_000,
               np.zeros(2))
    phi = traj[:, 2]
    k = np.nonzero(np.sign(phi[1:]) != np.sign(phi[:-1]))[0]
    t = (k + phi[k] / (phi[k] - phi[k + 1])) * dt          # interpolated crossings
    t = t[t > 1.0]                                           # past the real-mode transient
    assert len(t) >= 8
    period = 2 * (t[-1] - t[0]) / (len(t) - 1)
    assert period == pytest.approx(2 * math.pi / w, rel=0.01)


# --------------------------------------------------------------------------- motor (4.14)

def test_motor_model_4_14_from_tables(tables):
    c = motor_constants(tables)
    # eta_g eta_m K_m K_g / R_a = 0.8 * 0.85 * 0.0333 * 23 / 0.62
    assert c.torque_per_volt == pytest.approx(0.840019, rel=1e-5)
    assert c.damping == pytest.approx(0.643371, rel=1e-5)    # ... * K_g * K_e
    assert c.J_eq == pytest.approx(0.279832, rel=1e-5)       # 0.0111 + 0.8 * 23^2 * 6.35e-4
    A, B = motor_state_space(c)
    np.testing.assert_allclose(A, [[0, 1], [0, -2.29913]], rtol=1e-5)
    np.testing.assert_allclose(B, [[0], [3.00187]], rtol=1e-5)
    assert -B[1, 0] / A[1, 1] == pytest.approx(1.30565, rel=1e-5)   # rad/s per volt


def test_motor_model_4_14_damping_and_print_inertia(tables, print_params):
    p = dict(tables)
    p['motor.B_eq'] = 0.01
    A, _ = motor_state_space(motor_constants(p))
    assert A[1, 1] == pytest.approx(-(0.01 + 0.643371) / 0.279832, rel=1e-5)
    c = motor_constants(print_params)
    assert c.J_eq == pytest.approx(0.01414, rel=1e-3)
    A, B = motor_state_space(c)
    assert A[1, 1] == pytest.approx(-45.49, rel=1e-3)
    # neither matches the identified model of section 4.2
    assert IDENTIFIED_4_2['a'] == -368.9291 and IDENTIFIED_4_2['b'] == 180.4475
    assert -IDENTIFIED_4_2['b'] / IDENTIFIED_4_2['a'] == pytest.approx(0.48911, rel=1e-4)


def test_make_model_builds_mip(tables):
    model = make_model(read_params_file(config_path('mip.yaml')), 'mip.yaml')
    assert model.name == 'mip' and model.input_unit == 'V'
    assert model.wheel_radius == 0.093 and model.track == 0.35
    assert model.input_limit == 12.0
