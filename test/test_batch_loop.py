"""The vectorised closed loop is N single-robot loops: robot k of a batch runs what
:class:`~mip_sim.closed_loop.ClosedLoop` runs for its parameters, seed and inputs.

Each robot of the batch gets its own plant (masses and a motor or drive constant off the
design), initial pitch, sensor latency, noise seed, push force and push duration; the
controllers are designed once on the config. The oracle is the one-robot ROS-free loop,
itself the ROS graph to 1e-9 (``test_closed_loop_pure.py``).
"""
from __future__ import annotations

import pickle

import numpy as np
import pytest

from mip_control.config import load_config
from mip_control.control.safety import STATE_CODES
from mip_control.scenario import Scenario
from mip_sim.batch_loop import BatchLoop
from mip_sim.closed_loop import ClosedLoop

STEPS = [{'arm': True}, {'duration': 1.0}, {'duration': 0.8, 'linear': 0.5},
         {'push': [0.0, 0.0, 0.0]}, {'duration': 0.7, 'angular': 1.0}]
DURATION = 2.5
# per config: the mass and the motor/drive constant varied, the push force scale (the last
# robot's push, its initial pitch and a 15 % heavier body make it fall: a robot that
# tips over and lies on the ground must also be its single run)
VARIED = {'mip.yaml': ('pendulum.M_P', 'motor.K_m', 60.0),
          'twsbt.yaml': ('rider.m_P', 'drive.psi', 600.0)}
N = 5


def _robots(config):
    cfg = load_config(config)
    mass, motor, force = VARIED[config]
    p = cfg.node_params('plant_sim')
    plant = [{mass: p[mass] * (0.85 + 0.075 * k), motor: p[motor] * (1.1 - 0.05 * k),
              'initial_state.phi': 0.03 * k - 0.05, 'sensors.latency': 0.005 * (k % 3),
              'disturbance_duration': 0.05 + 0.05 * k} for k in range(N)]
    pushes = [(force * k, 0.0, 0.0) for k in range(N)]
    pushes[-1] = (force * 4, 0.0, 0.0)
    return cfg, plant, pushes, [11 + 3 * k for k in range(N)]


@pytest.mark.parametrize('config', ['mip.yaml', 'twsbt.yaml'])
def test_robot_k_of_a_batch_is_its_single_robot_loop(config):
    cfg, plant, pushes, seeds = _robots(config)
    batch = BatchLoop.from_config(cfg, plant=plant, seeds=seeds, record=True)
    metrics = batch.run(DURATION, Scenario(STEPS), pushes=pushes)
    truth = batch.truth()
    for k in (0, 2, N - 1):
        steps = [dict(s) for s in STEPS]
        steps[3] = {'push': list(pushes[k])}
        loop = ClosedLoop.from_config(cfg, seed=seeds[k], overrides={'plant_sim': plant[k]})
        single = loop.run(DURATION, Scenario(steps)).arrays()[0]
        assert truth['t'].shape == (len(single['t']), N)
        for name in ('phi', 'v', 'yaw_rate', 'X', 'Y'):
            np.testing.assert_allclose(truth[name][:, k], single[name], rtol=0, atol=1e-9,
                                       err_msg=f'robot {k}: {name}')
        assert STATE_CODES[batch.balance.safety.state[k]] is loop.balance.safety.state
        assert metrics['max_pitch'][k] == pytest.approx(np.abs(single['phi'][1:]).max(),
                                                        abs=1e-12)
    # the batch is not trivially one robot: they differ, and the last one fell
    assert np.ptp(truth['phi'][-1]) > 0.1
    assert metrics['lost'][-1] and not metrics['lost'][0]
    assert metrics['armed'].all()


def test_a_batch_pickled_between_slices_runs_on_identically():
    cfg, plant, pushes, seeds = _robots('mip.yaml')
    whole = BatchLoop.from_config(cfg, plant=plant, seeds=seeds)
    whole.run(DURATION, Scenario(STEPS), pushes=pushes)
    sliced = BatchLoop.from_config(cfg, plant=plant, seeds=seeds)
    sliced.drive(Scenario(STEPS), pushes=pushes, end=DURATION)
    for until in (0.7, 1.9, DURATION):
        sliced = pickle.loads(pickle.dumps(sliced))
        sliced.advance(until)
    np.testing.assert_array_equal(sliced.plant.state, whole.plant.state)
    for key, value in whole.metrics.results().items():
        np.testing.assert_array_equal(sliced.metrics.results()[key], value, err_msg=key)


def test_robots_of_a_batch_must_share_the_time_base():
    cfg = load_config('mip.yaml')
    with pytest.raises(ValueError, match="'physics_rate' must be the same"):
        BatchLoop.from_config(cfg, plant=[{}, {'physics_rate': 2000.0}])
    with pytest.raises(ValueError, match='2 robots but 3 seeds'):
        BatchLoop.from_config(cfg, plant=[{}, {}], seeds=[1, 2, 3])


def test_a_batch_estimator_restarts_and_gates_each_robot_as_its_own_filter():
    """Robot 1's encoders jump by 21 rad at rest (its filter restarts on the second
    inconsistent sample), robot 2 has a one-sample outlier (left out, no restart), robot 0
    nothing: each robot of the batch estimator equals a one-robot estimator fed its
    samples, every field of every estimate."""
    from mip_control.control.estimator import StateEstimator
    from mip_control.control.estimator_config import EstimatorConfig
    cfg = EstimatorConfig(wheel_radius=0.093, track=0.35, imu_height=0.1)
    batch = StateEstimator(cfg, robots=3)
    singles = [StateEstimator(cfg) for _ in range(3)]
    rng = np.random.default_rng(1)
    for k in range(800):
        gyro = 0.002 * rng.standard_normal((3, 3))
        accel = np.array([0.0, 0.0, 9.81]) + 0.04 * rng.standard_normal((3, 3))
        accel[:, 0] += 0.3 * np.sin(0.01 * k)              # some motion to follow
        wheels = np.zeros((3, 2)) + 0.002 * k
        wheels[1] += 21.0 if k >= 400 else 0.0
        wheels[2] += 5.0 if k == 600 else 0.0
        est = batch.update_at(k * 5_000_000, tuple(gyro.T), tuple(accel.T), tuple(wheels.T))
        for i, single in enumerate(singles):
            one = single.update_at(k * 5_000_000, gyro[i].tolist(), accel[i].tolist(),
                                   wheels[i].tolist())
            for name in ('x', 'X', 'Y', 'phi', 'delta', 'x_dot', 'phi_dot', 'delta_dot',
                         'x_ddot', 'travel_innovation', 'reinitialised'):
                assert np.broadcast_to(getattr(est, name), 3)[i] == getattr(one, name), \
                    (k, i, name)
            assert np.broadcast_to(est.pose_cov[28], 3)[i] == one.pose_cov[28]
            assert np.broadcast_to(est.gyro_bias[0], 3)[i] == one.gyro_bias[0]
    assert list(batch.reinitialisations) == [s.reinitialisations for s in singles] == [0, 1, 0]
    assert list(batch.gated) == [s.gated for s in singles] == [0, 2, 1]
