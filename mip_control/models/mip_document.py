"""Document 000 beside the MIP model: the ``mip model`` report hook of :class:`MipModel`.

For one parameter set: the general formulas (4.45)/(4.51) computed as printed, beside the
printed matrices (4.46)/(4.52) entry by entry and their eigenvalues; the parameters that
reproduce the print (DESIGN.md: J_P ~ 0.61 kg m^2, J_m ~ 7.2e-6 kg m^2); the motor model
(4.14) beside the identified model of section 4.2; the two documented-vs-physical
findings (reaction-torque sign, r^2 in (4.40)) quantified; and the pitch authority. No
rclpy.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from mip_control.models.mip import PRINTED, REP103_FROM_DOC, document_linearization
from mip_control.models.motor import IDENTIFIED_4_2, motor_state_space
from mip_control.models.reporting import compare_values, eig_line, eig_list, mat

__all__ = ['PRINT_J_P', 'PRINT_J_M', 'REPRODUCE_PRINT_COMMAND', 'report', 'format_lines']

# The effective inertias that reproduce the printed (4.46)/(4.52) (DESIGN.md).
PRINT_J_P = 0.61                     # kg m^2 (Table 4.1: 0.36)
PRINT_J_M = 7.195e-6                 # kg m^2 (Table 4.2: 6.35e-4)
REPRODUCE_PRINT_COMMAND = 'mip model --set pendulum.J_P=0.61 --set motor.J_m=7.195e-6'
_PRINT_TOL = 0.005 + 1e-9            # half a unit of the printed second decimal


def _document(model) -> dict:
    p = model.params
    doc = {
        'coordinates': "document 000: [x, x', phi_P, phi_P', delta_doc, delta_doc'], inputs "
                       '[V_aL, V_aR]; phi_P = -phi (theta_P = pi + phi_P), delta_doc = '
                       '-delta',
        'sign_map': 'ours = T doc T for A, T doc for B, T = diag(1, 1, -1, -1, -1, -1)',
        'T': mat(REP103_FROM_DOC),
    }
    reproduces = True
    worst = 0.0
    for point, eq in (('upright', '(4.46)'), ('hanging', '(4.52)')):
        pr = PRINTED[point]
        Ap, Bp = np.array(pr['A'], float), np.array(pr['B'], float)
        Ac, Bc = document_linearization(p, point)
        dA, dB = Ac - Ap, Bc - Bp
        ev_c = np.linalg.eigvals(Ac[:4, :4])          # the document's "balancing model"
        rows = compare_values(pr['eigenvalues'], ev_c)
        worst_here = float(max(np.abs(dA).max(), np.abs(dB).max()))
        worst = max(worst, worst_here)
        reproduces &= worst_here <= _PRINT_TOL
        doc[point] = {
            'equation': eq,
            'A': mat(Ap), 'B': mat(Bp),
            'eigenvalues': [[complex(v).real, complex(v).imag] for v in pr['eigenvalues']],
            'eigenvalues_of_printed_matrix': eig_list(np.linalg.eigvals(Ap[:4, :4])),
            'computed': {'A': mat(Ac), 'B': mat(Bc), 'eigenvalues': eig_list(ev_c)},
            'difference': {'A': mat(dA), 'B': mat(dB),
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
    setting = p.get('reaction_torque', 'physical')
    same = all(doc[point]['ours_equals_T_doc_T'] for point in ('upright', 'hanging'))
    doc['equations'] = 'document'
    doc['variants'] = (
        "Variants: this side by side computes (4.45)/(4.51) on the document's own "
        'equations (motor reaction as printed in (4.27)), whatever the config; the '
        'linearisations, subsystems, gains and the simulated plant above use '
        f'reaction_torque: {setting} (' + ('= T A_doc T, the same equations' if same else
                                           'not T A_doc T: B2, B4 and the back-emf '
                                           'terms differ') + ').')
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


def _motor(model) -> dict:
    c = model.motor
    Am, Bm = motor_state_space(c)
    a, b = float(Am[1, 1]), float(Bm[1, 0])
    ia, ib, ts = IDENTIFIED_4_2['a'], IDENTIFIED_4_2['b'], IDENTIFIED_4_2['sample_time']
    return {
        'equation': '(4.14): omega_l\' = a omega_l + b V_a, a = -(B_eq + eta_g eta_m K_m '
                    'K_g^2 K_e / R_a) / J_eq, b = eta_g eta_m K_m K_g / (J_eq R_a)',
        'tables': {'A': mat(Am), 'B': mat(Bm), 'a': a, 'b': b, 'J_eq': c.J_eq,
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


def _findings(model) -> list[dict]:
    """The two documented-vs-physical findings of the mip_model docstring, quantified."""
    p = model.params
    M = model.mechanical_linearization(0.0)[0][:2, :2]
    Minv = np.linalg.inv(M)
    kt, r = model.motor.torque_per_volt, p['pendulum.r']
    B_doc = Minv @ np.array([kt / r, kt])            # per wheel, ours [x'', phi'']: +C (4.27)
    B_phys = Minv @ np.array([kt / r, -kt])          # the stator's reaction -C on the body
    b6 = float(document_linearization(p)[1][5, 0])           # (4.40) as printed
    setting = p.get('reaction_torque', 'physical')
    yaw = p.get('yaw_equation', 'document')
    A_t, B_t = model.linearize('upright')
    A_yaw, B_yaw = float(A_t[5, 5]), float(B_t[5, 1])
    return [
        {'name': 'reaction torque sign',
         'where': '(4.27) -> (4.38)',
         'text': ('The document puts the motor reaction into the body equation (4.27) as '
                  '-(C_WL + C_WR) in its own angle, i.e. pushing the body the same way as '
                  'the wheels; physically the reaction is opposite (document 003, Fig. 2 and '
                  'eq. 16). Per wheel at upright (ours): as printed B2 = '
                  f'{B_doc[0]:.4g}, B4 = {B_doc[1]:.4g} (a forward voltage pitches the body '
                  f"{'forward' if B_doc[1] > 0 else 'backward'}, so the robot leans back to "
                  f'accelerate); with the physical sign B2 = {B_phys[0]:.4g}, B4 = '
                  f'{B_phys[1]:.4g}. This model uses reaction_torque: {setting} '
                  "('physical' also takes the back-emf on the wheel speed relative to the "
                  'body' + ('; --set reaction_torque=document for the equations as printed'
                            if setting == 'physical' else '') + ').'),
         'reaction_torque': setting,
         'printed_sign': {'B2': float(B_doc[0]), 'B4': float(B_doc[1])},
         'physical_sign': {'B2': float(B_phys[0]), 'B4': float(B_phys[1])}},
        {'name': 'r^2 in (4.40)',
         'where': '(4.31) -> (4.32)/(4.40)',
         'text': ('(4.31) with (4.12) gives delta\'\' = eta_g eta_m K_m K_g D / (2 J_Pdelta R_a '
                  'r) (V_aL - V_aR) (a force C/r times D/2 is a torque); (4.32)/(4.40) divide '
                  'by r^2. yaw_equation: document implements it as printed (the printed B6 = 30.19 '
                  'needs the r^2): '
                  f'B6 = {abs(b6):.4g} per volt here, {abs(b6) * r:.4g} with r. '
                  + (f'This model uses yaw_equation: physical (with the wheels\' and rotors\' '
                     f'inertia and the back-emf): B6 = {abs(B_yaw):.4g}, A66 = {A_yaw:.4g}.'
                     if yaw == 'physical' else
                     '--set yaw_equation=physical adds the wheels\' and rotors\' inertia and '
                     'the back-emf.')),
         'printed_B6': abs(b6), 'physical_B6': abs(b6) * r, 'yaw_equation': yaw},
    ]


def _doc_lines(doc: Mapping) -> list[str]:
    out = ['Document 000 side by side, in the document\'s coordinates ' +
           "[x, x', phi_P, phi_P', delta, delta'] (phi_P = -phi, delta_doc = -delta)",
           f"  sign mapping: {doc['sign_map']}"]
    entries = [('A', 1, 1), ('A', 1, 2), ('A', 3, 1), ('A', 3, 2),
               ('B', 1, 0), ('B', 3, 0), ('B', 5, 0)]
    for point in ('upright', 'hanging'):
        d = doc[point]
        out.append(f"  {d['equation']} {point}: entry   printed   computed   difference")
        for name, i, j in entries:
            pv, cv = d[name][i][j], d['computed'][name][i][j]
            out.append(f'    {name}{i + 1}{j + 1:<8} {pv:9.4g} {cv:10.4g} {cv - pv:12.4g}')
        out.append(f"    largest difference over all entries: {d['max_abs_difference']:.4g}")
        out.append('    eigenvalues (balance block): printed ' +
                   eig_line(d['eigenvalues']) + ' | computed ' +
                   eig_line([r['computed'] for r in d['eigenvalue_comparison']]))
        out.append('    (eigenvalues of the printed, rounded matrix: ' +
                   eig_line(d['eigenvalues_of_printed_matrix']) + ')')
    out.append('  ' + doc['statement'])
    out.append('  ' + doc['variants'])
    return out


def report(model, balance=None, steering=None) -> dict:
    """The document-000 part of the ``mip model`` report (merged into its top level)."""
    doc = _document(model)
    A_t, B_t = model.linearize('upright')
    return {
        'reaction_torque': model.params.get('reaction_torque', 'physical'),
        'document': doc, 'motor': _motor(model), 'findings': _findings(model),
        'pitch_authority': {
            'text': 'linear bound: the largest pitch at which the full common-mode input still '
                    'out-accelerates gravity, 2 limit |B4| / A43, velocity terms ignored',
            'this_model_rad': _pitch_hold(A_t, B_t, model.input_limit),
            'printed_4_46_rad': _pitch_hold(np.array(doc['upright']['A']),
                                            np.array(doc['upright']['B']), model.input_limit),
        },
    }


def format_lines(r: Mapping[str, Any]) -> list[str]:
    """Text of :func:`report` (``r`` is the whole ``mip model`` report)."""
    out = _doc_lines(r['document']) + ['']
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
    out.append('Documented vs physical:')
    for f in r['findings']:
        out.append(f"  - {f['name']}, {f['where']}: {f['text']}")
    return out
