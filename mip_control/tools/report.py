"""The model report of ``mip model``: linearisations, subsystems, gains and the documents' numbers.

:func:`model_report` collects, for one parameter set, everything ``mip model`` shows:
the linearisations at the upright and hanging points in our (REP-103) coordinates, the
balance and steering subsystems with their controllability, the discrete LQR gains of
:mod:`mip_control.design`, and a like-for-like comparison with the numbers printed in
the source document (document 000: (4.46), (4.52), the motor model (4.14) against the
identified model of section 4.2; document 003: the poles (27) and the steering transfer
function (28), and which parameters were fitted to them). :func:`format_report` turns it
into text. The dictionary is JSON-ready (lists and floats only), laid out as SPEC.md
describes for ``mip model --json``. No rclpy.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import control as ct
import numpy as np

from mip_control.control.design import DesignError, design_balance, design_steering
from mip_control.models.base import STATE_NAMES, make_model
from mip_control.parameters.spec import ParameterError

__all__ = [
    'model_report', 'format_report', 'controller_weights', 'DEFAULT_WEIGHTS',
    'PRINT_J_P', 'PRINT_J_M', 'REPRODUCE_PRINT_COMMAND', 'TWSBT_ASSUMED_KEYS',
]

# Controller weights when the params file has no balance_controller/steering_controller
# section: Q on [x, x_dot, phi, phi_dot] and on [delta_dot error, its integral].
DEFAULT_WEIGHTS = {
    'mip': {'balance.Q': [10.0, 1.0, 100.0, 1.0], 'balance.R': 1.0,
            'steering.Q': [1.0, 1.0], 'steering.R': 0.1},
    'twsbt': {'balance.Q': [10.0, 1.0, 100.0, 1.0], 'balance.R': 0.01,
              'steering.Q': [1.0, 1.0], 'steering.R': 0.01},
}
DEFAULT_SENSOR_RATE = 200.0          # Hz, SPEC default control rate

# The effective inertias that reproduce the printed (4.46)/(4.52) (DESIGN.md).
PRINT_J_P = 0.61                     # kg m^2 (Table 4.1: 0.36)
PRINT_J_M = 7.195e-6                 # kg m^2 (Table 4.2: 6.35e-4)
REPRODUCE_PRINT_COMMAND = 'mip model --set pendulum.J_P=0.61 --set motor.J_m=7.195e-6'

# Inputs of twsbt_fit.fit_twsbt (its docstring): the values that are assumed, not fitted.
TWSBT_ASSUMED_KEYS = ('g', 'rider.m_P', 'rider.height', 'wheel.r', 'wheel.m_w',
                      'wheel.J_w', 'wheel.D')

_PRINT_TOL = 0.005 + 1e-9            # half a unit of the printed second decimal


# --------------------------------------------------------------------------- helpers

def _mat(a) -> list:
    return np.asarray(a, float).tolist()


def _sorted_eig(values) -> np.ndarray:
    ev = np.asarray(values, complex).ravel()
    return ev[np.lexsort((-ev.imag, -ev.real))]


def _eig_list(values) -> list[list[float]]:
    """Eigenvalues as ``[[re, im], ...]`` sorted by real part, then imaginary part."""
    return [[float(v.real), float(v.imag)] for v in _sorted_eig(values)]


def _ctrb_rank(A, B) -> int:
    return int(np.linalg.matrix_rank(ct.ctrb(np.asarray(A, float), np.asarray(B, float))))


def _state_space(A, B, **extra) -> dict:
    n = np.asarray(A).shape[0]
    rank = _ctrb_rank(A, B)
    out = {'A': _mat(A), 'B': _mat(B), 'eigenvalues': _eig_list(np.linalg.eigvals(A)),
           'controllability_rank': rank, 'controllable': rank == n}
    out.update(extra)
    return out


def _match(printed: Sequence, computed: Sequence) -> list[complex]:
    """For each printed eigenvalue, the nearest not yet used computed one."""
    left = [complex(c) for c in computed]
    out = []
    for p in printed:
        k = int(np.argmin([abs(c - complex(p)) for c in left]))
        out.append(left.pop(k))
    return out


def _compare_values(printed: Sequence, computed: Sequence) -> list[dict]:
    rows = []
    for p, c in zip(printed, _match(printed, computed)):
        p = complex(p)
        err = abs(c - p)
        rows.append({'printed': [p.real, p.imag], 'computed': [c.real, c.imag],
                     'abs_error': err,
                     'relative_error': err / abs(p) if p != 0 else None})
    return rows


def _jsonable(obj):
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj)
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    return obj


# --------------------------------------------------------------------------- weights

def _weight_vector(key, value, n, source):
    where = f"{source}: parameter '{key}'"
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise ParameterError(f'{where} must be a list of {n} numbers, got {value!r}')
    if len(value) != n:
        raise ParameterError(f'{where} must have {n} entries, got {len(value)}')
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v < 0:
            raise ParameterError(f'{where} entries must be finite numbers >= 0, got {v!r}')
        out.append(float(v))
    return out


def _weight_scalar(key, value, source):
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or not value > 0:
        raise ParameterError(f"{source}: parameter '{key}' must be a finite number > 0, "
                             f'got {value!r}')
    return float(value)


def controller_weights(params: Mapping[str, Any], model: str,
                       source: str = 'parameters') -> tuple[dict, dict]:
    """LQR weights ``balance.Q/R``, ``steering.Q/R`` from ``params`` or the defaults.

    Parameters
    ----------
    params : mapping
        Flat parameters; ``balance.*`` as in the ``balance_controller`` section of the
        params file, ``steering.*`` as in ``steering_controller``.
    model : str
        ``'mip'`` or ``'twsbt'`` (selects :data:`DEFAULT_WEIGHTS`).

    Returns
    -------
    weights : dict
        ``{'balance.Q': [4 floats], 'balance.R': float, 'steering.Q': [2], 'steering.R'}``.
    origin : dict
        For each key, ``'params'`` or ``'default'``.

    Raises
    ------
    ParameterError
        A weight of the wrong shape or sign, naming the key and ``source``.
    """
    defaults = DEFAULT_WEIGHTS[model]
    weights, origin = {}, {}
    for key, n in (('balance.Q', 4), ('balance.R', None), ('steering.Q', 2),
                   ('steering.R', None)):
        if key in params:
            value, origin[key] = params[key], 'params'
        else:
            value, origin[key] = defaults[key], 'default'
        weights[key] = (_weight_scalar(key, value, source) if n is None
                        else _weight_vector(key, value, n, source))
    return weights, origin


def _sensor_rate(params, source):
    if 'sensor_rate' not in params:
        return DEFAULT_SENSOR_RATE, 'default'
    return _weight_scalar('sensor_rate', params['sensor_rate'], source), 'params'


def _gains(model, params, source) -> dict:
    weights, origin = controller_weights(params, model.name, source)
    rate, rate_origin = _sensor_rate(params, source)
    dt = 1.0 / rate
    out = {'balance': None, 'steering': None, 'dt': dt, 'sensor_rate': rate,
           'sensor_rate_from': rate_origin, 'weights': weights, 'weights_from': origin,
           'balance_state': ['x', 'x_dot', 'phi', 'phi_dot'],
           'balance_input': 'u_theta = u_L + u_R: u_theta = -K (x - x_ref) + u_ff',
           'steering_state': ['delta_dot - r_ref', 'integral of (delta_dot - r_ref)'],
           'steering_input': 'u_delta = u_R - u_L', 'errors': []}
    try:
        b = design_balance(model, weights['balance.Q'], weights['balance.R'], dt)
        out.update(balance=_mat(b.K), balance_spectral_radius=b.spectral_radius,
                   balance_closed_loop_poles=_eig_list(b.closed_loop_poles),
                   speed_to_pitch=b.speed_to_pitch, speed_to_input=b.speed_to_input)
    except DesignError as exc:
        out['errors'].append(str(exc))
    try:
        s = design_steering(model, weights['steering.Q'], weights['steering.R'], dt)
        out.update(steering=_mat(s.K), steering_spectral_radius=s.spectral_radius,
                   steering_closed_loop_poles=_eig_list(s.closed_loop_poles),
                   steering_feedforward=s.feedforward)
    except DesignError as exc:
        out['errors'].append(str(exc))
    return out


# --------------------------------------------------------------------------- document 000

def _mip_document(model) -> dict:
    from mip_control.models.mip import PRINTED, REP103_FROM_DOC, document_linearization
    p = model.params
    doc = {
        'coordinates': "document 000: [x, x', phi_P, phi_P', delta_doc, delta_doc'], inputs "
                       '[V_aL, V_aR]; phi_P = -phi (theta_P = pi + phi_P), delta_doc = '
                       '-delta',
        'sign_map': 'ours = T doc T for A, T doc for B, T = diag(1, 1, -1, -1, -1, -1)',
        'T': _mat(REP103_FROM_DOC),
    }
    reproduces = True
    worst = 0.0
    for point, eq in (('upright', '(4.46)'), ('hanging', '(4.52)')):
        pr = PRINTED[point]
        Ap, Bp = np.array(pr['A'], float), np.array(pr['B'], float)
        Ac, Bc = document_linearization(p, point)
        dA, dB = Ac - Ap, Bc - Bp
        ev_c = np.linalg.eigvals(Ac[:4, :4])          # the document's "balancing model"
        rows = _compare_values(pr['eigenvalues'], ev_c)
        worst_here = float(max(np.abs(dA).max(), np.abs(dB).max()))
        worst = max(worst, worst_here)
        reproduces &= worst_here <= _PRINT_TOL
        doc[point] = {
            'equation': eq,
            'A': _mat(Ap), 'B': _mat(Bp),
            'eigenvalues': [[complex(v).real, complex(v).imag] for v in pr['eigenvalues']],
            'eigenvalues_of_printed_matrix': _eig_list(np.linalg.eigvals(Ap[:4, :4])),
            'computed': {'A': _mat(Ac), 'B': _mat(Bc), 'eigenvalues': _eig_list(ev_c)},
            'difference': {'A': _mat(dA), 'B': _mat(dB),
                           'eigenvalues': [[r['computed'][0] - r['printed'][0],
                                            r['computed'][1] - r['printed'][1]]
                                           for r in rows]},
            'eigenvalue_comparison': rows,
            'max_abs_difference': worst_here,
            'ours_equals_T_doc_T': bool(
                np.allclose(model.linearize(point)[0], REP103_FROM_DOC @ Ac @ REP103_FROM_DOC,
                            rtol=1e-9, atol=1e-12)
                and np.allclose(model.linearize(point)[1], REP103_FROM_DOC @ Bc,
                                rtol=1e-9, atol=1e-12)),
        }
    J_eq = model.motor.J_eq
    J_eq_print = p['pendulum.J_W'] + p['gear.eta_g'] * p['gear.K_g'] ** 2 * PRINT_J_M
    doc['max_abs_difference'] = worst
    doc['reproduces_print'] = bool(reproduces)
    doc['reproduce_command'] = REPRODUCE_PRINT_COMMAND
    doc['J_P'] = p['pendulum.J_P']
    doc['J_m'] = p['motor.J_m']
    doc['J_eq'] = J_eq
    doc['print_J_P'] = PRINT_J_P
    doc['print_J_m'] = PRINT_J_M
    doc['print_J_eq'] = J_eq_print
    if reproduces:
        doc['statement'] = (
            f"These parameters (J_P = {p['pendulum.J_P']:g} kg m^2, J_m = "
            f"{p['motor.J_m']:.4g} kg m^2, J_eq = {J_eq:.4g} kg m^2) reproduce the printed "
            f'(4.46) and (4.52) to print precision: every entry rounds to the printed value '
            f'(largest difference {worst:.4f}). The printed matrices follow from J_P ~ 0.61 '
            f'kg m^2 and J_m ~ 7.2e-6 kg m^2, not from Tables 4.1-4.3 (J_P = 0.36, J_m = '
            f'6.35e-4).')
    else:
        doc['statement'] = (
            f"The printed (4.46) and (4.52) do not follow from these parameters (largest "
            f"difference {worst:.3g}, J_P = {p['pendulum.J_P']:g} kg m^2, J_m = "
            f"{p['motor.J_m']:.4g} kg m^2). They follow from the same general formulas "
            f'(4.45)/(4.51) with J_P ~ 0.61 kg m^2 (Table 4.1: 0.36) and J_m ~ 7.2e-6 kg m^2 '
            f'(Table 4.2: 6.35e-4, probably a unit slip: a Faulhaber rotor is 1e-6..1e-5), '
            f'i.e. J_eq = J_W + eta_g K_g^2 J_m = {J_eq_print:.4g} kg m^2 instead of '
            f'{J_eq:.4g}. Reproduce them with: {REPRODUCE_PRINT_COMMAND}')
    return doc


def _pitch_hold(A, B, limit) -> float:
    """Largest pitch (rad) at which full common-mode input still out-accelerates gravity.

    ``|B4| * 2 * limit / A43`` for the balance rows at rest (velocity terms ignored).
    """
    a43, b4 = abs(A[3, 2]), abs(B[3, 0])
    return 2 * limit * b4 / a43 if a43 > 0 else math.inf


def _mip_motor(model) -> dict:
    from mip_control.models.motor import IDENTIFIED_4_2, motor_state_space
    c = model.motor
    Am, Bm = motor_state_space(c)
    a, b = float(Am[1, 1]), float(Bm[1, 0])
    ia, ib, ts = IDENTIFIED_4_2['a'], IDENTIFIED_4_2['b'], IDENTIFIED_4_2['sample_time']
    return {
        'equation': '(4.14): omega_l\' = a omega_l + b V_a, a = -(B_eq + eta_g eta_m K_m '
                    'K_g^2 K_e / R_a) / J_eq, b = eta_g eta_m K_m K_g / (J_eq R_a)',
        'tables': {'A': _mat(Am), 'B': _mat(Bm), 'a': a, 'b': b, 'J_eq': c.J_eq,
                   'torque_per_volt': c.torque_per_volt, 'damping': c.damping,
                   'time_constant': -1.0 / a if a < 0 else math.inf,
                   'steady_state_gain': -b / a if a < 0 else math.inf},
        'identified_4_2': {'A': [[0.0, 1.0], [0.0, ia]], 'B': [[0.0], [ib]], 'a': ia, 'b': ib,
                           'sample_time': ts, 'time_constant': -1.0 / ia,
                           'steady_state_gain': -ib / ia},
        'note': (f'The identified time constant {-1e3 / ia:.2f} ms is far below the '
                 f'{ts:g} s sampling period of the identification (a pole at {ia:.1f} rad/s '
                 f'is beyond the Nyquist frequency pi/{ts:g} = {math.pi / ts:.1f} rad/s), so '
                 'section 4.2 pins down the steady-state gain better than the time constant.'),
    }


def _mip_findings(model) -> list[dict]:
    """The two documented-vs-physical findings of the mip_model docstring, quantified."""
    p = model.params
    M = model.mechanical_linearization(0.0)[0][:2, :2]
    Minv = np.linalg.inv(M)
    kt, r = model.motor.torque_per_volt, p['pendulum.r']
    B_doc = Minv @ np.array([kt / r, kt])            # per wheel, ours [x'', phi'']: +C (4.27)
    B_phys = Minv @ np.array([kt / r, -kt])          # the stator's reaction -C on the body
    b6 = float(model.linearize('upright')[1][5, 1])
    setting = p.get('reaction_torque', 'document')
    return [
        {'name': 'reaction torque sign',
         'where': '(4.27) -> (4.38)',
         'text': ('The document puts the motor reaction into the body equation (4.27) as '
                  '-(C_WL + C_WR) in its own angle, i.e. pushing the body the same way as '
                  'the wheels; physically the reaction is opposite (document 003, eq. 16). '
                  'Per wheel at upright (ours): as printed B2 = '
                  f'{B_doc[0]:.4g}, B4 = {B_doc[1]:.4g} (a forward voltage pitches the body '
                  f"{'forward' if B_doc[1] > 0 else 'backward'}); with the physical sign "
                  f'B2 = {B_phys[0]:.4g}, B4 = {B_phys[1]:.4g}. This model uses '
                  f"reaction_torque: {setting} ('physical' also takes the back-emf on the "
                  'wheel speed relative to the body' +
                  ('' if setting == 'physical' else '; --set reaction_torque=physical') +
                  ').'),
         'reaction_torque': setting,
         'printed_sign': {'B2': float(B_doc[0]), 'B4': float(B_doc[1])},
         'physical_sign': {'B2': float(B_phys[0]), 'B4': float(B_phys[1])}},
        {'name': 'r^2 in (4.40)',
         'where': '(4.31) -> (4.32)/(4.40)',
         'text': ('(4.31) with (4.12) gives delta\'\' = eta_g eta_m K_m K_g D / (2 J_Pdelta R_a '
                  'r) (V_aL - V_aR) (a force C/r times D/2 is a torque); (4.32)/(4.40) divide '
                  'by r^2. Implemented as printed (the printed B6 = 30.19 needs the r^2): '
                  f'B6 = {abs(b6):.4g} per volt here, {abs(b6) * r:.4g} with r.'),
         'printed_B6': abs(b6), 'physical_B6': abs(b6) * r},
    ]


# --------------------------------------------------------------------------- document 003

def _twsbt_document(model, balance, steering) -> dict:
    from mip_control.models.twsbt import PRINTED, document_decoupling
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
                      'A': _mat(A_N), 'B': _mat(B_N),
                      'eigenvalues': _eig_list(np.linalg.eigvals(A_N))}
    A_N, B_N = document_decoupling(p, 1.0)
    order = [0, 2, 1, 3]                    # [X, th, X', th'] -> [x, x', phi, phi']
    doc['balance_block_difference'] = float(max(
        np.abs(A_N[np.ix_(order, order)] - balance.A).max(),
        np.abs(B_N[order, 0] - balance.B[:, 0]).max()))
    doc['steering_block_difference'] = float(max(
        np.abs(A_N[4:, 4:] - steering.A).max(), np.abs(B_N[4:, 1] - steering.B[:, 0]).max()))
    doc['balance_poles_27'] = {'printed': list(PRINTED['balance_poles']),
                               'comparison': _compare_values(PRINTED['balance_poles'],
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


def _twsbt_fit(params) -> dict:
    from mip_control.models.twsbt_fit import fit_twsbt
    assumed = {k: params[k] for k in TWSBT_ASSUMED_KEYS}
    out = {'method': 'closed form, mip_control.twsbt_fit.fit_twsbt: the balance '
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


_TWSBT_NOTES = [
    'Printed (17) vs the Lagrangian (13)-(16): the yaw-pitch coupling terms of its first two '
    'rows lack a factor r^2 and the centrifugal term of its third row has the opposite sign '
    'to -dL/dtheta_P; the model follows the Lagrangian. Both terms vanish in the '
    'linearisation (18), so (19)-(28) are unaffected.',
    'With Segway-PT-sized wheels (r >= 0.15 m) (27) and (28) cannot hold together with a '
    'positive J_delta_P: config/twsbt.yaml assumes a hoverboard-sized wheel.',
]


# --------------------------------------------------------------------------- report

def model_report(params: Mapping[str, Any], source: str = 'parameters') -> dict:
    """Collect the model report for one parameter set.

    Parameters
    ----------
    params : mapping
        Flat parameters (``read_params_file`` plus any overrides): the physical
        parameters of the selected model, ``sensor_rate`` and optionally the LQR weights
        ``balance.Q``, ``balance.R``, ``steering.Q``, ``steering.R``.
    source : str
        Where the parameters came from, for error messages and the report header.

    Returns
    -------
    dict
        JSON-ready; the keys of SPEC.md (``model``, ``upright``, ``hanging``,
        ``balance``, ``steering``, ``controllable``, ``gains``, ``document``) and more.
        Matrices in our coordinates ``[x, x_dot, phi, phi_dot, delta, delta_dot]``,
        inputs ``[left, right]`` except under ``document`` (the document's own).

    Raises
    ------
    ParameterError
        A missing or bad parameter, naming it and ``source``.
    """
    model = make_model(params, source)
    rep: dict[str, Any] = {
        'model': model.name, 'source': source, 'states': list(STATE_NAMES),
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
    rep['gains'] = _gains(model, params, source)
    if model.name == 'mip':
        rep['reaction_torque'] = model.params.get('reaction_torque', 'document')
        rep['document'] = _mip_document(model)
        rep['motor'] = _mip_motor(model)
        rep['findings'] = _mip_findings(model)
        A_t, B_t = model.linearize('upright')
        rep['pitch_authority'] = {
            'text': 'linear bound: the largest pitch at which the full common-mode input still '
                    'out-accelerates gravity, 2 limit |B4| / A43, velocity terms ignored',
            'this_model_rad': _pitch_hold(A_t, B_t, model.input_limit),
            'printed_4_46_rad': _pitch_hold(
                np.array(rep['document']['upright']['A']),
                np.array(rep['document']['upright']['B']), model.input_limit),
        }
    else:
        rep['document'] = _twsbt_document(model, balance, steering)
        rep['fit'] = _twsbt_fit(model.params)
        rep['notes'] = list(_TWSBT_NOTES)
    return _jsonable(rep)


# --------------------------------------------------------------------------- text

def _fmt(v: float) -> str:
    return f'{v:.4g}'


def _fmt_c(pair, digits: int = 4) -> str:
    re_, im = pair
    if abs(im) < 1e-12:
        return f'{re_:.{digits}g}'
    return f'{re_:.{digits}g}{"+" if im >= 0 else "-"}{abs(im):.{digits}g}j'


def _matrix_lines(name: str, M, indent: str = '  ') -> list[str]:
    M = np.asarray(M, float)
    cells = [[_fmt(0.0 if abs(v) < 1e-13 else v) for v in row] for row in M]
    width = max(len(c) for row in cells for c in row)
    lines = []
    pad = len(name) + 3
    for i, row in enumerate(cells):
        label = f'{name} = ' if i == 0 else ''
        lines.append(f'{indent}{label:<{pad}}[ ' + '  '.join(c.rjust(width) for c in row) + ' ]')
    return lines


def _eig_line(values) -> str:
    return ', '.join(_fmt_c(v) for v in values)


def _ss_lines(title: str, ss: Mapping) -> list[str]:
    n = len(ss['A'])
    out = [title]
    out += _matrix_lines('A', ss['A'])
    out += _matrix_lines('B', ss['B'])
    out.append(f"  eigenvalues: {_eig_line(ss['eigenvalues'])}")
    out.append(f"  controllable: {'yes' if ss['controllable'] else 'NO'} "
               f"(rank of ctrb = {ss['controllability_rank']} of {n})")
    return out


def _gain_lines(g: Mapping) -> list[str]:
    w, src = g['weights'], g['weights_from']
    origin = 'params file' if all(v == 'params' for v in src.values()) else (
        'defaults' if all(v == 'default' for v in src.values()) else 'params file/defaults')
    out = [f"Designed gains (discrete LQR on the ZOH model, dt = {g['dt']:g} s = 1/"
           f"sensor_rate; weights from the {origin})"]
    if g['balance'] is not None:
        out.append(f"  balance  K = [{', '.join(_fmt(k) for k in g['balance'])}]  on [x, x_dot, "
                   f"phi, phi_dot], Q = {w['balance.Q']}, R = {w['balance.R']:g}; closed-loop "
                   f"spectral radius {g['balance_spectral_radius']:.5f}")
    if g['steering'] is not None:
        out.append(f"  steering K = [{', '.join(_fmt(k) for k in g['steering'])}]  on [yaw-rate "
                   f"error, its integral], Q = {w['steering.Q']}, R = {w['steering.R']:g}; "
                   f"spectral radius {g['steering_spectral_radius']:.5f}")
    for err in g['errors']:
        out.append(f'  DESIGN FAILED: {err}')
    return out


def _mip_doc_lines(doc: Mapping) -> list[str]:
    out = ['Document 000 side by side, in the document\'s coordinates ' +
           "[x, x', phi_P, phi_P', delta, delta'] (phi_P = -phi, delta_doc = -delta)",
           f"  sign mapping: {doc['sign_map']}"]
    entries = [('A', 1, 1), ('A', 1, 2), ('A', 3, 1), ('A', 3, 2),
               ('B', 1, 0), ('B', 3, 0), ('B', 5, 0)]
    for point in ('upright', 'hanging'):
        d = doc[point]
        out.append(f"  {d['equation']} {point}: entry   printed   computed   difference")
        for mat, i, j in entries:
            pv, cv = d[mat][i][j], d['computed'][mat][i][j]
            out.append(f'    {mat}{i + 1}{j + 1:<8} {pv:9.4g} {cv:10.4g} {cv - pv:12.4g}')
        out.append(f"    largest difference over all entries: {d['max_abs_difference']:.4g}")
        out.append('    eigenvalues (balance block): printed ' +
                   _eig_line(d['eigenvalues']) + ' | computed ' +
                   _eig_line([r['computed'] for r in d['eigenvalue_comparison']]))
        out.append('    (eigenvalues of the printed, rounded matrix: ' +
                   _eig_line(d['eigenvalues_of_printed_matrix']) + ')')
    out.append('  ' + doc['statement'])
    for point in ('upright', 'hanging'):
        if not doc[point]['ours_equals_T_doc_T']:
            out.append(f'  Note: at {point} our linearisation is NOT T A_doc T (the model '
                       "departs from the printed equations: see reaction_torque below).")
    return out


def format_report(report: Mapping) -> str:
    """Human-readable text of :func:`model_report`."""
    r = report
    doc_name = 'document 000' if r['model'] == 'mip' else 'document 003'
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
    if r['model'] == 'mip':
        out += _mip_doc_lines(r['document']) + ['']
        pa = r['pitch_authority']
        out.append(f"Pitch authority at {r['input_limit']:g} {r['input_unit']}: "
                   f"{pa['this_model_rad']:.3g} rad here, {pa['printed_4_46_rad']:.3g} rad "
                   f"with the printed (4.46) ({pa['text']})")
        out.append('')
        m = r['motor']
        t, i = m['tables'], m['identified_4_2']
        out.append('DC motor, ' + m['equation'])
        out.append(f"  from the parameters (J_eq = {t['J_eq']:.4g} kg m^2): a = {t['a']:.4g} 1/s, "
                   f"b = {t['b']:.4g} rad/s^2/V, time constant {t['time_constant'] * 1e3:.4g} ms, "
                   f"steady-state gain {t['steady_state_gain']:.4g} rad/s/V")
        out.append(f"  identified, section 4.2:           a = {i['a']:.5g} 1/s, b = {i['b']:.5g} "
                   f"rad/s^2/V, time constant {i['time_constant'] * 1e3:.4g} ms, steady-state "
                   f"gain {i['steady_state_gain']:.4g} rad/s/V")
        out.append('  ' + m['note'])
        out.append('')
        out.append('Documented vs physical (implemented as printed):')
        for f in r['findings']:
            out.append(f"  - {f['name']}, {f['where']}: {f['text']}")
    else:
        d = r['document']
        out.append('Document 003 side by side')
        out.append('  balance poles (27): printed | computed | relative error')
        for row in d['balance_poles_27']['comparison']:
            rel = row['relative_error']
            rel_s = f'{rel:.2e}' if rel is not None else f"(abs {row['abs_error']:.1e})"
            out.append(f"    {_fmt_c(row['printed'], 6):>10} | {_fmt_c(row['computed'], 6):>12} | "
                       f'{rel_s}')
        s = d['steering_tf_28']
        out.append(f"  steering (28) delta/tau_delta = gain / (s (s - pole)): printed gain "
                   f"{s['printed']['gain']:g}, pole {s['printed']['pole']:g} | computed gain "
                   f"{s['computed']['gain']:.5g}, pole {s['computed']['pole']:.5g} | relative "
                   f"errors {s['relative_error']['gain']:.2e}, {s['relative_error']['pole']:.2e}")
        out.append(f"  document decoupling (22)-(26) vs our subsystems: largest difference "
                   f"{d['balance_block_difference']:.3g} (balance), "
                   f"{d['steering_block_difference']:.3g} (steering)")
        out += _matrix_lines('A_N', d['upright']['A'], indent='    ')
        out += _matrix_lines('B_N', d['upright']['B'], indent='    ')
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
    return '\n'.join(out) + '\n'
