"""Tests of mip_control.control.estimator against synthetic sensors from a known trajectory
(no rclpy)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mip_control.control.estimator import StateEstimator, accel_pitch
from mip_control.control.estimator_config import EstimatorConfig
from mip_sim.sensors import specific_force

G = 9.81
R_WHEEL, TRACK, H_IMU = 0.093, 0.35, 0.1          # the MIP of config/mip.yaml
TICKS = 4096
RATE = 200.0
BIAS = (0.004, -0.02, 0.015)                        # gyro bias x, y, z (rad/s)


def _bump(t, t0, width):
    """sin^2 bump on [t0, t0 + width] with unit integral."""
    u = np.clip((t - t0) / width, 0.0, 1.0)
    return np.where((t > t0) & (t < t0 + width), np.sin(np.pi * u) ** 2, 0.0) * 2 / width


def trajectory(duration=9.0, fine=0.0005, wobble=0.01):
    """The lead's scenario as kinematics: hold 2 s, 0.5 m/s, turn 1 rad/s, stop.

    The pitch leans into the base acceleration (phi ~ x''/g, as a balancing robot must)
    plus a balance wobble whose base motion keeps the accelerometer x axis almost level:
    without acceleration compensation the accelerometer would say 'upright'.
    """
    t = np.arange(0.0, duration + fine / 2, fine)
    phi_w = wobble * np.sin(2 * np.pi * 1.5 * t) + 0.3 * wobble * np.sin(2 * np.pi * 5 * t + 1)
    a = 0.5 * (_bump(t, 2.0, 0.6) - _bump(t, 7.0, 0.6)) + G * phi_w
    v = np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * fine)])
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * fine)])
    phi = 0.02 + np.arctan(a / G) * 0.9
    yaw_rate = 1.0 * (_cum(_bump(t, 5.0, 0.3), fine) - _cum(_bump(t, 7.0, 0.3), fine))
    delta = _cum(yaw_rate, fine)
    d = lambda y: np.gradient(y, fine, edge_order=2)      # noqa: E731
    phi_dot = d(phi)
    return dict(t=t, x=x, v=v, a=a, phi=phi, phi_dot=phi_dot, phi_ddot=d(phi_dot),
                delta=delta, delta_dot=yaw_rate, delta_ddot=d(yaw_rate))


def _cum(y, dt):
    return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * dt)])


def sensors(traj, rate=RATE, seed=1, gyro_std=0.002, accel_std=0.05, bias=BIAS):
    """Sample the trajectory at ``rate``: gyro, accelerometer, quantised encoders."""
    fine = traj['t'][1] - traj['t'][0]
    step = int(round(1.0 / (rate * fine)))
    k = slice(0, None, step)
    s = {name: val[k] for name, val in traj.items()}
    rng = np.random.default_rng(seed)
    n = s['t'].size
    phi = s['phi']
    gyro = np.stack([-np.sin(phi) * s['delta_dot'], s['phi_dot'],
                     np.cos(phi) * s['delta_dot']], axis=1)
    gyro += np.asarray(bias) + gyro_std * rng.standard_normal((n, 3))
    # the plant's accelerometer model (checked against finite differences of a 3-D
    # trajectory in test_sim_maths.py), not the estimator's own compensation formula
    state = np.stack([s['x'], s['v'], phi, s['phi_dot'], s['delta'], s['delta_dot']], axis=1)
    deriv = np.stack([s['v'], s['a'], s['phi_dot'], s['phi_ddot'], s['delta_dot'],
                      s['delta_ddot']], axis=1)
    accel = specific_force(state, deriv, H_IMU, G) + accel_std * rng.standard_normal((n, 3))
    # document 003 eq. (1): chassis-relative = ground-referenced wheel angle - pitch
    ground_L = (s['x'] - 0.5 * TRACK * s['delta']) / R_WHEEL
    ground_R = (s['x'] + 0.5 * TRACK * s['delta']) / R_WHEEL
    q = 2 * np.pi / TICKS
    wheels = np.floor(np.stack([ground_L - phi, ground_R - phi], axis=1) / q) * q
    s.update(gyro=gyro, accel=accel, wheels=wheels)
    return s


def run(s, **overrides):
    kwargs = dict(wheel_radius=R_WHEEL, track=TRACK, imu_height=H_IMU, gravity=G)
    kwargs.update(overrides)
    cfg = EstimatorConfig(**kwargs)
    est = StateEstimator(cfg)
    out = []
    for k in range(s['t'].size):
        dt = None if k == 0 else s['t'][k] - s['t'][k - 1]
        out.append(est.update(s['gyro'][k], s['accel'][k], s['wheels'][k], dt))
    return out


@pytest.fixture(scope='module')
def drive():
    s = sensors(trajectory())
    return s, run(s)


def _rms(e):
    return float(np.sqrt(np.mean(np.square(e))))


def _imu(phi, x_ddot=0.0):
    """Specific force of the plant's accelerometer model at rest pitched by ``phi``."""
    state = np.array([0.0, 0.0, phi, 0.0, 0.0, 0.0])
    accel = np.array([0.0, x_ddot, 0.0, 0.0, 0.0, 0.0])
    return specific_force(state, accel, 0.1, G)


