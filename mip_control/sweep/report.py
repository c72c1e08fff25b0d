"""A finished sweep in words, numbers and pictures: verdicts, summary, table, figures.

Verdicts per run (from :class:`~mip_sim.closed_loop.RunMetrics`):

- *balanced* (Monte Carlo): armed, never disarmed afterwards (tip-over, saturation) and
  ``|pitch|`` below the plant's ``fall_pitch_limit`` throughout;
- *tracks*: balanced and the speed-tracking RMS (outside the grace after each change of
  the command) within ``tolerance`` (10 %) of the largest commanded speed;
- *recovered* (region of attraction, push): armed, never disarmed, and ``|pitch|`` below
  ``settle`` over the last half second;
- *balanced*, *steady* (a grid of two plant parameters): :mod:`.grid`.

The table (CSV: one row per run, its inputs, its metrics, its verdicts) and each figure
are written to a temporary file beside the target and renamed onto it: a file is there
whole or not at all, and written once. No rclpy.
"""
from __future__ import annotations

import contextlib
import csv
import math
import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ['verdicts', 'summarise', 'format_summary', 'write_outputs', 'atomic_write',
           'largest_contiguous', 'to_json']


def verdicts(plan, run, tolerance: float = 0.1, settle: float = 0.05) -> dict:
    """``{name: (runs,) bool array}`` (module docstring); False for unfinished runs."""
    r, done = run.results, run.done
    held = r['armed'] & ~r['lost'] & done
    if plan.kind == 'grid':
        from mip_control.sweep.grid import grid_verdicts
        return grid_verdicts(plan, run)
    if plan.kind == 'montecarlo':
        fall = plan.config.node_params('plant_sim')['fall_pitch_limit']
        balanced = held & (r['max_pitch'] < fall)
        peak = max((abs(s.get('linear', 0.0)) for s in plan.steps), default=0.0)
        rms = np.nan_to_num(r['speed_rms'], nan=0.0)
        tracks = balanced & (rms <= tolerance * peak) if peak > 0 else balanced
        return {'balanced': balanced, 'tracks': tracks}
    return {'recovered': held & (r['tail_pitch'] < settle)}


def largest_contiguous(values, ok) -> float:
    """The largest ``value`` such that every run from the first one up to it is ok (0 if
    the first fails); ``values`` ascending from 0 (one side of a grid)."""
    ok = np.asarray(ok, bool)
    bad = np.flatnonzero(~ok)
    last = (len(ok) if bad.size == 0 else bad[0]) - 1
    return float(np.asarray(values)[last]) if last >= 0 else 0.0


def summarise(plan, run, tolerance: float = 0.1, settle: float = 0.05) -> dict:
    """The JSON-ready summary of a sweep."""
    v = verdicts(plan, run, tolerance, settle)
    done = run.done
    n = int(done.sum())
    period = 1.0 / plan.config.node_params('plant_sim')['sensor_rate']
    out = {'kind': plan.kind, 'config': str(plan.config.source), 'settings': plan.settings,
           'runs': plan.runs, 'finished': n, 'interrupted': run.interrupted,
           'duration_s': plan.duration, 'wall_s': run.wall, 'workers': run.workers,
           'chunks': run.chunks, 'runs_per_s': n / run.wall if run.wall > 0 else math.nan,
           'robot_steps_per_s': n * plan.duration / period / run.wall if run.wall > 0
           else math.nan}
    share = {k: float(a[done].mean()) if n else math.nan for k, a in v.items()}
    if plan.kind == 'montecarlo':
        out.update(_montecarlo(plan, run, v, share, tolerance))
    elif plan.kind == 'grid':
        from mip_control.sweep.grid import grid_summary
        out.update(grid_summary(plan, run, v))
    elif plan.kind == 'roa':
        out.update(_roa(plan, run, v, share, settle))
    else:
        out.update(_push(plan, run, v, share, settle))
    return out


