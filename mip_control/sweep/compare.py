"""``mip sweep compare``: the same sweep for several balance laws, side by side (no rclpy).

:func:`parse_laws` reads ``--laws`` (``balance.law`` names,
:data:`~mip_control.parameters.tables.BALANCE_LAWS`), :func:`law_plan` gives a sweep's
plan with the controllers' ``balance.law`` set (the same runs, seeds, initial states and
pushes for every law: only the law differs), :func:`compare_summary` the table of the
laws' summaries (:func:`~mip_control.sweep.report.summarise`) with each one's ratio to the
first law, :func:`format_compare` its text and :func:`write_compare` the files (each law's
own files in ``DIR/<law>/``, the table as CSV and JSON and the figure overlaying the
boundaries, :func:`~mip_control.sweep.figures.compare_figure`).

The table (rows: what is compared; a column per law):

- region of attraction: share of the grid recovered, *recovered area* (that share of the
  grid's rectangle, rad x rad/s; rad for the pitch axis alone), largest recoverable
  pitch at zero rate (the lesser side, and each side), the share kept balanced;
- push map: largest force recovered per push duration, largest impulse, and the largest
  force *kept balanced* per duration (never disarmed, below the plant's
  ``fall_pitch_limit``, whether or not settled by the end: a law that holds a lean bound
  may take longer to come back than the verdict's 3 s);
- Monte Carlo: share balanced throughout, share balanced and tracking, median
  speed-tracking RMS, largest pitch.
"""
from __future__ import annotations

import csv
import dataclasses
import difflib
import math
from pathlib import Path

import numpy as np

from mip_control.parameters.spec import ParameterError
from mip_control.parameters.tables import BALANCE_LAWS

__all__ = ['parse_laws', 'check_designs', 'law_plan', 'compare_summary', 'compare_rows',
           'format_compare', 'write_compare', 'unstable_mode_bound', 'held', 'held_summary']


def parse_laws(text: str) -> list[str]:
    """The laws of ``--laws`` (comma separated, in order).

    Raises
    ------
    ParameterError
        An empty list, a name twice, or a name that is no law (with the nearest names).
    """
    names = [n.strip() for n in str(text).split(',')]
    if not any(names) or not all(names):
        raise ParameterError(f"--laws {text!r}: give balance laws separated by commas "
                             f"(of {', '.join(BALANCE_LAWS)})")
    for name in names:
        if name not in BALANCE_LAWS:
            near = difflib.get_close_matches(name.lower(), BALANCE_LAWS, n=2, cutoff=0.3)
            hint = f"; did you mean {' or '.join(repr(n) for n in near)}?" if near else ''
            raise ParameterError(f"--laws: {name!r} is not a balance law (one of "
                                 f"{', '.join(BALANCE_LAWS)}){hint}")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ParameterError(f"--laws: {', '.join(twice)} given more than once")
    return names


def check_designs(config, laws, overrides=None) -> None:
    """Design each law on the config as the balance controller would.

    Raises
    ------
    ParameterError
        A law whose design is not possible (``balance.law <name>: <reason>``).
    """
    from mip_control.control.balance import balance_config
    model = config.model('balance_controller')
    base = {**config.node_params('balance_controller'),
            **dict((overrides or {}).get('balance_controller', {}))}
    for law in laws:
        try:
            balance_config(model, {**base, 'balance.law': law})
        except ValueError as exc:                # DesignError, ParameterError
            raise ParameterError(f'balance.law {law}: {exc}') from None


def law_plan(plan, law: str):
    """``plan`` with the balance controller's ``balance.law`` = ``law`` (nothing else
    changed: the same runs, seeds and pushes)."""
    overrides = {node: dict(values) for node, values in plan.overrides.items()}
    overrides.setdefault('balance_controller', {})['balance.law'] = law
    return dataclasses.replace(plan, overrides=overrides,
                               settings={**plan.settings, 'law': law})


def unstable_mode_bound(config, plan=None) -> dict:
    """What no balance law can recover from on the linear model, whatever it commands.

    The balance subsystem's unstable mode ``z = w' x`` (``w' A = p w'``, ``p > 0``) obeys
    ``z' = p z + (w' B) u``; with ``|u| <= u_max`` (the whole common mode) it can be
    brought back only from ``|z| < |w' B| u_max / p``. At rest in position and speed that
    is the strip ``|phi + (w_phi_dot / w_phi) phi_dot| < pitch_at_zero_rate`` of the
    (pitch, pitch rate) plane. Returns ``slope`` (``w_phi_dot / w_phi``, s),
    ``pitch_at_zero_rate_rad`` and, with a region-of-attraction ``plan``, the strip's
    ``share`` of its grid and ``area`` (the plan's units).
    """
    model = config.model('balance_controller')
    balance, _, _ = model.subsystems('upright')
    A, B = np.asarray(balance.A, float), np.asarray(balance.B, float)
    values, vectors = np.linalg.eig(A.T)
    i = int(np.argmax(values.real))
    p, w = float(values[i].real), vectors[:, i].real
    out = {'unstable_pole': p, 'slope_s': float(w[3] / w[2]),
           'pitch_at_zero_rate_rad': float(abs(w @ B[:, 0]) * 2.0 * model.input_limit / p
                                           / abs(w[2]))}
    if plan is not None and plan.kind == 'roa':
        pitch, rate = plan.inputs['pitch'], plan.inputs['rate']
        inside = np.abs(pitch + out['slope_s'] * rate) < out['pitch_at_zero_rate_rad']
        out['share'] = float(inside.mean())
        out['area'] = out['share'] * _area(plan)
    return out


