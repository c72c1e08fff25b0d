"""Limit cycles from backlash (mip_control/analysis/limit_cycle.py).

Oracles: a sampled sinusoid's amplitude and frequency; python-control's describing
function of a friction-dominated backlash (``control.friction_backlash_nonlinearity``)
against the limit cycle of the same loop simulated step by step with that very
nonlinearity (the describing function's own hypothesis: a low-pass linear part,
``K / (s (s + 1)^2)``); the backlash loop of the balance controller closes, without
backlash, on the design's closed-loop poles.
"""
from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from mip_control.analysis.limit_cycle import (
    encoder_backlash_loop,
    encoder_loop_response,
    fourier_ratio,
    oscillation,
    predict,
)
from mip_control.config import load_config
from mip_sim.closed_loop import ClosedLoop


def test_oscillation_of_a_sampled_sinusoid():
    t = np.arange(0.0, 30.0, 0.005)
    x = 0.3 + 0.02 * np.sin(2 * math.pi * 1.7 * t + 0.4) + 0.5 * np.exp(-5 * t)
    o = oscillation(t, x, after=5.0)
    assert o.frequency == pytest.approx(1.7, rel=2e-3)
    assert o.crossing_frequency == pytest.approx(1.7, rel=1e-2)
    assert o.amplitude == pytest.approx(0.02, rel=1e-2)
    assert o.half_p2p == pytest.approx(0.02, rel=1e-3)
    assert o.tone == pytest.approx(0.02, rel=0.05)


def _simulate(H, b, steps, kick=1.0):
    """``x = -H y``, ``y = backlash(x)``, one sample at a time; ``(t, x)``."""
    F = ct.friction_backlash_nonlinearity(b)
    A, B, C = np.asarray(H.A), np.asarray(H.B)[:, 0], np.asarray(H.C)[0]
    s, x, out = np.zeros(A.shape[0]), kick, []
    for _ in range(steps):
        s = A @ s - B * F(x)
        x = float(C @ s)
        out.append(x)
    return np.arange(1, steps + 1) * H.dt, np.array(out)


@pytest.mark.parametrize('gain', [1.2, 1.6])
@pytest.mark.slow
def test_describing_function_predicts_the_simulated_backlash_cycle(gain):
    dt, b = 0.01, 0.2
    H = ct.sample_system(ct.ss(ct.tf([gain], [1.0, 2.0, 1.0, 0.0])), dt, 'zoh')
    t, x = _simulate(H, b, 40000)
    measured = oscillation(t, x, after=150.0)
    omega = np.geomspace(0.1, 10.0, 400)               # rad/s, around the cycle
    cycles = predict(H, b, omega=omega)
    assert cycles, 'no intersection'
    amplitude, frequency = cycles[-1]            # the larger: the stable cycle
    assert amplitude == pytest.approx(measured.amplitude, rel=0.30)
    assert frequency == pytest.approx(measured.frequency, rel=0.20)
    # the continuous loop gives the same cycle (python-control's frequency units)
    a_c, f_c = predict(ct.ss(ct.tf([gain], [1.0, 2.0, 1.0, 0.0])), b, omega=omega)[-1]
    assert f_c == pytest.approx(frequency, rel=0.05) and a_c == pytest.approx(amplitude, rel=0.1)


@pytest.mark.parametrize('name', ['twsbt.yaml', 'mip.yaml'])
def test_the_encoder_backlash_loop_is_the_controllers_own_law(name):
    """Closed without backlash (the encoders read ``theta``), ``H``'s realisation runs the
    balance law's own code on the ZOH plant, step for step."""
    import dataclasses

    from mip_control.control.reference import Reference
    loop = ClosedLoop.from_config(load_config(name))
    design, law = loop.balance.config.design, loop.balance.law
    r, dt = loop.design_model.wheel_radius, design.dt
    H = encoder_backlash_loop(design, r)
    A = np.asarray(H.A) - np.asarray(H.B) @ np.asarray(H.C)      # y = x = -H y
    ref = Reference(*[0.0] * len(dataclasses.fields(Reference)))
    law.reset()
    p = np.array([0.0, 0.0, 0.002, 0.0])
    previous = p[0] / r - p[2]
    s = np.array([*p, 0.0, previous])
    for _ in range(400):
        theta = p[0] / r - p[2]
        u = law.command(r * ((theta - previous) / dt + p[3]), p[2], p[3], ref, dt)
        p, previous = design.Ad @ p + design.Bd[:, 0] * u, theta
        s = A @ s
        np.testing.assert_allclose(s[:4], p, rtol=0, atol=1e-12)
        assert s[4] == pytest.approx(law.position_error, abs=1e-12)
    assert np.max(np.abs(np.linalg.eigvals(A))) <= 1.0 + 1e-9          # it balances


def test_fourier_ratio_is_the_frequency_response():
    H = ct.sample_system(ct.ss(ct.tf([2.0], [1.0, 0.7, 3.0])), 0.005, 'zoh')
    f = 0.4
    t = np.arange(0, 40000) * 0.005
    u = np.sin(2 * math.pi * f * t)
    y = ct.forced_response(H, t, u).outputs
    keep = (t >= 40.0) & (t < 40.0 + 60.0 / f)       # whole periods after the transient
    expected = complex(H(np.exp(2j * math.pi * f * 0.005)))
    assert fourier_ratio(t[keep], y[keep], u[keep], f) == pytest.approx(expected, rel=1e-3)


@pytest.mark.slow
def test_the_transporters_backlash_cycle_amplitude_as_its_loop_predicts():
    """The describing function of the loop measured on itself (estimator and all) against
    the simulated cycle of the motor angle (noise off, 0.02 rad of play): the amplitude
    within 30 %; the frequency is not met (docs/real_robot.md)."""
    from scipy.signal import welch
    quiet = ['sensors.gyro_noise_std=0', 'sensors.accel_noise_std=0',
             'sensors.gyro_bias=[0,0,0]', 'sensors.encoder_ticks_per_rev=0']
    freqs = np.geomspace(0.15, 0.5, 8)                 # Hz, about the cycle (0.175-0.28)
    _, H = encoder_loop_response(load_config('twsbt.yaml', quiet), freqs, cycles=3)
    b = 0.02
    cycles = predict(H, b, omega=2 * math.pi * np.geomspace(freqs[0], freqs[-1], 600))
    assert cycles
    amplitude, frequency = cycles[-1]
    loop = ClosedLoop.from_config(load_config('twsbt.yaml', quiet + [
        f'plant_sim.drive.backlash={b}', 'plant_sim.initial_state.phi=0.02']), record=False)
    while not loop.request_arm(True)[0]:
        loop.advance(loop.t + 0.05)
    angle = []
    while loop.t < 80.0:
        loop.step()
        angle.append(loop.plant.drive.bk.motor_angle[0])
    x = np.array(angle[int(20.0 * 200):])
    f, P = welch(x - x.mean(), fs=200.0, nperseg=4000)
    band = (f > 0.05) & (f < 1.0)
    measured = math.sqrt(2.0 * np.sum(P[band]) * (f[1] - f[0]))   # the band's tone amplitude
    assert amplitude == pytest.approx(measured, rel=0.30)
    assert 1.0 * b < measured < 3.0 * b
    assert 0.1 < frequency < 0.5
