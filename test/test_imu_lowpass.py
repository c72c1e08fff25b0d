"""The IMU's on-chip digital low-pass (``sensors.gyro_lowpass_hz``, ``accel_lowpass_hz``).

Oracles: the sampled first-order filter ``y_k = y_{k-1} + a (x_k - y_{k-1})``, ``a = 1 -
exp(-2 pi f_c T)`` -- its step response ``1 - (1 - a)^k``, its frequency response ``a / (1
- (1 - a) e^{-j w T})``, the variance ``a / (2 - a)`` of white noise through it -- robot k
of a batch against its one-robot simulator, and the refusal of a corner above Nyquist.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from mip_control.config import load_config
from mip_control.parameters.spec import ParameterError
from mip_sim.sensors import SensorConfig, Sensors, check_lowpass, lowpass_gain
from mip_sim.simulator import Simulator

G = 9.81
T = 0.005                                   # 200 Hz
QUIET = dict(imu_height=0.0, gyro_noise_std=0.0, accel_noise_std=0.0, encoder_ticks_per_rev=0.0)


def _sensors(**kw):
    return Sensors(SensorConfig(**{**QUIET, **kw}), 0.1, 0.4, G, T, seed=3)


def _pitch_rate(rate):
    return np.array([0.0, 0.0, 0.0, rate, 0.0, 0.0])


def test_the_gain_is_one_minus_the_exponential_of_the_corner():
    assert lowpass_gain(20.0, T) == pytest.approx(1 - math.exp(-2 * math.pi * 20 * T),
                                                  rel=1e-15)
    assert lowpass_gain(0.0, T) == 1.0


@pytest.mark.parametrize('fc', [5.0, 20.0, 98.0])
def test_the_filtered_gyro_and_accelerometer_step_as_1_minus_1_minus_a_to_the_k(fc):
    """Noise off: at rest for the first sample (the state starts there), then a unit step
    of pitch rate and of forward acceleration: after ``k`` samples of the step the gyro's y
    axis reads ``1 - (1 - a)^k`` and the accelerometer's x axis ``1 - (1 - a)^k`` (its z
    axis ``g`` throughout, no start transient; the IMU on the axle)."""
    a = lowpass_gain(fc, T)
    s = _sensors(gyro_lowpass_hz=fc, accel_lowpass_hz=fc)
    first = s.sample(0, _pitch_rate(0.0), np.zeros(6))
    assert list(first.gyro) == [0.0, 0.0, 0.0] and first.accel[2] == G
    step = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    for k in range(1, 200):
        m = s.sample(k, _pitch_rate(1.0), step)
        want = 1 - (1 - a) ** k
        assert abs(m.gyro[1] - want) < 1e-12
        assert abs(m.accel[0] - want) < 1e-12
        assert m.accel[2] == pytest.approx(G, abs=1e-12)


def test_off_the_reading_is_the_raw_sample():
    """0 (the default) is a pass-through: the step appears in one sample."""
    s = _sensors()
    assert s.lowpass == {'gyro_lowpass_hz': None, 'accel_lowpass_hz': None}
    s.sample(0, _pitch_rate(0.0), np.zeros(6))
    assert s.sample(1, _pitch_rate(1.0), np.zeros(6)).gyro[1] == 1.0


@pytest.mark.parametrize('fc,f', [(20.0, 5.0), (20.0, 20.0), (10.0, 60.0), (80.0, 40.0)])
def test_a_sinusoid_passes_with_the_discrete_first_order_gain_and_phase(fc, f):
    """A pitch rate ``sin(w t)``: after the transient the reading is ``|H| sin(w t +
    arg H)`` with ``H = a / (1 - (1 - a) e^{-j w T})`` (least squares over whole cycles),
    gain and phase within 1 %; the continuous filter ``1 / (1 + j f / f_c)`` differs
    (where ``f`` is not small against the sample rate) by more than the tolerance."""
    a = lowpass_gain(fc, T)
    w = 2 * math.pi * f
    s = _sensors(gyro_lowpass_hz=fc)
    n = 4000
    t = np.arange(n) * T
    y = np.array([s.sample(k, _pitch_rate(math.sin(w * tk)), np.zeros(6)).gyro[1]
                  for k, tk in enumerate(t)])
    keep = slice(1000, n)                       # (1 - a)^1000 is far below 1e-12
    basis = np.stack([np.sin(w * t[keep]), np.cos(w * t[keep])], axis=1)
    (p, q), *_ = np.linalg.lstsq(basis, y[keep], rcond=None)
    gain, phase = math.hypot(p, q), math.atan2(q, p)
    H = a / (1 - (1 - a) * np.exp(-1j * w * T))
    assert gain == pytest.approx(abs(H), rel=0.01)
    assert phase == pytest.approx(np.angle(H), rel=0.01)
    continuous = 1 / (1 + 1j * f / fc)
    if f >= 20.0:
        assert abs(phase - np.angle(continuous)) > 0.01 * abs(np.angle(H))


@pytest.mark.slow
@pytest.mark.parametrize('fc', [5.0, 30.0])
def test_white_noise_through_the_filter_has_std_sigma_sqrt_a_over_2_minus_a(fc):
    """The std the user sets is the one before the filter (the chip filters its own noise):
    over 40000 seeded samples at rest the gyro and accelerometer std are ``sigma sqrt(a /
    (2 - a))`` within 3 %, and the same seed draws the same noise as without the filter."""
    a = lowpass_gain(fc, T)
    n = 40000

    def readings(corner):
        s = Sensors(SensorConfig(gyro_noise_std=0.01, accel_noise_std=0.2,
                                 gyro_lowpass_hz=corner, accel_lowpass_hz=corner),
                    0.1, 0.4, G, T, seed=11)
        return np.array([[*m.gyro, *m.accel] for m in
                         (s.sample(k, np.zeros(6), np.zeros(6)) for k in range(n))])
    raw, filtered = readings(0.0), readings(fc)
    ratio = math.sqrt(a / (2 - a))
    np.testing.assert_allclose(raw[:, :3].std(axis=0), 0.01, rtol=0.03)
    np.testing.assert_allclose(filtered[:, :3].std(axis=0), 0.01 * ratio, rtol=0.03)
    np.testing.assert_allclose(filtered[:, 3:].std(axis=0), 0.2 * ratio, rtol=0.03)
    # the filter applied offline to the unfiltered readings gives the filtered ones
    y = raw[0].copy()
    for k in range(1, 50):
        y = y + a * (raw[k] - y)
    np.testing.assert_allclose(filtered[49], y, rtol=0, atol=1e-12)


def _snapshot(*sets):
    return load_config('mip.yaml', list(sets)).node_params('plant_sim')


@pytest.mark.parametrize('extra', [
    [{}, {'sensors.gyro_lowpass_hz': 20.0},
     {'sensors.gyro_lowpass_hz': 42.0, 'sensors.accel_lowpass_hz': 7.5, 'sensors.latency': 0.01}],
    [{'sensors.gyro_lowpass_hz': 5.0, 'sensors.accel_lowpass_hz': 100.0},
     {'sensors.gyro_lowpass_hz': 60.0, 'sensors.accel_lowpass_hz': 3.0}],
], ids=['mixed', 'all-filtered'])
def test_robot_k_of_n_filters_as_its_one_robot_simulator_bit_for_bit(extra):
    """A batch with the filters off, gyro only, both (different corners), or every robot
    filtered: every sample of robot k is its one-robot Simulator's, bit for bit, across a
    plant reset."""
    base = _snapshot()
    snaps = [{**base, **e, 'seed': k} for k, e in enumerate(extra)]
    batch, singles = Simulator(snaps), [Simulator(s) for s in snaps]
    rng = np.random.default_rng(5)

    def compare():
        m = batch.sample()
        for k, one in enumerate(singles):
            o = one.sample()
            for got, want in ((m.gyro, o.gyro), (m.accel, o.accel),
                              (m.wheel_pos, o.wheel_pos), (m.wheel_vel, o.wheel_vel)):
                assert [float(v[k]) for v in got] == list(want)
    for step in range(120):
        if step == 60:
            for sim in (batch, *singles):
                sim.reset(sim.plant.state * 0.5)
        u = rng.uniform(-6, 6)
        for sim in (batch, *singles):
            sim.plant.set_command((u, u))
            sim.plant.step_control_period()
        compare()


def test_a_plant_reset_restarts_the_filter_at_the_first_sample():
    """After a reset the first reading is the raw sample (no state carried over)."""
    quiet = ['sensors.gyro_noise_std=0', 'sensors.accel_noise_std=0',
             'sensors.gyro_bias=[0, 0, 0]', 'ground_pitch_limit=4.0']
    filtered = Simulator({**_snapshot(*quiet, 'sensors.gyro_lowpass_hz=2'),
                          'initial_state.phi': 0.3})
    raw = Simulator({**_snapshot(*quiet), 'initial_state.phi': 0.3})
    for sim in (filtered, raw):
        sim.sample()
        for _ in range(30):                         # falling: the pitch rate grows
            sim.plant.step_control_period()
    lagging = filtered.sample().gyro[1]
    assert abs(lagging) < 0.5 * abs(raw.sample().gyro[1])
    state = raw.plant.state.copy()
    for sim in (filtered, raw):
        sim.reset(state)
    assert filtered.sample().gyro == raw.sample().gyro


def test_the_nyquist_corner_itself_is_taken():
    """A corner at the Nyquist frequency of the sample rate passes the check (the corners
    above it, below 0, and the loop's and ``mip run --set``'s refusals of them:
    test_ground_imu.py's ``test_bad_ground_and_imu_are_refused_in_one_line``)."""
    check_lowpass(_snapshot('sensors.gyro_lowpass_hz=100', 'sensors.accel_lowpass_hz=100'))


@pytest.mark.slow
def test_plant_sim_refuses_a_corner_above_nyquist(ros_context, repo_root):
    """The node refuses at start-up with the same line (run_node: exit status 2)."""
    from rclpy.parameter import Parameter

    from mip_sim.plant_sim import PlantSimNode
    with pytest.raises(ParameterError, match=r"'sensors.gyro_lowpass_hz' \(150 Hz\)"):
        PlantSimNode(context=ros_context, cli_args=[
            '--ros-args', '--params-file', str(repo_root / 'config' / 'mip.yaml')],
            parameter_overrides=[Parameter('sensors.gyro_lowpass_hz', value=150.0)])
