"""The closed loop of N robots is N single-robot loops: robot k of a batch runs what
:class:`~mip_sim.closed_loop.ClosedLoop` of one robot runs for its parameters, seed and
inputs.

Each robot of the batch gets its own plant (masses and a motor or drive constant off the
design), initial pitch, sensor latency, noise seed, push force and push duration; the
controllers are designed once on the config. The oracle is the one-robot ROS-free loop,
itself the ROS graph to 1e-9 (``test_closed_loop_pure.py``).
"""
from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from mip_control.config import load_config
from mip_control.control.ops import ARRAY, FLOAT
from mip_control.control.safety import STATE_CODES
from mip_control.conventions import odom_readback
from mip_control.models.sensors import SensorConfig
from mip_control.scenario import Scenario
from mip_sim.closed_loop import ClosedLoop
from mip_sim.sensors import Sensors
from mip_sim.simulator import Simulator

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
@pytest.mark.slow
def test_robot_k_of_a_batch_is_its_single_robot_loop(config):
    cfg, plant, pushes, seeds = _robots(config)
    batch = ClosedLoop.from_config(cfg, plant=plant, seed=seeds, metrics=True)
    truth = batch.run(DURATION, Scenario(STEPS), pushes=pushes).arrays()[0]
    metrics = batch.metrics.results()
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


@pytest.mark.slow
def test_a_batch_pickled_between_slices_runs_on_identically():
    cfg, plant, pushes, seeds = _robots('mip.yaml')
    whole = ClosedLoop.from_config(cfg, plant=plant, seed=seeds, record=False, metrics=True)
    whole.run(DURATION, Scenario(STEPS), pushes=pushes)
    sliced = ClosedLoop.from_config(cfg, plant=plant, seed=seeds, record=False, metrics=True)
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
        ClosedLoop.from_config(cfg, plant=[{}, {'physics_rate': 2000.0}])
    with pytest.raises(ValueError, match='2 robots but 3 seeds'):
        ClosedLoop.from_config(cfg, plant=[{}, {}], seed=[1, 2, 3])


@pytest.mark.parametrize('keeps', [False, True])
def test_a_batch_estimator_restarts_and_gates_each_robot_as_its_own_filter(keeps):
    """Robot 1's encoders jump by 21 rad at rest (its filter restarts on the second
    inconsistent sample), robot 2 has a one-sample outlier (left out, no restart), robot 0
    nothing: each robot of the batch estimator equals a one-robot estimator fed its
    samples, every field of every estimate; with and without filter.slip_keeps_pitch."""
    from mip_control.control.estimator import StateEstimator
    from mip_control.control.estimator_config import EstimatorConfig
    cfg = EstimatorConfig(wheel_radius=0.093, track=0.35, imu_height=0.1,
                          slip_keeps_pitch=keeps, gyro_range=4.0)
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


@pytest.mark.parametrize('config', ['mip.yaml', 'twsbt.yaml'])
def test_robot_k_of_a_plant_of_n_is_its_one_robot_plant(config):
    """Each robot its own masses, drive constant, initial pitch, command (one saturated),
    push and push duration; they fall onto the ground one by one: every robot's state and
    acceleration after 1.5 s are its one-robot plant's, bit for bit."""
    p = load_config(config).node_params('plant_sim')
    mass, motor, force = VARIED[config]
    snaps = [{**p, mass: p[mass] * (0.8 + 0.1 * k), motor: p[motor] * (1.2 - 0.1 * k),
              'initial_state.phi': 0.1 * k - 0.1, 'disturbance_duration': 0.02 * (k + 1),
              'command_timeout': 0.0} for k in range(4)]
    many = Simulator(snaps).plant
    ones = [Simulator(q).plant for q in snaps]
    limit = p['actuator.limit']
    left = np.array([0.2, -1.5, 0.5, 0.0]) * limit
    right = np.array([0.1, 0.3, 0.5, -0.2]) * limit
    pushes = np.array([[force, 0.0, 0.0], [0.0, 0.0, 0.0], [-force, 0.0, 0.0], [force, 0, 0]])
    grounded = set()
    for i in range(300):
        grounded.add(int(many.on_ground().sum()))
        if i == 10:
            many.set_command((left, right))
            for k, one in enumerate(ones):
                one.set_command((left[k], right[k]))
        if i in (20, 22):                   # robots 0, 2 and 3 pushed, robot 3 twice
            who = np.array([i == 20, False, i == 20, True])
            many.apply_disturbance(pushes, np.zeros((4, 3)) + [0.0, 1.0, 0.5], who)
            for k in np.flatnonzero(who):
                ones[k].apply_disturbance(pushes[k], [0.0, 1.0, 0.5])
        many.step_control_period()
        for one in ones:
            one.step_control_period()
    for k, one in enumerate(ones):
        np.testing.assert_array_equal(many.state[k], one.state, err_msg=f'robot {k}')
        np.testing.assert_array_equal(many.accel[k], one.accel, err_msg=f'robot {k}')
    assert many.saturated and ones[1].saturated and not ones[0].saturated
    assert grounded > {1, 2, 3}            # some robots on the ground, others not
    np.testing.assert_array_equal(many.u_applied[:, 0], np.clip(left, -limit, limit))


