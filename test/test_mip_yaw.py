"""Document 000's yaw with the wheels' and rotors' inertia (``yaw_equation: physical``).

Oracles: the Newtonian differential mode of (4.29)-(4.33) solved as a linear system; the
closed form of the first-order yaw-rate equation; the energy balance (every watt the
motors take is ``kb`` times their speed squared); a finite-difference Jacobian; the
document's equation (4.40) bit for bit under ``yaw_equation: document``.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from oracle import energy_rates, reference, rk4

from mip_control.config import load_config
from mip_control.control.design import design_steering
from mip_control.control.ops import FLOAT
from mip_control.models.base import numerical_jacobian
from mip_control.models.mip import MipModel
from mip_control.models.registry import validate
from mip_control.parameters.files import config_path, read_params_file
from mip_sim.backlash import Backlash
from mip_sim.drive import wheel_torque_per_input
from mip_sim.integrator import MassMatrix, Plant

# Tables 4.1-4.3 (config/mip.yaml), written out so the oracle does not read the model
R, D, M_W, J_W, J_PD = 0.093, 0.35, 1.282, 0.0111, 0.563
K_M, K_E, R_A, ETA_M, J_M, ETA_G, K_G = 0.0333, 0.0333, 0.62, 0.85, 0.000635, 0.80, 23.0
KT = ETA_G * ETA_M * K_M * K_G / R_A            # N m/V at the wheel, (4.12)
KB = KT * K_G * K_E                             # N m s/rad, (4.12)
J_EQ = J_W + ETA_G * K_G ** 2 * J_M             # (4.13)
J_Y = J_PD + M_W * D ** 2 / 2 + J_EQ * D ** 2 / (2 * R ** 2)


@pytest.fixture(scope='module')
def params():
    p = validate(read_params_file(config_path('mip.yaml')), 'mip.yaml')
    assert p['yaw_equation'] == 'document'           # the default: (4.40) as printed
    return p


@pytest.fixture(scope='module')
def physical(params):
    return dict(params, yaw_equation='physical')


def _newtonian_yaw(v_l, v_r, delta_dot):
    """``delta''`` of the differential mode by the route of (4.29)-(4.33), unknowns
    ``[theta_R'' - theta_L'', F_R - F_L, delta'']``: the wheels ``J_eq theta'' = C - F r``
    subtracted, the yaw ``(J_Pdelta + 2 M_W (D/2)^2) delta'' = (D/2) (F_R - F_L)``, rolling
    ``theta_R - theta_L = D delta / r``; ``C = kt V - kb w`` (w relative to the body; the
    pitch rate cancels in the difference)."""
    dC = KT * (v_r - v_l) - KB * D * delta_dot / R
    A = np.array([[J_EQ, R, 0.0],
                  [0.0, -D / 2, J_PD + 2 * M_W * (D / 2) ** 2],
                  [1.0, 0.0, -D / R]])
    return np.linalg.solve(A, [dC, 0.0, 0.0])[2]


def test_physical_yaw_is_the_newtonian_differential_mode(physical):
    model = MipModel(physical)
    assert model.yaw_inertia == pytest.approx(J_Y, rel=1e-12)
    assert model.yaw_inertia == pytest.approx(2.62322, rel=1e-5)
    rng = np.random.default_rng(7)
    for _ in range(10):
        x = rng.normal(size=6)
        u = rng.normal(size=2) * 5
        dd = model.derivative(x, u)[5]
        assert dd == pytest.approx(_newtonian_yaw(u[0], u[1], x[5]), rel=1e-10)
    # the same for the document's reaction sign: the back-emf difference has no pitch rate
    doc_sign = MipModel(dict(physical, reaction_torque='document'))
    x = np.array([0.1, 0.4, 0.2, -1.3, 0.0, 0.7])
    assert doc_sign.derivative(x, np.array([1.0, 3.0]))[5] == pytest.approx(
        _newtonian_yaw(1.0, 3.0, 0.7), rel=1e-10)
    # B6 50 times below the printed 30.19: the r instead of r^2 and J_y = 4.66 J_Pdelta
    A, B = model.linearize('upright')
    assert B[5, 1] == pytest.approx(KT * D / (2 * R * J_Y), rel=1e-12)
    assert B[5, 1] == pytest.approx(0.60257, rel=1e-4)
    assert A[5, 5] == pytest.approx(-KB * D ** 2 / (2 * R ** 2 * J_Y), rel=1e-12)


def test_document_yaw_is_4_40_bit_for_bit(params):
    model = MipModel(params)
    same = MipModel(dict(params, yaw_equation='document'))
    rng = np.random.default_rng(8)
    X, U = rng.normal(size=(20, 6)), rng.normal(size=(20, 2))
    assert np.array_equal(model.derivative(X, U), same.derivative(X, U))
    kyaw = KT * D / (2 * J_PD * R ** 2)
    np.testing.assert_allclose(model.derivative(X, U)[:, 5], kyaw * (U[:, 1] - U[:, 0]),
                               rtol=1e-12)
    assert model.yaw_inertia == J_PD and model.generalized_mass(0.3)[2, 2] == J_PD
    A, B = model.linearize('upright')
    assert A[5, 5] == 0.0 and abs(B[5, 1]) == pytest.approx(30.19, abs=5e-3)


@pytest.mark.parametrize('reaction', ['physical', 'document'])
@pytest.mark.parametrize('point', ['upright', 'hanging'])
def test_physical_yaw_linearisation_is_the_finite_difference(physical, reaction, point):
    model = MipModel(dict(physical, reaction_torque=reaction))
    A, B = model.linearize(point)
    Aj, Bj = numerical_jacobian(model.derivative, model.operating_point(point), np.zeros(2))
    np.testing.assert_allclose(Aj, A, rtol=1e-6, atol=1e-6 * np.abs(A).max())
    np.testing.assert_allclose(Bj, B, rtol=1e-6, atol=1e-6 * np.abs(B).max())
    M = model.generalized_mass(0.0)
    assert M[2, 2] == pytest.approx(J_Y, rel=1e-12)
    assert MassMatrix(model).yaw(0.9) == pytest.approx(J_Y, rel=1e-12)


def test_physical_yaw_energy_conserved_without_back_emf(physical):
    """Zero input, no back-emf: 10 s swinging about the hanging point while turning; the
    energy with J_y/2 delta'^2 is constant and the yaw rate stays."""
    model = MipModel(physical, back_emf=False)
    x0 = np.array([0.0, 0.0, math.pi - 0.5, 0.0, 0.0, 0.8])
    traj = reference(model.derivative, x0, 10.0, np.zeros(2))
    E = model.energy(traj)
    assert np.abs(E - E[0]).max() / abs(E[0]) < 1e-6
    assert np.abs(traj[:, 5] - 0.8).max() < 1e-12
    assert E[0] - model.energy(x0 * [1, 1, 1, 1, 1, 0]) == pytest.approx(0.5 * J_Y * 0.64,
                                                                         rel=1e-12)


