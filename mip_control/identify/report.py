"""``mip identify``'s result: the fits beside (4.14) and section 4.2, as text, JSON, Fig. 4.3.

No rclpy.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mip_control.identify.data import load_experiment
from mip_control.identify.fit import fit_initial_state, fit_motor
from mip_control.models.motor import IDENTIFIED_4_2, motor_constants, motor_state_space
from mip_control.models.registry import validate

__all__ = ['WHEELS', 'reference_models', 'identify_bag', 'jsonable', 'format_identification',
           'plot_identification']

WHEELS = ('left', 'right')


def reference_models(params: dict) -> dict:
    """The (4.14) model from the tables (``J_l = J_W``) and §4.2's identified one."""
    out = {}
    if params.get('model') == 'mip':
        p = validate(params, 'parameters')
        A, Bm = motor_state_space(motor_constants(p))
        out['tables_4_14'] = {'a': float(A[1, 1]), 'b': float(Bm[1, 0]),
                              'label': '(4.14) from Tables 4.1-4.3 (J_l = J_W)'}
    out['identified_4_2'] = {'a': IDENTIFIED_4_2['a'], 'b': IDENTIFIED_4_2['b'],
                             'sample_time': IDENTIFIED_4_2['sample_time'],
                             'label': 'section 4.2 identified (RPEM, Ts = 0.04 s)'}
    for ref in out.values():
        ref['tau'] = -1.0 / ref['a']
        ref['gain'] = -ref['b'] / ref['a']
    return out


def identify_bag(bag_path, params: dict, *, wheel: str = 'both', method: str = 'pem',
                 input: str = 'command', namespace: str = '') -> dict:
    """Load, fit (per wheel and pooled) and compare with the references.

    Returns ``{'bag', 'samples', 'sample_time', 'duration', 'input_range', 'method',
    'input', 'fits': {name: MotorFit}, 'reference': {name: {a, b, tau, gain, label,
    fit_percent: {record: %}}}, 'data': (t, uL, uR, thL, thR)}``.
    """
    t, uL, uR, thL, thR = load_experiment(bag_path, namespace=namespace, input=input)
    cols = {'left': (uL, thL), 'right': (uR, thR)}
    names = [wheel] if wheel in cols else ['left', 'right', 'both']
    fits = {}
    for name in names:
        if name == 'both':
            u = np.column_stack([uL, uR])
            th = np.column_stack([thL, thR])
        else:
            u, th = cols[name]
        fits[name] = fit_motor(t, u, th, method=method)
    refs = reference_models(params)
    for ref in refs.values():
        ref['fit_percent'] = {}
        for name in names:
            if name == 'both':
                u, th = np.column_stack([uL, uR]), np.column_stack([thL, thR])
            else:
                u, th = cols[name]
            ref['fit_percent'][name] = fit_initial_state(ref['a'], ref['b'], t, u, th)[2]
    return {'bag': str(bag_path), 'samples': int(t.size), 'sample_time': fits[names[0]]
            .sample_time, 'duration': float(t[-1] - t[0]),
            'input_range': [float(min(uL.min(), uR.min())), float(max(uL.max(), uR.max()))],
            'method': method, 'input': input, 'fits': fits, 'reference': refs,
            'data': (t, uL, uR, thL, thR)}


def jsonable(result: dict) -> dict:
    """The result as JSON types (fits as dicts, NaN as null)."""
    def f(x):
        return None if x is None or not math.isfinite(x) else float(x)
    refs = {k: {kk: (f(vv) if isinstance(vv, float) else
                     {r: f(p) for r, p in vv.items()} if isinstance(vv, dict) else vv)
                for kk, vv in v.items()} for k, v in result['reference'].items()}
    out = {k: result[k] for k in ('bag', 'samples', 'sample_time', 'duration', 'input_range',
                                  'method', 'input')}
    out['fits'] = {k: v.to_dict() for k, v in result['fits'].items()}
    out['reference'] = refs
    for k in ('plot', 'experiment'):
        if k in result:
            out[k] = result[k]
    return out


