"""``mip sweep grid``: two plant parameters on a grid, a standstill per point (no rclpy).

Each point of the grid is one robot of the batch with the plant parameters ``x`` and
``y`` set to the point's values (``drive.backlash``, ``driver.deadzone``,
``drive.coulomb_torque``, ``sensors.imu_misalignment[1]`` -- one entry of a vector
parameter by its index -- or any other double of the plant_sim table), set down at rest
leaning ``initial_pitch`` (default 0.01 rad: never exactly upright, or a deadzone would
hold the unstable equilibrium forever), armed at the first tick and left standing for
``duration`` s; the controllers are designed once on
the config (``--set`` items reach every point: the balance controller's parameters, a
compensation switched on or off, or a third plant value held fixed).

Per point (:class:`~mip_sim.closed_loop.RunMetrics`): the pitch's peak-to-peak over the
last ``tail`` s (after the transients: default the second half of the run), the largest
``|pitch|``, and the verdicts

- *balanced*: armed, never disarmed afterwards and ``|pitch|`` below the plant's
  ``fall_pitch_limit`` throughout;
- *steady*: balanced with the tail's peak-to-peak within ``limit`` (default 0.01 rad, the
  standstill goal of issue 19).

The summary gives the largest value of each parameter the design tolerates (steady at
every grid value from the first one up to it) with the other at its first value, and the
largest ``y`` tolerated at each ``x``. Every run's noise seed comes from the sweep's seed
and the run's index: the same seed gives the same numbers.
"""
from __future__ import annotations

import math
import re

import numpy as np

from mip_control.config import node_specs
from mip_control.parameters.spec import ParameterError, coerce
from mip_control.sweep.plan import Plan, _check, _duration, _seeds

__all__ = ['Axis', 'parse_axis', 'grid_plan', 'grid_verdicts', 'grid_summary',
           'format_grid', 'grid_figure']

_AXIS = re.compile(r'^\s*([A-Za-z_][\w.]*)(?:\[(\d+)\])?\s*=\s*([^:]+):([^:]+):(\d+)\s*$')


class Axis:
    """One axis of the grid: a plant_sim parameter (``index``: an entry of a vector one)
    from ``low`` to ``high`` in ``count`` values."""

    def __init__(self, name: str, index: int | None, low: float, high: float, count: int):
        self.name, self.index = name, index
        self.low, self.high, self.count = float(low), float(high), int(count)

    @property
    def label(self) -> str:
        """``name`` or ``name[index]``."""
        return self.name if self.index is None else f'{self.name}[{self.index}]'

    @property
    def values(self) -> np.ndarray:
        return np.linspace(self.low, self.high, self.count)

    def __repr__(self) -> str:
        return f'{self.label}={self.low:g}:{self.high:g}:{self.count}'


def parse_axis(text: str, flag: str = '--x') -> Axis:
    """``NAME=LOW:HIGH:COUNT`` (``NAME[i]=...`` for entry ``i`` of a vector parameter)."""
    m = _AXIS.match(str(text))
    if not m:
        raise ParameterError(f'{flag} must be NAME=LOW:HIGH:COUNT (e.g. drive.backlash=0:0.04:9),'
                             f' got {text!r}')
    name, index, low, high, count = m.groups()
    try:
        low_v, high_v = float(low), float(high)
    except ValueError:
        raise ParameterError(f'{flag} {text!r}: LOW and HIGH must be numbers') from None
    if not (math.isfinite(low_v) and math.isfinite(high_v) and low_v <= high_v):
        raise ParameterError(f'{flag} {text!r}: needs finite LOW <= HIGH')
    _check(flag.lstrip('-') + ' count', int(count), 1, 1000)
    return Axis(name, None if index is None else int(index), low_v, high_v, int(count))


