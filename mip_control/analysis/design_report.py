"""The controller part of ``mip model``: gains, stability margins, step responses (no rclpy).

:func:`loop_report` designs both loops from the controllers' own parameters (their node
tables, the params file and ``--set``) exactly as the nodes do
(:func:`~mip_control.control.balance.balance_config`,
:func:`~mip_control.control.steering.steering_config`), and adds the margins of the
designed discrete loops (:mod:`mip_control.analysis.margins`) and the step metrics on the
linear and the nonlinear closed loop (:mod:`mip_control.analysis.steps`);
:func:`loop_lines` is its text.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from mip_control.analysis.margins import design_margins, pid_margins
from mip_control.analysis.steps import step_report
from mip_control.control.balance import balance_config
from mip_control.control.design import DesignError
from mip_control.control.steering import steering_config
from mip_control.models.reporting import eig_line, eig_list, fmt, mat

__all__ = ['WEIGHT_KEYS', 'loop_report', 'loop_lines']

#: The parameters each gain mode designs from (their node in brackets of the text).
WEIGHT_KEYS = {
    ('balance_controller', 'bryson'): ('balance.max_deviation',),
    ('balance_controller', 'lqr'): ('balance.Q', 'balance.R'),
    ('balance_controller', 'manual'): ('balance.K',),
    ('steering_controller', 'bryson'): ('steering.max_deviation',),
    ('steering_controller', 'lqr'): ('steering.Q', 'steering.R'),
}


def _origin(cfg, node: str, keys) -> dict[str, str]:
    return {k: 'params' if (k in cfg.file_params(node) or k in cfg.node_overrides(node))
            else 'default' for k in keys}


def loop_report(cfg, model, *, nonlinear: bool = True) -> tuple[dict, dict]:
    """``(gains, extras)``: the ``gains`` entry of ``mip model --json``
    (:func:`~mip_control.analysis.model_report.model_report`) and ``{'margins': ...,
    'steps': ...}``; designs that fail are listed in ``gains['errors']``.
    """
    bp = cfg.node_params('balance_controller')
    sp = cfg.node_params('steering_controller')
    rate = bp['sensor_rate']
    out: dict[str, Any] = {
        'balance': None, 'steering': None, 'dt': 1.0 / rate, 'sensor_rate': rate,
        'balance_gain_mode': bp['balance.gain_mode'], 'balance_law': bp['balance.law'],
        'pid': None, 'mpc': None,
        'steering_gain_mode': sp['steering.gain_mode'],
        'weights_from': {**_origin(cfg, 'balance_controller',
                                   WEIGHT_KEYS['balance_controller', bp['balance.gain_mode']]),
                         **_origin(cfg, 'steering_controller',
                                   WEIGHT_KEYS['steering_controller', sp['steering.gain_mode']])},
        'parameters': {'balance.max_deviation': bp['balance.max_deviation'],
                       'steering.max_deviation': sp['steering.max_deviation'],
                       'balance.Q': bp['balance.Q'], 'balance.R': bp['balance.R'],
                       'steering.Q': sp['steering.Q'], 'steering.R': sp['steering.R']},
        'balance_state': ['x', 'x_dot', 'phi', 'phi_dot'],
        'balance_input': 'u_theta = u_L + u_R: u_theta = -K (x - x_ref) + u_ff',
        'steering_state': ['delta_dot - r_ref', 'integral of (delta_dot - r_ref)'],
        'steering_input': 'u_delta = u_R - u_L', 'errors': []}
    bal = st = None
    try:
        bc = balance_config(model, bp)
        bal = bc.design
        if bc.pid is not None:
            out['pid'] = {**pid_margins(bc.pid), 'max_pitch_target': bc.pid.max_pitch_target}
        if bc.mpc is not None:
            m = bc.mpc
            out['mpc'] = {'horizon_s': m.horizon, 'periods': m.periods, 'moves': m.moves,
                          'block_ends': list(m.ends), 'input_limit': m.input_limit,
                          'lean_limit': m.lean_limit, 'lean_weight': bp['balance.mpc.lean_weight'],
                          'max_iter': m.max_iter, 'time_limit_s': m.time_limit}
        out.update(balance=mat(bal.K), balance_spectral_radius=bal.spectral_radius,
                   balance_closed_loop_poles=eig_list(bal.closed_loop_poles),
                   balance_Q=None if bal.Q is None else mat(bal.Q), balance_R=bal.R,
                   speed_to_pitch=bal.speed_to_pitch, speed_to_input=bal.speed_to_input,
                   lean_per_accel=bal.lean_per_accel, rollback=bal.rollback)
    except DesignError as exc:
        out['errors'].append(str(exc))
    try:
        st = steering_config(model, sp).design
        out.update(steering=mat(st.K), steering_spectral_radius=st.spectral_radius,
                   steering_closed_loop_poles=eig_list(st.closed_loop_poles),
                   steering_Q=mat(st.Q), steering_R=st.R,
                   steering_feedforward=st.feedforward,
                   steering_accel_feedforward=st.accel_feedforward)
    except DesignError as exc:
        out['errors'].append(str(exc))
    extras = {'margins': design_margins(bal, st),
              'steps': step_report(cfg, model, nonlinear=nonlinear)
              if bal is not None and st is not None else None}
    return out, extras


# --------------------------------------------------------------------------- text

def _num(v, spec: str = '.4g', none: str = 'none') -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return none
    return format(v + 0.0, spec)            # + 0.0: no '-0'


def _f(v) -> str:
    return fmt(v + 0.0)


def _gain_lines(g: Mapping) -> list[str]:
    src = g['weights_from']
    origin = 'params file' if all(v == 'params' for v in src.values()) else (
        'node defaults' if all(v == 'default' for v in src.values())
        else 'params file/node defaults')
    how = {'bryson': "Bryson's rule, Q = diag(1/e^2), R = 1/u_max^2", 'lqr': 'Q and R as given',
           'manual': 'manual gains', 'pid': 'the cascade of balance.law pid as a state feedback'}
    out = [f"Designed gains (discrete LQR on the ZOH model, dt = {g['dt']:g} s = 1/"
           f"sensor_rate; {', '.join(src)} from the {origin})"]
    p = g['parameters']
    if g['balance'] is not None:
        mode = 'pid' if g.get('balance_law') == 'pid' else g['balance_gain_mode']
        weights = (f"e_max = {p['balance.max_deviation']}, " if mode == 'bryson' else '')
        if g['balance_Q'] is not None:
            weights += (f"Q = [{', '.join(fmt(q) for q in g['balance_Q'])}], "
                        f"R = {fmt(g['balance_R'])}; ")
        out.append(f"  balance  K = [{', '.join(fmt(k) for k in g['balance'])}]  on [x, x_dot, "
                   f"phi, phi_dot] ({how[mode]}): {weights}closed-loop spectral radius "
                   f"{g['balance_spectral_radius']:.5f}")
        out.append(f"           feed-forward of the flat output: lean {fmt(g['lean_per_accel'])} "
                   f"rad per m/s^2 of acceleration, x_dot = v - {fmt(g['rollback'])} s^2 x jerk "
                   f"(roll-back), {fmt(g['speed_to_input'])} per m/s of speed")
    if g['steering'] is not None:
        mode = g['steering_gain_mode']
        weights = (f"e_max = {p['steering.max_deviation']}, " if mode == 'bryson' else '')
        out.append(f"  steering K = [{', '.join(fmt(k) for k in g['steering'])}]  on [yaw-rate "
                   f"error, its integral] ({how[mode]}): {weights}Q = "
                   f"[{', '.join(fmt(q) for q in g['steering_Q'])}], R = {fmt(g['steering_R'])}; "
                   f"spectral radius {g['steering_spectral_radius']:.5f}; feed-forward "
                   f"{_f(g['steering_feedforward'])} per rad/s, "
                   f"{fmt(g['steering_accel_feedforward'])} per rad/s^2")
    out += _law_lines(g)
    for err in g['errors']:
        out.append(f'  DESIGN FAILED: {err}')
    return out


def _law_lines(g: Mapping) -> list[str]:
    """The balance law's own lines (``balance.law`` 'pid' or 'mpc'; the LQR's are above)."""
    p, m = g.get('pid'), g.get('mpc')
    if p is not None:
        k = p['gains']
        rule = (f"rule: inner crossover {p['rule'][0]:.4g} rad/s at {p['rule'][2]:g} deg, "
                f"outer {p['rule'][1]:.4g} rad/s at {p['rule'][3]:g} deg"
                if p['rule'] else 'manual gains')
        out = [f"  balance.law pid: kp = {fmt(k['kp'])}, kd = {fmt(k['kd'])} (pitch PD, D on the "
               f"gyro rate), kp_v = {fmt(k['kp_v'])} rad per m/s, ki_v = {fmt(k['ki_v'])} rad "
               "per m "
               f"(speed PI, pitch target within +-{p['max_pitch_target']:g} rad); {rule}; the K "
               'above is its equivalent state feedback']
        for name, label in (('inner', 'pitch loop (outer open)'), ('outer', 'speed loop (inner '
                            'closed)'), ('plant_input', 'both closed, at the plant input')):
            x = p[name]
            out.append(f"    {label}: gain {_gm(x)}; phase margin "
                       f"{_num(x['phase_margin_deg'], '.4g')} deg at "
                       f"{_num(x['crossover_rad_s'], '.4g')} rad/s; delay margin "
                       f"{_num(x['delay_margin_ms'], '.4g')} ms" + ('' if x['stable'] else
                       ' (closed alone: not stable, the speed mode needs the outer loop)'))
        return out
    if m is not None:
        limit = 'none' if not m['time_limit_s'] else f"{m['time_limit_s']:g} s"
        return [f"  balance.law mpc: horizon {m['horizon_s']:g} s ({m['periods']} periods), "
                f"{m['moves']} correction blocks ending at {m['block_ends']} periods; |u_theta| <= "
                f"{m['input_limit']:g} (hard), |pitch| <= {m['lean_limit']:g} rad (soft, weight "
                f"{m['lean_weight']:g}); OSQP, at most {m['max_iter']} iterations, time limit "
                f"{limit}, else the LQR command; unconstrained it is the LQR above"]
    return []


def _gm(m: Mapping) -> str:
    lower, upper = m['gain_margin_lower'], m['gain_margin_upper']
    low = ('down to 0' if lower is None or lower < 1e-6 else
           f'down to x{lower:.4g} ({20 * math.log10(lower):+.2f} dB)')
    high = ('no upper limit' if upper is None else
            f'up to x{upper:.4g} ({20 * math.log10(upper):+.2f} dB)')
    return f'{low}, {high}'


def _margin_lines(margins: Mapping, unit: str) -> list[str]:
    out = ['Stability margins of the designed discrete loops (state feedback, broken at the '
           f'plant input, u in {unit}; python-control stability_margins)']
    for name in ('balance', 'steering'):
        m = margins.get(name)
        if m is None:
            continue
        dm = m['delay_margin_ms']
        samples = '' if dm is None else f' = {dm / (1e3 * m["dt"]):.2f} samples'
        out.append(f"  {name:<9}gain {_gm(m)}; phase margin "
                   f"{_num(m['phase_margin_deg'], '.4g')} deg at "
                   f"{_num(m['crossover_rad_s'], '.4g')} rad/s; delay margin "
                   f"{_num(dm, '.4g')} ms{samples}")
        z = np.array([complex(*p) for p in m['closed_loop_poles']])
        s = np.log(z.astype(complex)) / m['dt']
        out.append(f"  {'':<9}closed-loop poles z = {eig_line(m['closed_loop_poles'])} "
                   f"(s = log(z)/dt: {eig_line(eig_list(s))} 1/s)")
    return out


_STEP_ROWS = (('speed', 'settle_s', 'speed settled within 5 % after', 's', '.4g'),
              ('speed', 'overshoot', 'speed overshoot', 'fraction', '.3f'),
              ('speed', 'backward', 'backward excursion', 'm/s', '.4f'),
              ('speed', 'peak_pitch_rad', 'peak |pitch|', 'rad', '.4f'),
              ('yaw', 'settle_s', 'yaw rate settled within 5 % after', 's', '.4g'),
              ('yaw', 'overshoot', 'yaw-rate overshoot', 'fraction', '.3f'))


def _step_lines(s: Mapping) -> list[str]:
    nl = s['nonlinear']
    out = [f"Step responses from rest: {s['speed_step']:g} m/s on linear.x, "
           f"{s['yaw_step']:g} rad/s on angular.z (linear: the ZOH model and the laws as "
           'implemented, control.forced_response; nonlinear: ClosedLoop, the nodes\' blocks '
           'with sensor noise, seed 0' + ('' if nl else '; skipped: --linear-only') + ')',
           f"  {'':<36}{'linear':>10}{'nonlinear':>11}"]
    for loop, key, label, unit, spec in _STEP_ROWS:
        lin = s['linear'][loop].get(key)
        non = None if nl is None else nl[loop].get(key)
        out.append(f"  {label:<36}{_num(lin, spec):>10}{_num(non, spec, '-'):>11} {unit}")
    r, b = s['reference'], s['bound']
    out.append(f"  reference: acceleration <= {r['accel_limit']:.4g} m/s^2 (max_lean "
               f"{b['max_lean']:g} rad), rising jerk from the roll-back bound {r['rollback']:g} "
               f"m/s and c = {r['c']:.4g} s^2, approach time {r['approach_time']:.4g} s "
               f"(= sqrt(c): no overshoot), smoothing {r['smoothing']:g} s")
    out.append(f"  bound: on the linear model, settling the step within {b['settle_s']:g} s needs "
               f"a peak lean of at least {_num(b['least_peak_lean_rad'], '.4g')} rad, whatever "
               'the reference and the controller (a linear program over the motion of the '
               'flat output)')
    return out


def loop_lines(r: Mapping) -> list[str]:
    """Text of the gains, margins and steps of the whole ``mip model`` report ``r``."""
    out = _gain_lines(r['gains']) + ['']
    out += _margin_lines(r['margins'], r['input_unit']) + ['']
    if r.get('steps'):
        out += _step_lines(r['steps']) + ['']
    return out