def test_accel_pitch_sign_rep103():
    # leaning forward (rotation about +y) tilts the accelerometer's x axis down
    phi = 0.3
    fx, _, fz = _imu(phi)
    assert fx == pytest.approx(-G * math.sin(phi))
    assert accel_pitch(fx, fz, 0.0, G) == pytest.approx(phi)
    # a known base acceleration is removed: lean atan(a/g) reads level uncompensated
    a = 2.0
    phi = math.atan(a / G)
    fx, _, fz = _imu(phi, a)
    assert accel_pitch(fx, fz, 0.0, G) == pytest.approx(0.0, abs=1e-12)
    assert accel_pitch(fx, fz, a, G) == pytest.approx(phi)


def test_pitch_and_bias(drive):
    s, out = drive
    phi = np.array([e.phi for e in out])
    err = phi - s['phi']
    assert _rms(err) < 0.005
    assert _rms(err[s['t'] > 2.0]) < 0.0015
    b_y = np.array([e.gyro_bias[0] for e in out])
    assert abs(b_y[-1] - BIAS[1]) < 0.003
    # the pitch rate is the bias-corrected gyro
    rate_err = np.array([e.phi_dot for e in out]) - s['phi_dot']
    assert _rms(rate_err[s['t'] > 2.0]) < 0.006


def test_compensation_matters(drive):
    # the accelerometer as a plain inclinometer is fooled by the base acceleration, and
    # a wrong IMU mount height (tangential/centripetal terms) costs accuracy: the filter
    # must model both to reach its accuracy
    s, out = drive
    good = _rms(np.array([e.phi for e in out[400:]]) - s['phi'][400:])
    inclinometer = np.array([accel_pitch(a[0], a[2], 0.0, G) for a in s['accel']])
    assert good < 0.05 * _rms(inclinometer - s['phi'])
    for h in (0.0, 2 * H_IMU):
        wrong = run(s, imu_height=h)
        assert good < 0.3 * _rms(np.array([e.phi for e in wrong[400:]]) - s['phi'][400:])


def test_yaw_and_yaw_rate(drive):
    s, out = drive
    delta = np.array([e.delta for e in out])
    assert _rms(delta - s['delta']) < 0.02
    assert abs(delta[-1] - 2.0) < 0.02                # 1 rad/s for 2 s
    b_z = out[-1].gyro_bias[1]
    assert abs(b_z - BIAS[2]) < 0.005
    rate_err = np.array([e.delta_dot for e in out]) - s['delta_dot']
    assert _rms(rate_err) < 0.01


def test_travel_and_world_position(drive):
    s, out = drive
    x = np.array([e.x for e in out])
    v = np.array([e.x_dot for e in out])
    assert _rms(x - s['x']) < 0.002
    assert _rms(v - s['v']) < 0.02
    assert x[-1] == pytest.approx(s['x'][-1], abs=0.003)
    # integrate the truth along the true heading (document 003, eq. 4)
    fine = trajectory()
    X = _cum(fine['v'] * np.cos(fine['delta']), fine['t'][1])
    Y = _cum(fine['v'] * np.sin(fine['delta']), fine['t'][1])
    assert out[-1].X == pytest.approx(X[-1], abs=0.01)
    assert out[-1].Y == pytest.approx(Y[-1], abs=0.01)
    assert Y[-1] > 0.3                                # a left (CCW) turn moves to +Y


