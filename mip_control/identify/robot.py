"""The identified robot: the experiments' estimates turned into model parameters, and the
params file of the identified robot (no rclpy).

Given (not identified): the masses from a scale (``pendulum.M_P``, ``pendulum.M_W``), the
geometry from a ruler (``pendulum.r``, ``pendulum.D``), gravity, and the motor's data
sheet -- its stall torque per volt ``kt = eta_g eta_m K_m K_g / R_a`` of (4.12) and the
wheel's ``J_W``. The experiments are homogeneous in torque (every torque and every
inertia scaled alike leaves each record unchanged), so one absolute torque scale must be
given: ``kt`` (or a current measurement times ``K_m``). From it, document 000:

=========  ============================================================================
motor      ``b = kt / J_eq``, ``a = -(kb + B_eq) / J_eq`` (4.14): ``J_eq`` hence
           ``J_m = (J_eq - J_W) / (eta_g K_g^2)`` (4.13), and ``K_e = (-a J_eq - B_eq) /
           (kt K_g)`` (4.12)
hold       ``|k| = kt / (M_P g L)``: ``L = kt / (g |k| M_P)``
swing      ``omega_n^2 = M_P g L / (J_P + M_P L^2)``: ``J_P = M_P g L / omega_n^2 - M_P L^2``;
           the swing's damping ``2 kb / (J_P + M_P L^2)`` checks the motor's ``kb``
spin       ``b = kt D / (2 J_Pdelta r^2)`` (4.40): ``J_Pdelta = kt D / (2 r^2 b)``; with
           ``yaw_equation: physical`` ``b = kt D / (2 r J_y)``: ``J_Pdelta = kt D / (2 r b)
           - M_W D^2 / 2 - J_eq D^2 / (2 r^2)`` (``J_eq = kt / b`` of the motor, or of the
           given ``J_m``)
friction   ``B_eq = c - kb`` (the ramp's whole viscous term less the back-emf's)
=========  ============================================================================
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import yaml

from mip_control.identify.estimate import Estimate, propagate

__all__ = ['GIVEN', 'GIVEN_TWSBT', 'torque_per_volt', 'identified_parameters', 'format_params_file',
           'write_params_file', 'format_robot']

#: Parameters a user measures or reads (scale, ruler, data sheet), never identified.
GIVEN = ('pendulum.g', 'pendulum.r', 'pendulum.M_W', 'pendulum.M_P', 'pendulum.J_W',
         'pendulum.D', 'motor.K_m', 'motor.R_a', 'motor.eta_m', 'gear.eta_g', 'gear.K_g',
         'motor.B_eq')


def torque_per_volt(p: Mapping[str, Any]) -> float:
    """``kt = eta_g eta_m K_m K_g / R_a`` (N m/V), (4.12)."""
    return p['gear.eta_g'] * p['motor.eta_m'] * p['motor.K_m'] * p['gear.K_g'] / p['motor.R_a']


def identified_parameters(results: Mapping[str, dict], given: Mapping[str, Any]) -> dict:
    """``{parameter: Estimate}`` of the model parameters the experiments determine.

    Parameters
    ----------
    results : mapping
        Experiment name -> its fit result (:func:`~mip_control.identify.experiments.fit_record`);
        any subset of motor, hold, swing, spin.
    given : mapping
        The :data:`GIVEN` values (a validated mip parameter set).

    Returns
    -------
    dict
        Parameter name -> Estimate, plus ``'check.swing_damping'``: the swing's damping over
        the one the motor's ``kb`` predicts (1 when the two agree; needs motor and swing).
    """
    if given.get('model') == 'twsbt':
        return _twsbt_parameters(results, given)
    g, r, D, M_P = (given[k] for k in ('pendulum.g', 'pendulum.r', 'pendulum.D',
                                       'pendulum.M_P'))
    kt = torque_per_volt(given)
    K_g, eta_g, J_W, B_eq = given['gear.K_g'], given['gear.eta_g'], given['pendulum.J_W'], \
        given['motor.B_eq']
    out: dict[str, Estimate] = {}
    if 'motor' in results:
        a, b = results['motor']['a'], results['motor']['b']
        out['motor.J_m'] = propagate(lambda b: (kt / b - J_W) / (eta_g * K_g ** 2), b,
                                     unit='kg m^2')
        out['motor.K_e'] = propagate(lambda a, b: (-a * kt / b - B_eq) / (kt * K_g), a, b,
                                     unit='V s/rad')
    if 'hold' in results:
        k = results['hold']['k']
        out['pendulum.L'] = propagate(lambda k: kt / (g * abs(k) * M_P), k, unit='m')
        if 'swing' in results:
            w2 = results['swing']['omega_n2']

            def J_P(k, w2):
                L = kt / (g * abs(k) * M_P)
                return M_P * g * L / w2 - M_P * L * L
            out['pendulum.J_P'] = propagate(J_P, k, w2, unit='kg m^2')
            if 'motor' in results:
                a, b = results['motor']['a'], results['motor']['b']

                def ratio(c, k, w2, a, b):
                    Jt = kt / (abs(k) * w2)
                    return c / (2 * (-a * kt / b) / Jt)       # 2 sigma = 2 kb / Jt
                out['check.swing_damping'] = propagate(
                    ratio, results['swing']['damping'], k, w2, a, b)
    if 'spin' in results and given.get('yaw_equation', 'document') == 'physical':
        M_W = given['pendulum.M_W']
        if 'motor' in results:
            def J_Pd(b, bm):
                return kt * D / (2 * r * abs(b)) - M_W * D * D / 2 - kt / bm * D * D / (2 * r * r)
            out['pendulum.J_P_delta'] = propagate(J_Pd, results['spin']['b'],
                                                  results['motor']['b'], unit='kg m^2')
        else:
            J_eq = J_W + eta_g * K_g ** 2 * given['motor.J_m']
            out['pendulum.J_P_delta'] = propagate(
                lambda b: kt * D / (2 * r * abs(b)) - M_W * D * D / 2 - J_eq * D * D / (2 * r * r),
                results['spin']['b'], unit='kg m^2')
    elif 'spin' in results:
        out['pendulum.J_P_delta'] = propagate(lambda b: kt * D / (2 * r * r * abs(b)),
                                              results['spin']['b'], unit='kg m^2')
    if 'friction' in results:
        fr = results['friction']
        out['drive.coulomb_torque'] = fr['coulomb']
        out['drive.breakaway_torque'] = fr['breakaway']
        if 'motor' in results:
            a, b = results['motor']['a'], results['motor']['b']
            out['motor.B_eq'] = propagate(lambda c, a, b: c - (-a * kt / b), fr['viscous'],
                                          a, b, unit='N m s/rad')
    return out


#: document 003's given values: the torque input needs no data-sheet scale; the rider's
#: height (a ruler) sets ``L = height / 2`` (eq. 9).
GIVEN_TWSBT = ('g', 'rider.m_P', 'rider.height', 'wheel.r', 'wheel.m_w', 'wheel.J_w',
               'wheel.D', 'drive.rho')


def _twsbt_parameters(results, given) -> dict:
    """Document 003 (torque input ``tau`` at the motor, ``tau / rho`` at the wheel):

    motor ``b = 1 / (rho J)``, ``a = -c / J`` with ``J = J_w + J_m / rho^2``, ``c = psi /
    rho^2`` (eqs. 6, 12): ``J_m = (1/(rho b) - J_w) rho^2``, ``psi = -a rho / b``; swing
    ``omega_n^2 = m_P g L / (m_P L^2 + J_thetaP + 2 J_m / rho^2)``; spin ``b = D / (2 r rho
    J_yaw)`` with ``J_yaw = J_deltaP + J_m D^2 / (2 r^2 rho^2)`` upright; hold ``|k| =
    1 / (rho m_P g L)`` checks the height.
    """
    g, m_P, r, D, rho, J_w = (given[k] for k in ('g', 'rider.m_P', 'wheel.r', 'wheel.D',
                                                 'drive.rho', 'wheel.J_w'))
    L = given['rider.height'] / 2
    out: dict[str, Estimate] = {}
    if 'motor' not in results:
        return out
    a, b = results['motor']['a'], results['motor']['b']

    def J_m(b):
        return (1.0 / (rho * b) - J_w) * rho ** 2
    out['drive.J_m'] = propagate(J_m, b, unit='kg m^2')
    out['drive.psi'] = propagate(lambda a, b: -a * rho / b, a, b, unit='N m s/rad')
    if 'swing' in results:
        out['rider.J_theta_P'] = propagate(
            lambda w2, b: m_P * g * L / w2 - m_P * L * L - 2 * J_m(b) / rho ** 2,
            results['swing']['omega_n2'], b, unit='kg m^2')
    if 'spin' in results:
        out['rider.J_delta_P'] = propagate(
            lambda by, b: D / (2 * r * rho * abs(by)) - J_m(b) * D * D / (2 * r * r * rho ** 2),
            results['spin']['b'], b, unit='kg m^2')
    if 'hold' in results:
        out['check.height'] = propagate(lambda k: 2.0 / (rho * g * abs(k) * m_P),
                                        results['hold']['k'], unit='m')
    return out


def _nest(flat: Mapping[str, Any]) -> dict:
    tree: dict = {}
    for key, value in flat.items():
        node = tree
        parts = key.split('.')
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return tree


def _emit(tree: dict, notes: Mapping[str, str], indent: int, prefix: str, lines: list):
    pad = ' ' * indent
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            lines.append(f'{pad}{key}:')
            _emit(value, notes, indent + 2, name + '.', lines)
            continue
        text = yaml.safe_dump(value, default_flow_style=True, width=1000).strip()
        text = text.removesuffix('...').strip()
        note = notes.get(name)
        lines.append(f'{pad}{key}: {text}' + (f'  # {note}' if note else ''))


def format_params_file(sections: Mapping[str, Mapping[str, Any]], physical: Mapping[str, Any],
                       estimates: Mapping[str, Estimate], source: str) -> str:
    """Params file text: ``sections`` (flat, :func:`params_file_sections` layout) with the
    robot's ``physical`` parameters under ``/**`` (and removed from node sections), each
    identified one set to its estimate with the interval in a comment; the drive's friction
    (plant_sim parameters) under ``plant_sim``. ``motor.B_eq`` only when its interval is
    above 0 (else the back-emf explains the ramp's whole viscous term)."""
    from mip_control.parameters.tables import PLANT_SIM
    plant_names = {spec.name for spec in PLANT_SIM}
    estimates = {k: e for k, e in estimates.items()
                 if not (k == 'motor.B_eq' and e.ci[0] <= 0.0)}
    notes = {k: e.comment() for k, e in estimates.items()
             if k in physical or k in plant_names}
    phys = {k: (float(estimates[k].value) if k in estimates else v)
            for k, v in physical.items()}
    plant = {k: max(float(e.value), 0.0) for k, e in estimates.items()
             if k in plant_names and k not in physical}
    if 'drive.breakaway_torque' in plant:
        plant['drive.breakaway_torque'] = max(plant['drive.breakaway_torque'],
                                              plant.get('drive.coulomb_torque', 0.0))
    sections = {k: dict(v) for k, v in sections.items()}
    if plant:
        sections.setdefault('plant_sim', {}).update(plant)
    lines = [f'# The robot identified by mip identify (base: {source}).',
             '# Identified values carry their 95 % interval; the others are the given ones',
             '# (scale, ruler, data sheet) of the base file.']
    for section, body in sections.items():
        flat = dict(body)
        if section == '/**':
            flat.update(phys)
        else:
            flat = {k: v for k, v in flat.items() if k not in physical}
        lines.append(f"{section if section == '/**' else '/**/' + section}:")
        lines.append('  ros__parameters:')
        _emit(_nest(flat), notes, 4, '', lines)
    return '\n'.join(lines) + '\n'


def write_params_file(path: str | Path, text: str) -> Path:
    """Write ``text``; the parent directory is created."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path



#: What each experiment's result prints (its estimates, by key).
_SHOWN = {'motor': ('a', 'b'), 'swing': ('omega_n2', 'damping'), 'hold': ('k',),
          'spin': ('b',), 'friction': ('viscous', 'coulomb', 'breakaway')}


def format_robot(results: Mapping[str, dict], estimates: Mapping[str, Estimate]) -> str:
    """Text of the experiments' estimates and the identified parameters, each with its
    95 % interval."""
    lines = ['mip identify: the whole robot (95 % intervals)']
    for name, res in results.items():
        for key in _SHOWN.get(name, ()):
            e = res[key]
            lines.append(f'  {name:<9}{key:<10}{e.value:>14.6g}  [{e.ci[0]:.6g}, '
                         f'{e.ci[1]:.6g}] {e.unit}')
    if estimates:
        lines.append('identified parameters:')
    for key, e in estimates.items():
        lines.append(f'  {key:<24}{e.value:>14.6g}  [{e.ci[0]:.6g}, {e.ci[1]:.6g}] {e.unit}')
    return '\n'.join(lines) + '\n'