def test_physical_yaw_energy_falls_by_the_motors_dissipation(physical):
    """With back-emf and zero input: ``dE/dt = -kb (w_L^2 + w_R^2)`` (each motor's speed
    relative to the body), so the energy never increases; RK4 from a turning swing."""
    model = MipModel(physical)
    for x, dE in energy_rates(model, [1, 1, 1.5, 2, 1, 2], seed=9):
        w_l = (x[1] - D / 2 * x[5]) / R - x[3]
        w_r = (x[1] + D / 2 * x[5]) / R - x[3]
        assert dE == pytest.approx(-KB * (w_l ** 2 + w_r ** 2), rel=1e-6, abs=1e-8)
    traj = rk4(model.derivative, np.array([0.0, 0.0, math.pi - 0.5, 0.0, 0.0, 2.0]), 1e-3,
               3000, np.zeros(2))
    E = model.energy(traj)
    assert np.all(np.diff(E) <= 1e-12)
    tau = 2 * R ** 2 * J_Y / (KB * D ** 2)               # the yaw rate's time constant
    assert traj[-1, 5] == pytest.approx(2.0 * math.exp(-3.0 / tau), rel=1e-6)


def test_differential_step_is_the_first_order_yaw_rate(physical):
    """The plant (mip_sim, RK4 at 1 kHz) upright with ``u_R - u_L = 2 V`` from rest: no
    common mode, so only the yaw moves, ``delta' = (b/a)(1 - exp(-a t))``."""
    model = MipModel(physical)
    plant = Plant(model, 1000.0, 200.0, command_timeout=0.0, ground_pitch_limit=None)
    plant.set_command((-1.0, 1.0))
    a = KB * D ** 2 / (2 * R ** 2 * J_Y)
    b = KT * D / (2 * R * J_Y) * 2.0
    for k in range(1, 401):
        plant.step_control_period()
        t = k / 200.0
        assert plant.state[5] == pytest.approx(b / a * (1 - math.exp(-a * t)), rel=1e-9)
    assert plant.state[4] == pytest.approx(b / a * (2.0 - (1 - math.exp(-2.0 * a)) / a),
                                           rel=1e-9)
    assert plant.state[1] == 0.0 and plant.state[3] == 0.0
    assert b / a == pytest.approx(2.0 / (K_G * K_E * D / R), rel=1e-12)    # 0.69 rad/s


