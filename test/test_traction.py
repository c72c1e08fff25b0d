"""Traction control: the command within the contact force the grip carries
(mip_control/control/traction.py, compensation.traction_grip)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mip_control.analysis.trials import TRIALS, run_trial
from mip_control.config import load_config
from mip_control.control.balance import balance_config
from mip_control.control.compensation import Compensation
from mip_control.control.design import DesignError
from mip_control.control.traction import contact_force_map, translating_mass
from mip_control.models.registry import make_model

LOW_GRIP = {t.name: t for t in TRIALS}['low_grip']


def _snapshot(name: str, sets=()):
    p = load_config(name, list(sets)).node_params('balance_controller')
    return make_model(p), p


@pytest.mark.parametrize('name', ['mip.yaml', 'twsbt.yaml'])
def test_the_masses_are_the_grounds_and_the_mass_matrix(name):
    """``m_t`` is the mass the plant's ground acts on and ``a`` the mass matrix' coupling
    ``M_12 = a cos(phi) + b`` the integrator reads (mip_sim), to 1e-12; for the
    transporter ``a = m_P L`` of document 003, eq. (13): 80 kg at 0.9 m."""
    from mip_sim.ground import ground_masses
    from mip_sim.integrator import MassMatrix
    model, _ = _snapshot(name)
    m_t, a = translating_mass(model)
    assert m_t == pytest.approx(ground_masses(model)[0], rel=1e-12)
    assert a == pytest.approx(MassMatrix(model).a, rel=1e-12)
    if name == 'twsbt.yaml':
        assert (m_t, a) == pytest.approx((140.0, 72.0), rel=1e-12)


@pytest.mark.parametrize('name', ['mip.yaml', 'twsbt.yaml'])
def test_the_force_of_a_command_is_the_continuous_models(name):
    """At rest a common-mode command ``u`` asks ``F = m_t x'' + a phi''`` of the tyres, with
    ``x''``, ``phi''`` from the continuous linearisation (``B``, half of ``u`` on each
    wheel): the ZOH map's ``f_u`` is its period mean, within 2 % (the MIP's back-emf
    slows the wheels within the period: 1.3 %; the transporter's 0.01 %); and a lean
    with no command asks the force the body's weight pulls the wheels with, ``f_phi``
    against ``m_t A[1, 2] + a A[3, 2]`` alike."""
    model, p = _snapshot(name)
    design = balance_config(model, p).design
    m_t, a = translating_mass(model)
    f_v, f_phi, f_w, f_u = contact_force_map(design, m_t, a)
    A, B = model.linearize('upright')
    assert f_u == pytest.approx(m_t * B[1, 0] + a * B[3, 0], rel=2e-2)
    assert f_phi == pytest.approx(m_t * A[1, 2] + a * A[3, 2], rel=2e-2)


def test_the_cap_holds_the_force_to_the_grip_and_leaves_the_rest():
    """Every command whose force is within ``mu m_t g`` passes bit for bit; beyond, the
    command given asks exactly ``mu m_t g`` (1e-9), on one robot and on a batch alike."""
    model, p = _snapshot('twsbt.yaml', ['compensation.traction_grip=0.1'])
    config = balance_config(model, p).compensation
    limit = 0.1 * 140.0 * model.gravity
    assert config.traction_force == pytest.approx(limit, rel=1e-12)
    f_v, f_phi, f_w, f_u = config.force_map
    rng = np.random.default_rng(3)
    v, phi, phi_dot = rng.normal(0, [0.5, 0.05, 0.3], (400, 3)).T
    u = rng.normal(0.0, 8.0, 400)
    force = f_v * v + f_phi * phi + f_w * phi_dot + f_u * u
    one = Compensation(config)
    out = np.array([one.traction(*args)[0] for args in zip(u, v, phi, phi_dot)])
    batch, held = Compensation(config, robots=400).traction(u, v, phi, phi_dot)
    assert np.array_equal(out, batch)
    inside = np.abs(force) <= limit
    assert inside.any() and (~inside).any()
    assert np.array_equal(out[inside], u[inside]) and not held[inside].any()
    given = f_v * v + f_phi * phi + f_w * phi_dot + f_u * out
    assert np.abs(given[~inside]) == pytest.approx(np.full((~inside).sum(), limit), abs=1e-9)
    assert np.array_equal(np.sign(given[~inside]), np.sign(force[~inside]))


def test_the_reference_accelerates_within_its_share_of_the_grip():
    """The shaped reference's acceleration bound is ``traction_accel_share mu g`` (0.25 x
    0.1 x 9.81) where that is below the lean's; off, the lean's (0.47 m/s^2 at 0.06 rad)."""
    model, p = _snapshot('twsbt_real.yaml', ['compensation.traction_grip=0.1'])
    assert balance_config(model, p).limits.accel == pytest.approx(0.25 * 0.1 * 9.81,
                                                                   rel=1e-12)
    model, p = _snapshot('twsbt_real.yaml')
    assert balance_config(model, p).limits.accel == pytest.approx(0.47, abs=0.01)


def test_a_model_without_a_translating_mass_is_refused():
    """Traction control needs the model's mass on the ground: a model that has none is a
    design error naming the parameter."""
    model, p = _snapshot('twsbt.yaml')

    class Other:
        name, params = 'other', model.params

    with pytest.raises(DesignError, match='compensation.traction_grip: model .other.'):
        translating_mass(Other())


@pytest.mark.slow
def test_the_transporters_demo_at_grip_0_1_completes_on_six_seeds():
    """The demo at grip 0.1 on twsbt_real, the controller told the grip: no seed of six
    falls, the tyres slide less than 5 J (the robot with its compensations but without
    traction control: 1181 J on seed 0, and seed 3 falls), the largest pitch stays within
    the 0.06 rad lean bound and the speed tracks within 1.2 x the ideal robot's at full
    grip (0.158 m/s RMS; the reference is slower: 0.25 mu g = 0.245 m/s^2)."""
    for seed in range(6):
        cfg = load_config('twsbt_real.yaml', [f'plant_sim.seed={seed}'])
        out = run_trial(LOW_GRIP, cfg, told=True)
        assert not out['fell'], seed
        assert out['slip_work_J'] < 5.0, seed
        assert out['max_pitch_rad'] < 0.06, seed
        assert out['speed_rms_mps'] < 1.2 * 0.158, seed
        assert 0.0 < out['traction_held'] < 0.5, seed
    off = run_trial(LOW_GRIP, load_config('twsbt_real.yaml', ['plant_sim.seed=3']))
    assert off['fell'] and off['traction_held'] == 0.0 and math.isfinite(off['slip_work_J'])


@pytest.mark.slow
def test_robot_k_of_a_batch_with_traction_control_is_its_one_robot_loop():
    """Three transporters told grip 0.1, at grips 0.1, 0.15 and 0.3 and sensor seeds 1-3 (no
    sample drops: a batch does not coast), the demo's first 5 s: robot k of the batch is its
    one-robot loop to 1e-9 (pitch, speed, position), its clamped periods counted alike; the
    clamp binds on each."""
    from mip_control.scenario import DEFAULT_SCENARIO, Scenario
    from mip_sim.closed_loop import ClosedLoop
    cfg = load_config('twsbt_real.yaml', ['compensation.traction_grip=0.1',
                                          'plant_sim.sensors.drop_rate=0'])   # a batch's
    plant = [{'ground.grip': g} for g in (0.1, 0.15, 0.3)]
    seeds = [1, 2, 3]
    batch = ClosedLoop.from_config(cfg, plant=plant, seed=seeds)
    truth = batch.run(5.0, Scenario(DEFAULT_SCENARIO)).arrays()[0]
    held = batch.balance.compensation.capped
    for k in range(3):
        loop = ClosedLoop.from_config(cfg, seed=seeds[k], overrides={'plant_sim': plant[k]})
        single = loop.run(5.0, Scenario(DEFAULT_SCENARIO)).arrays()[0]
        for name in ('phi', 'v', 'X'):
            np.testing.assert_allclose(truth[name][:, k], single[name], rtol=0, atol=1e-9,
                                       err_msg=f'robot {k}: {name}')
        assert held[k] == loop.balance.compensation.capped > 0
