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

Friction (:func:`friction_release`): the document says (section 4.5, Figs. 4.7/4.8) that
its experiments converge faster than its simulations because of friction. The same
releases on the plant of :mod:`mip_sim` (its :class:`~mip_sim.integrator.Plant`, the
drive's stick-slip friction of :mod:`mip_sim.drive`) with a real profile's Coulomb and
break-away torques (``config/mip_real.yaml``), beside the same plant without them. This
runs on the physical equations (``reaction_torque: physical``, the config's): the printed
reaction of (4.27) is not an internal torque between wheel and body, so a friction torque
given through the model's input does work there (a stuck wheel pumps energy into the
swing) and is not a friction.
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
           'format_validation', 'FRICTION_KEYS', 'rolling_period', 'friction_release']

#: The drive parameters of the friction release (a real profile's; mip_sim.drive): the
#: wheel-body friction alone, not the gears' free play.
FRICTION_KEYS = ('drive.coulomb_torque', 'drive.breakaway_torque')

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
                      angles=INITIAL_ANGLES, drive: Mapping[str, Any] | None = None) -> dict:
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
        ``theta`` are the response curves (arrays, for plots); ``'friction'``: the
        :func:`friction_release` with ``drive`` (``None`` without).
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
    out['friction'] = None if drive is None else friction_release(params, drive, angles,
                                                                  dt=dt)
    return out


def rolling_period(model: PlantModel) -> float:
    """Small-oscillation period (s) about the hanging point of the robot with its wheels
    locked to the body, rolling without slip as one rigid body: ``x' = r phi'`` in the
    kinetic energy of ``M(phi)`` (:class:`~mip_sim.integrator.MassMatrix`) gives the inertia
    ``m11 r^2 + 2 r M_12(pi) + m22`` against the pendulum's ``m g L`` of (4.38)-(4.39)."""
    from mip_sim.ground import ground_masses
    from mip_sim.integrator import MassMatrix
    mass, r = MassMatrix(model), model.wheel_radius
    inertia = mass.m11 * r * r + 2.0 * r * float(mass.m12(math.pi)) + mass.m22
    return 2.0 * math.pi * math.sqrt(inertia / ground_masses(model)[1])


