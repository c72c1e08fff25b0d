"""Drive friction from a slow voltage ramp, wheels off the ground (no rclpy).

Karnopp's model of one drive as seen at the wheel (torque per volt ``kt`` of (4.12) at
stall, ``J`` the equivalent inertia of (4.13))::

    moving:  J w' = kt V - c w - T_c sign(w)
    stuck:   w = 0 while |kt V| <= T_s (break-away)

``c`` is the whole viscous term (the back-emf braking ``kb`` of (4.12) plus the
mechanical ``B_eq``: with a voltage input the two are one coefficient). The ramp
(``0 -> +V -> -V -> 0``, slow against ``J / c``) gives both parts of the record:

* moving samples: the linear regression of ``kt V`` on ``[w', w, sign(w)]``, with ``w``
  and ``w'`` from a Savitzky-Golay fit of the encoder angle over ``window`` s, sampled
  once per window so the regression's residuals are close to independent (ordinary least
  squares intervals, Student's ``t``); the first ``skip`` s after each start are left out;
* each start from rest: the time ``t_b`` the wheel broke away, fitted to the angle over
  the next ``settle`` s by the moving dynamics (known ``J``, ``c``, ``T_c``, from ``w = 0``
  at ``t_b``), hence ``T_s = kt |V(t_b)|``; the interval from that fit (the starts pooled:
  their mean and its standard error with Student's ``t`` over the starts, the wheels that
  start within 0.1 s of each other counted as one start).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mip_control.identify.estimate import Estimate, estimate

__all__ = ['FrictionFit', 'fit_friction_ramp']


@dataclass
class FrictionFit:
    """``viscous`` (N m s/rad), ``coulomb`` and ``breakaway`` (N m) and ``inertia`` (kg
    m^2) as :class:`~mip_control.identify.estimate.Estimate`, the starts seen."""

    viscous: Estimate
    coulomb: Estimate
    breakaway: Estimate
    inertia: Estimate
    starts: int


def _starts(y, step):
    """``(index, samples at rest before)`` where a wheel at rest (encoder unchanged for 20
    samples or more) starts moving."""
    moving = np.abs(np.diff(y)) > 0.5 * step
    idx = []
    rest = 0
    for k, m in enumerate(moving):
        if not m:
            rest += 1
        else:
            if rest >= 20:
                idx.append((k, rest))
            rest = 0
    return idx


def _simulate_from(tb, t, V, J, c, Tc, kt, direction, sub=20):
    """Angle increments after break-away at ``tb`` (w = 0 there) at the samples ``t``."""
    out = np.zeros(t.size)
    w, th, tt = 0.0, 0.0, tb
    for i, ti in enumerate(t):
        if ti <= tb:
            continue
        h = (ti - tt) / sub
        for _ in range(sub):
            v = V(tt)
            w += h * (kt * v - c * w - Tc * direction) / J
            th += h * w
            tt += h
        out[i] = th
    return out


def fit_friction_ramp(t, u, wheel_pos, kt: float, *, window: float = 0.2,
                      skip: float = 0.5, settle: float = 0.4, step: float = None
                      ) -> FrictionFit:
    """Viscous, Coulomb and break-away torques of a ramp record (module docstring).

    Parameters
    ----------
    t : (n,) sample times (s); u : (n,) or (n, m) volts held from each sample;
    wheel_pos : (n,) or (n, m) encoder angles (rad), one column per wheel (pooled).
    kt : float
        Stall torque per volt (N m/V), from the data sheet, (4.12).
    step : float, optional
        Encoder step (rad); default the smallest non-zero angle change seen.
    """
    from scipy.optimize import least_squares
    from scipy.signal import savgol_filter
    from scipy.stats import t as student_t
    t = np.asarray(t, float)
    U = np.asarray(u, float).reshape(t.size, -1)
    Y = np.asarray(wheel_pos, float).reshape(t.size, -1)
    Ts = float(np.median(np.diff(t)))
    n_win = max(5, int(round(window / Ts)) | 1)
    if step is None:
        d = np.abs(np.diff(Y, axis=0))
        step = float(np.min(d[d > 1e-12])) if np.any(d > 1e-12) else 1e-6
    rows, rhs, starts = [], [], []
    for j in range(Y.shape[1]):
        y = Y[:, j]
        w = savgol_filter(y, n_win, 3, deriv=1, delta=Ts)
        a = savgol_filter(y, n_win, 3, deriv=2, delta=Ts)
        st = _starts(y, step)
        starts += [(j, k, rest) for k, rest in st]
        keep = np.abs(w) > 20 * step / window
        for k, _ in st:
            keep[k:k + int(round((skip + window) / Ts))] = False
        keep[:n_win] = keep[-n_win:] = False
        sel = np.flatnonzero(keep)[::n_win]
        rows.append(np.column_stack([a[sel], w[sel], np.sign(w[sel])]))
        rhs.append(kt * U[sel, j])
    X, b = np.vstack(rows), np.concatenate(rhs)
    if X.shape[0] < 10:
        raise ValueError(f'friction ramp too short: {X.shape[0]} moving windows, need 10')
    coef, *_ = np.linalg.lstsq(X, b, rcond=None)
    r = b - X @ coef
    dof = max(X.shape[0] - 3, 1)
    cov = float(r @ r) / dof * np.linalg.inv(X.T @ X)
    q = float(student_t.ppf(0.975, dof))
    J, c, Tc = (float(v) for v in coef)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    # break-away of each start
    tbs = []
    for j, k, rest in starts:
        y, uj = Y[:, j], U[:, j]
        lo = max(k - min(rest, int(round(1.0 / Ts))), 0)      # at rest since
        hi = min(k + int(round(settle / Ts)), t.size)
        direction = 1.0 if y[min(k + 1, t.size - 1)] > y[k] else -1.0
        tt = t[lo:hi]
        y0 = y[k]

        def V(x, lo=lo, uj=uj):
            i = min(max(int(np.searchsorted(t, x, side='right')) - 1, 0), t.size - 1)
            return uj[i]

        def res(p, tt=tt, yy=y[lo:hi], direction=direction, V=V):
            r = p[1] + _simulate_from(p[0], tt, V, J, c, Tc, kt, direction, sub=4) - yy
            return r

        try:
            sol = least_squares(res, [t[k], y0],
                                bounds=([tt[0], y0 - 0.5 * step],
                                        [t[min(k + 1, t.size - 1)], y0 + 0.5 * step]),
                                diff_step=1e-4)
        except ValueError:
            continue
        tbs.append((float(sol.x[0]), abs(kt * np.interp(sol.x[0], t, uj))))
    # wheels that start together (both driven alike) are one event, not two
    events: list[list[float]] = []
    for when, torque in sorted(tbs):
        if events and when - events[-1][0] < 0.1:
            events[-1][1].append(torque)
        else:
            events.append([when, [torque]])
    tbs = [float(np.mean(torques)) for _, torques in events]
    if len(tbs) >= 2:
        tb = np.array(tbs)
        qb = float(student_t.ppf(0.975, tb.size - 1))
        brk = estimate(float(tb.mean()), float(tb.std(ddof=1) / math.sqrt(tb.size)), qb, 'N m')
    elif tbs:
        brk = estimate(tbs[0], kt * step, unit='N m')
    else:
        raise ValueError('friction ramp: the wheels never started from rest')
    return FrictionFit(viscous=estimate(c, se[1], q, 'N m s/rad'),
                       coulomb=estimate(Tc, se[2], q, 'N m'), breakaway=brk,
                       inertia=estimate(J, se[0], q, 'kg m^2'), starts=len(starts))
