"""``mip identify``: identification of the DC motor model of document 000, section 4.2 (no rclpy).

The motor with its gearbox and the wheel as load, eq. (4.14)/(4.15), is::

    theta'' = a theta' + b V,        y = theta

(``a = -(B_eq + eta_g eta_m K_m K_g^2 K_e / R_a) / J_eq``, ``b = eta_g eta_m K_m K_g /
(J_eq R_a)``). Section 4.2 identifies it from a PRBS voltage experiment (robot held in the
air, wheels free) sampled at 0.04 s with a recursive prediction error method and prints
``a = -368.9291``, ``b = 180.4475`` (:data:`mip_control.motor.IDENTIFIED_4_2`); Fig. 4.3
compares measured and predicted angle and speed.

Method (:func:`fit_motor`)
--------------------------
The input is piecewise constant between samples (a digital controller's zero-order hold),
so the model is discretised exactly (:func:`discretize_motor`). The output is the
measured wheel angle: encoder quantisation plus white measurement noise, both additive at
the output. The wheels spin in the air with a known input, so there is no load
disturbance (process noise) worth modelling: the noise model is ``H(q) = 1`` (an
output-error model). For that noise model the optimal one-step-ahead predictor of the
prediction error method has a zero Kalman gain -- it *is* the simulated output of the
deterministic model from the initial state -- so the prediction errors are the simulation
errors and PEM is an output-error (simulation-error) fit. It is consistent under white
output noise (an equation-error ARX fit is not: differencing the noisy angle puts noise
in the regressors and biases it), and it is the maximum-likelihood estimate for Gaussian
noise. The unknowns are ``a``, ``b`` and the initial state ``theta_0``, ``omega_0`` of
each record (``theta_0`` also absorbs the mean quantisation error of a flooring encoder,
half a tick). The prediction errors are minimised with
:func:`scipy.optimize.least_squares` from the linear least-squares ARX fit of the exact
discrete model (:func:`arx_motor`), which needs no hand tuning.

Uncertainty: with ``J`` the Jacobian of the residuals at the optimum and
``s^2 = RSS / (N - p)``, ``cov = s^2 (J^T J)^-1``; 95 % intervals use Student's ``t``.
They assume white residuals: the lag-1 autocorrelation of the residuals is reported to
judge that (quantisation error is close to white while the wheel moves many ticks per
sample). Fit quality is MATLAB ``compare``'s NRMSE fit, ``100 (1 - |y - yhat| / |y -
mean(y)|)``, for the angle and for the speed (mean speed over each sample interval,
measured = angle difference / Ts).

Sampling: at ``Ts = 0.04`` s the §4.2 pole ``a = -368.9`` rad/s lies far beyond the
Nyquist frequency ``pi / Ts = 78.5`` rad/s: ``exp(a Ts) = 4e-7``, the speed settles within
one sample and the discrete model is almost ``theta_{k+1} - theta_k = c_0 u_k + c_1
u_{k-1}``. ``a`` is then seen only through the ratio ``c_1 / c_0 ~ 1 / (|a| Ts - 1)`` (the
share of the step response lost in the first interval), so it is poorly determined;
sample faster (e.g. 1 ms) to identify such a fast motor. The tables' (4.14) motor,
``a = -2.30``, is well inside the band at any rate used here.

Bags (:func:`load_experiment`): ``wheel_cmd`` (JointState ``effort``, volts) and
``joint_states`` (JointState ``position``, wheel angle relative to the chassis, rad), as
SPEC.md lays them out; the command is held (zero-order hold) from its ``header.stamp`` to
each ``joint_states`` stamp.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = [
    'LFSR_TAPS', 'LfsrBits', 'prbs', 'discretize_motor', 'simulate_motor', 'arx_motor', 'MotorFit',
    'fit_motor', 'fit_initial_state', 'nrmse_fit', 'load_experiment', 'reference_models',
    'identify_bag', 'format_identification', 'plot_identification', 'add_identify_arguments',
    'identify_main', 'run_experiment',
]

# Fibonacci LFSR feedback taps (1-based bit positions) of maximal length 2^m - 1
# (primitive polynomials; Xilinx XAPP052 table).
LFSR_TAPS = {
    2: (2, 1), 3: (3, 2), 4: (4, 3), 5: (5, 3), 6: (6, 5), 7: (7, 6), 8: (8, 6, 5, 4),
    9: (9, 5), 10: (10, 7), 11: (11, 9), 12: (12, 6, 4, 1), 13: (13, 4, 3, 1),
    14: (14, 5, 3, 1), 15: (15, 14), 16: (16, 15, 13, 4), 17: (17, 14), 18: (18, 11),
    19: (19, 6, 2, 1), 20: (20, 17), 21: (21, 19), 22: (22, 21), 23: (23, 18),
    24: (24, 23, 22, 17), 25: (25, 22), 26: (26, 6, 2, 1), 27: (27, 5, 2, 1), 28: (28, 25),
    29: (29, 27), 30: (30, 6, 4, 1), 31: (31, 28), 32: (32, 22, 2, 1),
}
WHEELS = ('left', 'right')
EXPERIMENT_TOPICS = ('wheel_cmd', 'joint_states', 'clock')


# --------------------------------------------------------------------------- input signal

class LfsrBits:
    """Maximum-length Fibonacci LFSR: :meth:`next` gives bits of period ``2^order - 1``.

    ``seed`` selects the initial register state (``seed mod (2^order - 1) + 1``, never the
    all-zero lock-up state), i.e. the phase of the sequence.
    """

    def __init__(self, order: int = 11, seed: int = 0):
        if order not in LFSR_TAPS:
            raise ValueError(f'LFSR order must be 2..32, got {order}')
        self.order = int(order)
        self.period = (1 << self.order) - 1
        self._shifts = [self.order - tap for tap in LFSR_TAPS[self.order]]
        self.state = int(seed) % self.period + 1

    def next(self) -> int:
        """The next bit (0 or 1)."""
        s = self.state
        fb = 0
        for sh in self._shifts:
            fb ^= (s >> sh) & 1
        self.state = (s >> 1) | (fb << (self.order - 1))
        return s & 1


def prbs(n: int, *, seed: int = 0, amplitude: float = 1.0, hold: int = 1,
         order: int | None = None) -> np.ndarray:
    """Pseudo-random binary sequence: a maximum-length LFSR sequence of levels ``+-amplitude``.

    Parameters
    ----------
    n : int
        Number of output samples.
    seed : int
        Selects the register's initial (non-zero) state, i.e. the phase of the sequence.
    amplitude : float
        Levels are ``+amplitude`` (bit 1) and ``-amplitude`` (bit 0).
    hold : int
        Each LFSR bit is held for ``hold`` samples (a PRBS clocked every ``hold`` samples).
    order : int, optional
        Register length ``m`` (2..32); the period is ``2^m - 1`` bits. Default: the
        smallest ``m >= 5`` whose period covers the ``ceil(n / hold)`` bits needed, so the
        sequence does not repeat within the experiment.

    Returns
    -------
    ndarray of shape (n,)
    """
    if n < 0 or hold < 1:
        raise ValueError(f'need n >= 0 and hold >= 1, got n={n}, hold={hold}')
    bits_needed = max(1, -(-n // hold))
    if order is None:
        order = 5
        while (1 << order) - 1 < bits_needed and order < 32:
            order += 1
    gen = LfsrBits(order, seed)
    bits = np.fromiter((gen.next() for _ in range(bits_needed)), dtype=np.int8,
                       count=bits_needed)
    levels = np.where(bits == 1, float(amplitude), -float(amplitude))
    return np.repeat(levels, hold)[:n]


# --------------------------------------------------------------------------- model

def _phi_terms(a: float, h: float) -> tuple[float, float, float]:
    """``(e^{a h}, (e^{a h} - 1) / a, (e^{a h} - 1 - a h) / a^2)``, exact also near a = 0."""
    x = a * h
    p = math.exp(x)
    if abs(x) < 1e-4:
        f = h * (1.0 + x / 2.0 + x * x / 6.0)
        q = h * h * (0.5 + x / 6.0 + x * x / 24.0)
    else:
        f = math.expm1(x) / a
        q = (math.expm1(x) - x) / (a * a)
    return p, f, q


def discretize_motor(a: float, b: float, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of (4.14): ``x_{k+1} = Ad x_k + Bd u_k``.

    State ``x = [theta, omega]``; ``u_k`` is held over ``[t_k, t_k + Ts)``::

        Ad = [[1, (e^{a Ts} - 1)/a], [0, e^{a Ts}]]
        Bd = b [(e^{a Ts} - 1 - a Ts)/a^2, (e^{a Ts} - 1)/a]
    """
    p, f, q = _phi_terms(float(a), float(Ts))
    return np.array([[1.0, f], [0.0, p]]), np.array([b * q, b * f])