def test_steering_design_follows_the_yaw_equation(physical, params):
    """The feedforward ``-a/b`` is the back-emf's ``K_g K_e D / r`` V per rad/s; the
    document's undamped (4.40) needs none."""
    phys = design_steering(MipModel(physical), [1.0, 1.0], 0.1, 0.005)
    assert phys.feedforward == pytest.approx(K_G * K_E * D / R, rel=1e-12)
    assert phys.accel_feedforward == pytest.approx(2 * R * J_Y / (KT * D), rel=1e-12)
    doc = design_steering(MipModel(params), [1.0, 1.0], 0.1, 0.005)
    assert doc.feedforward == 0.0
    assert phys.spectral_radius < 1.0 and not np.allclose(phys.K, doc.K)


def test_backlash_gap_cancels_the_yaw_back_emf(physical, params):
    """A gear apart gives its wheel no torque in the yaw too: the inputs the gap gives the
    model make its differential torque ``0 - C_R`` (right free) with the back-emf of the
    physical yaw (``c_yaw = c_m``); the printed (4.40) has none (``c_yaw = 0``)."""
    model = MipModel(physical)
    k = wheel_torque_per_input(model)
    bk = Backlash(0.02, model, FLOAT, None, k)
    assert bk.c_yaw == bk.c == pytest.approx(KB, rel=1e-12)
    assert Backlash(0.02, MipModel(params), FLOAT, None, k).c_yaw == 0.0
    u_l, u_r, w_l, w_r = 3.0, -2.0, 4.0, 1.5
    bk.u, bk.w = (u_l, u_r), (w_l, w_r)
    nl, nr = bk._inputs(False, True)                 # right gear apart
    c_l = KT * u_l - KB * w_l
    assert KT * (nl + nr) - KB * (w_l + w_r) == pytest.approx(c_l, rel=1e-12)
    assert KT * (nr - nl) - KB * (w_r - w_l) == pytest.approx(-c_l, rel=1e-12)


@pytest.mark.slow
def test_backlash_does_not_kick_the_physical_yaw(repo_root):
    """config/mip_real.yaml's demo with 0.02 rad of free play against none: the printed
    (4.40) takes the impacts' momentum in the body's J_Pdelta alone (kicks over 2 rad/s),
    the physical yaw in J_y with the back-emf (under 0.3 rad/s)."""
    from mip_control.scenario import DEFAULT_SCENARIO, Scenario
    from mip_sim.closed_loop import ClosedLoop
    path = repo_root / 'config' / 'mip_real.yaml'

    def yaw_rate(sets):
        scenario = Scenario(DEFAULT_SCENARIO)
        loop = ClosedLoop.from_config(load_config(path, sets))
        truth = loop.run(scenario.duration, scenario).arrays()[0]
        assert loop.balance.safety.armed
        return truth['yaw_rate']
    kick = {}
    for yaw in ('document', 'physical'):
        sets = [f'yaw_equation={yaw}']
        kick[yaw] = float(np.max(np.abs(yaw_rate(sets + ['plant_sim.drive.backlash=0.02'])
                                        - yaw_rate(sets + ['plant_sim.drive.backlash=0']))))
    assert kick['document'] > 2.0
    assert kick['physical'] < 0.3


