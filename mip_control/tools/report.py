"""The model report of ``mip model``: linearisations, subsystems, gains, the document's numbers.

:func:`model_report` collects, for one configuration, everything ``mip model`` shows: the
linearisations at the upright and hanging points in our (REP-103) coordinates, the
balance and steering subsystems with their controllability, the discrete LQR gains of
:mod:`mip_control.control.design` from the controllers' own parameters (their node
tables, the params file and ``--set``), and the model's comparison with its source
document (the model's :meth:`~mip_control.models.base.PlantModel.document_report` hook).
:func:`format_report` turns it into text. The dictionary is JSON-ready, laid out as
SPEC.md describes for ``mip model --json``. No rclpy.
"""
from __future__ import annotations

from typing import Any, Mapping

import control as ct
import numpy as np

from mip_control.control.design import DesignError, design_balance, design_steering
from mip_control.models.base import STATE_NAMES
from mip_control.models.registry import model_class
from mip_control.models.reporting import eig_line, eig_list, fmt, jsonable, mat, matrix_lines
from mip_control.tools.config import Config

__all__ = ['model_report', 'format_report', 'WEIGHT_KEYS']

#: The controller parameters the report designs with, and the node that owns each.
WEIGHT_KEYS = {'balance.Q': 'balance_controller', 'balance.R': 'balance_controller',
               'steering.Q': 'steering_controller', 'steering.R': 'steering_controller'}


# --------------------------------------------------------------------------- helpers

def _ctrb_rank(A, B) -> int:
    return int(np.linalg.matrix_rank(ct.ctrb(np.asarray(A, float), np.asarray(B, float))))


def _state_space(A, B, **extra) -> dict:
    n = np.asarray(A).shape[0]
    rank = _ctrb_rank(A, B)
    out = {'A': mat(A), 'B': mat(B), 'eigenvalues': eig_list(np.linalg.eigvals(A)),
           'controllability_rank': rank, 'controllable': rank == n}
    out.update(extra)
    return out




# --------------------------------------------------------------------------- gains

def _gains(model, cfg: Config) -> dict:
    balance = cfg.node_params('balance_controller')
    steering = cfg.node_params('steering_controller')
    values = {**{k: balance[k] for k in ('balance.Q', 'balance.R')},
              **{k: steering[k] for k in ('steering.Q', 'steering.R')}}
    origin = {}
    for key, node in WEIGHT_KEYS.items():
        given = key in cfg.file_params(node) or key in cfg.node_overrides(node)
        origin[key] = 'params' if given else 'default'
    rate = balance['sensor_rate']
    dt = 1.0 / rate
    out = {'balance': None, 'steering': None, 'dt': dt, 'sensor_rate': rate,
           'weights': values, 'weights_from': origin,
           'balance_state': ['x', 'x_dot', 'phi', 'phi_dot'],
           'balance_input': 'u_theta = u_L + u_R: u_theta = -K (x - x_ref) + u_ff',
           'steering_state': ['delta_dot - r_ref', 'integral of (delta_dot - r_ref)'],
           'steering_input': 'u_delta = u_R - u_L', 'errors': []}
    try:
        b = design_balance(model, values['balance.Q'], values['balance.R'], dt)
        out.update(balance=mat(b.K), balance_spectral_radius=b.spectral_radius,
                   balance_closed_loop_poles=eig_list(b.closed_loop_poles),
                   speed_to_pitch=b.speed_to_pitch, speed_to_input=b.speed_to_input)
    except DesignError as exc:
        out['errors'].append(str(exc))
    try:
        s = design_steering(model, values['steering.Q'], values['steering.R'], dt)
        out.update(steering=mat(s.K), steering_spectral_radius=s.spectral_radius,
                   steering_closed_loop_poles=eig_list(s.closed_loop_poles),
                   steering_feedforward=s.feedforward)
    except DesignError as exc:
        out['errors'].append(str(exc))
    return out


# --------------------------------------------------------------------------- report

