"""The batch path's stacked forms are the column forms bit for bit.

:func:`mip_sim.rk4_arrays.rk4_stacked` against :func:`mip_sim.integrator._rk4` (the plant of
``N`` robots stepped both ways: pushes, the ground contact, a slope and a tyre that
slips, the non-ideal drive), :mod:`mip_control.control.filter_arrays` against the list
algebra of :mod:`mip_control.control.filter_algebra`, and the batch namespace's ``stack``,
``unstack``, ``any``, ``all`` against numpy's own. Equality is exact (``array_equal``):
robot ``k`` of a batch must stay its one-robot run.
"""
from __future__ import annotations

import numpy as np
import pytest

import mip_sim.integrator as integrator
from mip_control.config import load_config
from mip_control.control import filter_algebra, filter_arrays
from mip_control.control.ops import ARRAY
from mip_sim.integrator import _READ, MassMatrix, Wrench, rates
from mip_sim.rk4_arrays import rk4_stacked
from mip_sim.simulator import Simulator

N = 6


def _states(rng):
    S = rng.normal(0.0, 0.3, (N, 8))
    S[0, 2], S[0, 3] = 1.56, 0.4        # on the ground, pitching further
    S[1, 2], S[1, 3] = -1.6, -0.2
    return S


@pytest.mark.parametrize('config', ['mip.yaml', 'twsbt.yaml'])
def test_the_stacked_rk4_step_is_the_column_step(config):
    cfg = load_config(config)
    plant = Simulator([cfg.node_params('plant_sim')] * N).plant
    model, mass, L = plant.model, MassMatrix(plant.model), plant.L
    rng = np.random.default_rng(5)
    z = ARRAY.unstack(_states(rng))
    wrench = Wrench(rng.normal(0, 20.0, (N, 3)), rng.normal(0, 2.0, (N, 3)))
    # (N,) inputs, and the floats of a timed-out command (some rates then floats)
    for u_l, u_r in ((rng.normal(0, 1.0, N), rng.normal(0, 1.0, N)), (0.0, 0.0)):
        for w in (None, wrench):
            def f(s):
                return rates(ARRAY, model, s, u_l, u_r, w, mass, L, 1.55)
            for start in (z, [0.0] + z[1:]):    # (a float component: every robot's)
                stacked = rk4_stacked(f, start, 1e-3, _READ)
                columns = integrator._rk4(f, start, 1e-3, _READ)
                assert len(stacked) == 8
                for k, (a, b) in enumerate(zip(stacked, columns)):
                    assert np.array_equal(a, b), f'component {k}'
                assert not np.array_equal(stacked[2], z[2])      # it did step


def _run(config, plants, monkeypatch=None):
    cfg = load_config(config)
    sim = Simulator([{**cfg.node_params('plant_sim'), 'command_timeout': 0.0, **p}
                     for p in plants])
    plant = sim.plant
    rng = np.random.default_rng(9)
    state = _states(rng)[:len(plants)] * 0.3
    plant.reset(state)
    for i in range(120):
        if i % 40 == 0:
            plant.set_command(tuple(rng.normal(0, 0.6 * plant.model.input_limit,
                                               (2, len(plants)))))
        if i == 30:
            plant.apply_disturbance((40.0, 0.0, 5.0), (0.0, 3.0, 1.0),
                                    np.arange(len(plants)) % 2 == 0)
        plant.step_control_period()
    return plant.state.copy(), plant.accel.copy()


@pytest.mark.parametrize('config, plants', [
    ('mip.yaml', [{}, {'ground.slope': 0.05}, {'ground.grip': 0.05},
                  {'ground.grip': 0.7, 'ground.slope': 0.03}]),
    ('twsbt.yaml', [{}, {'ground.grip': 0.1}, {'ground.slope': -0.04}]),
    ('mip_real.yaml', [{}, {'ground.grip': 0.2}, {'drive.breakaway_torque': 0.0}])])