def _setter(axis: Axis, nominal: dict, flag: str):
    """``(point, value) -> point`` with the axis's plant_sim key set (refused in one line
    if the plant has no such number, or the index is not one of its vector's)."""
    if axis.name.startswith('plant_sim.'):
        axis.name = axis.name[len('plant_sim.'):]
    if axis.name not in nominal:
        raise ParameterError(f"{flag}: plant_sim has no parameter '{axis.name}'")
    base = nominal[axis.name]
    if axis.index is None:
        if isinstance(base, (list, tuple)) or isinstance(base, (bool, str)):
            raise ParameterError(f"{flag}: '{axis.name}' is not a number"
                                 + (' (a vector: give NAME[i])'
                                    if isinstance(base, (list, tuple)) else ''))
        return lambda point, v: {**point, axis.name: float(v)}
    if not isinstance(base, (list, tuple)) or not 0 <= axis.index < len(base):
        raise ParameterError(f"{flag}: '{axis.name}' has no entry [{axis.index}]")

    def vector(point, v):
        out = [float(e) for e in point.get(axis.name, base)]
        out[axis.index] = float(v)
        return {**point, axis.name: out}
    return vector


def grid_plan(config, x: Axis, y: Axis, duration: float = 10.0, tail: float | None = None,
              limit: float = 0.01, seed: int = 0, initial_pitch: float = 0.01) -> Plan:
    """The grid ``x`` by ``y`` (module docstring); a value the plant refuses at a corner
    of the grid is refused here, in the plant's one line."""
    from mip_sim.simulator import Simulator
    duration = _duration([], duration)
    tail = 0.5 * duration if tail is None else _check('tail', float(tail), 0.005, duration)
    _check('limit', float(limit), 0.0, 10.0)
    _check('initial-pitch', abs(float(initial_pitch)), 0.0, 0.3)
    nominal = config.node_params('plant_sim')
    sx, sy = _setter(x, nominal, '--x'), _setter(y, nominal, '--y')
    if x.label == y.label:
        raise ParameterError(f'--x and --y are the same parameter ({x.label})')
    specs = node_specs('plant_sim', config.model_name('plant_sim'))
    for vx in (x.low, x.high):                # the corners: the table's ranges, then the
        for vy in (y.low, y.high):            # plant's own refusals
            point = sy(sx({}, vx), vy)
            for key, value in point.items():
                coerce(specs[key], value, '--x/--y')
            Simulator({**nominal, **point})
    X, Y = np.meshgrid(x.values, y.values, indexing='ij')
    lean = {'initial_state.phi': float(initial_pitch)}
    plant = [sy(sx(lean, a), b) for a, b in zip(X.ravel(), Y.ravel())]
    steps = [{'arm': True}, {'duration': duration}]
    return Plan('grid', config, {}, plant, _seeds(seed, len(plant)), steps, duration,
                cmd_rate=200.0, inputs={x.label: X.ravel(), y.label: Y.ravel()},
                settings=dict(x=repr(x), y=repr(y), duration=duration, tail=tail,
                              limit=limit, seed=seed, initial_pitch=initial_pitch), tail=tail)


def _largest(values, ok) -> float:
    """The largest of ``values`` (ascending) up to which every one is ok (NaN: the first
    is not); :func:`~mip_control.sweep.report.largest_contiguous` from the grid's start."""
    bad = np.flatnonzero(~np.asarray(ok, bool))
    last = (len(values) if bad.size == 0 else bad[0]) - 1
    return float(values[last]) if last >= 0 else math.nan


def grid_verdicts(plan, run) -> dict:
    """``{'balanced', 'steady'}``: (runs,) bool arrays (module docstring)."""
    r, done = run.results, run.done
    fall = plan.config.node_params('plant_sim')['fall_pitch_limit']
    balanced = r['armed'] & ~r['lost'] & done & (r['max_pitch'] < fall)
    p2p = np.nan_to_num(r['tail_pitch_p2p'], nan=math.inf)
    return {'balanced': balanced, 'steady': balanced & (p2p <= plan.settings['limit'])}


def _axes(plan):
    names = list(plan.inputs)[:2]
    xs, ys = (np.unique(plan.inputs[n]) for n in names)
    return names, xs, ys


