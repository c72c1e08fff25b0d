"""The tracking table of each balance law on the one-robot loop (no rclpy).

:func:`tracking_row` measures one law on :class:`~mip_sim.closed_loop.ClosedLoop` (the
nodes' blocks, the config's sensor noise and gyro bias, seed 0 unless given) exactly as
``docs/analysis.md`` (Step metrics) and ``test/test_tracking.py`` do for the LQR:

- the 0.5 m/s step from rest (:func:`~mip_control.analysis.steps.closed_loop_steps`:
  armed at once, held 2 s): time after which the speed stays within 5 %, overshoot,
  backward excursion, peak ``|pitch|``; the 1 rad/s yaw-rate step's time to 5 %;
- drift: auto-armed (held upright, the default), then 10 s at zero ``cmd_vel``: the
  largest distance from where it armed;
- from 0.2 rad: armed at the first scripted tick, the time from arming after which
  ``|pitch|`` stays below 0.01 rad (watched for 8 s; ``nan``: not within them);
- the demo scenario (:data:`~mip_control.scenario.DEFAULT_SCENARIO`): still armed at
  its end, and its largest ``|pitch|``.

:func:`least_settle_time` is the bound beside them: the least time in which the linear
model can settle the step with a given peak lean, whatever the controller (bisection on
:func:`~mip_control.analysis.steps.least_peak_lean`). :func:`tracking_table` puts it all
together for a list of laws; the command runs :func:`tracking_row` as one task per law.
"""
from __future__ import annotations

import math

import numpy as np

from mip_control.analysis.steps import closed_loop_steps, least_peak_lean
from mip_control.scenario import DEFAULT_SCENARIO, Scenario

__all__ = ['TRACKING_ROWS', 'tracking_row', 'least_settle_time', 'tracking_bound',
           'tracking_table', 'format_tracking', 'DRIFT_SECONDS', 'RECOVERY_PITCH',
           'RECOVERY_BAND', 'RECOVERY_SECONDS']

DRIFT_SECONDS = 10.0
RECOVERY_PITCH = 0.2       # rad
RECOVERY_BAND = 0.01       # rad
RECOVERY_SECONDS = 8.0

#: ``(key, label, unit)`` of the table, in order.
TRACKING_ROWS = (
    ('speed_settle_s', '0.5 m/s: within 5 % from', 's'),
    ('speed_overshoot', 'overshoot', 'fraction'),
    ('speed_backward_mps', 'backward excursion', 'm/s'),
    ('speed_peak_pitch_rad', 'peak |pitch|', 'rad'),
    ('yaw_settle_s', '1 rad/s yaw rate: within 5 % from', 's'),
    ('drift_m', f'drift over {DRIFT_SECONDS:g} s after auto-arming', 'm'),
    ('recovery_s', f'from {RECOVERY_PITCH:g} rad: |pitch| < {RECOVERY_BAND:g} after', 's'),
    ('demo_armed', 'demo scenario: balanced to the end', 'bool'),
    ('demo_peak_pitch_rad', 'demo scenario: peak |pitch|', 'rad'),
)


def _law(law: str, seed: int, extra=None) -> dict:
    return {'balance_controller': {'balance.law': law},
            'plant_sim': {'seed': int(seed), **dict(extra or {})}}


def _armed_at(wheel) -> float:
    moving = np.flatnonzero(wheel['left'] != 0.0)
    return float(wheel['t'][moving[0]]) if moving.size else math.nan


def tracking_row(config, law: str, seed: int = 0) -> dict:
    """The rows of :data:`TRACKING_ROWS` for ``law`` on ``config`` (module docstring), the
    plant's sensor noise seeded by ``seed``."""
    from mip_sim.closed_loop import ClosedLoop
    steps = closed_loop_steps(config, overrides=_law(law, seed))
    speed, yaw = steps['speed'], steps['yaw']
    out = {'law': law, 'speed_settle_s': speed['settle_s'], 'speed_overshoot':
           speed['overshoot'], 'speed_backward_mps': speed['backward'],
           'speed_peak_pitch_rad': speed['peak_pitch_rad'], 'yaw_settle_s': yaw['settle_s']}

    loop = ClosedLoop.from_config(config, overrides=_law(law, seed))
    truth, _, _, wheel = loop.run(DRIFT_SECONDS + 1.5,
                                  Scenario([{'duration': DRIFT_SECONDS + 1.5}])).arrays()
    armed = _armed_at(wheel)
    sel = (truth['t'] >= armed) & (truth['t'] <= armed + DRIFT_SECONDS)
    out['drift_m'] = (float(np.abs(truth['X'][sel] - truth['X'][sel][0]).max())
                      if sel.any() else math.nan)

    loop = ClosedLoop.from_config(config, overrides=_law(law, seed, {'initial_state.phi':
                                                                     RECOVERY_PITCH}))
    truth, _, _, wheel = loop.run(RECOVERY_SECONDS, Scenario([{'arm': True}, {
        'duration': RECOVERY_SECONDS}])).arrays()
    armed = _armed_at(wheel)
    outside = np.flatnonzero(np.abs(truth['phi']) >= RECOVERY_BAND)
    settled = outside.size and outside[-1] + 1 < truth['t'].size
    out['recovery_s'] = (float(truth['t'][outside[-1] + 1] - armed) if settled
                         and loop.balance.safety.armed else math.nan)

    loop = ClosedLoop.from_config(config, overrides=_law(law, seed))
    duration = Scenario(DEFAULT_SCENARIO).duration
    truth, *_ = loop.run(duration, Scenario(DEFAULT_SCENARIO)).arrays()
    out['demo_armed'] = bool(loop.balance.safety.armed)
    out['demo_peak_pitch_rad'] = float(np.abs(truth['phi']).max())
    return out


