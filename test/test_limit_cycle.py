"""Limit cycles from backlash (mip_control/analysis/limit_cycle.py, gear_balance.py).

Oracles: a sampled sinusoid's amplitude and frequency; python-control's describing
function of a friction-dominated backlash (``control.friction_backlash_nonlinearity``)
against the limit cycle of the same loop simulated step by step with that very
nonlinearity (the describing function's own hypothesis: a low-pass linear part,
``K / (s (s + 1)^2)``); the backlash loop of the balance controller closes, without
backlash, on the design's closed-loop poles. The rotor in the gap against its closed form
(undamped, a sinusoidal drive) and a fine stepping; the loop's linear part, measured on
the ClosedLoop, against the model without its rotors; the harmonic balance against the
transporter's simulated cycle (one run, and one measured loop, per module), and its
``K = 1`` against python-control's describing-function crossing.
"""
from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from mip_control.analysis.gear_balance import (
    GearLoop,
    band_amplitude,
    describing_function_cycle,
    gear_balance,
    gear_loop_response,
    impact_specific_force,
    rotor_in_gap,
)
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


QUIET = ['sensors.gyro_noise_std=0', 'sensors.accel_noise_std=0', 'sensors.gyro_bias=[0,0,0]',
         'sensors.encoder_ticks_per_rev=0']
PLAY = 0.02                                     # rad of free play at the wheel


def test_band_amplitude_of_a_tone_beside_others():
    t = np.arange(0.0, 60.0, 0.005)
    x = (0.3 * np.sin(2 * math.pi * 1.95 * t + 0.2) + 0.5 * np.sin(2 * math.pi * 0.17 * t)
         + 0.1 * np.sin(2 * math.pi * 6.0 * t) + 0.2)
    assert band_amplitude(t, x, 1.95) == pytest.approx(0.3, rel=0.02)
    assert band_amplitude(t, x, 0.17, width=0.5, segment=40.0) == pytest.approx(0.5, rel=0.02)


def test_the_gear_balance_refuses_bad_input():
    loop = GearLoop(np.array([1.0, 10.0]), np.ones(2, complex), np.zeros(2, complex),
                    np.ones(2, complex), 0.025, 0.013, 5.6, 0.005)
    with pytest.raises(ValueError, match='backlash'):
        gear_balance(loop, 0.0)
    with pytest.raises(ValueError, match='levels'):
        gear_balance(loop, 0.02, levels=[2, 4])
    with pytest.raises(ValueError, match='outside the measured'):
        loop.at([0.5])
    with pytest.raises(ValueError, match='inertia'):
        rotor_in_gap([0.1], 1.0, 0.0, 0.01, 0.02)


def test_the_rotor_in_the_gap_against_its_closed_form():
    """Undamped, ``tau = T sin(w t)``: the rotor leaves the rear wall at ``t = 0``, flies
    ``g = -b/2 + T/(J w^2) (w t - sin w t)``, hits the front wall at ``w t_i - sin w t_i =
    J w^2 b / T`` with ``g' = T/(J w) (1 - cos w t_i)`` (the impulse ``J g'``), is pressed
    there until ``T sin`` turns at ``w t = pi``; then the mirror image."""
    from scipy.optimize import brentq
    J, b, w = 0.025, 0.02, 2 * math.pi * 2.0
    for beta in (0.5, 1.0, 3.0, 10.0):                 # beta = T / (J w^2 b)
        T = beta * J * w * w * b
        th = brentq(lambda x: x - math.sin(x) - 1.0 / beta, 1e-9, math.pi)
        period = 2 * math.pi / w
        P1 = 4.0 / period * J * T / (J * w) * (1 - math.cos(th)) * np.exp(-1j * th)
        contact = (-0.25 * (1 - math.cos(2 * th))
                   - 0.5j * (math.pi - th + 0.5 * math.sin(2 * th))) / w
        F1 = P1 + 4.0 / period * T * contact
        gear = rotor_in_gap([-1j * T], w, J, 0.0, b)
        assert gear.F[0, 0] == pytest.approx(F1, rel=3e-4)
        assert gear.P[0, 0] == pytest.approx(P1, rel=3e-4)
        assert gear.free[0] == pytest.approx(th / math.pi, abs=1e-4)