def model_report(cfg: Config) -> dict:
    """Collect the model report for one configuration (:func:`~mip_control.tools.config.load_config`).

    Returns
    -------
    dict
        JSON-ready; the keys of SPEC.md (``model``, ``upright``, ``hanging``,
        ``balance``, ``steering``, ``controllable``, ``gains``, ``document``) and more.
        Matrices in our coordinates ``[x, x_dot, phi, phi_dot, delta, delta_dot]``,
        inputs ``[left, right]`` except under ``document`` (the document's own).
        The model is the controllers' design model (``balance_controller``'s view).

    Raises
    ------
    ParameterError
        A missing or bad parameter, naming it and the file.
    """
    model = cfg.model('balance_controller')
    rep: dict[str, Any] = {
        'model': model.name, 'source': cfg.source, 'states': list(STATE_NAMES),
        'inputs': ['left', 'right'], 'input_unit': model.input_unit,
        'input_limit': model.input_limit,
    }
    for point in ('upright', 'hanging'):
        rep[point] = _state_space(*model.linearize(point))
    balance, steering, coupling = model.subsystems('upright')
    rep['balance'] = _state_space(balance.A, balance.B, states=list(balance.states),
                                  input=balance.input_name)
    rep['steering'] = _state_space(steering.A, steering.B, states=list(steering.states),
                                   input=steering.input_name)
    rep['coupling'] = coupling
    rep['controllable'] = bool(rep['balance']['controllable']
                               and rep['steering']['controllable'])
    rep['gains'] = _gains(model, cfg)
    rep.update(model.document_report(balance, steering))
    return jsonable(rep)


# --------------------------------------------------------------------------- text

def _ss_lines(title: str, ss: Mapping) -> list[str]:
    n = len(ss['A'])
    out = [title]
    out += matrix_lines('A', ss['A'])
    out += matrix_lines('B', ss['B'])
    out.append(f"  eigenvalues: {eig_line(ss['eigenvalues'])}")
    out.append(f"  controllable: {'yes' if ss['controllable'] else 'NO'} "
               f"(rank of ctrb = {ss['controllability_rank']} of {n})")
    return out


def _gain_lines(g: Mapping) -> list[str]:
    w, src = g['weights'], g['weights_from']
    origin = 'params file' if all(v == 'params' for v in src.values()) else (
        'node defaults' if all(v == 'default' for v in src.values())
        else 'params file/node defaults')
    out = [f"Designed gains (discrete LQR on the ZOH model, dt = {g['dt']:g} s = 1/"
           f"sensor_rate; weights from the {origin})"]
    if g['balance'] is not None:
        out.append(f"  balance  K = [{', '.join(fmt(k) for k in g['balance'])}]  on [x, x_dot, "
                   f"phi, phi_dot], Q = {w['balance.Q']}, R = {w['balance.R']:g}; closed-loop "
                   f"spectral radius {g['balance_spectral_radius']:.5f}")
    if g['steering'] is not None:
        out.append(f"  steering K = [{', '.join(fmt(k) for k in g['steering'])}]  on [yaw-rate "
                   f"error, its integral], Q = {w['steering.Q']}, R = {w['steering.R']:g}; "
                   f"spectral radius {g['steering_spectral_radius']:.5f}")
    for err in g['errors']:
        out.append(f'  DESIGN FAILED: {err}')
    return out


def format_report(report: Mapping) -> str:
    """Human-readable text of :func:`model_report`."""
    r = report
    doc_name = model_class(r['model']).document
    out = [f"mip model: model '{r['model']}' ({doc_name}), parameters from {r['source']}",
           f"state [{', '.join(r['states'])}] (REP-103: phi > 0 leaning forward, delta "
           f"counter-clockwise), inputs [left, right] in {r['input_unit']} (limit "
           f"{r['input_limit']:g})", '']
    out += _ss_lines('Upright (phi = 0), our coordinates', r['upright']) + ['']
    out += _ss_lines('Hanging (phi = pi), our coordinates', r['hanging']) + ['']
    out += _ss_lines(f"Balance subsystem [x, x_dot, phi, phi_dot], input {r['balance']['input']}",
                     r['balance']) + ['']
    out += _ss_lines(f"Steering subsystem [delta, delta_dot], input {r['steering']['input']}",
                     r['steering'])
    out.append(f"  cross terms neglected by the split: {r['coupling']:.3g}; both subsystems "
               f"controllable: {'yes' if r['controllable'] else 'NO'}")
    out += [''] + _gain_lines(r['gains']) + ['']
    out += model_class(r['model']).format_document(r)
    return '\n'.join(out) + '\n'