def held(plan, run) -> np.ndarray:
    """Runs *kept balanced*: armed, never disarmed, below ``fall_pitch_limit`` throughout
    (finished ones only)."""
    r = run.results
    fall = plan.config.node_params('plant_sim')['fall_pitch_limit']
    return np.asarray(r['armed'] & ~r['lost'] & (r['max_pitch'] < fall) & run.done, bool)


def held_summary(plan, run) -> dict:
    """The kept-balanced part of a law's entry: ``share_held`` and, for a push map,
    ``largest_held_force_by_duration`` (as the summary's ``largest_force_by_duration``)."""
    from mip_control.sweep.report import largest_contiguous
    ok = held(plan, run)
    out = {'share_held': float(ok[run.done].mean()) if run.done.any() else math.nan}
    if plan.kind == 'push':
        force, duration = np.unique(plan.inputs['force']), np.unique(plan.inputs['push_duration'])
        grid = ok.reshape(len(force), len(duration))
        done = run.done.reshape(len(force), len(duration)).all(axis=0)
        out['largest_held_force_by_duration'] = [
            {'duration_s': float(d), 'largest_force_n': largest_contiguous(force, grid[:, j])
             if done[j] else math.nan} for j, d in enumerate(duration)]
    return out


def _area(plan) -> float:
    """The rectangle of a region-of-attraction grid (rad x rad/s; rad on one axis)."""
    s = plan.settings
    width = 2.0 * s['pitch_max']
    return width * 2.0 * s['rate_max'] if s['rate_max'] > 0 else width


def compare_rows(kind: str, summaries: dict, plan=None) -> list[dict]:
    """The table's rows: ``{'key', 'label', 'unit', 'values': {law: value}}``."""
    laws = list(summaries)

    def row(key, label, unit, get):
        return {'key': key, 'label': label, 'unit': unit,
                'values': {law: _number(get(summaries[law])) for law in laws}}

    if kind == 'roa':
        area = _area(plan) if plan is not None else math.nan
        return [row('share_recovered', 'recovered share of the grid', 'fraction',
                    lambda s: s['share_recovered']),
                row('recovered_area', 'recovered area (pitch x pitch rate)',
                    'rad^2/s' if plan is None or plan.settings['rate_max'] > 0 else 'rad',
                    lambda s: s['share_recovered'] * area),
                row('largest_recoverable_pitch_rad', 'largest recoverable pitch at zero '
                    'rate', 'rad', lambda s: s['largest_recoverable_pitch_rad']),
                row('largest_recoverable_pitch_forward_rad', '... forward', 'rad',
                    lambda s: s['largest_recoverable_pitch_forward_rad']),
                row('largest_recoverable_pitch_backward_rad', '... backward', 'rad',
                    lambda s: s['largest_recoverable_pitch_backward_rad']),
                row('share_held', 'kept balanced to the end, settled or not', 'fraction',
                    lambda s: s.get('share_held'))]
    if kind == 'push':
        first = summaries[laws[0]]['largest_force_by_duration']
        rows = [row(f"largest_force_n@{p['duration_s']:.4g}",
                    f"largest push recovered, {p['duration_s']:.3f} s", 'N',
                    lambda s, j=j: s['largest_force_by_duration'][j]['largest_force_n'])
                for j, p in enumerate(first)]
        held_rows = [row(f"largest_held_force_n@{p['duration_s']:.4g}",
                         f"largest push kept balanced, {p['duration_s']:.3f} s", 'N',
                         lambda s, j=j: s['largest_held_force_by_duration'][j]['largest_force_n']
                         if 'largest_held_force_by_duration' in s else None)
                     for j, p in enumerate(first)]
        return rows + [row('largest_impulse_ns', 'largest impulse recovered', 'N s',
                           lambda s: s['largest_impulse_ns']),
                       row('share_recovered', 'recovered share of the map', 'fraction',
                           lambda s: s['share_recovered'])] + held_rows + [
                       row('share_held', 'kept balanced share of the map', 'fraction',
                           lambda s: s.get('share_held'))]
    return [row('share_balanced', 'balanced throughout', 'fraction',
                lambda s: s['share_balanced']),
            row('share_ok', f"balanced and tracking within "
                f"{100 * summaries[laws[0]]['tolerance']:g} %", 'fraction',
                lambda s: s['share_ok']),
            row('speed_rms_median_mps', 'median speed-tracking RMS', 'm/s',
                lambda s: s['speed_rms_median_mps']),
            row('max_pitch_max_rad', 'largest pitch of any run', 'rad',
                lambda s: s['max_pitch_max_rad'])]


