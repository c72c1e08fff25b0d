"""The figure of a sweep (matplotlib, no display; no rclpy).

- Monte Carlo: the speed-tracking RMS of every balanced run (the tolerance marked) and
  that RMS against the most sensitive input (runs that fell in red);
- region of attraction: recovered or not over initial pitch x pitch rate, its boundary,
  the largest recoverable pitch at zero rate marked (runs a Ctrl-C left out blank);
- push map: recovered or not over push force x duration, its boundary;
- grid of two plant parameters: the standstill pitch peak-to-peak, the runs that fell, the
  steady boundary (:func:`~mip_control.sweep.grid.grid_figure`).
"""
from __future__ import annotations

import numpy as np

__all__ = ['figure']


def figure(plan, run, verdicts: dict, summary: dict):
    """A matplotlib ``Figure`` for the sweep."""
    from matplotlib.figure import Figure
    fig = Figure(figsize=(10, 4.5) if plan.kind == 'montecarlo' else (6.5, 5.2),
                 layout='constrained')
    title = f"{plan.config.model_name('plant_sim')}: "
    if plan.kind == 'montecarlo':
        _montecarlo(fig, plan, run, verdicts, summary, title)
    elif plan.kind == 'grid':
        from mip_control.sweep.grid import grid_figure
        grid_figure(fig, plan, run, verdicts, summary, title)
    else:
        _map(fig, plan, np.where(run.done, verdicts['recovered'], np.nan), summary, title)
    return fig


def _montecarlo(fig, plan, run, v, summary, title):
    a, b = fig.subplots(1, 2)
    rms = run.results['speed_rms']
    ok = v['balanced'] & np.isfinite(rms)
    peak = max((abs(s.get('linear', 0.0)) for s in plan.steps), default=0.0)
    a.hist(rms[ok], bins=40, color='tab:blue')
    if peak > 0:
        a.axvline(summary['tolerance'] * peak, color='k', ls='--',
                  label=f"{100 * summary['tolerance']:g} % of {peak:g} m/s")
        a.legend()
    a.set_xlabel('speed-tracking RMS (m/s)')
    a.set_ylabel('runs')
    a.set_title(title + f"{100 * summary['share_ok']:.1f} % balanced and tracking "
                f"({int(run.done.sum())} runs)", fontsize=9)
    if summary['sensitivity']:
        name = summary['sensitivity'][0]['input']
        x = plan.inputs[name]
        fell = run.done & ~v['balanced']
        b.scatter(x[ok], rms[ok], s=6, color='tab:blue', label='balanced')
        if fell.any():
            top = np.nanmax(rms[ok]) if ok.any() else 1.0
            b.scatter(x[fell], np.full(fell.sum(), top), s=12, color='tab:red', marker='x',
                      label='fell')
        b.set_xlabel(name + (' (factor of the config)' if name in _factors(plan) else ''))
        b.set_ylabel('speed-tracking RMS (m/s)')
        b.set_title(f"most sensitive: Spearman {summary['sensitivity'][0]['spearman']:+.2f}",
                    fontsize=9)
        b.legend()


def _factors(plan):
    return [k for k in plan.inputs if k not in ('noise_scale', 'sensors.latency')]


def _map(fig, plan, recovered, summary, title):
    ax = fig.subplots()
    if plan.kind == 'roa':
        x, y, label = 'pitch', 'rate', ('initial pitch (rad)', 'initial pitch rate (rad/s)')
        what = f"largest recoverable pitch {summary['largest_recoverable_pitch_rad']:.3f} rad"
    else:
        x, y, label = 'force', 'push_duration', ('push force at the centre of mass (N)',
                                                 'push duration (s)')
        what = f"largest impulse recovered {summary['largest_impulse_ns']:.1f} N s"
    xs, ys = np.unique(plan.inputs[x]), np.unique(plan.inputs[y])
    grid = np.asarray(recovered, float).reshape(len(xs), len(ys)).T     # NaN: not run
    ax.pcolormesh(xs, ys, np.ma.masked_invalid(grid), cmap='RdYlGn', vmin=0, vmax=1,
                  shading='nearest')
    if np.isfinite(grid).all() and 0 < grid.mean() < 1 and min(grid.shape) > 1:
        ax.contour(xs, ys, grid, levels=[0.5], colors='k', linewidths=1.2)
    if plan.kind == 'roa' and np.isfinite(summary['largest_recoverable_pitch_rad']):
        p = summary['largest_recoverable_pitch_rad']
        ax.plot([-p, p], [0, 0], 'k|-', ms=12)
    ax.set_xlabel(label[0])
    ax.set_ylabel(label[1])
    ax.set_title(title + f"recovered (green) {100 * summary['share_recovered']:.1f} %; "
                 + what, fontsize=9)