def grid_summary(plan, run, v) -> dict:
    """The grid's part of the summary (module docstring)."""
    (nx, ny), xs, ys = _axes(plan)
    steady = v['steady'].reshape(len(xs), len(ys))
    balanced = v['balanced'].reshape(len(xs), len(ys))
    p2p = run.results['tail_pitch_p2p'].reshape(len(xs), len(ys))
    complete = bool(run.done.all())

    def largest(values, ok):
        return _largest(values, ok) if complete else math.nan
    return {'x': nx, 'y': ny, 'limit_rad': plan.settings['limit'],
            'tail_s': plan.settings['tail'],
            'share_balanced': float(v['balanced'][run.done].mean()) if run.done.any()
            else math.nan,
            'share_steady': float(v['steady'][run.done].mean()) if run.done.any()
            else math.nan,
            'p2p_at_origin_rad': float(p2p[0, 0]),
            'largest_x_steady': largest(xs, steady[:, 0]),
            'largest_y_steady': largest(ys, steady[0, :]),
            'largest_x_balanced': largest(xs, balanced[:, 0]),
            'largest_y_balanced': largest(ys, balanced[0, :]),
            'largest_y_steady_by_x': [{'x': float(a), 'y': largest(ys, steady[i, :])}
                                      for i, a in enumerate(xs)],
            'p2p_rad': [[float(e) for e in row] for row in p2p]}


def format_grid(s: dict) -> list[str]:
    """The grid's lines of ``mip sweep``'s summary."""
    x, y = s['x'], s['y']
    lines = [f"  balanced: {100 * s['share_balanced']:.1f} % of the grid; steady (tail pitch "
             f"peak-to-peak <= {s['limit_rad']:g} rad over the last {s['tail_s']:g} s): "
             f"{100 * s['share_steady']:.1f} %; at the first point {s['p2p_at_origin_rad']:.4f}"
             ' rad',
             f"  tolerated, the other at its first value: {x} up to {s['largest_x_steady']:.4g}"
             f" (balanced up to {s['largest_x_balanced']:.4g}); {y} up to "
             f"{s['largest_y_steady']:.4g} (balanced up to {s['largest_y_balanced']:.4g})",
             f'  largest {y} steady at each {x}:']
    for p in s['largest_y_steady_by_x']:
        lines.append(f"    {x} {p['x']:.4g}: {p['y']:.4g}")
    return lines


def grid_figure(fig, plan, run, v, summary, title) -> None:
    """The pitch peak-to-peak over the grid (log colour), the runs that fell marked, the
    steady boundary (``limit``) drawn."""
    from matplotlib.colors import LogNorm
    ax = fig.subplots()
    (nx, ny), xs, ys = _axes(plan)
    p2p = np.where(run.done & v['balanced'], run.results['tail_pitch_p2p'], np.nan)
    grid = p2p.reshape(len(xs), len(ys)).T
    finite = grid[np.isfinite(grid) & (grid > 0)]
    norm = LogNorm(vmin=max(finite.min(), 1e-5), vmax=max(finite.max(), 2e-5)) \
        if finite.size else None
    mesh = ax.pcolormesh(xs, ys, np.ma.masked_invalid(grid), cmap='viridis', norm=norm,
                         shading='nearest')
    fig.colorbar(mesh, ax=ax, label='pitch peak-to-peak after transients (rad)')
    fell = (run.done & ~v['balanced']).reshape(len(xs), len(ys))
    gx, gy = np.meshgrid(xs, ys, indexing='ij')
    if fell.any():
        ax.scatter(gx[fell], gy[fell], marker='x', color='tab:red', label='fell')
        ax.legend(loc='upper right')
    limit = plan.settings['limit']
    # the boundary of 'steady': a run that fell counts as beyond the limit
    steady = np.where(fell.T, np.inf, np.nan_to_num(grid, nan=np.inf))
    line = np.minimum(steady, 2.0 * limit)
    if run.done.all() and min(grid.shape) > 1 and line.min() < limit < line.max():
        ax.contour(xs, ys, line, levels=[limit], colors='w', linewidths=1.2)
    specs = node_specs('plant_sim', plan.config.model_name('plant_sim'))

    def label(name):
        unit = specs[name.split('[')[0]].unit
        return f'{name} ({unit})' if unit else name
    ax.set_xlabel(label(nx))
    ax.set_ylabel(label(ny))
    ax.set_title(title + f"standstill {plan.duration:g} s; steady (<= {limit:g} rad, white "
                 f"line) {100 * summary['share_steady']:.0f} %, balanced "
                 f"{100 * summary['share_balanced']:.0f} %", fontsize=9)