def _number(x) -> float:
    return float(x) if x is not None else math.nan


def _ratio(a: float, b: float) -> float:
    return a / b if math.isfinite(a) and math.isfinite(b) and b != 0 else math.nan


def compare_summary(kind: str, plan, summaries: dict, interrupted: bool = False,
                    plans=None, runs=None) -> dict:
    """The JSON-ready comparison: the rows, each law's ratio to the first law, and each
    law's own summary (``laws``; with ``plans`` and ``runs``, ``{law: ...}``, its
    :func:`held_summary` added to it)."""
    if plans is not None and runs is not None and kind in ('roa', 'push'):
        summaries = {law: {**s, **held_summary(plans[law], runs[law])}
                     for law, s in summaries.items()}
    rows = compare_rows(kind, summaries, plan)
    base = next(iter(summaries))
    for r in rows:
        r['ratio_to_' + base] = {law: _ratio(v, r['values'][base])
                                 for law, v in r['values'].items()}
    out = {'kind': kind, 'compare': list(summaries), 'baseline': base,
           'config': str(plan.config.source), 'settings': plan.settings,
           'interrupted': interrupted, 'rows': rows, 'laws': summaries}
    if kind == 'roa':
        out['linear_bound'] = unstable_mode_bound(plan.config, plan)
    return out


def _cell(v: float, unit: str) -> str:
    if not math.isfinite(v):
        return '-'
    if unit == 'fraction':
        return f'{100 * v:.1f} %'
    return f'{v + 0.0:.4g}'                     # + 0.0: no '-0'


def format_compare(c: dict) -> str:
    """The table as the lines ``mip sweep compare`` prints."""
    laws, base = c['compare'], c['baseline']
    first = c['laws'][base]
    lines = [f"mip sweep compare {c['kind']}: balance.law {', '.join(laws)} on the same "
             f"{first['runs']} runs of {first['duration_s']:g} s ({c['config']})"
             + (' -- interrupted' if c['interrupted'] else '')]
    width = max(len(r['label']) + len(r['unit']) + 3 for r in c['rows'])
    head = ''.join(f'{law:>12}' for law in laws)
    ratio = ''.join(f'{law + "/" + base:>12}' for law in laws if law != base)
    lines.append(f"  {'':<{width}}{head}{ratio}")
    for r in c['rows']:
        label = f"{r['label']} ({r['unit']})" if r['unit'] != 'fraction' else r['label']
        cells = ''.join(f"{_cell(r['values'][law], r['unit']):>12}" for law in laws)
        rat = ''.join(f"{_cell(r['ratio_to_' + base][law], ''):>12}" for law in laws
                      if law != base)
        lines.append(f'  {label:<{width}}{cells}{rat}')
    b = c.get('linear_bound')
    if b is not None:
        lines.append(f"  no law recovers beyond the linear model's unstable mode under the input "
                     f"limit: |pitch + {b['slope_s']:.4g} s x rate| < "
                     f"{b['pitch_at_zero_rate_rad']:.4g} rad, {100 * b['share']:.1f} % of the "
                     f"grid (area {b['area']:.4g})")
    for law in laws:
        s = c['laws'][law]
        lines.append(f"  {law}: {s['finished']} of {s['runs']} runs, {s['wall_s']:.1f} s on "
                     f"{s['workers']} worker thread(s)")
    return '\n'.join(lines) + '\n'


def write_compare(kind: str, plans: dict, runs: dict, c: dict, out) -> list[Path]:
    """Each law's files into ``out/<law>/``, then ``compare_<kind>.csv`` (the table),
    ``compare_<kind>_summary.json`` and ``compare_<kind>.png`` (the figure) into ``out``."""
    from mip_control.sweep.figures import compare_figure
    from mip_control.sweep.report import atomic_write, to_json, verdicts, write_outputs
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for law, plan in plans.items():
        paths += write_outputs(plan, runs[law], c['laws'][law], out / law)
    laws, base = c['compare'], c['baseline']

    def table(f):
        w = csv.writer(f)
        w.writerow(['key', 'unit', *laws, *(f'{law}/{base}' for law in laws if law != base)])
        for r in c['rows']:
            w.writerow([r['key'], r['unit'], *(repr(r['values'][law]) for law in laws),
                        *(repr(r['ratio_to_' + base][law]) for law in laws if law != base)])
    paths.append(atomic_write(out / f'compare_{kind}.csv', table))
    paths.append(atomic_write(out / f'compare_{kind}_summary.json',
                              lambda f: f.write(to_json(c))))
    verdict = {law: verdicts(plans[law], runs[law]) for law in laws}
    fig = compare_figure(kind, plans, runs, verdict, c)
    paths.append(atomic_write(out / f'compare_{kind}.png', lambda f: fig.savefig(f, format='png')))
    return paths