def test_robot_k_of_sensors_of_n_is_its_one_robot_sensors():
    """Each robot its own noise, biases, IMU height, latency (0 to 3 samples) and seed, a
    common bias random walk: every value of every delivered sample, before and after a
    reset of the history, is its one-robot sensors'."""
    configs = [SensorConfig(gyro_noise_std=0.002 * (k + 1), accel_noise_std=0.02 * (k + 1),
                            gyro_bias=(0.01 * k, -0.02, 0.003), accel_bias=(0.0, 0.1 * k, 0.0),
                            imu_height=0.1 + 0.05 * k, latency=0.005 * k,
                            gyro_bias_random_walk=1e-3, encoder_ticks_per_rev=4096)
               for k in range(4)]
    radius, seeds = np.array([0.09, 0.1, 0.11, 0.1]), [3, 5, 7, 9]
    many = Sensors(configs, radius, 0.35, 9.81, 0.005, seed=seeds)
    ones = [Sensors(c, radius[k], 0.35, 9.81, 0.005, seed=seeds[k])
            for k, c in enumerate(configs)]
    rng = np.random.default_rng(0)
    for i in range(150):
        if i == 80:
            many.reset_history()
            for one in ones:
                one.reset_history()
        state, accel = rng.normal(0, 0.5, (4, 8)), rng.normal(0, 2.0, (4, 6))
        m = many.sample(i * 5_000_000, state, accel)
        for k, one in enumerate(ones):
            o = one.sample(i * 5_000_000, state[k], accel[k])
            for name in ('gyro', 'accel', 'wheel_pos', 'wheel_vel'):
                assert [a[k] for a in getattr(m, name)] == list(getattr(o, name)), (i, k, name)
    assert list(many.delay) == [0, 1, 2, 3]


def test_the_float_and_array_namespaces_give_the_same_numbers():
    """Every function both namespaces have, and the odom read-back, on values where numpy
    and libm may differ (NaN and signed zeros included; NaN not for maximum and minimum,
    where Python's keep the first argument): robot by robot the same."""
    x = np.array([-2.5, -1e-300, -0.0, 0.0, 1e-17, 0.7, 3.0, math.nan])
    y = np.array([0.3, -4.0, 2.0, -0.0, 1.0, -1e-9, 3.0, 1.0])
    for name in ('sin', 'cos', 'exp', 'abs', 'sign', 'isfinite', 'isnan', 'not_'):
        arr, one = getattr(ARRAY, name)(x), [getattr(FLOAT, name)(v) for v in x.tolist()]
        np.testing.assert_array_equal(arr, one, err_msg=name)
    for name in ('atan2', 'copysign', 'maximum', 'minimum'):
        a, b = (x, y) if name in ('atan2', 'copysign') else (x[:-1], y[:-1])
        np.testing.assert_array_equal(getattr(ARRAY, name)(a, b), [getattr(FLOAT, name)(
            u, v) for u, v in zip(a.tolist(), b.tolist())], err_msg=name)
    u = np.linspace(-1, 1, 7)
    np.testing.assert_array_equal(ARRAY.asin(u), [math.asin(v) for v in u])
    np.testing.assert_array_equal(ARRAY.floor(1e3 * x[:-1]), [math.floor(v) for v in
                                                              (1e3 * x[:-1]).tolist()])
    assert np.signbit(ARRAY.sign(-0.0)) == np.signbit(FLOAT.sign(-0.0))
    rng = np.random.default_rng(2)
    values = [rng.uniform(-4, 4, 200) for _ in range(5)]
    batch = odom_readback(*values, ARRAY)
    for k in range(200):
        assert [b[k] for b in batch] == list(odom_readback(*(v[k] for v in values)))
