"""Fits of the body experiments of ``mip identify``: swing, hold and spin (no rclpy).

The rig is :mod:`mip_sim.stand`'s (a real robot on a stand or held by hand does the same):

swing (``stand: axle``)
    The body hangs below the fixed axle, the wheels locked to the stand, the motors at
    0 V (driver output shorted). The reduced dynamics of the model's ``M q'' = f`` with
    ``x`` and ``delta`` held, about the hanging point ``phi = pi + psi``, document 000
    (4.38) with ``theta_P = -psi``::

        (J_P + M_P L^2) psi'' = -M_P g L sin(psi) - 2 kb psi'

    (``kb`` the back-emf braking of (4.12), acting on the wheel speed relative to the
    body; none with ``reaction_torque: document``). Linearised: a damped oscillator with
    ``omega_n^2 = M_P g L / (J_P + M_P L^2)`` and ``2 sigma = 2 kb / (J_P + M_P L^2)``.
    :func:`fit_swing` fits ``y = y_0 + e^{-sigma t} (A cos omega_d t + B sin omega_d t)``
    to the encoder angle (the chassis-relative wheel angle reads ``-phi``), ``omega_n^2
    = omega_d^2 + sigma^2``, then, from there, the pendulum equation itself (``sin psi``:
    the linear fit would read the period lengthened by ``~A^2/16`` at an amplitude ``A``,
    0.125 % in ``omega_n^2`` at 0.1 rad, which ``J_P = M_P g L / omega_n^2 - M_P L^2``
    amplifies).
hold (``stand: axle``)
    A constant voltage on both motors holds the body at a tilt where gravity balances the
    stall torque: ``M_P g L sin(psi) = kt (V_L + V_R)`` (``kt = eta_g eta_m K_m K_g /
    R_a``, (4.12), at zero speed). :func:`fit_hold` fits ``y = y_0 + asin(k V_sum)`` to
    the settled angle of each level: ``|k| = kt / (M_P g L)``.
spin (``stand: upright``)
    The body held upright, the wheels on the ground, a differential voltage: (4.40),
    ``delta'' = a delta' + b (V_R - V_L)`` with ``b = kt D / (2 J_Pdelta r^2)`` (and ``a =
    0`` as printed); the yaw from the encoders ``delta = r (theta_R - theta_L) / D``.
    :func:`fit_spin` is the output-error fit of :func:`~mip_control.identify.fit.fit_motor`
    on that first-order yaw-rate subsystem.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mip_control.identify.estimate import Estimate, estimate
from mip_control.identify.fit import MotorFit, fit_motor

__all__ = ['SwingFit', 'fit_swing', 'HoldFit', 'hold_levels', 'fit_hold', 'fit_spin']


@dataclass
class SwingFit:
    """Result of :func:`fit_swing`: ``omega_n^2`` (1/s^2) and ``2 sigma`` (1/s) with
    intervals, the residual RMS (rad), the periods seen and the fitted curve."""

    omega_n2: Estimate
    damping: Estimate
    omega_d: float
    zeta: float
    residual_rms: float
    periods: float
    amplitude: float
    t: np.ndarray
    y: np.ndarray
    y_hat: np.ndarray


def _swing_model(x, tau):
    y0, A, B, sigma, wd = x
    e = np.exp(-sigma * tau)
    return y0 + e * (A * np.cos(wd * tau) + B * np.sin(wd * tau))


def _pendulum(x, tau, sub: int = 2):
    """``y0 + psi(tau)`` of ``psi'' = -omega_n^2 sin(psi) - 2 sigma psi'`` (RK4 at the
    samples, ``sub`` steps each), ``x = (y0, psi0, psi0', sigma, omega_n^2)``."""
    y0, p, v, sigma, w2 = (float(c) for c in x)
    c = 2.0 * sigma
    out = np.empty(tau.size)
    out[0] = p
    for i in range(1, tau.size):
        h = (tau[i] - tau[i - 1]) / sub
        for _ in range(sub):
            k1p, k1v = v, -w2 * math.sin(p) - c * v
            p2, v2 = p + 0.5 * h * k1p, v + 0.5 * h * k1v
            k2p, k2v = v2, -w2 * math.sin(p2) - c * v2
            p3, v3 = p + 0.5 * h * k2p, v + 0.5 * h * k2v
            k3p, k3v = v3, -w2 * math.sin(p3) - c * v3
            p4, v4 = p + h * k3p, v + h * k3v
            k4p, k4v = v4, -w2 * math.sin(p4) - c * v4
            p += h / 6.0 * (k1p + 2 * (k2p + k3p) + k4p)
            v += h / 6.0 * (k1v + 2 * (k2v + k3v) + k4v)
        out[i] = p
    return y0 + out


def fit_swing(t, y, *, min_periods: float = 1.5, resolution: float = 0.0) -> SwingFit:
    """Damped free swing about the hanging point (module docstring).

    Parameters
    ----------
    t : array (n,)
        Sample times (s), from the release.
    y : array (n,)
        Encoder angle (rad), either wheel or their mean.
    min_periods : float
        Fewer oscillation periods in the record are refused.
    resolution : float
        Encoder step (rad); a swing within 10 steps is refused.

    Raises
    ------
    ValueError
        A swing too short (or too small) to fit, in one line.
    """
    from scipy.optimize import least_squares
    from scipy.stats import t as student_t
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    if t.size < 20:
        raise ValueError(f'swing too short to fit: {t.size} samples, need at least 20')
    tau = t - t[0]
    y0 = float(np.mean(y[-max(5, y.size // 5):]))
    d = y - y0
    amp = float(np.max(np.abs(d)))
    if amp < max(10 * resolution, 1e-9):
        raise ValueError(f'swing too small to fit: amplitude {amp:.3g} rad, need at least '
                         f'{10 * resolution:.3g} rad (10 encoder steps)')
    crossings = np.flatnonzero(np.signbit(d[1:]) != np.signbit(d[:-1]))
    periods = 0.5 * max(crossings.size - 1, 0) + (0.5 if crossings.size else 0.0)
    if crossings.size < 2 or periods < min_periods:
        raise ValueError(f'swing too short to fit: {periods:.1f} periods seen, need at least '
                         f'{min_periods:g}')
    half = np.diff(tau[crossings]).mean()
    wd0 = math.pi / half
    # log decrement of the extremes between crossings
    peaks = [np.max(np.abs(d[a:b])) for a, b in zip(crossings[:-1], crossings[1:])]
    sigma0 = 0.5
    if len(peaks) >= 2 and peaks[0] > 0 and peaks[-1] > 0:
        sigma0 = max(math.log(peaks[0] / peaks[-1]) / (half * (len(peaks) - 1)), 1e-3)
    x0 = np.array([y0, d[0], 0.0, sigma0, wd0])

    def res(x):
        return _swing_model(x, tau) - y

    sol = least_squares(res, x0, x_scale='jac', xtol=1e-12, ftol=1e-12, gtol=1e-12)
    y0, A, B, sigma, wd = sol.x
    # the pendulum itself (no small-angle error), started from the linear fit
    z0 = np.array([y0, A, -sigma * A + wd * B, sigma, wd * wd + sigma * sigma])

    def res_nl(z):
        return _pendulum(z, tau) - y

    sol = least_squares(res_nl, z0, x_scale='jac', xtol=1e-12, ftol=1e-12, gtol=1e-12)
    z = sol.x
    r = res_nl(z)
    J = sol.jac
    dof = max(r.size - z.size, 1)
    s2 = float(r @ r) / dof
    cov = s2 * np.linalg.pinv(J.T @ J)
    q = float(student_t.ppf(0.975, dof))
    sigma, w2 = float(z[3]), float(z[4])
    se_w2 = math.sqrt(max(float(cov[4, 4]), 0.0))
    se_c = 2 * math.sqrt(max(float(cov[3, 3]), 0.0))
    wd = math.sqrt(max(w2 - sigma * sigma, 0.0))
    return SwingFit(omega_n2=estimate(w2, se_w2, q, '1/s^2'),
                    damping=estimate(2 * sigma, se_c, q, '1/s'), omega_d=wd,
                    zeta=sigma / math.sqrt(w2), residual_rms=math.sqrt(float(r @ r) / r.size),
                    periods=periods, amplitude=amp, t=t, y=y, y_hat=_pendulum(z, tau))


@dataclass
class HoldFit:
    """Result of :func:`fit_hold`: ``k`` (1/V, ``sin(psi) = k V_sum``) with its interval,
    the rest reading ``y0`` and the levels ``(V_sum, settled angle)`` used."""

    k: Estimate
    y0: float
    volts: np.ndarray
    angles: np.ndarray
    residual_rms: float


def hold_levels(t, u_sum, y, *, tail: float = 0.5, max_drift: float = 0.01,
                resolution: float = 0.0):
    """The settled angle of each constant-input level of a hold record.

    Each run of equal ``u_sum`` is one level; its last ``tail`` s are averaged. A level
    whose angle still moves more than ``max_drift`` rad (or 1.5 encoder steps,
    ``resolution``) over that tail is refused, but for the last one (the record ended
    before it settled), which is left out.

    Returns
    -------
    volts, angles : ndarrays (levels,)
    """
    t, u_sum, y = (np.asarray(a, float) for a in (t, u_sum, y))
    edges = np.flatnonzero(np.diff(u_sum) != 0) + 1
    starts, ends = np.r_[0, edges], np.r_[edges, u_sum.size]
    volts, angles = [], []
    max_drift = max(max_drift, 1.5 * resolution)
    for a, b in zip(starts, ends):
        first = max(a, int(np.searchsorted(t, t[b - 1] - tail)))
        if t[b - 1] - t[a] < tail or b - first < 5:
            continue
        drift = float(np.ptp(y[first:b]))
        if drift > max_drift:
            if b == u_sum.size:
                continue
            raise ValueError(f'hold level {u_sum[a]:+.3g} V not settled: the angle moves '
                             f'{drift:.3g} rad over its last {tail:g} s')
        volts.append(float(u_sum[a]))
        angles.append(float(np.mean(y[first:b])))
    return np.array(volts), np.array(angles)


def fit_hold(volts, angles, *, resolution: float = 0.0) -> HoldFit:
    """``angle = y0 + asin(k V_sum)`` over the levels (at least 3, two signs or zero).

    The residual variance is taken at least that of an encoder reading at rest, which is
    off by up to one step (``resolution``, rad): ``resolution^2 / 6`` (the difference of two
    uniform quantisation errors) -- at rest the quantisation does not average out.
    """
    from scipy.optimize import least_squares
    from scipy.stats import t as student_t
    v, a = np.asarray(volts, float), np.asarray(angles, float)
    if v.size < 3 or np.unique(v).size < 3:
        raise ValueError(f'hold test needs at least 3 settled voltage levels, got '
                         f'{np.unique(v).size} (a longer record: each level is held until '
                         'the body settles)')
    # start: the linear fit angle ~ y0 + k V
    k0, y00 = np.polyfit(v, a, 1)
    vmax = float(np.max(np.abs(v)))

    def res(x):
        s = np.clip(x[1] * v, -1.0, 1.0)
        return x[0] + np.arcsin(s) - a

    sol = least_squares(res, [y00, k0], bounds=([-np.inf, -1.0 / vmax], [np.inf, 1.0 / vmax]),
                        x_scale='jac', xtol=1e-14, ftol=1e-14, gtol=1e-14)
    r = res(sol.x)
    dof = max(v.size - 2, 1)
    s2 = max(float(r @ r) / dof, resolution ** 2 / 6.0, 1e-30)
    cov = s2 * np.linalg.pinv(sol.jac.T @ sol.jac)
    q = float(student_t.ppf(0.975, dof))
    k = float(sol.x[1])
    return HoldFit(k=estimate(k, math.sqrt(max(cov[1, 1], 0.0)), q, '1/V'),
                   y0=float(sol.x[0]), volts=v, angles=a,
                   residual_rms=math.sqrt(float(r @ r) / r.size))


def fit_spin(t, u_diff, yaw) -> MotorFit:
    """The yaw subsystem ``delta'' = a delta' + b u_diff`` (output-error, as the motor).

    ``yaw`` from the encoders (``r (theta_R - theta_L) / D``), ``u_diff = V_R - V_L``.
    """
    yaw = np.asarray(yaw, float)
    if float(np.ptp(yaw)) < 1e-3:
        raise ValueError(f'spin too small to fit: the yaw moved {np.ptp(yaw):.3g} rad')
    return fit_motor(t, u_diff, yaw)