def test_covariances(drive):
    s, out = drive
    for e in (out[0], out[len(out) // 2], out[-1]):
        for cov in (e.pose_covariance, e.twist_covariance):
            assert cov.shape == (6, 6)
            assert np.all(np.linalg.eigvalsh(cov) > 0)
    # the pitch and bias variances shrink from their priors; dead-reckoned X, Y grow
    assert out[-1].pose_covariance[4, 4] < 0.25 * out[0].pose_covariance[4, 4]
    assert out[-1].twist_covariance[4, 4] < 0.1 * out[0].twist_covariance[4, 4]
    assert out[-1].pose_covariance[0, 0] > out[10].pose_covariance[0, 0]
    # the pitch variance is of the right order, on the safe side (the tuning inflates
    # the accelerometer noise for unmodelled effects the synthetic data do not have)
    err = np.array([e.phi for e in out[400:]]) - s['phi'][400:]
    std = np.sqrt([e.pose_covariance[4, 4] for e in out[400:]])
    assert 0.05 < _rms(err) / _rms(std) < 1.5


def test_bad_input_leaves_filter_untouched():
    est = StateEstimator(EstimatorConfig(wheel_radius=R_WHEEL, track=TRACK, imu_height=H_IMU))
    e0 = est.update([0, 0, 0], [0, 0, G], [0, 0], None)
    with pytest.raises(ValueError, match='non-finite'):
        est.update([0, math.nan, 0], [0, 0, G], [0, 0], 0.005)
    with pytest.raises(ValueError, match='expected'):
        est.update([0, 0], [0, 0, G], [0, 0], 0.005)
    assert est.count == 1 and est.last is e0
    with pytest.raises(ValueError, match='wheel_radius'):
        EstimatorConfig(wheel_radius=0.0, track=TRACK, imu_height=H_IMU)


def test_compensation_formula_matches_the_plants_accelerometer():
    """The estimator's compensation inverts the plant's IMU model: with the IMU's own
    forward acceleration a_f and G = g - its vertical acceleration, accel_pitch recovers
    the pitch from the plant's specific force."""
    rng = np.random.default_rng(7)
    state = rng.normal(size=(200, 6))
    state[:, 2] = rng.uniform(-1.2, 1.2, 200)
    deriv = rng.normal(size=(200, 6))
    f = specific_force(state, deriv, H_IMU, G)
    phi, phi_dot, delta_dot = state[:, 2], state[:, 3], state[:, 5]
    s, c = np.sin(phi), np.cos(phi)
    a_f = deriv[:, 1] + H_IMU * (c * deriv[:, 3] - s * phi_dot ** 2) - H_IMU * s * delta_dot ** 2
    G_k = G - H_IMU * (s * deriv[:, 3] + c * phi_dot ** 2)
    got = [accel_pitch(f[i, 0], f[i, 2], a_f[i], G_k[i]) for i in range(len(phi))]
    np.testing.assert_allclose(got, phi, rtol=0, atol=1e-12)


def _slip_run(keeps: bool, gyro_range: float = 0.0, clip_at: int | None = None):
    """A robot at rest pitched 0.02 rad; at sample 300 its wheels spin 3 rad ahead (a slip)
    while the base accelerates at 1.5 m/s^2 (what the accelerometer sees mid-slip): the
    estimate before and at the restart, and the restart's estimate."""
    cfg = EstimatorConfig(wheel_radius=R_WHEEL, track=TRACK, imu_height=H_IMU,
                          slip_keeps_pitch=keeps, gyro_range=gyro_range)
    est = StateEstimator(cfg)
    phi, dt = 0.02, 1 / RATE
    still, slipping = _imu(phi).tolist(), _imu(phi, x_ddot=1.5).tolist()
    before = None
    for k in range(302):
        rate = gyro_range if k == clip_at else BIAS[1]
        gyro = [BIAS[0], rate, BIAS[2]]
        wheels = [0.0, 0.0] if k < 300 else [3.0, 3.0]
        e = est.update(gyro, slipping if k >= 300 else still, wheels, None if k == 0 else dt)
        if e.reinitialised and k >= 300:
            return before, gyro, e, est
        before = e
    raise AssertionError('no restart')


def test_a_slip_restart_keeps_the_gyro_pitch_and_restarts_the_travel():
    """The encoders jump (outside the gate twice) while the IMU is consistent: with
    filter.slip_keeps_pitch the restart's pitch is the gyro's one-period prediction
    ``phi + (omega_y - b_y) dt`` to 1e-12 and the travel is the encoders' (``x = r theta +
    r phi``, document 003 eq. 1), its variance and the IMU's speed kept; without it the
    accelerometer's pitch, off by about a / g = 0.15 rad."""
    before, gyro, e, est = _slip_run(True)
    assert est.reinitialisations == 1 and 'travel' in est.reinit_reason
    predicted = before.phi + (gyro[1] - before.gyro_bias[0]) / RATE
    assert e.phi == pytest.approx(predicted, abs=1e-12)
    assert abs(e.phi - 0.02) < 2e-3
    assert e.gyro_bias[0] == before.gyro_bias[0]
    assert e.x == pytest.approx(R_WHEEL * 3.0 + R_WHEEL * e.phi, abs=1e-12)
    assert e.x_dot == pytest.approx(before.x_dot + 1.5 / RATE, abs=2e-3)   # the IMU's speed
    # the pitch's variance is its prediction's: no jump to a prior (ReinitWatch's 2x)
    assert before.pitch_variance <= e.pitch_variance < 1.01 * before.pitch_variance
    _, _, old, _ = _slip_run(False)
    assert old.phi == pytest.approx(0.02 - math.atan(1.5 / G), abs=2e-3)


def test_a_slip_restart_after_a_clipped_gyro_takes_the_accelerometer_pitch():
    """One sample at the gyro's range since the start (a range of 0.05 rad/s: one such
    sample does not trip the gate itself): the gyro has lost pitch, the restart takes the
    accelerometer's as before."""
    _, _, e, _ = _slip_run(True, gyro_range=0.05, clip_at=100)
    _, _, old, _ = _slip_run(False, gyro_range=0.05, clip_at=100)
    assert e.phi == old.phi
    assert abs(e.phi - (0.02 - math.atan(1.5 / G))) < 2e-3