def least_settle_time(design, lean: float, low: float = 0.2, high: float = 4.0,
                      tol: float = 1e-3) -> float:
    """The least time in which the linear model settles the 0.5 m/s step within 5 % with
    a peak ``|pitch|`` of at most ``lean`` (``nan``: not within ``high``; the LP's own
    5 s horizon)."""
    if not least_peak_lean(design, high) <= lean:
        return math.nan
    while high - low > tol:                # least_peak_lean falls with the settling time
        mid = 0.5 * (low + high)
        if least_peak_lean(design, mid) <= lean:
            high = mid
        else:
            low = mid
    return high


def tracking_bound(config) -> dict:
    """The lean bound (``balance.mpc.lean_limit``, the issue's bound on the lean) and the
    least settling time it allows the 0.5 m/s step."""
    from mip_control.control.balance import balance_config
    params = config.node_params('balance_controller')
    lean = float(params['balance.mpc.lean_limit'])
    bal = balance_config(config.model('balance_controller'), {**params, 'balance.law': 'lqr'})
    return {'lean_bound_rad': lean, 'least_settle_s': least_settle_time(bal.design, lean),
            'max_lean': float(params['max_lean'])}


def tracking_table(config, rows: dict) -> dict:
    """The JSON-ready table: ``rows`` (``{law: tracking_row}``), the bound and each law's
    step time over the bound."""
    bound = tracking_bound(config)
    least = bound['least_settle_s']
    over = {law: r['speed_settle_s'] / least if least and math.isfinite(least) else math.nan
            for law, r in rows.items()}
    return {'kind': 'tracking', 'compare': list(rows), 'config': str(config.source),
            'model': config.model_name('plant_sim'), 'rows': rows, 'bound': bound,
            'settle_over_least': over,
            'labels': [{'key': k, 'label': label, 'unit': unit}
                       for k, label, unit in TRACKING_ROWS]}


def format_tracking(t: dict) -> str:
    """The table as the lines ``mip sweep compare ... tracking`` prints."""
    laws = t['compare']
    lines = [f"mip sweep compare tracking: balance.law {', '.join(laws)} on the one-robot "
             f"loop, seed {t.get('seed', 0)} ({t['config']})",
             f"  {'':<44}" + ''.join(f'{law:>10}' for law in laws)]
    for key, label, unit in TRACKING_ROWS:
        cells = []
        for law in laws:
            v = t['rows'][law][key]
            if unit == 'bool':
                cells.append('yes' if v else 'NO')
            elif v is None or not math.isfinite(v):
                cells.append('-')
            elif unit == 'fraction':
                cells.append(f'{100 * v:.1f} %')
            elif unit == 'm':
                cells.append(f'{1e3 * v:.1f} mm')
            else:
                cells.append(f'{v:.4g}')
        suffix = '' if unit in ('bool', 'fraction', 'm') else f' ({unit})'
        lines.append(f'  {label + suffix:<44}' + ''.join(f'{c:>10}' for c in cells))
    b = t['bound']
    least = b['least_settle_s']
    lines.append(f"  {'0.5 m/s step time / least time (LP)':<44}"
                 + ''.join(f"{_f(t['settle_over_least'][law]):>10}" for law in laws))
    lines.append(f"  least time the lean bound {b['lean_bound_rad']:g} rad allows the 0.5 m/s "
                 f"step on the linear model: {_f(least)} s (least_peak_lean; the reference's "
                 f"max_lean is {b['max_lean']:g} rad)")
    return '\n'.join(lines) + '\n'


def _f(v) -> str:
    return '-' if v is None or not math.isfinite(v) else f'{v:.4g}'
