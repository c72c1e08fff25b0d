"""The figure of a sweep (matplotlib, no display; no rclpy).

- Monte Carlo: the speed-tracking RMS of every balanced run (the tolerance marked) and
  that RMS against the most sensitive input (runs that fell in red);
- region of attraction: recovered or not over initial pitch x pitch rate, its boundary,
  the largest recoverable pitch at zero rate marked (runs a Ctrl-C left out blank);
- push map: recovered or not over push force x duration, its boundary;
- ``mip sweep compare`` (:func:`compare_figure`): each law's boundary on one map, or
  each law's Monte Carlo shares and speed-tracking RMS.
- grid of two plant parameters: the standstill pitch peak-to-peak, the runs that fell, the
  steady boundary (:func:`~mip_control.sweep.grid.grid_figure`).
"""
from __future__ import annotations

import numpy as np

__all__ = ['figure', 'compare_figure', 'recovered_grid', 'LAW_COLOURS']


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


#: A colour per balance law in the comparison figures.
LAW_COLOURS = {'lqr': 'tab:blue', 'pid': 'tab:orange', 'mpc': 'tab:green'}


def compare_figure(kind: str, plans: dict, runs: dict, verdicts: dict, comparison: dict):
    """The figure of ``mip sweep compare``: each law's boundary on one map (region of
    attraction, push), or each law's shares and speed-tracking RMS (Monte Carlo)."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    laws = comparison['compare']
    first = plans[laws[0]]
    title = f"{first.config.model_name('plant_sim')}: "
    if kind == 'montecarlo':
        fig = Figure(figsize=(10, 4.5), layout='constrained')
        a, b = fig.subplots(1, 2)
        rows = {r['key']: r['values'] for r in comparison['rows']}
        x = np.arange(len(laws))
        a.bar(x - 0.2, [rows['share_balanced'][law] for law in laws], 0.4,
              color='tab:gray', label='balanced throughout')
        a.bar(x + 0.2, [rows['share_ok'][law] for law in laws], 0.4,
              color=[LAW_COLOURS.get(law, 'k') for law in laws], label='and tracking')
        a.set_xticks(x, laws)
        a.set_ylim(0, 1.05)
        a.set_ylabel('share of the runs')
        a.legend(loc='lower right')
        a.set_title(title + f'{first.runs} runs per law, the same plants', fontsize=9)
        for law in laws:
            rms = runs[law].results['speed_rms'][verdicts[law]['balanced']]
            rms = rms[np.isfinite(rms)]
            if rms.size:
                b.hist(rms, bins=40, histtype='step', lw=1.5, color=LAW_COLOURS.get(law, 'k'),
                       label=law)
        b.set_xlabel('speed-tracking RMS of the balanced runs (m/s)')
        b.set_ylabel('runs')
        b.legend()
        return fig
    fig = Figure(figsize=(6.5, 6.0), layout='constrained')
    ax = fig.subplots()
    handles = []
    for law in laws:
        xs, ys, grid = recovered_grid(plans[law], runs[law], verdicts[law])
        colour = LAW_COLOURS.get(law, 'k')
        if np.isfinite(grid).all() and 0 < grid.mean() < 1 and min(grid.shape) > 1:
            ax.contour(xs, ys, grid, levels=[0.5], colors=colour, linewidths=1.6)
        elif min(grid.shape) == 1:                    # one axis: the recovered points
            ok = np.nan_to_num(grid.ravel()) > 0.5
            line = xs if len(xs) > 1 else ys
            ax.plot(line[ok], np.full(ok.sum(), laws.index(law)), '.', color=colour)
        handles.append(Line2D([], [], color=colour, lw=1.6, label=law))
    bound = comparison.get('linear_bound')
    xs, ys, _ = recovered_grid(first, runs[laws[0]], verdicts[laws[0]])
    if kind == 'roa' and bound is not None and min(len(xs), len(ys)) > 1:
        rate = np.array([ys.min(), ys.max()])
        for side in (1.0, -1.0):
            ax.plot(side * bound['pitch_at_zero_rate_rad'] - bound['slope_s'] * rate, rate,
                    'k--', lw=1.0)
        ax.set_xlim(xs.min(), xs.max())
        ax.set_ylim(ys.min(), ys.max())
        handles.append(Line2D([], [], color='k', ls='--', lw=1.0,
                              label='linear model: the most any law can recover'))
    if kind == 'roa':
        ax.set_xlabel('initial pitch (rad)')
        ax.set_ylabel('initial pitch rate (rad/s)')
        key = 'recovered_area'
    else:
        ax.set_xlabel('push force at the centre of mass (N)')
        ax.set_ylabel('push duration (s)')
        key = 'largest_impulse_ns'
    values = next(r for r in comparison['rows'] if r['key'] == key)
    fig.legend(handles=handles, title='balance.law: boundary of the recovered runs',
               loc='outside lower center', ncols=2, fontsize=8, title_fontsize=8)
    what = 'recovered area' if kind == 'roa' else 'largest impulse'
    ax.set_title(title + f'{what}: ' + ', '.join(f'{law} {values["values"][law]:.3g}'
                                                 for law in laws), fontsize=9)
    return fig


def recovered_grid(plan, run, verdict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(x, y, grid)`` of a map's recovered runs (NaN: not finished), ``grid[y, x]``."""
    x, y = ('pitch', 'rate') if plan.kind == 'roa' else ('force', 'push_duration')
    xs, ys = np.unique(plan.inputs[x]), np.unique(plan.inputs[y])
    grid = np.where(run.done, verdict['recovered'], np.nan).astype(float)
    return xs, ys, grid.reshape(len(xs), len(ys)).T
