"""Closed-loop metrics from logged time series (no rclpy); shared by ``mip run``/``analyze``.

The tracking metrics compare the robot with the command as the controllers obey it
(:func:`effective_command`): limited to ``max_speed``/``max_yaw_rate``, a non-finite
value ignored, and zero once the last command is older than ``cmd_vel_timeout`` (their
watchdog). A client that stops publishing is not held to its last command forever.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mip_control.parameters.spec import defaults
from mip_control.parameters.tables import BALANCE_CONTROLLER, STEERING_CONTROLLER

__all__ = ['settling_time', 'tracking_rms', 'wrap_angle', 'matched_rms', 'summary',
           'format_summary', 'step_overshoot', 'percentiles', 'CommandRules',
           'effective_command']

_B, _S = defaults(BALANCE_CONTROLLER), defaults(STEERING_CONTROLLER)


@dataclass(frozen=True)
class CommandRules:
    """How the controllers obey ``cmd_vel`` (their parameters; defaults: the tables').

    Timeouts in s (0: none), limits in m/s and rad/s.
    """

    speed_timeout: float = _B['cmd_vel_timeout']
    yaw_rate_timeout: float = _S['cmd_vel_timeout']
    max_speed: float = _B['max_speed']
    max_yaw_rate: float = _S['max_yaw_rate']

    @classmethod
    def of(cls, balance: dict, steering: dict) -> 'CommandRules':
        """From the two controllers' parameter snapshots."""
        return cls(balance['cmd_vel_timeout'], steering['cmd_vel_timeout'],
                   balance['max_speed'], steering['max_yaw_rate'])


def effective_command(t, value, timeout: float, limit: float = math.inf):
    """``(t, value)`` of a command series as a controller obeys it.

    Non-finite values are dropped (the controller ignores them), the rest clipped to
    ``+-limit``, and a zero is inserted ``timeout`` after each command the next one does
    not follow within ``timeout`` (the watchdog: a target older than the timeout is 0).
    """
    t, value = np.asarray(t, float), np.asarray(value, float)
    keep = np.isfinite(value) & np.isfinite(t)
    t, value = t[keep], np.clip(value[keep], -limit, limit)
    if timeout <= 0 or t.size == 0:
        return t, value
    lapse = np.append(np.diff(t) > timeout, True)
    t_all = np.concatenate([t, t[lapse] + timeout])
    v_all = np.concatenate([value, np.zeros(int(lapse.sum()))])
    order = np.argsort(t_all, kind='stable')
    return t_all[order], v_all[order]


def wrap_angle(a):
    """Wrap angles to (-pi, pi]."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def settling_time(t, y, band: float) -> float:
    """Time from ``t[0]`` after which ``|y|`` stays below ``band`` (``nan`` if never)."""
    t, y = np.asarray(t), np.asarray(y)
    outside = np.nonzero(np.abs(y) >= band)[0]
    if outside.size == 0:
        return 0.0
    if outside[-1] == len(y) - 1:
        return float('nan')
    return float(t[outside[-1] + 1] - t[0])


def tracking_rms(t, y, t_ref, ref, grace: float = 1.0) -> float:
    """RMS of ``y - ref`` (ref zero-order held) leaving out ``grace`` s after each change."""
    t, y, t_ref, ref = map(np.asarray, (t, y, t_ref, ref))
    if t.size == 0 or t_ref.size == 0:
        return float('nan')
    idx = np.clip(np.searchsorted(t_ref, t, side='right') - 1, 0, len(t_ref) - 1)
    r = ref[idx]
    changes = t_ref[1:][np.diff(ref) != 0]
    keep = np.ones(t.shape, bool)
    for c in changes:
        keep &= ~((t >= c) & (t < c + grace))
    keep &= t >= t_ref[0]
    if not keep.any():
        return float('nan')
    return float(np.sqrt(np.mean((y[keep] - r[keep]) ** 2)))


def matched_rms(t_a, a, t_b, b, angle: bool = False) -> float:
    """RMS of ``a - b`` over the samples whose stamps appear in both series."""
    t_a, a, t_b, b = map(np.asarray, (t_a, a, t_b, b))
    common, ia, ib = np.intersect1d(t_a, t_b, return_indices=True)
    if common.size == 0:
        return float('nan')
    d = a[ia] - b[ib]
    if angle:
        d = wrap_angle(d)
    return float(np.sqrt(np.mean(d ** 2)))


def summary(truth: dict, estimate: dict | None, command: dict | None, wheel: dict | None,
            limit: float, settle_band: float = 0.01, wall_time: float | None = None,
            rules: CommandRules | None = None) -> dict:
    """The table printed at the end of ``mip run`` and by ``mip analyze``.

    Each argument is a dict of equal-length arrays: ``truth``/``estimate`` with ``t, v,
    phi, delta, yaw_rate`` (stamps in s), ``command`` with ``t, v, w`` (cmd_vel as sent),
    ``wheel`` with ``t, left, right``. ``rules``: how the controllers obey the command
    (default: the tables' defaults); tracking is measured against the effective command.
    """
    rules = CommandRules() if rules is None else rules
    out = {}
    t = np.asarray(truth['t'])
    out['duration_s'] = float(t[-1] - t[0]) if t.size else 0.0
    out['max_abs_pitch_rad'] = float(np.max(np.abs(truth['phi']))) if t.size else float('nan')
    out['settling_time_s'] = settling_time(t, truth['phi'], settle_band) if t.size else float('nan')
    notes = {}
    if t.size and not np.isfinite(out['settling_time_s']):
        notes['settling_time_s'] = f'not settled within the run (|pitch| >= {settle_band:g} rad ' \
                                   'at the end)'
    if command is not None and len(command['t']):
        for key, series, ref, what, timeout, cap in (
                ('speed_rms_mps', 'v', 'v', 'speed', rules.speed_timeout, rules.max_speed),
                ('yaw_rate_rms_radps', 'yaw_rate', 'w', 'yaw-rate', rules.yaw_rate_timeout,
                 rules.max_yaw_rate)):
            t_ref, obeyed = effective_command(command['t'], command[ref], timeout, cap)
            if not np.any(obeyed != 0):
                out[key] = float('nan')
                notes[key] = f'no {what} command in this run'
                continue
            out[key] = tracking_rms(t, truth[series], t_ref, obeyed)
            if not np.isfinite(out[key]):
                notes[key] = 'no steady stretch to measure (1 s of grace after each change)'
    else:
        notes['speed_rms_mps'] = notes['yaw_rate_rms_radps'] = 'no cmd_vel in this run'
        out['speed_rms_mps'] = out['yaw_rate_rms_radps'] = float('nan')
    if estimate is not None and len(estimate['t']):
        out['est_pitch_rms_rad'] = matched_rms(estimate['t'], estimate['phi'], t, truth['phi'])
        out['est_yaw_rms_rad'] = matched_rms(estimate['t'], estimate['delta'], t,
                                             truth['delta'], angle=True)
        out['est_speed_rms_mps'] = matched_rms(estimate['t'], estimate['v'], t, truth['v'])
    if wheel is not None and len(wheel['t']):
        u = np.abs(np.stack([wheel['left'], wheel['right']]))
        out['saturation_share'] = float(np.mean(np.any(u >= 0.999 * limit, axis=0)))
    if wall_time:
        out['real_time_factor'] = out['duration_s'] / wall_time
    for key, value in out.items():
        if key not in notes and not np.isfinite(value):
            notes[key] = 'nothing to measure it on'
    out['notes'] = notes
    return out


_LABELS = [
    ('max_abs_pitch_rad', 'max |pitch|', 'rad'),
    ('settling_time_s', 'settling (|pitch|<0.01)', 's'),
    ('speed_rms_mps', 'speed tracking RMS', 'm/s'), ('yaw_rate_rms_radps', 'yaw-rate tracking RMS',
                                                     'rad/s'),
    ('est_pitch_rms_rad', 'estimator pitch RMS', 'rad'), ('est_yaw_rms_rad', 'estimator yaw RMS',
                                                         'rad'),
    ('est_speed_rms_mps', 'estimator speed RMS', 'm/s'), ('saturation_share', 'saturated samples',
                                                          'fraction'),
    ('real_time_factor', 'real-time factor', 'x'), ('duration_s', 'sim time', 's'),
]


def format_summary(m: dict) -> str:
    """Aligned two-column text table of :func:`summary`."""
    notes = m.get('notes') or {}
    rows = []
    for key, label, unit in _LABELS:
        if key not in m:
            continue
        value = m[key]
        if value is None or not np.isfinite(value):
            rows.append(f"  {label:<26} {notes.get(key, 'not measured')}")
        else:
            rows.append(f'  {label:<26} {value:>10.4f} {unit}')
    return '\n'.join(rows)


def step_overshoot(t, y, t_ref, ref, min_step: float = 1e-3) -> float:
    """Largest overshoot of ``y`` after a step of ``ref`` (zero-order held), as a fraction.

    For each change of ``ref`` by at least ``min_step`` at ``t_ref[i]``, the overshoot is the
    furthest ``y`` goes beyond the new value in the step's direction, until the next change,
    divided by the step size (0 if it never passes it). ``nan`` if there is no step.
    """
    t, y, t_ref, ref = map(np.asarray, (t, y, t_ref, ref))
    if t.size == 0 or t_ref.size < 2:
        return float('nan')
    steps = np.nonzero(np.abs(np.diff(ref)) >= min_step)[0] + 1
    found = []
    for j, i in enumerate(steps):
        end = t_ref[steps[j + 1]] if j + 1 < len(steps) else np.inf
        size = ref[i] - ref[i - 1]
        seg = y[(t >= t_ref[i]) & (t < end)]
        if seg.size == 0:
            continue
        found.append(max(0.0, float(np.max((seg - ref[i]) * np.sign(size)))) / abs(size))
    return max(found) if found else float('nan')


def percentiles(x, qs=(50, 90, 99)) -> dict:
    """``{'count', 'mean', 'p50', ..., 'max'}`` of the finite values of ``x`` (empty: count 0)."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {'count': 0}
    return {'count': int(x.size), 'mean': float(x.mean()),
            **{f'p{q}': float(np.percentile(x, q)) for q in qs}, 'max': float(x.max())}