def _montecarlo(plan, run, v, share, tolerance):
    from scipy.stats import spearmanr
    r, done = run.results, run.done
    ok = v['balanced'] & v['tracks']
    rms = r['speed_rms'][v['balanced']]
    # worst first: not balanced, then not tracking, then by the speed-tracking error
    badness = np.where(v['balanced'], np.nan_to_num(r['speed_rms'], nan=0.0), np.inf)
    order = [int(i) for i in np.argsort(-np.where(done, badness, -np.inf), kind='stable')
             if done[i]][:5]
    worst = [{'run': i, 'balanced': bool(v['balanced'][i]), 'tracks': bool(v['tracks'][i]),
              'speed_rms_mps': float(r['speed_rms'][i]), 'max_pitch_rad': float(r['max_pitch'][i]),
              'max_effort': float(r['max_effort'][i]),
              'inputs': {k: float(a[i]) for k, a in plan.inputs.items()}} for i in order]
    rank = np.where(np.isfinite(badness), badness, np.nanmax(
        np.where(np.isfinite(badness), badness, np.nan), initial=0.0) + 1.0)
    sensitivity = []
    for name, a in plan.inputs.items():
        # how far from nominal (a factor 1; no extra noise or latency) against how badly
        # the run went: a wheel radius 20 % off either way hurts alike
        off = np.abs(a - (0.0 if name == 'sensors.latency' else 1.0))
        if done.sum() > 2 and np.ptp(off[done]) > 0 and np.ptp(rank[done]) > 0:
            sensitivity.append({
                'input': name, 'spearman': float(spearmanr(off[done], rank[done]).statistic),
                'spearman_signed': float(spearmanr(a[done], rank[done]).statistic)})
    sensitivity.sort(key=lambda s: -s['spearman'])
    return {'share_balanced': share['balanced'], 'share_ok': float(ok[done].mean())
            if done.any() else math.nan, 'tolerance': tolerance,
            'speed_rms_median_mps': float(np.median(rms[np.isfinite(rms)]))
            if np.isfinite(rms).any() else math.nan,
            'max_pitch_max_rad': float(np.nanmax(r['max_pitch'][done])) if done.any()
            else math.nan, 'worst': worst, 'sensitivity': sensitivity[:5]}


def _grid(plan, a, x, y):
    xs, ys = np.unique(plan.inputs[x]), np.unique(plan.inputs[y])
    return xs, ys, np.asarray(a).reshape(len(xs), len(ys))


def _roa(plan, run, v, share, settle):
    pitch, rate, grid = _grid(plan, v['recovered'], 'pitch', 'rate')
    zero = int(np.argmin(np.abs(rate)))
    row = grid[:, zero]
    forward = largest_contiguous(pitch[pitch >= 0], row[pitch >= 0])
    backward = largest_contiguous(-pitch[pitch <= 0][::-1], row[pitch <= 0][::-1])
    if not _grid(plan, run.done, 'pitch', 'rate')[2][:, zero].all():
        forward = backward = math.nan           # that row did not finish (Ctrl-C)
    return {'share_recovered': share['recovered'], 'settle_rad': settle,
            'largest_recoverable_pitch_rad': min(forward, backward),
            'largest_recoverable_pitch_forward_rad': forward,
            'largest_recoverable_pitch_backward_rad': backward}


def _push(plan, run, v, share, settle):
    force, duration, grid = _grid(plan, v['recovered'], 'force', 'push_duration')
    finished = _grid(plan, run.done, 'force', 'push_duration')[2].all(axis=0)
    per = [{'duration_s': float(d), 'largest_force_n': largest_contiguous(force, grid[:, j])
            if finished[j] else math.nan} for j, d in enumerate(duration)]
    impulse = max((p['largest_force_n'] * p['duration_s'] for p in per
                   if math.isfinite(p['largest_force_n'])), default=math.nan)
    return {'share_recovered': share['recovered'], 'settle_rad': settle,
            'largest_force_by_duration': per, 'largest_impulse_ns': impulse}


