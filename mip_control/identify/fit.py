"""Fit of the DC motor model of document 000, section 4.2, to an experiment (no rclpy).

The motor with its gearbox and the wheel as load, eq. (4.14)/(4.15), is::

    theta'' = a theta' + b V,        y = theta

(``a = -(B_eq + eta_g eta_m K_m K_g^2 K_e / R_a) / J_eq``, ``b = eta_g eta_m K_m K_g /
(J_eq R_a)``). Section 4.2 identifies it from a PRBS voltage experiment (robot held in the
air, wheels free) sampled at 0.04 s with a recursive prediction error method and prints
``a = -368.9291``, ``b = 180.4475`` (:data:`mip_control.models.motor.IDENTIFIED_4_2`); Fig. 4.3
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

"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ['discretize_motor', 'simulate_motor', 'nrmse_fit', 'arx_motor', 'MotorFit',
           'fit_initial_state', 'fit_motor']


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