def friction_release(params: Mapping[str, Any], drive: Mapping[str, Any],
                     angles=INITIAL_ANGLES, t_end: float = 15.0, dt: float = 1e-3,
                     cycles: int = 2) -> dict:
    """The releases of section 4.5 on the plant with and without the drive's friction.

    Parameters
    ----------
    params : mapping
        plant_sim parameters of the ``mip`` model (its physical equations are used).
    drive : mapping
        The friction, :data:`FRICTION_KEYS` (e.g. ``config/mip_real.yaml``'s).
    cycles : int
        The decay is compared over the first ``cycles`` cycles (``2 cycles`` peaks of
        ``|theta_P|``, one each half cycle).

    Returns
    -------
    dict
        ``{'drive', 'rolling_period', 'curves': [{'theta0', 'kind' ('ideal' or
        'friction'), 'log_decrement' (per cycle: twice the mean ``ln`` of successive peaks of
        ``|theta_P|`` over the first ``cycles``), 't10' (first peak below 10 % of
        ``theta0``, s; NaN if none), 'stuck_at' (the wheels stick to the body from then
        on, s; NaN if not), 'residual' (mean peak after that, rad), 'residual_period'
        (s), 'final' (largest ``|theta_P|`` over the last 2 s), 't', 'theta'}, ...]}``.
    """
    from mip_control.parameters.spec import defaults
    from mip_control.parameters.tables import DRIVE
    from mip_sim.drive import drive_config
    from mip_sim.integrator import Plant
    base = {**params, 'model': 'mip', 'reaction_torque': 'physical'}
    model = make_model(base, 'validation (friction)')
    friction = {**defaults(DRIVE), **{k: float(drive[k]) for k in FRICTION_KEYS}}
    n = int(round(t_end / dt))
    t = np.arange(n + 1) * dt
    out = {'drive': {k: friction[k] for k in FRICTION_KEYS},
           'rolling_period': rolling_period(model), 'curves': []}
    for theta0 in angles:
        for kind in ('ideal', 'friction'):
            x0 = np.zeros(8)
            x0[2] = math.pi - theta0
            cfg = drive_config(friction, model) if kind == 'friction' else None
            plant = Plant(model, 1.0 / dt, 1.0 / dt, command_timeout=0.0,
                          ground_pitch_limit=None, initial_state=x0, drive=cfg)
            theta, slipping = np.empty(n + 1), np.zeros(n + 1, bool)
            theta[0] = theta0
            slipping[0] = cfg is not None
            for i in range(n):
                plant.step_control_period()
                theta[i + 1] = math.pi - plant.state[2]
                if cfg is not None:
                    slipping[i + 1] = not (plant.drive.stuck[0] and plant.drive.stuck[1])
            tp, yp = peaks(t, np.abs(theta), 0.0)
            k = min(2 * cycles, yp.size - 1)
            below = np.flatnonzero(yp < 0.1 * theta0)
            moved = np.flatnonzero(slipping)
            stuck_at = (t[moved[-1] + 1] if cfg is not None and moved.size
                        and moved[-1] < n else math.nan)
            after = tp > stuck_at if math.isfinite(stuck_at) else np.zeros(tp.size, bool)
            out['curves'].append({
                'theta0': theta0, 'kind': kind,
                'log_decrement': float(2.0 * np.mean(np.log(yp[:k] / yp[1:k + 1]))),
                't10': float(tp[below[0]]) if below.size else math.nan,
                'stuck_at': float(stuck_at),
                'residual': float(np.mean(yp[after])) if after.sum() else math.nan,
                'residual_period': (float(2.0 * np.mean(np.diff(tp[after])))
                                    if after.sum() > 1 else math.nan),
                'final': float(np.max(np.abs(theta[t > t_end - 2.0]))),
                't': t, 'theta': theta})
    return out


def _format_friction(f: dict) -> list[str]:
    d = f['drive']
    lines = ['', '  with the drive friction of a real profile (the plant of mip_sim, physical '
             'equations): Coulomb', f"  {d['drive.coulomb_torque']:g} N m, break-away "
             f"{d['drive.breakaway_torque']:g} N m at each wheel; rigid rolling period "
             f"(wheels locked to the body) {f['rolling_period']:.4f} s",
             f"    {'theta0':>6} {'plant':<9} {'log dec':>7} {'to 10 %':>8} {'stuck at':>8} "
             f"{'then':>8} {'period':>7} {'last 2 s':>8}"]

    def num(v, fmt):
        return f'{v:{fmt}}' if math.isfinite(v) else f"{'never' if fmt[-1] != 'f' else '-':>8}"
    for c in f['curves']:
        lines.append(f"    {c['theta0']:>6.2f} {c['kind']:<9} {c['log_decrement']:>7.4f} "
                     f"{num(c['t10'], '>8.2f')} {num(c['stuck_at'], '>8.3f')} "
                     f"{num(c['residual'], '>8.4f')} {num(c['residual_period'], '>7.4f')} "
                     f"{c['final']:>8.4f}")
    lines.append('  log dec: per cycle, from the peaks of |theta_P| (each half cycle) over '
                 'the first two cycles; to 10 %:')
    lines.append('  the first such peak below 0.1 theta0; stuck at: the wheels stay stuck to '
                 'the body from then on; then: the')
    lines.append('  amplitude and period of the swing after it (one rigid body rolling, '
                 'no loss left in the model)')
    return lines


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
    if report.get('friction') is not None:
        lines += _format_friction(report['friction'])
    return '\n'.join(lines) + '\n'
