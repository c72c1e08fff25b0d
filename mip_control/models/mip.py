"""Document 000: the voltage-driven MIP, Newtonian model (4.38)-(4.40) (no rclpy).

Sign mapping, done here and nowhere else. The document measures the body angle
``theta_P`` from the hanging position in the opposite rotational sense to the wheels
(its body centre of mass is at ``x + L sin(theta_P)``, upright is ``theta_P = pi``), and
counts yaw from ``v_L - v_R``. With REP-103 pitch ``phi`` (rotation about +y, 0 upright)
and yaw ``delta`` (counter-clockwise):

    theta_P = pi - phi,    delta_doc = -delta.

In state coordinates the document's linearisations map with
``T = diag(1, 1, -1, -1, -1, -1)``: ``A = T A_doc T``, ``B = T B_doc``.

The equations are implemented as printed, including two features a reader should know
(``mip model`` reports both):

* the motor reaction enters the body equation (4.27) as ``-(C_WL + C_WR)`` in the
  document's angle ``theta_P``, which turns the opposite way to the wheel angle
  (``x = r theta_W`` but the body's centre of mass is at ``x + L sin(theta_P)``); the
  stator's reaction on the body is ``-C`` in the wheels' sense, i.e. ``+C`` in
  ``theta_P``'s. As printed, a forward voltage therefore pitches the body forward
  (``B4 > 0`` in REP-103 pitch) and the robot leans back to accelerate. Parameter
  ``reaction_torque: physical`` flips that sign and, so that the motor can only
  dissipate energy, takes the back-emf on the wheel speed relative to the body,
  ``x'/r - phi'`` (document 003, eqs. 6 and 16, does both) and is the default;
  ``document`` keeps the equations as printed (back-emf on ``x'/r``, section 4.3);
* the yaw equation (4.40) divides by ``r^2`` where (4.31) implies ``r`` (a force times
  ``D/2`` is a torque). The printed ``B6 = 30.19`` needs the ``r^2``. It also has no
  wheel or rotor inertia and no back-emf in yaw. Parameter ``yaw_equation: physical``
  (default ``document``, as printed) derives the differential mode by the route of
  (4.29)-(4.33): each wheel ``J_eq theta_w'' = C_w - F_w r`` (``J_eq`` the wheel plus the
  reflected rotor, eq. 4.13, as in ``beta`` of 4.44), the body and the wheels' masses
  ``(J_Pdelta + 2 M_W (D/2)^2) delta'' = (D/2) (F_R - F_L)`` and rolling
  ``theta_R - theta_L = D delta / r`` (REP-103 yaw), ``C_w`` the motor torque of (4.12)
  with its back-emf. Eliminating ``F_R - F_L``::

      J_y delta'' = D / (2 r) (kt (V_R - V_L) - kb D delta' / r),
      J_y = J_Pdelta + M_W D^2 / 2 + J_eq D^2 / (2 r^2).

  The back-emf difference is the same on ``x'/r`` or on ``x'/r - phi'`` (the pitch rate
  cancels), so it holds for either ``reaction_torque``. Assumed, as in the document: the
  wheels' own inertia about a vertical axis, the rotors' gyroscopic torques and any
  yaw-pitch coupling (centripetal terms) are left out, and the wheels roll without slip.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from mip_control.models.base import PlantModel
from mip_control.models.motor import motor_constants, motor_state_space
from mip_control.parameters.spec import ParamSpec, physical

__all__ = ['MipModel', 'PARAMETERS', 'document_linearization', 'REP103_FROM_DOC', 'PRINTED']


def _pos(name, description, unit):
    return physical(name, description, unit)


def _frac(name, description):
    return physical(name, description + ' (fraction, 0 < eta <= 1)', '', high=1.0)


#: Physical parameters: Tables 4.1-4.3 (config/mip.yaml), the actuator and two choices.
PARAMETERS = (
    _pos('actuator.limit', 'actuator saturation per wheel: supply voltage', 'V'),
    _pos('pendulum.g', 'g, gravity constant, Table 4.1', 'm/s^2'),
    _pos('pendulum.r', 'r, wheel radius, Table 4.1', 'm'),
    _pos('pendulum.M_W', 'M_W, mass of one wheel, Table 4.1', 'kg'),
    _pos('pendulum.M_P', 'M_P, mass of the pendulum (body), Table 4.1', 'kg'),
    _pos('pendulum.J_W', 'J_W, wheel moment of inertia, Table 4.1', 'kg m^2'),
    _pos('pendulum.J_P', 'J_P, body moment of inertia about the pitch axis, Table 4.1',
         'kg m^2'),
    _pos('pendulum.J_P_delta', 'J_Pdelta, body moment of inertia about the yaw axis, '
         'Table 4.1', 'kg m^2'),
    _pos('pendulum.L', 'L, wheel axis to centre of gravity, Table 4.1', 'm'),
    _pos('pendulum.D', 'D, lateral distance between the wheel contact patches, Table 4.1',
         'm'),
    _pos('motor.K_m', 'K_m, motor torque constant, Table 4.2', 'N m/A'),
    _pos('motor.K_e', 'K_e, back-emf constant, Table 4.2', 'V s/rad'),
    _pos('motor.R_a', 'R_a, armature resistance, Table 4.2', 'ohm'),
    _frac('motor.eta_m', 'eta_m, motor efficiency, Table 4.2'),
    _pos('motor.J_m', 'J_m, motor rotor moment of inertia, Table 4.2', 'kg m^2'),
    ParamSpec('motor.B_eq', 0.0, 'B_eq, viscous damping at the output, eq. (4.13); not in '
              'the tables (assumption)', 'N m s/rad', 0.0, None, read_only=True),
    _frac('gear.eta_g', 'eta_g, gearbox efficiency, Table 4.3'),
    _pos('gear.K_g', 'K_g, gear ratio n2/n1, Table 4.3', ''),
    ParamSpec('reaction_torque', 'physical', "sign of the motor reaction on the body: "
              "'physical' opposite to the torque on the wheels, as a stator fixed to the body "
              "requires (document 003, Fig. 2 and eq. 16); 'document' -(C_WL + C_WR) in the "
              "document's angle as printed in (4.27)", choices=('document', 'physical'),
              read_only=True),
    ParamSpec('yaw_equation', 'document', "the yaw equation: 'document' (4.40) as printed "
              "(the body's J_Pdelta alone, no back-emf, the r^2); 'physical' with the wheels' "
              "masses, the wheels' and rotors' inertia J_eq and the back-emf: J_y delta'' = "
              "D/(2 r) (kt (V_R - V_L) - kb D delta'/r), J_y = J_Pdelta + M_W D^2/2 + J_eq "
              "D^2/(2 r^2) (the Newtonian route of 4.29-4.33)", choices=('document', 'physical'),
              read_only=True),
)

REP103_FROM_DOC = np.diag([1.0, 1.0, -1.0, -1.0, -1.0, -1.0])

# Printed results, document 000, in the document's own coordinates.
PRINTED = {
    'upright': {  # eq. (4.46)
        'A': [[0, 1, 0, 0, 0, 0], [0, -9.67, 1.95, 0, 0, 0], [0, 0, 0, 1, 0, 0],
              [0, -0.33, 20.63, 0, 0, 0], [0, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, 0]],
        'B': [[0, 0], [0.59, 0.59], [0, 0], [0.02, 0.02], [0, 0], [30.19, -30.19]],
        'eigenvalues': [0.0, -9.6769, 4.5371, -4.5284],
    },
    'hanging': {  # eq. (4.52)
        'A': [[0, 1, 0, 0, 0, 0], [0, -13.44, 1.95, 0, 0, 0], [0, 0, 0, 1, 0, 0],
              [0, 40.21, -20.63, 0, 0, 0], [0, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, 0]],
        'B': [[0, 0], [0.82, 0.82], [0, 0], [-2.44, -2.44], [0, 0], [30.19, -30.19]],
        'eigenvalues': [0.0, -13.0259, complex(-0.2060, 3.9014), complex(-0.2060, -3.9014)],
    },
}


def _constants(p: Mapping[str, Any]):
    m = motor_constants(p)
    r, M_W, M_P, L = p['pendulum.r'], p['pendulum.M_W'], p['pendulum.M_P'], p['pendulum.L']
    beta = 2 * M_W + 2 * m.J_eq / r ** 2 + M_P                    # below (4.44)
    alpha = p['pendulum.J_P'] * beta + 2 * M_P * L ** 2 * (M_W + m.J_eq / r ** 2)
    return m, beta, alpha


def document_linearization(p: Mapping[str, Any], point: str = 'upright'):
    """The general formulas (4.45) (upright) or (4.51) (hanging), as printed.

    Returns ``(A, B)`` in the document's coordinates ``[x, x', phi_P, phi_P', delta,
    delta']`` and inputs ``[V_aL, V_aR]``; :data:`REP103_FROM_DOC` maps them to ours.
    """
    m, beta, alpha = _constants(p)
    r, M_P, L, g = p['pendulum.r'], p['pendulum.M_P'], p['pendulum.L'], p['pendulum.g']
    J_P, D, J_Pd = p['pendulum.J_P'], p['pendulum.D'], p['pendulum.J_P_delta']
    kt, kb = m.torque_per_volt, m.damping   # eta_g eta_m K_m K_g / R_a, ... K_g^2 K_e / R_a
    ML = M_P * L
    A = np.zeros((6, 6))
    B = np.zeros((6, 2))
    A[0, 1] = A[2, 3] = A[4, 5] = 1.0
    A[1, 2] = ML ** 2 * g / alpha
    if point == 'upright':                       # (4.45)
        A[1, 1] = 2 * kb * (ML * r - J_P - M_P * L ** 2) / (r ** 2 * alpha)
        A[3, 1] = 2 * kb * (r * beta - ML) / (r ** 2 * alpha)
        A[3, 2] = M_P * g * L * beta / alpha
        B[1, :] = kt * (-ML * r + J_P + M_P * L ** 2) / (r * alpha)
        B[3, :] = kt * (ML - r * beta) / (r * alpha)
    elif point == 'hanging':                     # (4.51)
        A[1, 1] = -2 * kb * (ML * r + J_P + M_P * L ** 2) / (r ** 2 * alpha)
        A[3, 1] = 2 * kb * (r * beta + ML) / (r ** 2 * alpha)
        A[3, 2] = -M_P * g * L * beta / alpha
        B[1, :] = kt * (ML * r + J_P + M_P * L ** 2) / (r * alpha)
        B[3, :] = -kt * (ML + r * beta) / (r * alpha)
    else:
        raise ValueError(f"point must be 'upright' or 'hanging', got {point!r}")
    B[5, :] = np.array([1.0, -1.0]) * kt * D / (2 * J_Pd * r ** 2)
    return A, B


class MipModel(PlantModel):
    """Nonlinear MIP of document 000, eqs. (4.38)-(4.40), in REP-103 coordinates.

    Parameters
    ----------
    params : mapping
        Validated parameters (:func:`mip_control.models.registry.validate`), Tables 4.1-4.3.
    back_emf : bool
        ``False`` drops the back-emf braking and ``B_eq`` (for energy-conservation checks).
    """

    name = 'mip'
    document = 'document 000'
    report_module = 'mip_control.models.mip_document'
    input_unit = 'V'
    PARAMETERS = PARAMETERS

    def __init__(self, params: Mapping[str, Any], *, back_emf: bool = True):
        self.params = dict(params)
        p = self.params
        self.motor, self.beta, self.alpha = _constants(p)
        self.wheel_radius = p['pendulum.r']
        self.track = p['pendulum.D']
        self.gravity = p['pendulum.g']
        self.input_limit = p['actuator.limit']
        self.center_of_mass_height = p['pendulum.L']
        r, M_P, L = p['pendulum.r'], p['pendulum.M_P'], p['pendulum.L']
        self._r = r
        self._ML = M_P * L                                   # M_P L
        self._MgL = M_P * p['pendulum.g'] * L                # M_P g L
        self._Mx = self.beta                                 # 2 M_W + 2 J_eq / r^2 + M_P
        self._Jp = p['pendulum.J_P'] + M_P * L ** 2          # J_P + M_P L^2
        self._kt = self.motor.torque_per_volt
        # back-emf braking plus the output's viscous damping B_eq of (4.13) (0 in the tables)
        self._kb = self.motor.damping + self.motor.B_eq if back_emf else 0.0
        # +1: -(C_WL + C_WR) in theta_P as printed (4.27); -1: the physical reaction
        physical = p.get('reaction_torque', 'physical') == 'physical'
        self._reaction = -1.0 if physical else 1.0
        self._emf_pitch = 1.0 if physical else 0.0    # back-emf on x'/r - phi' if physical
        D, J_Pd = p['pendulum.D'], p['pendulum.J_P_delta']
        self.yaw_equation = p.get('yaw_equation', 'document')
        if self.yaw_equation == 'physical':
            # J_y delta'' = D / (2 r) (kt (V_R - V_L) - kb D delta' / r)  (module docstring)
            self.yaw_inertia = (J_Pd + p['pendulum.M_W'] * D ** 2 / 2
                                + self.motor.J_eq * D ** 2 / (2 * r ** 2))
            self._kyaw = self._kt * D / (2 * r * self.yaw_inertia)
            self._dyaw = self._kb * D ** 2 / (2 * r ** 2 * self.yaw_inertia)
        else:
            # (4.40): delta_doc'' = kt D / (2 J_Pdelta r^2) (V_L - V_R)
            self.yaw_inertia = J_Pd
            self._kyaw = self._kt * D / (2 * J_Pd * r ** 2)
            self._dyaw = None

    def wheel_torque_sum(self, x_dot, phi_dot, u_sum):
        """``C_WL + C_WR`` of eq. (4.33): ``kt (V_L + V_R) - 2 kb x' / r`` (N m).

        With ``reaction_torque: physical`` the back-emf acts on ``x'/r - phi'``.
        """
        return self._kt * u_sum - 2 * self._kb * (x_dot / self._r - self._emf_pitch * phi_dot)

    def accelerations(self, xp, x_dot, phi, phi_dot, delta_dot, u_l, u_r):
        """``(x'', phi'', delta'')`` of (4.38)-(4.40), the coupled pair solved as a 2x2 system.

        ``xp`` is ``math`` for Python floats (one robot, the plant's fast path) or
        ``numpy`` for arrays (a batch): the equations are written once for both.
        """
        s, c = xp.sin(phi), xp.cos(phi)
        C = self.wheel_torque_sum(x_dot, phi_dot, u_l + u_r)
        # (4.39): Mx x'' + M_P L cos(theta) theta'' = C/r + M_P L theta'^2 sin(theta)
        # (4.38): (J_P + M_P L^2) theta'' + M_P L cos(theta) x'' = -M_P g L sin(theta) - C
        # with theta = pi - phi: cos(theta) = -cos(phi), sin(theta) = sin(phi), theta'' = -phi''
        m12 = self._ML * c
        f1 = C / self._r + self._ML * (phi_dot * phi_dot) * s
        f2 = self._MgL * s + self._reaction * C
        det = self._Mx * self._Jp - m12 * m12
        x_dd = (self._Jp * f1 - m12 * f2) / det
        phi_dd = (self._Mx * f2 - m12 * f1) / det
        delta_dd = self._kyaw * (u_r - u_l)           # (4.40) with delta = -delta_doc
        if self._dyaw is not None:                    # yaw_equation: physical
            delta_dd = delta_dd - self._dyaw * delta_dot
        return x_dd, phi_dd, delta_dd

    def mechanical_linearization(self, phi0: float):
        c = math.cos(phi0)
        m12 = self._ML * c
        M = np.array([[self._Mx, m12, 0.0], [m12, self._Jp, 0.0], [0.0, 0.0, 1.0]])
        dfdq = np.zeros((3, 3))
        dfdq[1, 1] = self._MgL * c
        dfdv = np.zeros((3, 3))
        dC = np.array([-2 * self._kb / self._r, 2 * self._kb * self._emf_pitch])  # dC/d[x', phi']
        dfdv[0, :2] = dC / self._r
        dfdv[1, :2] = self._reaction * dC
        if self._dyaw is not None:
            dfdv[2, 2] = -self._dyaw
        G = np.array([[self._kt / self._r] * 2, [self._reaction * self._kt] * 2,
                      [-self._kyaw, self._kyaw]])
        return M, dfdq, dfdv, G

    def generalized_mass(self, phi0: float) -> np.ndarray:
        """``M(phi)`` in physical units: the yaw equation is written divided by its inertia
        (``J_Pdelta`` of (4.40), or ``J_y`` with ``yaw_equation: physical``)."""
        M = self.mechanical_linearization(phi0)[0].copy()
        M[2, 2] = self.yaw_inertia
        return M

    def energy(self, state):
        state = np.asarray(state, float)
        x_dot, phi, phi_dot, delta_dot = (state[..., 1], state[..., 2], state[..., 3],
                                          state[..., 5])
        T = (0.5 * self._Mx * x_dot ** 2 + self._ML * np.cos(phi) * x_dot * phi_dot
             + 0.5 * self._Jp * phi_dot ** 2
             + 0.5 * self.yaw_inertia * delta_dot ** 2)
        return T + self._MgL * np.cos(phi)

    def held_wheel_dynamics(self):
        """Motor model (4.14) with the wheel as load: ``(a, b)`` of ``theta'' = a theta' + b V``."""
        A, B = motor_state_space(self.motor)
        return float(A[1, 1]), float(B[1, 0])

    def document_matrices(self, point: str = 'upright'):
        """Document-coordinate ``(A, B)`` of (4.45)/(4.51) for these parameters."""
        return document_linearization(self.params, point)
