"""Document 000, section 4.5: zero-input responses about the hanging point (no rclpy).

The document releases the pendulum from rest at ``phi_P(0) = 0.5`` and ``0.95`` rad from
the hanging position and compares the nonlinear model (4.38)-(4.40) with its linearisation
(4.47)-(4.52) (Figs. 4.7, 4.8). Zero input means 0 V across the motor terminals, so the
back-emf still brakes the wheels (DESIGN.md): the oscillation decays.

Coordinates: our pitch ``phi`` is 0 upright, so the hanging point is ``phi = pi`` and the
document's angle from the hanging position is ``theta_P = pi - phi`` (mip_model.py).

Two parameter sets are compared: the tables verbatim (config/mip.yaml) and the effective
inertias that reproduce the printed matrix (4.52) (:data:`PRINTED_OVERRIDES`), whose
linear model has the printed poles ``-0.206 +- 3.90i``. Both on the document's own
equations (``reaction_torque: document``, the motor reaction as printed in (4.27)),
whatever the config says, as ``mip model``'s side by side with (4.46)/(4.52).
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
from scipy.linalg import expm
from scipy.special import ellipk

from mip_control.models.base import PlantModel
from mip_control.models.registry import make_model

__all__ = ['PRINTED_OVERRIDES', 'INITIAL_ANGLES', 'rk4_zero_input', 'zero_input_response',
           'peaks', 'oscillation', 'pendulum_period_ratio', 'validation_report',
           'format_validation']

PRINTED_OVERRIDES = {'pendulum.J_P': 0.61, 'motor.J_m': 7.195e-6}
INITIAL_ANGLES = (0.5, 0.95)


def rk4_zero_input(model: PlantModel, x0, dt: float, n: int) -> np.ndarray:
    """``n`` fixed RK4 steps (the plant's :func:`mip_sim.integrator.rk4_step_floats`, no
    ground) with ``u = 0``; ``x0`` of shape ``(6,)`` or ``(N, 6)`` (N releases); returns
    shape ``(n + 1,) + x0.shape``."""
    from mip_sim.integrator import MassMatrix, rk4_step_floats
    x0 = np.asarray(x0, float)
    if x0.ndim > 1:
        return np.stack([rk4_zero_input(model, row, dt, n) for row in x0], axis=1)
    mass = MassMatrix(model)
    z = list(x0) + [0.0, 0.0]
    out = np.empty((n + 1, 6))
    out[0] = x0
    for i in range(n):
        z = rk4_step_floats(model, z, 0.0, 0.0, dt, None, mass, 0.0, None)
        out[i + 1] = z[:6]
    return out


def zero_input_response(model: PlantModel, theta0, t_end: float = 10.0,
                        dt: float = 1e-3, linear: bool = False):
    """Release from rest at ``theta_P = theta0`` from the hanging point, 0 V input.

    ``theta0`` may be a sequence: the releases are integrated together (a batch).

    Returns
    -------
    t : (n,) array
    theta : (n,) or (n, len(theta0)) array
        Document angle from the hanging position, ``theta_P = pi - phi`` (rad).
    states : (n, 6) or (n, len(theta0), 6) array
        Full state (REP-103; for ``linear`` the deviation from the hanging point plus it).
    """
    n = int(round(t_end / dt))
    t = np.arange(n + 1) * dt
    theta0 = np.asarray(theta0, float)
    hanging = model.operating_point('hanging')
    x0 = np.broadcast_to(hanging, theta0.shape + (6,)).copy()
    x0[..., 2] = math.pi - theta0
    if linear:
        A, _ = model.linearize('hanging')
        step = expm(A * dt)                      # exact discretisation of x' = A x
        dx = np.empty((n + 1,) + x0.shape)
        dx[0] = x0 - hanging
        for i in range(n):
            dx[i + 1] = dx[i] @ step.T
        states = dx + hanging
    else:
        states = rk4_zero_input(model, x0, dt, n)
    return t, math.pi - states[..., 2], states


def peaks(t, y, rel_floor: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Times and values of the interior local maxima of ``y`` above ``rel_floor * max|y|``.

    Each is refined by the parabola through its three samples.
    """
    t, y = np.asarray(t, float), np.asarray(y, float)
    floor = rel_floor * np.max(np.abs(y))
    i = np.nonzero((y[1:-1] > y[:-2]) & (y[1:-1] >= y[2:]) & (y[1:-1] > floor))[0] + 1
    y0, y1, y2 = y[i - 1], y[i], y[i + 1]
    denom = y0 - 2 * y1 + y2
    off = np.where(denom != 0, 0.5 * (y0 - y2) / np.where(denom != 0, denom, 1), 0.0)
    return t[i] + off * (t[1] - t[0]), y1 - 0.25 * (y0 - y2) * off


def oscillation(t, y, rel_floor: float = 0.01) -> tuple[float, float, int]:
    """Period and logarithmic decrement per cycle of a decaying oscillation.

    From the :func:`peaks`: the period is the mean peak-to-peak time, the decrement the
    mean of ``ln(y_k / y_k+1)``. The release point ``t[0]`` is not counted (the fast real
    mode distorts the first cycle). Returns ``(period, log_decrement, cycles)``; NaN when
    fewer than two peaks.
    """
    tp, yp = peaks(t, y, rel_floor)
    if tp.size < 2:
        return math.nan, math.nan, 0
    return (float(np.mean(np.diff(tp))), float(np.mean(np.log(yp[:-1] / yp[1:]))),
            int(tp.size - 1))


