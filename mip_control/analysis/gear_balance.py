"""The transporter's backlash cycle by harmonic balance, the rotor free in the gap (no rclpy).

The gear of :mod:`mip_sim.backlash` (document 003: the rotor's inertia ``J = J_m / rho^2``
on the wheel's motion relative to the body, eq. 13) is a *dynamic* nonlinearity: inside
the play ``b`` the rotor flies on its own, ``J g'' + c g' = tau`` for the gap
``g = theta_m - theta`` (``c = psi / rho^2``, eq. 6), driven by

    tau = k u - c theta' - J theta''

(``k = 1 / rho`` the wheel torque per unit command, eq. 16; ``theta = x / r - phi`` the
wheel's angle relative to the body, what the encoders read); at a wall it stops in an
inelastic impact, an impulse ``P = J g'`` into the wheel, and stays while ``tau`` pushes
it there, transmitting ``F = tau``. The rest of the loop is linear and is measured on the
loop itself (:func:`gear_loop_response`), broken at the gear: the torque ``F`` the gear
puts on the wheel moves wheel and body and, through the sensors, estimator and balance
law, makes ``u``, which acts on the rotor alone; so ``tau = G F + G_a P`` with

- ``G(jw)``: from the gear's torque to ``tau`` (estimator and all);
- ``G_a(jw)``: what the impacts' impulses do *besides*: the sampled accelerometer of
  :mod:`mip_sim.sensors` reads the acceleration of the smooth motion at the sample
  instants and never the impulse itself, so at each impact it misses
  ``d_a P delta(t)`` (:func:`impact_specific_force`), which the estimator's integrated
  speed then lacks. ``G_a = -k C_a d_a`` with ``C_a`` the command's response to the
  accelerometer's forward reading.

Harmonic balance (:func:`gear_balance`): a periodic cycle with half-wave symmetry
(``tau(t + T/2) = -tau(t)``, odd harmonics ``1, 3, .., 2K - 1``), the gear's response to
that ``tau`` computed exactly in time (:func:`rotor_in_gap`), the harmonics of ``F`` and
``P`` taken back through ``G`` and ``G_a``: ``G(n w) F_n + G_a(n w) P_n = tau_n`` for every
``n``, solved by Newton's method for the waveform and the frequency (the phase fixed by
``tau_1`` real). ``K = 1`` is the describing function of the gear, ``N(A, w)``: it depends
on the frequency as well as the amplitude, through ``beta = A / (J w^2 b)``. Larger ``K``
keeps what the commands' jumps after each impact (the gyro sees the body's kick at once)
do to the contact, which one harmonic cannot. The system is homogeneous in ``b`` (no
other nonlinearity): the frequency does not depend on it, every amplitude is linear in it.

What it assumes: the loop without the gap is linear (sensor noise off, no saturation, the
estimator's adaptive accelerometer weighting negligible at these accelerations); a
symmetric periodic cycle; the harmonics used within the measured frequencies (well below
the control rate's Nyquist frequency: the hold and the sampling make the loop's response
to a continuous signal ambiguous near it); both wheels alike (common mode); the wheel's
inertia seen by the impact infinite against the rotor's (the impulse ``J g'``; the wheel
side has about 23 times it); the rotor's free flight without the pitch acceleration's
share ``J phi''`` (under 1 % of ``tau / J``); ``tau`` constant over each of ``steps``
intervals of a period, the impacts located exactly within them.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

__all__ = ['GapHarmonics', 'rotor_in_gap', 'impact_specific_force', 'GearLoop',
           'gear_loop_response', 'GearCycle', 'gear_balance', 'describing_function_cycle',
           'band_amplitude']


@dataclass(frozen=True)
class GapHarmonics:
    """The odd harmonics ``1, 3, ..`` (complex, ``(..., K)``; ``x(t) = Re sum X_n e^{j n w t}``)
    of the gear's torque on the wheel ``F`` (the impulses included), of the impulses ``P``
    alone and of the gap ``g``; ``free``: the fraction of the period the rotor is in the
    gap."""

    F: np.ndarray
    P: np.ndarray
    gap: np.ndarray
    free: np.ndarray


def _flight(d0, v0, tau, t, a, J):
    """The rotor's free flight over ``t`` under a constant ``tau``: ``(g, g')`` of
    ``g'' + a g' = tau / J`` (``a = c / J``), written with ``phi_1(z) = (e^z - 1) / z`` and
    ``phi_2(z) = (e^z - 1 - z) / z^2`` so that it holds to rounding for any ``a t``."""
    z = -a * t
    small = np.abs(z) < 1e-2
    zs = np.where(small, 1.0, z)
    phi1 = np.where(small, 1.0 + z / 2 + z * z / 6 + z ** 3 / 24, np.expm1(zs) / zs)
    phi2 = np.where(small, 0.5 + z / 6 + z * z / 24 + z ** 3 / 120, (np.expm1(zs) - zs) / (zs * zs))
    acc = tau / J
    return d0 + v0 * t * phi1 + acc * t * t * phi2, v0 * np.exp(z) + acc * t * phi1


def rotor_in_gap(tau, omega, inertia: float, damping: float, backlash: float,
                 steps: int = 256, periods: int = 2) -> GapHarmonics:
    """The rotor in the gap driven by a periodic ``tau`` (module docstring).

    Parameters
    ----------
    tau : array_like, complex, ``(K,)`` or ``(B, K)``
        The odd harmonics of the drive ``tau`` (N m), ``B`` drives at once.
    omega : float or ``(B,)``
        The fundamental (rad/s).
    inertia, damping : float
        ``J`` (kg m^2) and ``c`` (N m s/rad, >= 0) at the wheel.
    backlash : float
        The play ``b`` (rad).
    steps, periods : int
        ``tau`` is held at its mid-interval value over ``steps`` intervals a period;
        ``periods`` periods from the rotor at rest on the rear wall, the last one
        analysed (each contact forgets the past: when the rotor meets a wall every
        period, one period reaches the cycle).
    """
    tau = np.atleast_2d(np.asarray(tau, complex))
    B, K = tau.shape
    w = np.broadcast_to(np.asarray(omega, float), (B,))
    if not (inertia > 0 and damping >= 0 and backlash > 0):
        raise ValueError('the rotor needs inertia > 0, damping >= 0 and backlash > 0')
    J, c, h = float(inertia), float(damping), 0.5 * float(backlash)
    a = c / J
    orders = 2 * np.arange(K) + 1
    period = 2.0 * math.pi / w
    dt = period / steps
    phase = 2.0 * math.pi * (np.arange(steps) + 0.5) / steps
    basis = np.exp(1j * np.outer(phase, orders))                  # (steps, K)
    drive = (basis @ tau.T).real                                   # (steps, B)
    g, v, wall = np.full(B, -h), np.zeros(B), np.full(B, -1.0)     # wall: -1, +1, 0 free
    # the flight over a whole interval: g + v c1 + tau c2, v e1 + tau c3
    one = _flight(0.0, 1.0, 0.0, dt, a, J)
    push = _flight(0.0, 0.0, 1.0, dt, a, J)
    c1, e1, c2, c3 = one[0], one[1], push[0], push[1]
    F = np.zeros((B, K), complex)
    P = np.zeros((B, K), complex)
    G = np.zeros((B, K), complex)
    free_time = np.zeros(B)
    for p in range(periods):
        last = p == periods - 1
        for i in range(steps):
            t_i = drive[i]
            wall = np.where(wall * t_i < 0.0, 0.0, wall)           # pulled off its wall
            free = wall == 0.0
            g_new = np.where(free, g + v * c1 + t_i * c2, g)
            v_new = np.where(free, v * e1 + t_i * c3, 0.0)
            hit = np.flatnonzero(free & (np.abs(g_new) >= h))
            contact = np.where(free, 0.0, 1.0)
            pulse, when = np.zeros(0), np.zeros(0)
            if hit.size:                # the impacts, located within the interval
                g0, v0, th, dth = g[hit], v[hit], t_i[hit], dt[hit]
                s = np.sign(g_new[hit])
                tt = dth * np.clip((s * h - g0) / (g_new[hit] - g0), 0.0, 1.0)
                for _ in range(4):      # Newton from the linear guess
                    gg, vv = _flight(g0, v0, th, tt, a, J)
                    tt = np.clip(tt - (gg - s * h) / np.where(np.abs(vv) > 1e-12, vv, 1e-12),
                                 0.0, dth)
                pulse = J * _flight(g0, v0, th, tt, a, J)[1]
                stay = s * th >= 0.0    # pressed on: contact; else it flies back at once
                g_back, v_back = _flight(s * h, 0.0, th, dth - tt, a, J)
                g_new[hit] = np.where(stay, s * h, g_back)
                v_new[hit] = np.where(stay, 0.0, v_back)
                wall[hit] = np.where(stay, s, 0.0)
                contact[hit] = np.where(stay, (dth - tt) / dth, 0.0)
                when = i * dth + tt
            if last:
                down = np.conj(basis[i]) * (2.0 / steps)
                F += np.outer(t_i * contact, down)
                G += np.outer(g_new, down)
                free_time += 1.0 - contact
                if hit.size:
                    kick = (pulse * 2.0 / period[hit])[:, None] * np.exp(
                        -1j * np.outer(w[hit] * when, orders))
                    F[hit] += kick
                    P[hit] += kick
            g, v = g_new, v_new
    return GapHarmonics(F, P, G, free_time / steps)


def impact_specific_force(model, imu_height: float) -> float:
    """``d_a``: the forward specific force at the IMU (upright) per unit impulse of each
    gear, both wheels at once, ``d_a = [1, h] M'^-1 [2/r, -2]``, ``M'`` the mass matrix of
    ``[x, phi]`` without the rotors (document 003: ``M`` of eq. 13 less
    ``J [[2/r^2, -2/r], [-2/r, 2]]``); the torque-driven model only."""
    from mip_sim.backlash import motor_side
    if model.input_unit == 'V':
        raise ValueError('the gear balance is written for the torque-driven model (twsbt)')
    J, _ = motor_side(model)
    r = model.wheel_radius
    M = np.asarray(model.mechanical_linearization(0.0)[0], float)[:2, :2]
    M = M - J * np.array([[2.0 / r ** 2, -2.0 / r], [-2.0 / r, 2.0]])
    dx, dphi = np.linalg.solve(M, [2.0 / r, -2.0])
    return float(dx + imu_height * dphi)


@dataclass(frozen=True)
class GearLoop:
    """The linear part of the gear's loop at ``freqs`` (Hz): ``G``, ``G_a`` (module
    docstring) and ``wheel`` = ``Theta / F`` (rad per N m of gear torque on each wheel);
    ``inertia``, ``damping``, ``gain`` (``J``, ``c``, ``k``) and the control period
    ``dt``. :meth:`at` interpolates (linear in ``log f``)."""

    freqs: np.ndarray
    G: np.ndarray
    G_a: np.ndarray
    wheel: np.ndarray
    inertia: float
    damping: float
    gain: float
    dt: float

    def at(self, f):
        """``(G, G_a, wheel)`` at the frequencies ``f`` (Hz, inside :attr:`freqs`)."""
        f = np.asarray(f, float)
        if np.any(f < self.freqs[0] * (1 - 1e-9)) or np.any(f > self.freqs[-1] * (1 + 1e-9)):
            raise ValueError(f'frequencies {f.min():.3g}-{f.max():.3g} Hz outside the '
                             f'measured {self.freqs[0]:.3g}-{self.freqs[-1]:.3g} Hz')
        x, lf = np.log(self.freqs), np.log(f)
        return tuple(np.interp(lf, x, z.real) + 1j * np.interp(lf, x, z.imag)
                     for z in (self.G, self.G_a, self.wheel))


def gear_loop_response(config, freqs, torque: float = 0.02, accel: float = 0.02,
                       settle: float = 8.0, cycles: int = 6) -> GearLoop:
    """The linear part measured on the ROS-free
    :class:`~mip_sim.closed_loop.ClosedLoop` (``config`` as it is, backlash off: the
    rotor in contact, so the gear's torque is ``tau`` itself), two robots of one batch per
    frequency, armed at rest, ``settle`` s, then whole periods (``cycles``, at least 4 s):

    - a torque ``k d`` on each wheel (``d = torque sin(2 pi f t)`` added to the command the
      plant receives): ``F = tau + k d``, ``G = T / (T + k D)``, ``wheel = Theta / (T + k D)``;
    - ``a = accel sin(2 pi f t)`` (m/s^2) added to the accelerometer's forward reading:
      ``F = tau = G F + k C_a A``, so ``k C_a = T (1 - G) / A``, ``G_a = -k C_a d_a``;

    ``T = k U H + (J w^2 - j w c) Theta`` from the commands ``u`` and the wheel's relative
    angle, ``H = sinc(f dt) e^{-j pi f dt}`` what holding a sampled sinusoid over the
    control period ``dt`` does to it (the same for ``D``)."""
    from mip_sim.backlash import motor_side
    from mip_sim.closed_loop import ClosedLoop
    from mip_sim.drive import wheel_torque_per_input
    freqs = np.asarray(freqs, float)
    if freqs.ndim != 1 or freqs.size < 2 or np.any(np.diff(freqs) <= 0) or freqs[0] <= 0:
        raise ValueError('freqs must be at least two increasing frequencies > 0')
    n = freqs.size
    loop = ClosedLoop.from_config(config, robots=2 * n, record=False)
    model = loop.plant_model
    J, c = motor_side(model)
    k = float(wheel_torque_per_input(model))
    d_a = impact_specific_force(model, float(np.ravel(loop.sensors.h)[0]))
    loop.arm_at_rest()
    plant = loop.plant
    send = plant.set_command
    both = np.concatenate([freqs, freqs])
    torqued = np.arange(2 * n) < n
    held = {'d': np.zeros(2 * n), 'u': np.zeros(2 * n)}

    def command(u):                         # the plant receives the command plus k d
        held['u'] = np.asarray(u[0], float)
        send((np.asarray(u[0]) + held['d'], np.asarray(u[1]) + held['d']))

    plant.set_command = command
    t0, r = loop.t, model.wheel_radius
    end = settle + np.maximum(cycles, np.ceil(4.0 * both)) / both
    U, TH, D = (np.zeros(2 * n, complex) for _ in range(3))
    while loop.t - t0 < end.max():
        tau = loop.t - t0
        ramp = 0.5 - 0.5 * math.cos(math.pi * min(1.0, 2.0 * tau / settle))
        wave = ramp * np.sin(2.0 * math.pi * both * tau)
        held['d'] = np.where(torqued, torque * wave, 0.0)
        m = loop.measurement
        a = np.where(torqued, 0.0, accel * wave)
        loop.measurement = dataclasses.replace(m, accel=(m.accel[0] + a, m.accel[1], m.accel[2]))
        s = plant.state
        theta = s[:, 0] / r - s[:, 2]
        loop.step()
        e = np.exp(-2j * math.pi * both * tau) * ((tau >= settle) & (tau < end))
        U += held['u'] * e
        TH += theta * e
        D += np.where(torqued, torque, accel) * wave * e
    w = 2.0 * math.pi * both
    hold = _hold(both, loop.balance.dt)
    T = k * U * hold + (J * w * w - 1j * w * c) * TH
    F = T[:n] + k * D[:n] * hold[:n]
    G = T[:n] / F
    kC_a = T[n:] * (1.0 - G) / D[n:]
    return GearLoop(freqs, G, -kC_a * d_a, TH[:n] / F, float(J), float(c), k,
                    float(loop.balance.dt))


def _hold(f, dt):
    """The first harmonic of a sinusoid of frequency ``f`` sampled every ``dt`` and held:
    ``sinc(f dt) e^{-j pi f dt}`` times the sinusoid's."""
    f = np.asarray(f, float)
    return np.sinc(f * dt) * np.exp(-1j * math.pi * f * dt)


@dataclass(frozen=True)
class GearCycle:
    """A cycle of :func:`gear_balance`: ``frequency`` (Hz), ``harmonics`` (``K``), the odd
    harmonics (complex, ``(K,)``) of ``tau``, ``F``, ``P``, ``gap``, the wheel's relative
    angle ``theta`` (the encoders), the motor's ``motor = theta + gap`` and the command
    ``u``; ``free`` the gap's share of the period; ``residual`` the balance's (relative)."""

    frequency: float
    harmonics: int
    tau: np.ndarray
    F: np.ndarray
    P: np.ndarray
    gap: np.ndarray
    theta: np.ndarray
    motor: np.ndarray
    u: np.ndarray
    free: float
    residual: float

    def amplitude(self, name: str) -> float:
        """The first harmonic's amplitude of ``name`` (``'theta'``, ``'motor'``, ...)."""
        return float(abs(getattr(self, name)[0]))


def _unknowns(x, K):
    x = np.atleast_2d(x)
    tau = np.zeros((x.shape[0], K), complex)
    tau[:, 0] = np.exp(x[:, 0])
    if K > 1:
        tau[:, 1:] = x[:, 2::2] + 1j * x[:, 3::2]
    return tau, x[:, 1]


def _residual(x, K, loop: GearLoop, b: float, steps: int):
    tau, w = _unknowns(x, K)
    gear = rotor_in_gap(tau, w, loop.inertia, loop.damping, b, steps)
    f = np.outer(w / (2.0 * math.pi), 2 * np.arange(K) + 1)
    G, G_a, _ = loop.at(f)
    R = (G * gear.F + G_a * gear.P - tau) / tau[:, :1].real
    out = np.empty((x.shape[0], 2 * K))
    out[:, 0::2], out[:, 1::2] = R.real, R.imag
    return out, gear


def _start(loop: GearLoop, b: float, steps: int, top: float):
    """The describing function's start: the smallest ``K = 1`` residual over a grid of
    frequencies (the measured ones up to ``top`` Hz) and ``beta = A / (J w^2 b)`` from
    0.5 (the rotor just crosses the gap) to 50."""
    f = loop.freqs[loop.freqs <= top]
    if f.size == 0:
        raise ValueError(f'no measured frequency below {top:.3g} Hz')
    beta = np.geomspace(0.5, 50.0, 24)
    F, B = np.meshgrid(f, beta)
    w = 2.0 * math.pi * F.ravel()
    x = np.column_stack([np.log(B.ravel() * loop.inertia * w * w * b), w])
    R, _ = _residual(x, 1, loop, b, steps)
    return x[int(np.argmin(np.linalg.norm(R, axis=1)))]


def _norm(x, K, loop, b, steps) -> float:
    try:
        return float(np.linalg.norm(_residual(x, K, loop, b, steps)[0][0]))
    except ValueError:                  # a harmonic beyond the measured frequencies
        return math.inf


def gear_balance(loop: GearLoop, backlash: float, harmonics: int = 12, levels=None,
                 frequency: float | None = None, steps: int = 256,
                 tol: float = 1e-5, iterations: int = 30) -> list[GearCycle]:
    """The cycles of the harmonic balance (module docstring), one for each number of odd
    harmonics ``K`` in ``levels`` (increasing, default ``1, 2, 4, 7, 10, 14, 20`` up to
    ``harmonics``), each started from the last; ``K = 1`` (the describing function) from
    ``frequency`` (Hz) and ``beta = 3``, or by default from the best point of a grid
    (:func:`_start`) up to the frequency whose highest harmonic is the highest measured.
    Raises ``RuntimeError`` when Newton's method (a finite-difference Jacobian, the step
    halved until the residual falls) does not bring the residual below ``tol``."""
    if not backlash > 0:
        raise ValueError(f'the backlash must be > 0, got {backlash!r}')
    if harmonics < 1:
        raise ValueError(f'harmonics must be >= 1, got {harmonics!r}')
    if levels is None:
        levels = sorted({k for k in (1, 2, 4, 7, 10, 14, 20) if k < harmonics} | {harmonics})
    levels = [int(k) for k in levels]
    if levels[0] != 1 or any(b <= a for a, b in zip(levels, levels[1:])):
        raise ValueError(f'levels must increase from 1, got {levels!r}')
    J, c = loop.inertia, loop.damping
    if frequency is None:
        x = _start(loop, backlash, steps, loop.freqs[-1] / (2 * levels[-1] - 1))
    else:
        w0 = 2.0 * math.pi * frequency
        x = np.array([math.log(3.0 * J * w0 * w0 * backlash), w0])
    out, last = [], 1
    for K in levels:
        x = np.concatenate([x, np.zeros(2 * (K - last))])
        last = K
        for _ in range(iterations):
            eps = np.full(x.size, 1e-4 * math.exp(x[0]))
            eps[0], eps[1] = 1e-4, 1e-4 * x[1]
            R, _ = _residual(np.vstack([x, x + np.diag(eps)]), K, loop, backlash, steps)
            r0 = R[0]
            norm = float(np.linalg.norm(r0))
            if norm < tol:
                break
            step = np.linalg.lstsq(((R[1:] - r0) / eps[:, None]).T, -r0, rcond=None)[0]
            scale = 1.0
            for _ in range(10):                  # halve until the residual falls
                if _norm(x + scale * step, K, loop, backlash, steps) < norm:
                    break
                scale *= 0.5
            x = x + scale * step
        R, gear = _residual(x, K, loop, backlash, steps)
        norm = float(np.linalg.norm(R[0]))
        if not norm < tol:
            raise RuntimeError(f'the harmonic balance with {K} harmonics did not converge '
                               f'(residual {norm:.2g})')
        tau, w = _unknowns(x, K)
        f = float(w[0]) / (2.0 * math.pi)
        wn = w[0] * (2 * np.arange(K) + 1)
        _, _, wheel = loop.at(wn / (2.0 * math.pi))
        theta = wheel * gear.F[0]
        u = (tau[0] - (J * wn * wn - 1j * wn * c) * theta) / (
            loop.gain * _hold(wn / (2.0 * math.pi), loop.dt))
        out.append(GearCycle(f, K, tau[0], gear.F[0], gear.P[0], gear.gap[0], theta,
                             theta + gear.gap[0], u, float(gear.free[0]), norm))
    return out


def describing_function_cycle(loop: GearLoop, backlash: float, frequency: float | None = None,
                              iterations: int = 20, tol: float = 1e-4):
    """``(A, f)``: the ``K = 1`` cycle found by python-control's describing-function
    machinery (``control.describing_function_response``, its intersections of
    ``H(jw) = -G(jw)`` with ``-1 / N(A)``), which takes ``N`` static: so ``N`` is the gear's
    at one frequency, ``N(A) = (F_1 + P_1 G_a / G) / tau_1`` (:func:`rotor_in_gap`,
    tabulated over the amplitudes in one batch), the crossing's frequency becomes the next
    one, until it moves by less than ``tol`` (relative). ``A`` is ``|tau_1|`` (N m), ``f`` Hz;
    the start as :func:`gear_balance`'s."""
    import control as ct
    if not backlash > 0:
        raise ValueError(f'the backlash must be > 0, got {backlash!r}')
    J, c = loop.inertia, loop.damping
    if frequency is None:
        frequency = float(_start(loop, backlash, 256, loop.freqs[-1])[1]) / (2.0 * math.pi)

    class _GearAt(ct.DescribingFunctionNonlinearity):
        def __init__(self, w, amplitudes):
            super().__init__()
            gear = rotor_in_gap((-1j * amplitudes)[:, None], w, J, c, backlash)
            G, G_a, _ = loop.at(w / (2.0 * math.pi))
            self.log_a = np.log(amplitudes)
            self.N = (gear.F[:, 0] + G_a / G * gear.P[:, 0]) / (-1j * amplitudes)

        def describing_function(self, A):
            x = math.log(A)
            return complex(np.interp(x, self.log_a, self.N.real),
                           np.interp(x, self.log_a, self.N.imag))

    band = np.geomspace(loop.freqs[0], loop.freqs[-1], 400)
    H = ct.frd(-loop.at(band)[0], 2.0 * math.pi * band, smooth=True)

    def crossing(f):                    # python-control's crossing with N taken at f
        w = 2.0 * math.pi * f
        amplitudes = np.geomspace(0.3, 50.0, 150) * J * w * w * backlash
        found = ct.describing_function_response(H, _GearAt(w, amplitudes), amplitudes,
                                                2.0 * math.pi * band, refine=False,
                                                warn_nyquist=False).intersections
        if not found:
            raise RuntimeError(f'no describing-function crossing with N at {f:.3g} Hz')
        A, w_cross = min(found, key=lambda aw: abs(aw[1] - w))
        return float(A), float(w_cross) / (2.0 * math.pi) - f

    # the crossing's frequency moves about twice as far as N's, the other way: the
    # secant method on (crossing - f) instead of the bare iteration
    f0 = float(frequency)
    A, h0 = crossing(f0)
    f1 = f0 + 0.5 * h0
    for _ in range(iterations):
        A, h1 = crossing(f1)
        if abs(h1) < tol * f1:
            return A, f1
        f0, f1, h0 = f1, f1 - h1 * (f1 - f0) / (h1 - h0) if h1 != h0 else f1 + 0.5 * h1, h1
    raise RuntimeError(f'the describing function\'s crossing did not settle ({f1:.4g} Hz)')


def band_amplitude(t, x, frequency: float, width: float = 0.2, segment: float = 20.0) -> float:
    """The amplitude of ``x``'s content within ``frequency (1 +- width)``:
    ``sqrt(2 x`` its power there``)`` from a Welch spectrum (Hann, ``segment`` s): the
    amplitude of a narrow-band oscillation whose phase wanders (a line broadened over a
    few periods), which one Fourier coefficient of the whole record would underestimate."""
    from scipy.signal import welch
    t, x = np.asarray(t, float), np.asarray(x, float)
    fs = 1.0 / float(np.median(np.diff(t)))
    f, S = welch(x - x.mean(), fs=fs, nperseg=min(x.size, int(round(segment * fs))))
    band = (f >= frequency * (1.0 - width)) & (f <= frequency * (1.0 + width))
    return float(math.sqrt(2.0 * np.sum(S[band]) * (f[1] - f[0])))