def to_json(summary: dict) -> str:
    """The summary as JSON, a number that is not one (NaN: not finished, no sample) as
    ``null``."""
    import json

    def clean(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x
    return json.dumps(clean(summary), indent=2)


def format_summary(s: dict) -> str:
    """The summary as the lines ``mip sweep`` prints."""
    lines = [f"mip sweep {s['kind']}: {s['finished']} of {s['runs']} runs of "
             f"{s['duration_s']:g} s ({s['config']})"
             + (' -- interrupted, the finished runs kept' if s['interrupted'] else ''),
             f"  {s['wall_s']:.1f} s on {s['workers']} worker thread(s), {s['chunks']} chunks: "
             f"{s['runs_per_s']:.1f} runs/s, {s['robot_steps_per_s']:,.0f} robot-steps/s"]
    if s['kind'] == 'montecarlo':
        lines.append(f"  balanced throughout: {100 * s['share_balanced']:.1f} %; balanced and "
                     f"tracking within {100 * s['tolerance']:g} %: {100 * s['share_ok']:.1f} %"
                     f" (median speed RMS {s['speed_rms_median_mps']:.4f} m/s, largest pitch "
                     f"{s['max_pitch_max_rad']:.3f} rad)")
        lines.append('  worst runs:')
        for w in s['worst']:
            far = sorted(w['inputs'].items(), key=lambda kv: -abs(kv[1] - 1.0)
                         if kv[0] != 'sensors.latency' else -kv[1] * 100)[:4]
            what = ', '.join(f'{k} {v:.3g}' for k, v in far)
            lines.append(f"    run {w['run']}: {'balanced' if w['balanced'] else 'FELL'}, speed "
                         f"RMS {w['speed_rms_mps']:.4f} m/s, max pitch {w['max_pitch_rad']:.3f} "
                         f"rad, effort {w['max_effort']:.2f}; {what}")
        lines.append('  most sensitive (Spearman rank correlation of the distance from nominal '
                     'with how badly it went; of the value itself):')
        for x in s['sensitivity']:
            lines.append(f"    {x['input']}: {x['spearman']:+.2f} ({x['spearman_signed']:+.2f})")
    elif s['kind'] == 'grid':
        from mip_control.sweep.grid import format_grid
        lines.extend(format_grid(s))
    elif s['kind'] == 'roa':
        pitch = s['largest_recoverable_pitch_rad']
        lines.append(f"  recovered: {100 * s['share_recovered']:.1f} % of the grid; largest "
                     f"recoverable initial pitch at zero rate {pitch:.3f} rad (forward "
                     f"{s['largest_recoverable_pitch_forward_rad']:.3f}, backward "
                     f"{s['largest_recoverable_pitch_backward_rad']:.3f})")
    else:
        lines.append(f"  recovered: {100 * s['share_recovered']:.1f} % of the map; largest "
                     f"impulse recovered {s['largest_impulse_ns']:.1f} N s")
        per = s['largest_force_by_duration']
        for p in per[::max(1, len(per) // 5)]:
            lines.append(f"    {p['duration_s']:.3f} s: up to {p['largest_force_n']:.0f} N")
    return '\n'.join(lines) + '\n'


def atomic_write(path: Path, write) -> Path:
    """Call ``write(file object)`` on a temporary file beside ``path``, then rename it onto
    ``path`` (whole or not at all)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent)
    try:
        with os.fdopen(fd, 'w' if path.suffix in ('.csv', '.json') else 'wb') as f:
            write(f)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)          # as open() would make it, not mkstemp's 0600
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def write_outputs(plan, run, summary: dict, out: Path) -> list[Path]:
    """The table, the summary and the figure of a sweep into ``out``; the paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    v = verdicts(plan, run, summary.get('tolerance', 0.1), summary.get('settle_rad', 0.05))
    columns = {'run': np.arange(plan.runs), 'seed': np.asarray(plan.seeds),
               **plan.inputs, **run.results, **v, 'finished': run.done}

    def table(f):
        w = csv.writer(f)
        w.writerow(columns)
        for i in range(plan.runs):
            w.writerow([_cell(c[i]) for c in columns.values()])
    paths = [atomic_write(out / f'{plan.kind}.csv', table),
             atomic_write(out / f'{plan.kind}_summary.json', lambda f: f.write(to_json(summary)))]
    from mip_control.sweep.figures import figure
    fig = figure(plan, run, v, summary)
    paths.append(atomic_write(out / f'{plan.kind}.png', lambda f: fig.savefig(f, format='png')))
    return paths


def _cell(x):
    if isinstance(x, (bool, np.bool_)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return repr(float(x))
    return int(x)