def test_the_model_report_names_the_yaw_equation(physical, params):
    """``mip model``'s r^2 finding: the printed B6 whatever the setting, and the physical
    yaw's B6 and A66 when it is used."""
    from mip_control.models.mip_document import report
    phys = report(MipModel(physical))['findings'][1]
    assert phys['printed_B6'] == pytest.approx(30.1893, rel=1e-5)
    assert phys['yaw_equation'] == 'physical'
    assert 'B6 = 0.6026, A66 = -1.737' in phys['text']
    doc = report(MipModel(params))['findings'][1]
    assert doc['printed_B6'] == phys['printed_B6'] and '--set yaw_equation=physical' in doc['text']


@pytest.mark.slow
def test_the_spin_identifies_j_p_delta_on_the_physical_yaw():
    """``mip identify``'s spin and motor experiments on a simulated robot whose yaw is the
    physical one: ``J_Pdelta`` from ``b = kt D / (2 r J_y)`` less the wheels' and rotors'
    share (the printed (4.40)'s ``kt D / (2 r^2 b)`` would read ``J_y r``)."""
    from mip_control.identify.experiments import fit_record, run_simulated
    from mip_control.identify.robot import identified_parameters
    plant = dict(load_config(None, ['yaw_equation=physical']).node_params('plant_sim'))
    plant['pendulum.J_P_delta'] = 0.7                    # not the nominal 0.563
    given = {**MipModel(plant).params, 'model': 'mip'}
    results = {name: fit_record(name, run_simulated(name, plant), given)
               for name in ('motor', 'spin')}
    assert results['spin']['b'].value == pytest.approx(
        KT * D / (2 * R * (J_Y - J_PD + 0.7)), rel=0.02)
    est = identified_parameters(results, given)['pendulum.J_P_delta']
    assert est.value == pytest.approx(0.7, rel=1e-3)
    printed = identified_parameters(results, dict(given, yaw_equation='document'))
    assert printed['pendulum.J_P_delta'].value > 10 * 0.7


@pytest.mark.slow
def test_the_real_mip_profile_with_free_play_meets_the_goals(repo_root):
    """``config/mip_real.yaml`` as packaged (0.02 rad of free play, the physical yaw, the
    compensations on), ``mip trials``'s measurements, seed 0: every goal of the issue."""
    from mip_control.analysis.trials import TRIALS, run_trial
    real = load_config(repo_root / 'config' / 'mip_real.yaml')
    assert real.node_params('plant_sim')['drive.backlash'] == 0.02
    assert {real.node_params(n)['yaw_equation'] for n in
            ('plant_sim', 'state_estimator', 'steering_controller', 'balance_controller')} == {
                'physical'}
    by = {t.name: t for t in TRIALS}
    still = run_trial(by['standstill'], real)
    assert still['pitch_rms_rad'] <= 0.005 and still['pitch_p2p_rad'] <= 0.01
    assert still['drift_m'] <= 0.03 and still['armed_at_end']
    demo = run_trial(by['demo'], real)
    ideal = run_trial(by['demo'], load_config(repo_root / 'config' / 'mip.yaml'))
    assert not demo['fell'] and demo['speed_rms_mps'] <= 1.2 * ideal['speed_rms_mps']
    assert run_trial(by['slope_hold'], real)['drift_m'] <= 0.05
    assert run_trial(by['crooked_imu'], real)['drift_m'] <= 0.05
    assert run_trial(by['battery'], real)['ratio'] == pytest.approx(1.0, abs=0.05)