def test_a_batch_plant_on_stacked_steps_is_the_column_plant(config, plants, monkeypatch):
    stacked = _run(config, plants)
    monkeypatch.setattr(integrator, 'rk4_stacked', integrator._rk4)
    columns = _run(config, plants)
    for a, b in zip(stacked, columns):
        assert np.array_equal(a, b)
    assert np.ptp(stacked[0][:, 2]) > 1e-3         # the robots differ


def _list_cov(rng, floats=False):
    A = rng.normal(0.0, 1.0, (4, 4, N))
    P = [[A[i, j] + A[j, i] for j in range(4)] for i in range(4)]
    if floats:                  # a covariance fresh from the initialisation: some floats
        P[0][1] = P[1][0] = P[2][3] = P[3][2] = 0.0
        P[1][1] = 0.25
    return P


def _wide(v):
    return np.broadcast_to(v, (N,))     # a float entry of the list form, for every robot


@pytest.mark.parametrize('floats', [False, True])
def test_the_stacked_filter_algebra_is_the_list_algebra(floats):
    rng = np.random.default_rng(2)
    P = _list_cov(rng, floats)
    dt, a, b = 0.005, rng.normal(0, 1.0, N), rng.normal(0, 1.0, N)
    listed = filter_algebra.pitch_covariance_predict(P, dt, a, b)
    stacked = filter_arrays.pitch_covariance_predict(P, dt, a, b)
    assert stacked.shape == (4, 4, N)
    for i in range(4):
        for j in range(4):
            assert np.array_equal(stacked[i, j], _wide(listed[i][j])), (i, j)
    x = [rng.normal(0, 1.0, N), 0.0, rng.normal(0, 1.0, N), rng.normal(0, 1.0, N)]
    PH = [row[0] * -0.2 + row[3] for row in listed]
    S, innovation = PH[3] - 0.2 * PH[0] + 1e-3, rng.normal(0, 0.01, N)
    x1, P1 = filter_algebra.kf_update(x, listed, PH, S, innovation)
    x2, P2 = filter_arrays.kf_update(x, stacked, stacked[:, 0] * -0.2 + stacked[:, 3], S,
                                     innovation)
    for i in range(4):
        assert np.array_equal(x2[i], _wide(x1[i]))
        for j in range(4):
            assert np.array_equal(P2[i, j], _wide(P1[i][j])), (i, j)
    assert np.array_equal(P2[1, 2], P2[2, 1])       # still symmetric
    assert filter_arrays.square(stacked, (N,)) is stacked


def test_the_batch_namespace_is_numpy():
    rng = np.random.default_rng(4)
    r = rng.normal
    for parts in ([r(size=5), r(size=5)], [r(size=5), 0.0, r(size=5)], [1.0, 2.0],
                  [r(size=(3, 2)), r(size=(3, 2))], [r(size=5) > 0, r(size=5) > 1],
                  [r(size=1), r(size=5)]):
        ours = ARRAY.stack(parts)
        numpy = np.stack(np.broadcast_arrays(*parts), axis=-1)
        assert ours.dtype == numpy.dtype and ours.flags.c_contiguous
        assert np.array_equal(ours, numpy)
    for a in (r(size=(4, 8)), r(size=8), r(size=(2, 3, 8))):
        ours, numpy = ARRAY.unstack(a), list(np.moveaxis(a, -1, 0).copy())
        assert len(ours) == len(numpy) == 8
        assert all(np.array_equal(u, v) for u, v in zip(ours, numpy))
    for mask in (np.zeros(3, bool), np.array([False, True]), np.array([np.nan, 0.0]),
                 np.zeros(0, bool), np.array([0.0, -0.0]), True, False, [False, True]):
        assert ARRAY.any(mask) == np.asarray(mask).any()
        assert ARRAY.all(mask) == np.asarray(mask).all()