def format_identification(result: dict) -> str:
    """Text report: a, b with 95 % intervals and fit quality, beside the references."""
    lines = [f"mip identify: {result['bag']}",
             f"  {result['samples']} samples, Ts = {result['sample_time'] * 1e3:.3f} ms, "
             f"{result['duration']:.2f} s, input {result['input_range'][0]:+.2f} .. "
             f"{result['input_range'][1]:+.2f} V ({result['input']})",
             "  model theta'' = a theta' + b V (4.14); "
             + ('output-error prediction error method (zero Kalman gain: white output '
                'noise)' if result['method'] == 'pem' else 'ARX (equation error) only'),
             '',
             f"  {'':<24}{'a (1/s)':>12} {'95 % CI':>23} {'b (rad/s^2/V)':>14} "
             f"{'95 % CI':>23} {'tau (s)':>9} {'gain (rad/s/V)':>15} {'fit %':>7} "
             f"{'speed %':>8}"]
    for name, fit in result['fits'].items():
        label = {'both': 'pooled (both wheels)'}.get(name, f'{name} wheel')
        lines.append(
            f'  {label:<24}{fit.a:>12.4f} [{fit.ci_a[0]:>10.4f}, {fit.ci_a[1]:>10.4f}] '
            f'{fit.b:>14.4f} [{fit.ci_b[0]:>10.4f}, {fit.ci_b[1]:>10.4f}] {fit.tau:>9.4g} '
            f'{fit.gain:>15.4f} {fit.fit_percent:>7.2f} {fit.fit_percent_speed:>8.2f}')
    lines.append('')
    for key, ref in result['reference'].items():
        fits = ', '.join(f'{k} {v:.1f} %' for k, v in ref['fit_percent'].items())
        short = {'tables_4_14': '(4.14) from the tables', 'identified_4_2':
                 'section 4.2 identified'}.get(key, key)
        lines.append(f"  {short:<24}{ref['a']:>12.4f} {'':>23} {ref['b']:>14.4f} {'':>23} "
                     f"{ref['tau']:>9.4g} {ref['gain']:>15.4f}")
        lines.append(f"  {'':<24}{ref['label']}; fit on this data (initial state fitted): "
                     f"{fits}")
    if 'tables_4_14' not in result['reference']:
        lines.append('  (4.14) n/a: the configured model is not the voltage-driven MIP')
    lines.append('')
    for name, fit in result['fits'].items():
        refs = result['reference']
        rel = ''
        if 'tables_4_14' in refs:
            r = refs['tables_4_14']
            rel = (f"; vs (4.14): a {100 * (fit.a / r['a'] - 1):+.3f} %, "
                   f"b {100 * (fit.b / r['b'] - 1):+.3f} %")
        lines.append(f'  {name}: se(a) {fit.se_a:.3g}, se(b) {fit.se_b:.3g}, corr(a,b) '
                     f'{fit.corr_ab:+.3f}, residual RMS {fit.residual_rms:.3g} rad, lag-1 '
                     f'autocorrelation {fit.residual_lag1:+.2f}{rel}'
                     + ('' if fit.success else f' [optimiser: {fit.message}]'))
    if result['sample_time'] * 368.9 > math.pi:
        lines.append(f"  note: §4.2's pole at -368.9 rad/s is beyond the Nyquist frequency "
                     f"{math.pi / result['sample_time']:.1f} rad/s of this sampling")
    if 'plot' in result:
        lines.append(f"  figure: {result['plot']}")
    return '\n'.join(lines) + '\n'


def plot_identification(path: str | Path, result: dict) -> Path:
    """Fig. 4.3 layout: measured vs predicted angle and speed (and the input) per wheel."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fits = result['fits']
    wheels = [w for w in WHEELS if w in fits] or ['left', 'right']
    fig, axes = plt.subplots(3, len(wheels), figsize=(7 * len(wheels), 9), sharex=True,
                             squeeze=False)
    refs = result['reference']
    for c, w in enumerate(wheels):
        j = WHEELS.index(w)
        if w in fits:
            fit, col = fits[w], 0
        else:
            fit, col = fits['both'], j
        t = fit.t - fit.t[0]
        ax = axes[0, c]
        ax.plot(t, fit.theta[:, col], color='k', lw=1.0, label='measured')
        ax.plot(t, fit.theta_hat[:, col], color='C1', ls='--', lw=1.2,
                label=f'identified (a={fit.a:.3g}, b={fit.b:.3g})')
        if 'tables_4_14' in refs:
            r = refs['tables_4_14']
            th, _, _ = fit_initial_state(r['a'], r['b'], fit.t, fit.u[:, col],
                                         np.nan_to_num(fit.theta[:, col],
                                                       nan=np.nanmean(fit.theta[:, col])))
            ax.plot(t, th[:, 0], color='C2', ls=':', lw=1.0,
                    label=f"(4.14) tables (a={r['a']:.3g}, b={r['b']:.3g})")
        ax.set_ylabel('wheel angle (rad)')
        ax.set_title(f'{w} wheel: fit {fit.fit_percent:.1f} % (angle), '
                     f'{fit.fit_percent_speed:.1f} % (speed)')
        ax.legend(loc='best', fontsize=8)
        ax = axes[1, c]
        ax.plot(t, fit.omega_meas[:, col], color='k', lw=0.8, label='measured (dtheta/Ts)')
        ax.plot(t, fit.omega_hat[:, col], color='C1', ls='--', lw=1.2, label='identified')
        ax.set_ylabel('wheel speed (rad/s)')
        ax.legend(loc='best', fontsize=8)
        ax = axes[2, c]
        ax.step(t, fit.u[:, col], where='post', color='C0', lw=1.0)
        ax.set_ylabel('input (V)')
        ax.set_xlabel('time (s)')
    fig.suptitle(f"mip identify: {Path(result['bag']).name}")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
