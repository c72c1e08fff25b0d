"""Figures of a run and of the section 4.5 validation (matplotlib, Agg backend; no rclpy)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ['plot_run', 'plot_validation']


def _pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _step(ax, d, key, **kw):
    if d is not None and len(d.get('t', ())):
        ax.step(d['t'], d[key], where='post', **kw)


def _line(ax, d, key, **kw):
    if d is not None and len(d.get('t', ())):
        ax.plot(d['t'], d[key], **kw)


def plot_run(path: str | Path, truth: dict | None, estimate: dict | None = None,
             command: dict | None = None, wheel: dict | None = None,
             limit: float | None = None, unit: str = 'V', title: str | None = None) -> Path:
    """One figure of a run: pitch, speed, yaw rate (with references), wheel commands
    (with the supply limit) and estimator error.

    Arguments are dicts of arrays as :func:`mip_control.bags.reader.odometry_arrays` (``truth``,
    ``estimate``), :func:`~mip_control.bags.reader.twist_arrays` (``command``) and
    :func:`~mip_control.bags.reader.wheel_command_arrays` (``wheel``); any may be ``None``.
    Returns the path written.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(5, 1, figsize=(10, 12), sharex=True)
    ax = axes[0]
    _line(ax, truth, 'phi', label='pitch (truth)', color='C0')
    _line(ax, estimate, 'phi', label='pitch (estimate)', color='C1', ls='--')
    ax.axhline(0.0, color='k', lw=0.8, ls=':', label='reference (upright)')
    ax.set_ylabel('pitch (rad)')
    ax = axes[1]
    _line(ax, truth, 'v', label='speed (truth)', color='C0')
    _line(ax, estimate, 'v', label='speed (estimate)', color='C1', ls='--')
    _step(ax, command, 'v', label='cmd_vel linear.x', color='k', lw=1.0)
    ax.set_ylabel('speed (m/s)')
    ax = axes[2]
    _line(ax, truth, 'yaw_rate', label='yaw rate (truth)', color='C0')
    _line(ax, estimate, 'yaw_rate', label='yaw rate (estimate)', color='C1', ls='--')
    _step(ax, command, 'w', label='cmd_vel angular.z', color='k', lw=1.0)
    ax.set_ylabel('yaw rate (rad/s)')
    ax = axes[3]
    _step(ax, wheel, 'left', label='left', color='C2')
    _step(ax, wheel, 'right', label='right', color='C3')
    if limit is not None:
        for s in (1, -1):
            ax.axhline(s * limit, color='k', ls='--', lw=0.8,
                       label='supply limit' if s > 0 else None)
    ax.set_ylabel(f'wheel_cmd ({unit})')
    ax = axes[4]
    if truth is not None and estimate is not None and len(truth['t']) and len(estimate['t']):
        common, it, ie = np.intersect1d(truth['t'], estimate['t'], return_indices=True)
        ax.plot(common, estimate['phi'][ie] - truth['phi'][it], label='pitch error (rad)')
        ax.plot(common, estimate['v'][ie] - truth['v'][it], label='speed error (m/s)')
        ax.plot(common, estimate['yaw_rate'][ie] - truth['yaw_rate'][it],
                label='yaw-rate error (rad/s)')
    ax.set_ylabel('estimate - truth')
    ax.set_xlabel('time (s, message stamps)')
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc='upper right', fontsize=8)
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_validation(path: str | Path, report: dict) -> Path:
    """Figs. 4.7/4.8 analog: nonlinear vs linear zero-input responses, per parameter set
    (rows) and initial angle (columns), from
    :func:`mip_control.analysis.validate.validation_report`.
    """
    plt = _pyplot()
    sets = report['sets']
    angles = sorted({c['theta0'] for s in sets.values() for c in s['curves']})
    fig, axes = plt.subplots(len(sets), len(angles), figsize=(6 * len(angles), 3.6 * len(sets)),
                             squeeze=False, sharex=True)
    for r, (name, s) in enumerate(sets.items()):
        ov = ', '.join(f'{k}={v:g}' for k, v in s['overrides'].items()) or 'tables verbatim'
        for c in s['curves']:
            ax = axes[r, angles.index(c['theta0'])]
            style = {'nonlinear': dict(color='C0'), 'linear': dict(color='C3', ls='--')}
            ax.plot(c['t'], c['theta'], label=f"{c['kind']} (T = {c['period']:.3f} s)",
                    **style[c['kind']])
            ax.set_title(f"{name} ({ov}): theta_P(0) = {c['theta0']:g} rad", fontsize=9)
        for ax in axes[r]:
            ax.set_ylabel('theta_P from hanging (rad)')
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel('time (s), 0 V input')
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