def pendulum_period_ratio(theta0: float) -> float:
    """Simple-pendulum period at amplitude ``theta0`` over its small-angle period.

    ``T / T0 = 2 K(sin^2(theta0 / 2)) / pi`` (complete elliptic integral, parameter m).
    """
    return float(2.0 * ellipk(math.sin(theta0 / 2) ** 2) / math.pi)


def _balance_pair(model: PlantModel) -> complex:
    ev = np.linalg.eigvals(model.linearize('hanging')[0][:4, :4])
    return complex(ev[np.argmax(ev.imag)])


def validation_report(params: Mapping[str, Any], t_end: float = 10.0, dt: float = 1e-3,
                      angles=INITIAL_ANGLES) -> dict:
    """Section 4.5 for the tables' parameters and for the printed-matrix parameters.

    Returns
    -------
    dict
        ``{'sets': {name: {'overrides', 'eigenvalue': [re, im], 'linear_period',
        'linear_log_decrement', 'curves': [{'theta0', 'kind', 'period',
        'log_decrement', 'cycles', 'first_period', 'first_amplitude', 't', 'theta'},
        ...]}}, 'dt', 't_end'}``. ``first_period`` is the release to
        the first return peak, ``first_amplitude`` the geometric mean of the two peaks
        (the amplitude at which to read the pendulum formula for that cycle); ``t`` and
        ``theta`` are the response curves (arrays, for plots).
    """
    base = dict(params)
    base['model'] = 'mip'
    base['reaction_torque'] = 'document'         # the document's equations, as printed
    out = {'sets': {}, 'dt': dt, 't_end': t_end, 'equations': 'document'}
    for name, overrides in (('tables', {}), ('printed', PRINTED_OVERRIDES)):
        model = make_model({**base, **overrides}, f'validation ({name})')
        lam = _balance_pair(model)
        entry = {'overrides': dict(overrides), 'eigenvalue': [lam.real, lam.imag],
                 'linear_period': 2 * math.pi / lam.imag,
                 'linear_log_decrement': 2 * math.pi * -lam.real / lam.imag, 'curves': []}
        runs = {kind: zero_input_response(model, list(angles), t_end, dt, kind == 'linear')
                for kind in ('nonlinear', 'linear')}
        for j, theta0 in enumerate(angles):
            for kind in ('nonlinear', 'linear'):
                t, thetas, _ = runs[kind]
                theta = thetas[:, j]
                period, dec, cycles = oscillation(t, theta)
                tp, yp = peaks(t, theta)
                entry['curves'].append({
                    'theta0': theta0, 'kind': kind, 'period': period, 'log_decrement': dec,
                    'cycles': cycles, 'first_period': float(tp[0]),
                    'first_amplitude': math.sqrt(theta0 * yp[0]), 't': t, 'theta': theta})
        out['sets'][name] = entry
    return out


def format_validation(report: dict) -> str:
    """Text table of :func:`validation_report` (without the curves)."""
    lines = ['Document 000 section 4.5: zero-input response about the hanging point '
             '(0 V, back-emf braking)',
             f"  RK4 dt = {report['dt'] * 1e3:g} ms over {report['t_end']:g} s; "
             "theta_P = pi - phi from hanging; the document's equations (motor reaction as "
             'printed in (4.27), whatever the config says)', '']
    for name, s in report['sets'].items():
        ov = ', '.join(f'{k}={v:g}' for k, v in s['overrides'].items()) or 'tables verbatim'
        re_, im = s['eigenvalue']
        lines.append(f'  {name} ({ov}): linear poles {re_:+.4f} +- {im:.4f}i -> period '
                     f"{s['linear_period']:.4f} s, log decrement {s['linear_log_decrement']:.4f}")
        lines.append(f"    {'theta0':>6} {'model':<10} {'period s':>8} {'/linear':>7} "
                     f"{'log dec':>7} {'cycles':>6} {'1st cycle':>9} {'/linear':>7} "
                     f"{'pendulum':>8}")
        lin = {c['theta0']: c for c in s['curves'] if c['kind'] == 'linear'}
        for c in s['curves']:
            ref = lin[c['theta0']]
            pend = (f"{pendulum_period_ratio(c['first_amplitude']):>8.4f}"
                    if c['kind'] == 'nonlinear' else f"{'-':>8}")
            lines.append(f"    {c['theta0']:>6.2f} {c['kind']:<10} {c['period']:>8.4f} "
                         f"{c['period'] / ref['period']:>7.4f} {c['log_decrement']:>7.4f} "
                         f"{c['cycles']:>6d} {c['first_period']:>9.4f} "
                         f"{c['first_period'] / ref['first_period']:>7.4f} {pend}")
    lines.append('  period, log dec: means over the cycles after the first; 1st cycle: release '
                 'to first return;')
    lines.append('  pendulum: simple-pendulum T/T0 = 2K(sin^2(a/2))/pi at that cycle\'s mean '
                 'amplitude a')
    return '\n'.join(lines) + '\n'
