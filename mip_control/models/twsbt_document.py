"""Document 003 beside the transporter model: the ``mip model`` report hook of :class:`TwsbtModel`.

The change of coordinates and decoupling (22)-(26) computed as the document does, beside
our subsystems; the balance poles beside (27) and the steering transfer function beside
(28); which parameters were assumed and which fitted (``mip_control.models.twsbt_fit``),
and the notes on the printed (17). No rclpy.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from mip_control.models.reporting import compare_values, eig_list, fmt_complex, mat, matrix_lines
from mip_control.models.twsbt import PRINTED, document_decoupling
from mip_control.models.twsbt_fit import fit_twsbt

__all__ = ['TWSBT_ASSUMED_KEYS', 'report', 'format_lines']

# Inputs of twsbt_fit.fit_twsbt (its docstring): the values that are assumed, not fitted.
TWSBT_ASSUMED_KEYS = ('g', 'rider.m_P', 'rider.height', 'wheel.r', 'wheel.m_w',
                      'wheel.J_w', 'wheel.D')


def _document(model, balance, steering) -> dict:
    p = model.params
    states = ['X_b', 'theta_P', "X_b'", "theta_P'", 'delta_doc', "delta_doc'"]
    doc = {'coordinates': 'document 003, eq. (25): [X_b, theta_P, X_b\', theta_P\', '
                          'delta_doc, delta_doc\'], inputs [tau_theta, tau_delta] = '
                          '[tau_L + tau_R, tau_L - tau_R]; ours: phi = theta_P, delta = '
                          '-delta_doc, u_delta = u_R - u_L = -tau_delta',
           'states': states, 'inputs': ['tau_theta', 'tau_delta']}
    for point, cos_theta in (('upright', 1.0), ('hanging', -1.0)):
        A_N, B_N = document_decoupling(p, cos_theta)
        doc[point] = {'equation': '(22)-(26)' + (', about the hanging position'
                                                 if cos_theta < 0 else ''),
                      'A': mat(A_N), 'B': mat(B_N),
                      'eigenvalues': eig_list(np.linalg.eigvals(A_N))}
    A_N, B_N = document_decoupling(p, 1.0)
    order = [0, 2, 1, 3]                    # [X, th, X', th'] -> [x, x', phi, phi']
    doc['balance_block_difference'] = float(max(
        np.abs(A_N[np.ix_(order, order)] - balance.A).max(),
        np.abs(B_N[order, 0] - balance.B[:, 0]).max()))
    doc['steering_block_difference'] = float(max(
        np.abs(A_N[4:, 4:] - steering.A).max(), np.abs(B_N[4:, 1] - steering.B[:, 0]).max()))
    doc['balance_poles_27'] = {'printed': list(PRINTED['balance_poles']),
                               'comparison': compare_values(PRINTED['balance_poles'],
                                                             balance.eigenvalues)}
    gain, pole = float(steering.B[1, 0]), float(steering.A[1, 1])
    pg, pp = PRINTED['steering_tf']['gain'], PRINTED['steering_tf']['pole']
    doc['steering_tf_28'] = {
        'form': 'delta / tau_delta = gain / (s (s - pole))',
        'printed': {'gain': pg, 'pole': pp},
        'computed': {'gain': gain, 'pole': pole},
        'relative_error': {'gain': abs(gain - pg) / abs(pg), 'pole': abs(pole - pp) / abs(pp)},
    }
    return doc


def _fit(params) -> dict:
    assumed = {k: params[k] for k in TWSBT_ASSUMED_KEYS}
    out = {'method': 'closed form, mip_control.models.twsbt_fit.fit_twsbt: the balance '
                     'characteristic polynomial (27) gives J_theta_P, J_m/rho^2 and psi/rho^2; '
                     'the steering gain (28) gives rho, its pole J_delta_P',
           'assumed': assumed, 'fitted': {}, 'error': None}
    try:
        fit = fit_twsbt(assumed)
    except ValueError as exc:
        out['error'] = str(exc)
        return out
    for key, value in fit.items():
        have = params[key]
        out['fitted'][key] = {'params': have, 'refit': value,
                              'relative_difference': abs(have - value) / abs(value)}
    return out


_NOTES = [
    'Printed (17) vs the Lagrangian (13)-(16): the yaw-pitch coupling terms of its first two '
    'rows lack a factor r^2 and the centrifugal term of its third row has the opposite sign '
    'to -dL/dtheta_P; the model follows the Lagrangian. Both terms vanish in the '
    'linearisation (18), so (19)-(28) are unaffected.',
    'With Segway-PT-sized wheels (r >= 0.15 m) (27) and (28) cannot hold together with a '
    'positive J_delta_P: config/twsbt.yaml assumes a hoverboard-sized wheel.',
]


def report(model, balance, steering) -> dict:
    """The document-003 part of the ``mip model`` report (merged into its top level)."""
    return {'document': _document(model, balance, steering), 'fit': _fit(model.params),
            'notes': list(_NOTES)}


def format_lines(r: Mapping[str, Any]) -> list[str]:
    """Text of :func:`report` (``r`` is the whole ``mip model`` report)."""
    d = r['document']
    out = ['Document 003 side by side']
    out.append('  balance poles (27): printed | computed | relative error')
    for row in d['balance_poles_27']['comparison']:
        rel = row['relative_error']
        rel_s = f'{rel:.2e}' if rel is not None else f"(abs {row['abs_error']:.1e})"
        out.append(f"    {fmt_complex(row['printed'], 6):>10} | "
                   f"{fmt_complex(row['computed'], 6):>12} | {rel_s}")
    s = d['steering_tf_28']
    out.append(f"  steering (28) delta/tau_delta = gain / (s (s - pole)): printed gain "
               f"{s['printed']['gain']:g}, pole {s['printed']['pole']:g} | computed gain "
               f"{s['computed']['gain']:.5g}, pole {s['computed']['pole']:.5g} | relative "
               f"errors {s['relative_error']['gain']:.2e}, {s['relative_error']['pole']:.2e}")
    out.append(f"  document decoupling (22)-(26) vs our subsystems: largest difference "
               f"{d['balance_block_difference']:.3g} (balance), "
               f"{d['steering_block_difference']:.3g} (steering)")
    out += matrix_lines('A_N', d['upright']['A'], indent='    ')
    out += matrix_lines('B_N', d['upright']['B'], indent='    ')
    out.append('')
    fit = r['fit']
    out.append('Fitted parameters (' + fit['method'] + ')')
    out.append('  assumed: ' + ', '.join(f'{k} = {v:g}' for k, v in fit['assumed'].items()))
    if fit['error']:
        out.append(f"  the fit is impossible for these assumed values: {fit['error']}")
    for key, f in fit['fitted'].items():
        out.append(f"  {key:<16} params {f['params']:.6g}, refit {f['refit']:.6g} "
                   f"(relative difference {f['relative_difference']:.1e})")
    out.append('')
    out.append('Notes:')
    out += [f'  - {n}' for n in r['notes']]
    return out