def _stepped_gear(tau, w, J, c, b, n=20000, periods=3):
    """The rotor stepped finely (explicit Euler): a wall stops it (impulse ``J v``) and
    holds it while pressed; the odd harmonics of the torque on the wheel."""
    orders = 2 * np.arange(len(tau)) + 1
    dt, h = 2 * math.pi / w / n, b / 2
    t = (np.arange(n) + 0.5) * dt
    drive = (np.exp(1j * np.outer(w * t, orders)) @ np.asarray(tau)).real
    down = np.exp(-1j * np.outer(orders, w * t)) * 2.0 / n
    g, v, wall, F = -h, 0.0, -1.0, np.zeros(n)
    for _ in range(periods):
        for i in range(n):
            q, kick = drive[i], 0.0
            if wall * q < 0:
                wall = 0.0
            if wall == 0.0:
                v += dt * (q - c * v) / J
                g += dt * v
                if abs(g) >= h:
                    s = math.copysign(1.0, g)
                    g, kick, v = s * h, J * v, 0.0
                    wall = s if s * q >= 0 else 0.0
            F[i] = (q if wall != 0.0 else 0.0) + kick / dt
    return down @ F


@pytest.mark.parametrize('c, tau', [(0.5, [-0.1j]), (0.5, [0.3, 0.1 - 0.05j, 0.05j]),
                                    (0.013, [0.3, 0.1 - 0.05j, 0.05j])])
def test_the_rotor_in_the_gap_against_a_fine_stepping(c, tau):
    J, b, w = 0.025, 0.02, 2 * math.pi * 2.0
    gear = rotor_in_gap(tau, w, J, c, b)
    reference = _stepped_gear(tau, w, J, c, b)
    np.testing.assert_allclose(gear.F[0], reference, rtol=0, atol=2e-3 * abs(reference[0]))


def test_the_impacts_specific_force_is_the_models_own():
    """``d_a`` against the model's own accelerations with the rotor taken out
    (``drive.J_m = 0``) under one N m on each wheel: ``x'' + h phi''``."""
    from mip_control.models.twsbt import TwsbtModel
    model = ClosedLoop.from_config(load_config('twsbt.yaml')).plant_model
    params = dict(model.params, **{'drive.J_m': 0.0})
    rho, h = params['drive.rho'], 0.1
    x_dd, phi_dd, _ = TwsbtModel(params).accelerations(np, 0.0, 0.0, 0.0, 0.0, rho, rho)
    assert impact_specific_force(model, h) == pytest.approx(x_dd + h * phi_dd, rel=1e-12)
    mip = ClosedLoop.from_config(load_config('mip.yaml')).plant_model
    with pytest.raises(ValueError, match='torque-driven'):
        impact_specific_force(mip, h)


@pytest.fixture(scope='module')
def transporter_cycle():
    """The transporter's backlash cycle, simulated once: noise off, ``PLAY`` of free play,
    set down at 0.02 rad, armed, 80 s; from 20 s on, per control period: the command,
    the wheel's angle relative to the body (the encoders), the motor's, the gap, free."""
    loop = ClosedLoop.from_config(load_config('twsbt.yaml', QUIET + [
        f'plant_sim.drive.backlash={PLAY}', 'plant_sim.initial_state.phi=0.02']), record=False)
    while not loop.request_arm(True)[0]:
        loop.advance(loop.t + 0.05)
    bk, r = loop.plant.drive.bk, loop.plant_model.wheel_radius
    rows = []
    while loop.t < 80.0:
        loop.step()
        s = loop.plant.state
        rows.append((loop.t, loop.plant.u_applied[0], s[0] / r - s[2], bk.motor_angle[0], bk.gap[0],
                     float(bk.free[0])))
    rows = np.array(rows)
    rows = rows[rows[:, 0] >= 20.0]
    return dict(zip(('t', 'u', 'theta', 'motor', 'gap', 'free'), rows.T))


@pytest.mark.slow
def test_the_transporters_slow_wander_amplitude_as_its_encoder_loop_predicts(transporter_cycle):
    """The friction backlash (python-control) between the wheel and the encoders, on the
    loop measured on itself (estimator and all), against the motor angle's 0.05-1 Hz band:
    the amplitude within 30 %. That band is the cycle's slow, broadband wander (no line:
    docs/real_robot.md); its frequency is not predicted (0.28 Hz)."""
    from scipy.signal import welch
    freqs = np.geomspace(0.15, 0.5, 8)                 # Hz, about the wander (0.175-0.28)
    _, H = encoder_loop_response(load_config('twsbt.yaml', QUIET), freqs, cycles=3)
    cycles = predict(H, PLAY, omega=2 * math.pi * np.geomspace(freqs[0], freqs[-1], 600))
    assert cycles
    amplitude, frequency = cycles[-1]
    x = transporter_cycle['motor']
    f, P = welch(x - x.mean(), fs=200.0, nperseg=4000)
    band = (f > 0.05) & (f < 1.0)
    measured = math.sqrt(2.0 * np.sum(P[band]) * (f[1] - f[0]))   # the band's tone amplitude
    assert amplitude == pytest.approx(measured, rel=0.30)
    assert 1.0 * PLAY < measured < 3.0 * PLAY
    assert 0.1 < frequency < 0.5


