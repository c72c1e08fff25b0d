"""The model report of ``mip model``: linearisations, subsystems, gains, the document's numbers.

:func:`model_report` collects, for one configuration, everything ``mip model`` shows: the
linearisations at the upright and hanging points in our (REP-103) coordinates, the
balance and steering subsystems with their controllability, the discrete LQR gains of
:mod:`mip_control.control.design` from the controllers' own parameters (their node
tables, the params file and ``--set``), and the model's comparison with its source
document (the model's :meth:`~mip_control.models.base.PlantModel.document_report` hook).
:func:`format_report` turns it into text. The dictionary is JSON-ready: it is what
``mip model --json`` prints (its keys: :func:`model_report`). No rclpy.
"""
from __future__ import annotations

from typing import Any, Mapping

import control as ct
import numpy as np

from mip_control.analysis.design_report import loop_lines, loop_report
from mip_control.analysis.figures import figure_lines, figure_numbers
from mip_control.config import Config
from mip_control.models.base import STATE_NAMES
from mip_control.models.registry import model_class
from mip_control.models.reporting import eig_line, eig_list, jsonable, mat, matrix_lines

__all__ = ['model_report', 'format_report']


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




# --------------------------------------------------------------------------- report

def model_report(cfg: Config, *, nonlinear: bool = True) -> dict:
    """Collect the model report for one configuration (:func:`~mip_control.config.load_config`).

    ``nonlinear=False`` leaves out the step responses measured on the nonlinear closed
    loop (about a second of simulation per step).

    Returns
    -------
    dict
        JSON-ready; the keys (``model``, ``upright``, ``hanging``,
        ``balance``, ``steering``, ``controllable``, ``gains``, ``document``) and more:
        ``margins`` of the designed loops, ``steps`` (step metrics, linear and nonlinear).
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
    rep['gains'], extras = loop_report(cfg, model, nonlinear=nonlinear)
    rep.update(extras)
    designed = all(rep['margins'][k] is not None for k in ('balance', 'steering'))
    rep['figures'] = figure_numbers(model, rep) if designed else []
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
    out += [''] + loop_lines(r)
    if r['figures']:
        out += figure_lines(r['figures']) + ['']
    out += model_class(r['model']).format_document(r)
    return '\n'.join(out) + '\n'
