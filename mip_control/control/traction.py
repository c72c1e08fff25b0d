"""Traction control: the balance command kept within what the tyres carry (no rclpy).

On a low grip ``mu`` the tyres carry a tangential contact force of at most ``mu N``
(``N = m_t g`` on flat ground, ``m_t`` the mass the ground acts on: body and both wheels).
The design model's one-period prediction (the ZOH rows ``x_dot`` and ``phi_dot`` of ``Ad,
Bd`` that the trim and the slip detection use,
:class:`~mip_control.control.compensation_config.CompensationConfig` ``rows``) gives the
period's mean accelerations ``x''`` and ``phi''`` of a command ``u``, and with them the
contact force the command asks of the tyres: the translating mass' momentum balance
(document 003, eqs. (13)-(14), the constrained force of the no-slip model; document 000's
(4.38)-(4.39) alike) linearised at upright,

    F = m_t x'' + a phi'' = F0(v, phi, phi_dot) + F_u u,

``a = m L`` the coupling term of the mass matrix ``M_12 = a cos(phi) + b`` (the body's mass
times its centre of mass' height over the axle). ``compensation.traction_grip`` (``mu``)
keeps ``|F| <= mu m_t g``: the common-mode command is clamped to the interval that does,
so the tyres keep gripping and the encoders keep telling the body's motion (a slip throws
the estimate: its speed drifts off the body's, and the law balances on a wrong state).
The bound costs the law its authority (a force cap is an input limit that moves with the
state), so the shaped reference must ask for less: its acceleration at most
``compensation.traction_accel_share`` times ``mu g`` (the rest of the grip is the lean's
transients: to lean into an acceleration and out of it the wheels first run against it,
:mod:`mip_control.control.reference`). Off (``traction_grip`` 0) the command is untouched.

The turn needs a differential force per wheel, ``J_y delta'' / D`` with ``J_y`` the yaw
inertia; each tyre carries at most ``mu N / 2``, the common mode's share included. The
plant's traction limit is on the common mode only (:mod:`mip_sim.ground`: the yaw still
rolls), so the steering is not bounded here.
"""
from __future__ import annotations

import math

from mip_control.control.design import BalanceDesign, DesignError

__all__ = ['translating_mass', 'contact_force_map', 'traction_accel']


def translating_mass(model) -> tuple[float, float]:
    """``(m_t, a)`` of a model: the mass the ground acts on (kg; body and both wheels,
    the rotors' reflected inertia not: it turns, it does not translate) and the mass
    matrix' coupling coefficient ``a`` of ``M_12 = a cos(phi) + b`` (kg m).

    Raises
    ------
    DesignError
        A model with no known translating mass (only mip and twsbt have one).
    """
    p = model.params
    if model.name == 'mip':                       # document 000, Table 4.1
        m_t = 2 * p['pendulum.M_W'] + p['pendulum.M_P']
    elif model.name == 'twsbt':                   # document 003, eq. (9)
        m_t = p['rider.m_P'] + 2 * p['wheel.m_w']
    else:
        raise DesignError(f"compensation.traction_grip: model {model.name!r} has no known "
                          'translating mass (only mip and twsbt)')
    m0, mpi = model.generalized_mass(0.0), model.generalized_mass(math.pi)
    return float(m_t), float(0.5 * (m0[0, 1] - mpi[0, 1]))


def contact_force_map(design: BalanceDesign, m_t: float, a: float) -> tuple[float, ...]:
    """``(f_v, f_phi, f_phi_dot, f_u)``: the contact force (N) of one period's command on
    the ZOH design model, ``F = f_v v + f_phi phi + f_phi_dot phi_dot + f_u u`` (module
    docstring; ``u`` the common-mode command in the model's input unit)."""
    dt = design.dt
    rv = design.Ad[1, 1:] - [1.0, 0.0, 0.0]       # x_dot+ - x_dot over [x_dot, phi, phi_dot]
    rw = design.Ad[3, 1:] - [0.0, 0.0, 1.0]       # phi_dot+ - phi_dot
    f = (m_t * rv + a * rw) / dt
    f_u = (m_t * design.Bd[1, 0] + a * design.Bd[3, 0]) / dt
    return (*(float(x) for x in f), float(f_u))


def traction_accel(grip: float, share: float, g: float) -> float:
    """The shaped reference's acceleration bound (m/s^2) on a grip ``grip``:
    ``share mu g``; ``inf`` with traction control off (``grip`` 0)."""
    return share * grip * g if grip > 0.0 else math.inf