def _check_the_wheel_against_the_model_without_its_rotor(gear_loop):
    """The measured ``Theta / F`` (what the loop's split into ``tau`` and ``F`` rests on)
    against the model's ``[x, phi]`` without the rotors driven by ``F`` on each wheel,
    ``(-w^2 M' - diag(0, m g L)) q = [2/r, -2] F``, ``theta = x / r - phi``: within 2 %
    to 40 Hz, 5 % to 50 Hz (towards the Nyquist frequency, 100 Hz, the hold and the
    sampling part it from a continuous response)."""
    from mip_control.models.twsbt import TwsbtModel
    model = ClosedLoop.from_config(load_config('twsbt.yaml')).plant_model
    bare = TwsbtModel(dict(model.params, **{'drive.J_m': 0.0}))
    M, dfdq, _, _ = bare.mechanical_linearization(0.0)
    r = model.wheel_radius
    for f, wheel in zip(gear_loop.freqs, gear_loop.wheel):
        w = 2 * math.pi * f
        q = np.linalg.solve(-w * w * M[:2, :2] - np.diag([0.0, dfdq[1, 1]]), [2 / r, -2.0])
        assert wheel == pytest.approx(q[0] / r - q[1], rel=0.02 if f <= 40 else 0.05), f
    assert gear_loop.inertia == pytest.approx(
        model.params['drive.J_m'] / model.params['drive.rho'] ** 2, rel=1e-12)


@pytest.mark.slow
def test_the_harmonic_balance_predicts_the_transporters_backlash_cycle(transporter_cycle):
    """The cycle (the line of the command's spectrum, 1.95 Hz, which every signal shares)
    against the harmonic balance of the rotor in the gap on the loop measured on itself
    (1-50 Hz; one measurement for every check here, the first: the loop moves the wheel
    as the model without its rotors): with the odd harmonics to 50 Hz, the frequency
    within 20 % and the first harmonics of the command, the wheel's and the motor's angles
    and the gap within 30 % of the measured line's (its band, +-20 %); the describing
    function (one harmonic) has the frequency but not the amplitudes: the command's jumps
    after each impact, which only the harmonics carry, push the rotor off its wall again.
    Its ``K = 1`` two ways: Newton's method, and ``control.describing_function_response``
    with the gear's ``N`` taken at one frequency at a time (python-control's ``N`` is
    static) until the crossing's frequency is it. Without ``G_a`` (the accelerometer's
    blindness to the impacts) the describing function's cycle is another (about 4 Hz)."""
    gear_loop = gear_loop_response(load_config('twsbt.yaml', QUIET), np.geomspace(1.0, 50.0, 32))
    _check_the_wheel_against_the_model_without_its_rotor(gear_loop)
    run = transporter_cycle
    measured = oscillation(run['t'], run['u']).frequency
    assert 1.5 < measured < 2.5
    band = {name: band_amplitude(run['t'], run[name], measured)
            for name in ('u', 'theta', 'motor', 'gap')}
    cycles = gear_balance(gear_loop, PLAY)
    df, cycle = cycles[0], cycles[-1]
    assert (df.harmonics, cycle.harmonics) == (1, 12)
    assert cycle.frequency == pytest.approx(measured, rel=0.20)
    assert df.frequency == pytest.approx(measured, rel=0.20)
    for name, value in band.items():
        assert cycle.amplitude(name) == pytest.approx(value, rel=0.30), name
    assert cycle.free == pytest.approx(float(np.mean(run['free'])), abs=0.1)
    assert df.amplitude('theta') < 0.5 * band['theta']
    A, f = describing_function_cycle(gear_loop, PLAY)
    assert f == pytest.approx(df.frequency, rel=1e-3)
    assert A == pytest.approx(abs(df.tau[0]), rel=1e-2)
    # the accelerometer's blindness to the impacts is part of the loop: without it (an
    # accelerometer that saw each impulse) the describing function has another cycle
    import dataclasses
    seeing = dataclasses.replace(gear_loop, G_a=np.zeros_like(gear_loop.G_a))
    assert gear_balance(seeing, PLAY, harmonics=1)[0].frequency > 1.5 * measured
    # homogeneous in the play: twice the play, the same frequency, twice every amplitude
    double = gear_balance(gear_loop, 2 * PLAY, levels=[1, 2, 4, 7, 10, 12])[-1]
    assert double.frequency == pytest.approx(cycle.frequency, rel=1e-6)
    assert double.amplitude('theta') == pytest.approx(2 * cycle.amplitude('theta'), rel=1e-6)