def simulate_motor(a: float, b: float, u, Ts: float, theta0: float = 0.0,
                   omega0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Wheel angle and speed at the samples for a zero-order-held input (exact).

    Parameters
    ----------
    a, b : float
        Model ``theta'' = a theta' + b u`` (1/s, rad/s^2 per input unit).
    u : array of shape (n,)
        ``u[k]`` is held over ``[t_k, t_{k+1})``; the last value is not used.
    Ts : float
        Sample time (s).
    theta0, omega0 : float
        State at ``t_0``.

    Returns
    -------
    theta, omega : ndarrays of shape (n,)
        Samples ``theta(t_k)``, ``omega(t_k)``, ``theta[0] = theta0``.
    """
    from scipy.signal import lfilter
    u = np.asarray(u, float)
    n = u.shape[0]
    if n == 0:
        return np.zeros(0), np.zeros(0)
    p, f, q = _phi_terms(float(a), float(Ts))
    k = np.arange(n)
    with np.errstate(over='ignore', under='ignore', invalid='ignore'):
        omega = lfilter([0.0, b * f], [1.0, -p], u) + omega0 * np.power(p, k)
    dtheta = f * omega + (b * q) * u
    theta = np.empty(n)
    theta[0] = theta0
    np.cumsum(dtheta[:-1], out=theta[1:])
    theta[1:] += theta0
    return theta, omega


def nrmse_fit(y, yhat) -> float:
    """MATLAB ``compare`` fit (%): ``100 (1 - |y - yhat| / |y - mean(y)|)`` (NaNs skipped)."""
    y, yhat = np.asarray(y, float).ravel(), np.asarray(yhat, float).ravel()
    ok = np.isfinite(y) & np.isfinite(yhat)
    y, yhat = y[ok], yhat[ok]
    den = np.linalg.norm(y - y.mean()) if y.size else 0.0
    if den == 0.0:
        return math.nan
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / den))


# --------------------------------------------------------------------------- data layout

def _as_columns(x) -> np.ndarray:
    x = np.asarray(x, float)
    return x[:, None] if x.ndim == 1 else x


def _grid(t) -> tuple[float, np.ndarray, int]:
    """Uniform grid of the sample times: ``(Ts, index of each sample, grid length)``.

    Missing samples (lost messages) are allowed; other timing is refused.
    """
    t = np.asarray(t, float)
    if t.ndim != 1 or t.size < 8:
        raise ValueError(f'need at least 8 samples, got {t.size}')
    d = np.diff(t)
    if np.any(d <= 0):
        raise ValueError('sample times must increase strictly')
    Ts = float(np.median(d))
    idx = np.rint((t - t[0]) / Ts).astype(int)
    if np.max(np.abs(t - t[0] - idx * Ts)) > 0.05 * Ts or np.any(np.diff(idx) < 1):
        raise ValueError(f'samples are not on a uniform grid (median period {Ts:g} s)')
    # refine Ts on the whole record (stamps in ns are exact multiples in practice)
    if idx[-1] > 0:
        Ts = float((t[-1] - t[0]) / idx[-1])
    return Ts, idx, int(idx[-1] + 1)


def _zoh_on_grid(u: np.ndarray, idx: np.ndarray, m: int) -> np.ndarray:
    """Input on the full grid: each given value held until the next given one."""
    pos = np.searchsorted(idx, np.arange(m), side='right') - 1
    return u[pos]


# --------------------------------------------------------------------------- ARX start

def arx_motor(theta, u, Ts: float) -> tuple[float, float]:
    """Linear least-squares (equation-error) estimate of ``(a, b)`` on a uniform grid.

    The exact discrete model gives, with ``d_k = theta_k - theta_{k-1}``,
    ``p = e^{a Ts}``, ``f = (p - 1)/a``, ``q = (p - 1 - a Ts)/a^2``::

        d_{k+1} = p d_k + c_0 u_k + c_1 u_{k-1},   c_0 = b q,  c_1 = b (f^2 - p q)

    regressed on all columns (records) together. ``a = ln(p)/Ts``; ``b`` from the
    steady-state speed gain ``(c_0 + c_1) / ((1 - p) Ts) = -b/a``. A pole beyond the
    sampling band (``p <= 0``: the speed settles within a sample) is recovered from
    ``c_1 / c_0 ~ 1 / (|a| Ts - 1)`` instead. Biased under output noise; used as the
    starting point of :func:`fit_motor`.
    """
    th, uu = _as_columns(theta), _as_columns(u)
    d = np.diff(th, axis=0)                       # d[k-1] = theta_k - theta_{k-1}
    rows, rhs = [], []
    for j in range(th.shape[1]):
        ok = np.isfinite(d[:, j])
        dk, dk1 = d[:-1, j], d[1:, j]                 # d_k, d_{k+1}
        uk, ukm1 = uu[1:-1, j], uu[:-2, j]            # u_k, u_{k-1}
        sel = ok[:-1] & ok[1:]
        rows.append(np.column_stack([dk[sel], uk[sel], ukm1[sel]]))
        rhs.append(dk1[sel])
    X, y = np.vstack(rows), np.concatenate(rhs)
    (p, c0, c1), *_ = np.linalg.lstsq(X, y, rcond=None)
    if 0.0 < p < 1.0 - 1e-9:
        a = math.log(p) / Ts
        b = -a * (c0 + c1) / ((1.0 - p) * Ts)
    elif p <= 0.0:                                   # fast pole: speed settles in a sample
        r = c1 / c0 if c0 != 0 else 0.0
        r = min(max(r, 1e-6), 1e6)
        a = -(1.0 + 1.0 / r) / Ts
        # c0 + c1 ~ (b/|a|) Ts for p ~ 0
        b = -a * (c0 + c1) / Ts
    else:                                            # (near-)integrator: slow pole
        # regress d_{k+1} - d_k = a Ts d_k (approximately) + b Ts^2 u_k
        a = -1e-3 / Ts
        Xs = np.column_stack([X[:, 0] * Ts, X[:, 1] * Ts * Ts])
        (a, b), *_ = np.linalg.lstsq(Xs, y - X[:, 0], rcond=None)
        a = min(a, -1e-6 / Ts)
    return float(a), float(b)


# --------------------------------------------------------------------------- PEM fit

@dataclass
class MotorFit:
    """Result of :func:`fit_motor` (one record, or several with common ``a``, ``b``).

    Attributes
    ----------
    a, b : float
        Estimates (1/s; rad/s^2 per input unit).
    se_a, se_b : float
        Standard errors.
    ci_a, ci_b : tuple of float
        95 % confidence intervals.
    cov : ndarray (2, 2)
        Covariance of ``(a, b)``.
    corr_ab : float
        Correlation of the two estimates.
    tau, gain : float
        Time constant ``-1/a`` (s) and speed gain ``-b/a`` (rad/s per input unit).
    se_tau, se_gain : float
        Their standard errors (first-order propagation of ``cov``).
    theta0, omega0 : ndarray (m,)
        Estimated initial state of each record.
    residual_rms : float
        RMS prediction error of the angle (rad).
    residual_lag1 : float
        Lag-1 autocorrelation of the residuals (near 0 when the intervals are credible).
    fit_percent, fit_percent_speed : float
        NRMSE fit (%) of the angle and of the speed (see the module docstring).
    n : int
        Measured samples used (all records).
    sample_time : float
        Ts (s).
    method : str
        ``'pem'`` (output-error PEM) or ``'arx'`` (the linear start only).
    arx : tuple of float
        The ARX starting values ``(a, b)``.
    success : bool
    message : str
    nfev : int
    t, u, theta, theta_hat, omega_hat, omega_meas : ndarrays
        Times (n_grid,) and per-record columns on the uniform grid (missing samples NaN in
        ``theta``); ``omega_meas`` is the measured angle difference / Ts at ``t_k``
        (mean speed over ``[t_{k-1}, t_k]``, NaN at ``k = 0``).
    """

    a: float
    b: float
    se_a: float
    se_b: float
    ci_a: tuple
    ci_b: tuple
    cov: np.ndarray
    corr_ab: float
    tau: float
    gain: float
    se_tau: float
    se_gain: float
    theta0: np.ndarray
    omega0: np.ndarray
    residual_rms: float
    residual_lag1: float
    fit_percent: float
    fit_percent_speed: float
    n: int
    sample_time: float
    method: str
    arx: tuple
    success: bool
    message: str
    nfev: int
    t: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    theta: np.ndarray = field(repr=False)
    theta_hat: np.ndarray = field(repr=False)
    omega_hat: np.ndarray = field(repr=False)
    omega_meas: np.ndarray = field(repr=False)

    def to_dict(self) -> dict:
        """JSON-ready summary (no time series)."""
        def f(x):
            x = float(x)
            return x if math.isfinite(x) else None
        return {
            'a': f(self.a), 'b': f(self.b), 'se_a': f(self.se_a), 'se_b': f(self.se_b),
            'ci95_a': [f(v) for v in self.ci_a], 'ci95_b': [f(v) for v in self.ci_b],
            'corr_ab': f(self.corr_ab), 'tau': f(self.tau), 'gain': f(self.gain),
            'se_tau': f(self.se_tau), 'se_gain': f(self.se_gain),
            'theta0': [f(v) for v in self.theta0], 'omega0': [f(v) for v in self.omega0],
            'residual_rms': f(self.residual_rms), 'residual_lag1': f(self.residual_lag1),
            'fit_percent': f(self.fit_percent), 'fit_percent_speed': f(self.fit_percent_speed),
            'samples': int(self.n), 'sample_time': f(self.sample_time), 'method': self.method,
            'arx_start': {'a': f(self.arx[0]), 'b': f(self.arx[1])},
            'success': bool(self.success), 'message': self.message, 'nfev': int(self.nfev),
        }


def _simulate_columns(a, b, U, Ts, x0):
    m = U.shape[1]
    th = np.empty_like(U)
    om = np.empty_like(U)
    for j in range(m):
        th[:, j], om[:, j] = simulate_motor(a, b, U[:, j], Ts, x0[2 * j], x0[2 * j + 1])
    return th, om


def fit_initial_state(a: float, b: float, t, u, theta) -> tuple[np.ndarray, np.ndarray, float]:
    """Best initial state of each record for a *given* model; returns ``(theta, fit %)``.

    The output is linear in ``(theta_0, omega_0)``, so this is a linear least-squares fit:
    how a fixed model (the tables' (4.14), or §4.2's) predicts the recorded data.

    Returns
    -------
    theta_hat, omega_hat : ndarrays (n_grid, m)
    fit_percent : float
    """
    Ts, idx, mgrid = _grid(t)
    U = _zoh_on_grid(_as_columns(u), idx, mgrid)
    Y = np.full(U.shape, np.nan)
    Y[idx] = _as_columns(theta)
    p, f, _ = _phi_terms(float(a), Ts)
    forced, _ = _simulate_columns(a, b, U, Ts, np.zeros(2 * U.shape[1]))
    k = np.arange(mgrid)
    # free response theta_k = theta_0 + f omega_0 sum_{j<k} p^j
    if abs(1.0 - p) < 1e-12:
        s_omega = f * k
    else:
        with np.errstate(over='ignore', under='ignore'):
            s_omega = f * (1.0 - np.power(p, k)) / (1.0 - p)
    th, om = np.empty_like(U), np.empty_like(U)
    for j in range(U.shape[1]):
        ok = np.isfinite(Y[:, j])
        A = np.column_stack([np.ones(ok.sum()), s_omega[ok]])
        (t0, w0), *_ = np.linalg.lstsq(A, Y[ok, j] - forced[ok, j], rcond=None)
        th[:, j], om[:, j] = simulate_motor(a, b, U[:, j], Ts, t0, w0)
    return th, om, nrmse_fit(Y, th)


def fit_motor(t, u, theta, *, method: str = 'pem') -> MotorFit:
    """Fit ``theta'' = a theta' + b u`` to a recorded experiment (prediction error method).

    Parameters
    ----------
    t : array (n,)
        Sample times (s), on a uniform grid (missing samples allowed).
    u : array (n,) or (n, m)
        Input at each sample, held until the next sample (zero-order hold).
    theta : array (n,) or (n, m)
        Measured angle (rad). ``m`` columns are ``m`` records sharing ``a`` and ``b``
        (both wheels pooled) with their own initial states.
    method : {'pem', 'arx'}
        ``'pem'``: output-error prediction error method (module docstring) started from
        the ARX fit; ``'arx'``: the linear equation-error fit only (its intervals are
        those of the output-error residuals at the ARX values, for comparison).

    Returns
    -------
    MotorFit
    """
    from scipy.optimize import least_squares
    from scipy.stats import t as student_t
    if method not in ('pem', 'arx'):
        raise ValueError(f"method must be 'pem' or 'arx', got {method!r}")
    Ts, idx, mgrid = _grid(t)
    U0, Y0 = _as_columns(u), _as_columns(theta)
    if U0.shape != Y0.shape or U0.shape[0] != idx.size:
        raise ValueError(f'u {U0.shape} and theta {Y0.shape} must match t ({idx.size},)')
    if not (np.all(np.isfinite(U0)) and np.all(np.isfinite(Y0))):
        raise ValueError('u and theta must be finite')
    m = U0.shape[1]
    U = _zoh_on_grid(U0, idx, mgrid)
    Y = np.full(U.shape, np.nan)
    Y[idx] = Y0
    tgrid = t[0] + Ts * np.arange(mgrid)

    # start: ARX on the grid; initial state from the data
    a0, b0 = arx_motor(Y, U, Ts)
    x_init = []
    for j in range(m):
        th, om, _ = fit_initial_state(a0, b0, tgrid[idx], U0[:, j], Y0[:, j])
        x_init += [th[0, 0], om[0, 0]]
    scale = float(np.nanmax(np.abs(Y - np.nanmean(Y, axis=0)))) or 1.0

    def residuals(x):
        th, _ = _simulate_columns(x[0], x[1], U, Ts, x[2:])
        r = (th[idx] - Y0).ravel(order='F')
        if not np.all(np.isfinite(r)):
            return np.full(r.size, 1e3 * scale)
        return r

    x0 = np.array([a0, b0, *x_init], float)
    if method == 'pem':
        res = least_squares(residuals, x0, jac='3-point', x_scale='jac', method='trf',
                            xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000)
        x, success, message, nfev = res.x, bool(res.success), str(res.message), int(res.nfev)
    else:
        # keep a, b; refit only the initial states
        res = least_squares(lambda z: residuals(np.r_[a0, b0, z]), x0[2:], jac='3-point',
                            x_scale='jac', xtol=1e-12, ftol=1e-12, gtol=1e-12)
        x, success, message, nfev = np.r_[a0, b0, res.x], True, 'ARX (equation error)', 0
    r = residuals(x)
    J = _jacobian(residuals, x)
    n, npar = r.size, x.size
    dof = max(n - npar, 1)
    s2 = float(r @ r) / dof
    try:
        cov_full = s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        cov_full = np.full((npar, npar), np.nan)
    cov = cov_full[:2, :2]
    se_a, se_b = (math.sqrt(v) if v >= 0 else math.nan for v in np.diag(cov))
    q = float(student_t.ppf(0.975, dof))
    a, b = float(x[0]), float(x[1])
    tau, gain = -1.0 / a, -b / a
    g_tau = np.array([1.0 / a ** 2, 0.0])
    g_gain = np.array([b / a ** 2, -1.0 / a])
    se_tau = math.sqrt(max(float(g_tau @ cov @ g_tau), 0.0))
    se_gain = math.sqrt(max(float(g_gain @ cov @ g_gain), 0.0))
    corr = float(cov[0, 1] / (se_a * se_b)) if se_a > 0 and se_b > 0 else math.nan
    th_hat, om_hat = _simulate_columns(a, b, U, Ts, x[2:])
    lag1 = _lag1(r, m)
    # speed: mean over each interval, measured (angle difference) vs predicted
    om_meas = np.full(U.shape, np.nan)
    om_meas[1:] = np.diff(Y, axis=0) / Ts
    om_pred_mean = np.full(U.shape, np.nan)
    om_pred_mean[1:] = np.diff(th_hat, axis=0) / Ts
    return MotorFit(
        a=a, b=b, se_a=se_a, se_b=se_b, ci_a=(a - q * se_a, a + q * se_a),
        ci_b=(b - q * se_b, b + q * se_b), cov=cov, corr_ab=corr, tau=tau, gain=gain,
        se_tau=se_tau, se_gain=se_gain, theta0=x[2::2].copy(), omega0=x[3::2].copy(),
        residual_rms=float(math.sqrt(float(r @ r) / n)), residual_lag1=lag1,
        fit_percent=nrmse_fit(Y, th_hat), fit_percent_speed=nrmse_fit(om_meas, om_pred_mean),
        n=int(n), sample_time=Ts, method=method, arx=(a0, b0), success=success,
        message=message, nfev=nfev, t=tgrid, u=U, theta=Y, theta_hat=th_hat,
        omega_hat=om_hat, omega_meas=om_meas)


def _jacobian(fun, x) -> np.ndarray:
    """Central-difference Jacobian of the residuals (relative steps)."""
    r0 = fun(x)
    J = np.empty((r0.size, x.size))
    for i in range(x.size):
        h = 1e-6 * max(abs(x[i]), 1e-3)
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        J[:, i] = (fun(xp) - fun(xm)) / (2 * h)
    return J


def _lag1(r: np.ndarray, m: int) -> float:
    cols = np.split(r, m)
    num = sum(float(np.dot(c[1:] - c.mean(), c[:-1] - c.mean())) for c in cols)
    den = sum(float(np.dot(c - c.mean(), c - c.mean())) for c in cols)
    return num / den if den > 0 else math.nan


# --------------------------------------------------------------------------- bag I/O

def _dedupe(times: np.ndarray) -> np.ndarray:
    """Indices of the first message of each distinct stamp, in time order."""
    order = np.argsort(times, kind='stable')
    keep = np.ones(order.size, bool)
    keep[1:] = np.diff(times[order]) > 0
    return order[keep]


def load_experiment(bag_path: str | Path, *, namespace: str = '', input: str = 'command',
                    command_timeout: float | None = None):
    """Read an identification experiment from a bag.

    Parameters
    ----------
    bag_path : str or Path
        rosbag2 directory with ``wheel_cmd`` and ``joint_states``.
    namespace : str
        Robot namespace of the topics.
    input : {'command', 'applied'}
        ``'command'``: ``wheel_cmd`` efforts held (zero-order hold) from their
        ``header.stamp`` to each ``joint_states`` stamp (0 before the first command).
        ``'applied'``: the efforts plant_sim reports in ``joint_states`` (the input it
        applied over the period *ending* at that stamp, after saturation and command
        timeout), shifted to the period they start: exact for a free-running simulation
        whose commands arrive late.
    command_timeout : float, optional
        With ``'command'``: a command older than this (s) counts as 0 V, as plant_sim does.

    Returns
    -------
    t, u_left, u_right, theta_left, theta_right : ndarrays (n,)
        ``joint_states`` stamps (s, duplicates dropped) and, at each, the input held from
        that stamp to the next one and the wheel angles (rad).
    """
    from mip_control.tools import bag as B
    data = B.read_topics(bag_path, ('wheel_cmd', 'joint_states'), namespace)
    if not data['joint_states']:
        raise ValueError(f'{bag_path}: no joint_states messages')
    js = B.joint_state_arrays(data['joint_states'])
    keep = _dedupe(js['t'])
    t = js['t'][keep]
    pos = js['position'][keep]
    if not np.all(np.isfinite(pos)):
        bad = int(np.sum(~np.all(np.isfinite(pos), axis=1)))
        raise ValueError(f'{bag_path}: {bad} joint_states without both wheel positions')
    if input == 'applied':
        eff = js['effort'][keep]
        if not np.all(np.isfinite(eff)):
            raise ValueError(f'{bag_path}: joint_states carry no applied efforts; use '
                             "input='command'")
        u = np.vstack([eff[1:], eff[-1:]])             # effort at k+1 acts on [t_k, t_k+1)
    elif input == 'command':
        if not data['wheel_cmd']:
            raise ValueError(f'{bag_path}: no wheel_cmd messages')
        wc = B.wheel_command_arrays(data['wheel_cmd'])
        ck = _dedupe(wc['t'])
        # of several commands with one stamp the last received wins (as in plant_sim)
        tc = wc['t'][ck]
        last = {}
        for i, ti in enumerate(wc['t']):
            last[ti] = i
        cu = np.array([[wc['left'][last[ti]], wc['right'][last[ti]]] for ti in tc], float)
        pos_c = np.searchsorted(tc, t + 1e-9, side='right') - 1
        u = np.where(pos_c[:, None] >= 0, cu[np.maximum(pos_c, 0)], 0.0)
        if command_timeout is not None and command_timeout > 0:
            age = t - tc[np.maximum(pos_c, 0)]
            u[(pos_c >= 0) & (age > command_timeout + 1e-9)] = 0.0
        u = np.nan_to_num(u, nan=0.0)
    else:
        raise ValueError(f"input must be 'command' or 'applied', got {input!r}")
    return t, u[:, 0].copy(), u[:, 1].copy(), pos[:, 0].copy(), pos[:, 1].copy()


# --------------------------------------------------------------------------- report

def reference_models(params: dict) -> dict:
    """The (4.14) model from the tables (``J_l = J_W``) and §4.2's identified one."""
    from mip_control.models.motor import IDENTIFIED_4_2, motor_constants, motor_state_space
    out = {}
    if params.get('model') == 'mip':
        from mip_control.parameters.spec import validate
        p = validate(params, 'parameters')
        A, Bm = motor_state_space(motor_constants(p))
        out['tables_4_14'] = {'a': float(A[1, 1]), 'b': float(Bm[1, 0]),
                              'label': '(4.14) from Tables 4.1-4.3 (J_l = J_W)'}
    out['identified_4_2'] = {'a': IDENTIFIED_4_2['a'], 'b': IDENTIFIED_4_2['b'],
                             'sample_time': IDENTIFIED_4_2['sample_time'],
                             'label': 'section 4.2 identified (RPEM, Ts = 0.04 s)'}
    for ref in out.values():
        ref['tau'] = -1.0 / ref['a']
        ref['gain'] = -ref['b'] / ref['a']
    return out


def identify_bag(bag_path, params: dict, *, wheel: str = 'both', method: str = 'pem',
                 input: str = 'command', namespace: str = '') -> dict:
    """Load, fit (per wheel and pooled) and compare with the references.

    Returns ``{'bag', 'samples', 'sample_time', 'duration', 'input_range', 'method',
    'input', 'fits': {name: MotorFit}, 'reference': {name: {a, b, tau, gain, label,
    fit_percent: {record: %}}}, 'data': (t, uL, uR, thL, thR)}``.
    """
    t, uL, uR, thL, thR = load_experiment(bag_path, namespace=namespace, input=input)
    cols = {'left': (uL, thL), 'right': (uR, thR)}
    names = [wheel] if wheel in cols else ['left', 'right', 'both']
    fits = {}
    for name in names:
        if name == 'both':
            u = np.column_stack([uL, uR])
            th = np.column_stack([thL, thR])
        else:
            u, th = cols[name]
        fits[name] = fit_motor(t, u, th, method=method)
    refs = reference_models(params)
    for ref in refs.values():
        ref['fit_percent'] = {}
        for name in names:
            if name == 'both':
                u, th = np.column_stack([uL, uR]), np.column_stack([thL, thR])
            else:
                u, th = cols[name]
            ref['fit_percent'][name] = fit_initial_state(ref['a'], ref['b'], t, u, th)[2]
    return {'bag': str(bag_path), 'samples': int(t.size), 'sample_time': fits[names[0]]
            .sample_time, 'duration': float(t[-1] - t[0]),
            'input_range': [float(min(uL.min(), uR.min())), float(max(uL.max(), uR.max()))],
            'method': method, 'input': input, 'fits': fits, 'reference': refs,
            'data': (t, uL, uR, thL, thR)}


def _jsonable(result: dict) -> dict:
    def f(x):
        return None if x is None or not math.isfinite(x) else float(x)
    refs = {k: {kk: (f(vv) if isinstance(vv, float) else
                     {r: f(p) for r, p in vv.items()} if isinstance(vv, dict) else vv)
                for kk, vv in v.items()} for k, v in result['reference'].items()}
    out = {k: result[k] for k in ('bag', 'samples', 'sample_time', 'duration', 'input_range',
                                  'method', 'input')}
    out['fits'] = {k: v.to_dict() for k, v in result['fits'].items()}
    out['reference'] = refs
    for k in ('plot', 'experiment'):
        if k in result:
            out[k] = result[k]
    return out


def format_identification(result: dict) -> str:
    """Text report: a, b with 95 % intervals and fit quality, beside the references."""
    lines = [f"mip identify: {result['bag']}",
             f"  {result['samples']} samples, Ts = {result['sample_time'] * 1e3:.3f} ms, "
             f"{result['duration']:.2f} s, input {result['input_range'][0]:+.2f} .. "
             f"{result['input_range'][1]:+.2f} V ({result['input']})",
             "  model theta'' = a theta' + b V (4.14); "
             + ('output-error prediction error method (zero Kalman gain: white output '
                'noise)' if result['method'] == 'pem' else 'ARX (equation error) only'),
             '',
             f"  {'':<24}{'a (1/s)':>12} {'95 % CI':>23} {'b (rad/s^2/V)':>14} "
             f"{'95 % CI':>23} {'tau (s)':>9} {'gain (rad/s/V)':>15} {'fit %':>7} "
             f"{'speed %':>8}"]
    for name, fit in result['fits'].items():
        label = {'both': 'pooled (both wheels)'}.get(name, f'{name} wheel')
        lines.append(
            f'  {label:<24}{fit.a:>12.4f} [{fit.ci_a[0]:>10.4f}, {fit.ci_a[1]:>10.4f}] '
            f'{fit.b:>14.4f} [{fit.ci_b[0]:>10.4f}, {fit.ci_b[1]:>10.4f}] {fit.tau:>9.4g} '
            f'{fit.gain:>15.4f} {fit.fit_percent:>7.2f} {fit.fit_percent_speed:>8.2f}')
    lines.append('')
    for key, ref in result['reference'].items():
        fits = ', '.join(f'{k} {v:.1f} %' for k, v in ref['fit_percent'].items())
        short = {'tables_4_14': '(4.14) from the tables', 'identified_4_2':
                 'section 4.2 identified'}.get(key, key)
        lines.append(f"  {short:<24}{ref['a']:>12.4f} {'':>23} {ref['b']:>14.4f} {'':>23} "
                     f"{ref['tau']:>9.4g} {ref['gain']:>15.4f}")
        lines.append(f"  {'':<24}{ref['label']}; fit on this data (initial state fitted): "
                     f"{fits}")
    if 'tables_4_14' not in result['reference']:
        lines.append('  (4.14) n/a: the configured model is not the voltage-driven MIP')
    lines.append('')
    for name, fit in result['fits'].items():
        refs = result['reference']
        rel = ''
        if 'tables_4_14' in refs:
            r = refs['tables_4_14']
            rel = (f"; vs (4.14): a {100 * (fit.a / r['a'] - 1):+.3f} %, "
                   f"b {100 * (fit.b / r['b'] - 1):+.3f} %")
        lines.append(f'  {name}: se(a) {fit.se_a:.3g}, se(b) {fit.se_b:.3g}, corr(a,b) '
                     f'{fit.corr_ab:+.3f}, residual RMS {fit.residual_rms:.3g} rad, lag-1 '
                     f'autocorrelation {fit.residual_lag1:+.2f}{rel}'
                     + ('' if fit.success else f' [optimiser: {fit.message}]'))
    if result['sample_time'] * 368.9 > math.pi:
        lines.append(f"  note: §4.2's pole at -368.9 rad/s is beyond the Nyquist frequency "
                     f"{math.pi / result['sample_time']:.1f} rad/s of this sampling")
    if 'plot' in result:
        lines.append(f"  figure: {result['plot']}")
    return '\n'.join(lines) + '\n'


def plot_identification(path: str | Path, result: dict) -> Path:
    """Fig. 4.3 layout: measured vs predicted angle and speed (and the input) per wheel."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fits = result['fits']
    wheels = [w for w in WHEELS if w in fits] or ['left', 'right']
    fig, axes = plt.subplots(3, len(wheels), figsize=(7 * len(wheels), 9), sharex=True,
                             squeeze=False)
    refs = result['reference']
    for c, w in enumerate(wheels):
        j = WHEELS.index(w)
        if w in fits:
            fit, col = fits[w], 0
        else:
            fit, col = fits['both'], j
        t = fit.t - fit.t[0]
        ax = axes[0, c]
        ax.plot(t, fit.theta[:, col], color='k', lw=1.0, label='measured')
        ax.plot(t, fit.theta_hat[:, col], color='C1', ls='--', lw=1.2,
                label=f'identified (a={fit.a:.3g}, b={fit.b:.3g})')
        if 'tables_4_14' in refs:
            r = refs['tables_4_14']
            th, _, _ = fit_initial_state(r['a'], r['b'], fit.t, fit.u[:, col],
                                         np.nan_to_num(fit.theta[:, col],
                                                       nan=np.nanmean(fit.theta[:, col])))
            ax.plot(t, th[:, 0], color='C2', ls=':', lw=1.0,
                    label=f"(4.14) tables (a={r['a']:.3g}, b={r['b']:.3g})")
        ax.set_ylabel('wheel angle (rad)')
        ax.set_title(f'{w} wheel: fit {fit.fit_percent:.1f} % (angle), '
                     f'{fit.fit_percent_speed:.1f} % (speed)')
        ax.legend(loc='best', fontsize=8)
        ax = axes[1, c]
        ax.plot(t, fit.omega_meas[:, col], color='k', lw=0.8, label='measured (dtheta/Ts)')
        ax.plot(t, fit.omega_hat[:, col], color='C1', ls='--', lw=1.2, label='identified')
        ax.set_ylabel('wheel speed (rad/s)')
        ax.legend(loc='best', fontsize=8)
        ax = axes[2, c]
        ax.step(t, fit.u[:, col], where='post', color='C0', lw=1.0)
        ax.set_ylabel('input (V)')
        ax.set_xlabel('time (s)')
    fig.suptitle(f"mip identify: {Path(result['bag']).name}")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- experiment

def run_experiment(config: str | Path, *, duration: float = 60.0, out: str | Path = 'runs',
                   sample_time: float = 0.04, amplitude: float = 6.0, seed: int = 0,
                   lockstep: bool = True, rtf: float = 0.0, overrides=(), context=None,
                   progress=None, wall_timeout: float | None = None) -> Path:
    """Record a PRBS experiment with plant_sim in ``held`` mode; return the bag path.

    plant_sim (``held: true``: body clamped upright, wheels free), the PRBS node
    (:class:`mip_control.prbs_node.PrbsNode`) and the bag recorder run in this process on
    one private EventsExecutor until ``duration`` s of sim time.

    ``lockstep`` (default): the PRBS node answers each ``joint_states`` sample with a
    ``wheel_cmd`` of that stamp and plant_sim advances only then, so the recorded command
    is exactly the input of each period and the run goes as fast as the CPU allows.
    Without it plant_sim runs free at ``rtf`` (0 = as fast as possible) and the PRBS node
    publishes on a sim-time timer: commands then reach the plant late by a variable
    amount, so fit that bag with ``input='applied'``.

    Parameters
    ----------
    context : rclpy Context, optional
        Initialised context to use; default a new one (initialised and shut down here).
    overrides : sequence of rclpy Parameter
        Extra parameters for plant_sim (e.g. physical ``--set`` values).
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from mip_sim.plant_sim import PlantSim

    from mip_control.tools.bag import unique_bag_path
    from mip_control.ros.prbs_node import PrbsNode
    from mip_control.tools.record import BagRecorder
    from mip_control.ros.common import make_executor

    own = context is None
    if own:
        context = Context()
        rclpy.init(context=context)
    nodes = []
    executor = None
    recorder = None
    try:
        cli = ['--ros-args', '--params-file', str(config)]
        plant = PlantSim(context=context, cli_args=cli, parameter_overrides=[
            *overrides, Parameter('held', value=True), Parameter('lockstep', value=lockstep),
            Parameter('real_time_factor', value=float(rtf)),
            Parameter('use_sim_time', value=False)])
        nodes.append(plant)
        if not plant.has_parameter('held') or not plant.get_parameter('held').value:
            raise RuntimeError("plant_sim has no 'held' mode (parameter 'held')")
        prbs_node = PrbsNode(context=context, parameter_overrides=[
            Parameter('use_sim_time', value=True),
            Parameter('sample_time', value=float(sample_time)),
            Parameter('amplitude', value=float(amplitude)), Parameter('seed', value=int(seed)),
            Parameter('lockstep', value=bool(lockstep))])
        nodes.append(prbs_node)
        bag_path = unique_bag_path(out, time.strftime('mip_identify_%Y%m%d_%H%M%S'))
        recorder = BagRecorder(bag_path, storage='mcap', topics=list(EXPERIMENT_TOPICS),
                               context=context,
                               parameter_overrides=[Parameter('use_sim_time', value=True)])
        nodes.append(recorder)
        executor = make_executor('events', context)
        for n in nodes:
            executor.add_node(n)
        wall0 = time.monotonic()
        next_print = wall0 + 1.0
        end_ns = int(round(duration * 1e9))
        # EventsExecutor.spin() of rclpy 7.1 ignores shutdown: spin_once, bounded
        while plant.plant.t_ns < end_ns and context.ok():
            executor.spin_once(timeout_sec=0.05)
            now = time.monotonic()
            if wall_timeout is not None and now - wall0 > wall_timeout:
                raise TimeoutError(f'identification experiment: sim time {plant.plant.t:.2f} '
                                   f's of {duration} s after {wall_timeout} s wall time')
            if progress is not None and now >= next_print:
                next_print = now + 1.0
                progress(f'  t = {plant.plant.t:6.2f} s of {duration:g} s, '
                         f'{recorder.message_count} messages recorded', flush=True)
        # stop the plant, then take what is still queued for the recorder
        executor.remove_node(plant)
        idle, deadline = 0, time.monotonic() + 2.0
        while idle < 3 and time.monotonic() < deadline:
            before = recorder.message_count
            executor.spin_once(timeout_sec=0.02)
            idle = idle + 1 if recorder.message_count == before else 0
        recorder.close()
        return Path(bag_path)
    finally:
        if recorder is not None:
            recorder.close()
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        for n in nodes:
            n.destroy_node()
        if own:
            rclpy.try_shutdown(context=context)


# --------------------------------------------------------------------------- CLI

def add_identify_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mip identify`` (``--config``/``--set`` come from the CLI's common options)."""
    parser.add_argument('bag', nargs='?', default=None, metavar='BAG',
                        help='rosbag2 directory with wheel_cmd (volts) and joint_states '
                             '(wheel angles) of a PRBS experiment, wheels free')
    parser.add_argument('--json', action='store_true', help='machine-readable output')
    parser.add_argument('--plot', default=None, metavar='OUT.png',
                        help='figure as Fig. 4.3: measured vs predicted angle and speed')
    parser.add_argument('--wheel', choices=('left', 'right', 'both'), default='both',
                        help="fit one wheel, or 'both': each wheel and both pooled "
                             '(default)')
    parser.add_argument('--method', choices=('pem', 'arx'), default='pem',
                        help='pem: output-error prediction error method (default); arx: '
                             'linear equation-error fit only')
    parser.add_argument('--input', choices=('command', 'applied'), default=None,
                        help='command: wheel_cmd held at each joint_states stamp (default '
                             'for a BAG); applied: the effort plant_sim reports in '
                             'joint_states')
    parser.add_argument('--namespace', default='', metavar='NS',
                        help='robot namespace the topics were recorded under')
    parser.add_argument('--experiment', action='store_true',
                        help='first record an experiment: plant_sim held in the air '
                             '(held: true), a PRBS on both wheels, in this process')
    parser.add_argument('--duration', type=float, default=60.0, metavar='SECONDS',
                        help='--experiment: sim time to record (default 60)')
    parser.add_argument('--out', default='runs', metavar='DIR',
                        help='--experiment: directory for the bag (default runs/)')
    parser.add_argument('--sample-time', type=float, default=0.04, metavar='SECONDS',
                        help='--experiment: PRBS bit time (default 0.04 s as in section 4.2)')
    parser.add_argument('--amplitude', type=float, default=6.0, metavar='VOLTS',
                        help='--experiment: PRBS levels +-VOLTS (default 6)')
    parser.add_argument('--seed', type=int, default=0,
                        help='--experiment: PRBS seed (default 0)')
    parser.add_argument('--lockstep', action=argparse.BooleanOptionalAction, default=True,
                        help='--experiment: plant advances on each command (default); '
                             '--no-lockstep: free-running plant, PRBS on a sim-time timer')
    parser.add_argument('--rtf', type=float, default=0.0, metavar='FACTOR',
                        help='--experiment: real-time factor (default 0: as fast as possible)')


def _load_params(args) -> tuple[dict, Path]:
    from mip_control.parameters.spec import apply_overrides, read_params_file
    from mip_control.parameters.paths import config_path
    path = config_path(getattr(args, 'config', None) or 'mip.yaml')
    return apply_overrides(read_params_file(path), list(getattr(args, 'set', None) or [])), path


def _parameter_overrides(items):
    from rclpy.parameter import Parameter

    from mip_control.parameters.spec import apply_overrides
    return [Parameter(k, value=float(v) if isinstance(v, int) and not isinstance(v, bool)
                      else v) for k, v in apply_overrides({}, list(items or [])).items()]


def identify_main(args: argparse.Namespace) -> int:
    """Handler of ``mip identify``; returns the exit status (2: bad input)."""
    params, cfg = _load_params(args)
    experiment = None
    bag = args.bag
    input_kind = args.input
    if args.experiment:
        if params.get('model') != 'mip':
            print(f"mip identify: error: --experiment needs the voltage-driven model 'mip' "
                  f"(config {cfg} has model {params.get('model')!r})", file=sys.stderr)
            return 2
        import os
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        log = None if args.json else print
        if log:
            print(f'mip identify: experiment, plant_sim held (wheels free), PRBS '
                  f'+-{args.amplitude:g} V every {args.sample_time:g} s, {args.duration:g} s '
                  f"sim time, {'lockstep' if args.lockstep else 'free-running'}", flush=True)
        try:
            bag = run_experiment(cfg, duration=args.duration, out=args.out,
                                 sample_time=args.sample_time, amplitude=args.amplitude,
                                 seed=args.seed, lockstep=args.lockstep, rtf=args.rtf,
                                 overrides=_parameter_overrides(args.set), progress=log)
        except RuntimeError as exc:
            print(f'mip identify: error: {exc}', file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print('mip identify: interrupted', file=sys.stderr)
            return 130
        experiment = {'bag': str(bag), 'duration': args.duration,
                      'sample_time': args.sample_time, 'amplitude': args.amplitude,
                      'seed': args.seed, 'lockstep': bool(args.lockstep)}
        if input_kind is None:
            input_kind = 'command' if args.lockstep else 'applied'
    if bag is None:
        print('mip identify: error: give a BAG (or --experiment)', file=sys.stderr)
        return 2
    try:
        result = identify_bag(bag, params, wheel=args.wheel, method=args.method,
                              input=input_kind or 'command', namespace=args.namespace)
    except Exception as exc:          # rosbags raises several types for a bad bag
        print(f'mip identify: error: {bag}: {exc}', file=sys.stderr)
        return 2
    if experiment is not None:
        result['experiment'] = experiment
    if args.plot:
        result['plot'] = str(plot_identification(args.plot, result))
    if args.json:
        print(json.dumps(_jsonable(result), indent=2))
    else:
        sys.stdout.write(format_identification(result))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m mip_control.identify`` (the same options as ``mip identify``)."""
    parser = argparse.ArgumentParser(prog='mip identify', description=__doc__.splitlines()[0])
    parser.add_argument('--config', default=None, metavar='PATH')
    parser.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    add_identify_arguments(parser)
    return identify_main(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
