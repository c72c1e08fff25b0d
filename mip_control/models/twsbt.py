"""Document 003: the torque-driven two-wheel transporter, Lagrangian model (no rclpy).

The document writes the equations in the wheel angles ``alpha, beta`` (left, right,
ground-referenced) and the rider angle ``theta_P`` (0 upright, positive forward, the same
sense as REP-103 pitch). Here the same Lagrangian, eqs. (13)-(16) with the friction of
(6), is written in ``q = [x, phi, delta]`` with (eq. 2, yaw sign of REP-103)

    x = r (alpha + beta) / 2,   delta = r (beta - alpha) / D = -delta_doc,   phi = theta_P.

Kinetic energy (13), exactly as the document's Lagrangian (29) has it (its wheel term is
``(m_w r^2 + J_w)(alpha' + beta')^2 / 2``), with ``J_y = sin^2 J_thetaP + cos^2 J_deltaP``:

    T = m_P (x'^2 + L^2 phi'^2 + 2 L phi' x' cos phi) / 2 + J_thetaP phi'^2 / 2
        + J_y delta'^2 / 2 + 2 (m_w r^2 + J_w) x'^2 / r^2
        + J_m / rho^2 [(x'/r - phi')^2 + D^2 delta'^2 / (4 r^2)]
    U = m_P g L cos phi                                                   (14)

Generalised forces from (6) and (16): the motor torques ``tau/rho`` act between wheel and
body, the friction ``psi/rho^2`` on the wheel speed relative to the body.

Where the printed (17) differs from what (13)-(16) give, this module follows the
Lagrangian (the document says (17) was checked with Mathematica; the differences are
typesetting): the yaw-pitch coupling terms of the first two rows of (17) lack a factor
``r^2``, and the centrifugal term of the third row has the opposite sign to
``-dL/dtheta_P``. Both vanish in the linearisation (18), so (19)-(28) are unaffected.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from mip_control.models.base import PlantModel
from mip_control.parameters.spec import physical

__all__ = ['TwsbtModel', 'PARAMETERS', 'document_matrices_mck', 'document_linearization',
           'document_decoupling', 'PRINTED']


#: Physical parameters (config/twsbt.yaml: rider of document 003, the rest assumed or fitted).
PARAMETERS = (
    physical('actuator.limit', 'actuator saturation per wheel: motor torque', 'N m'),
    physical('g', 'g, gravity constant', 'm/s^2'),
    physical('rider.m_P', 'm_P, mass of the rider, document 003 section "stability"', 'kg'),
    physical('rider.height', 'rider height 2L: a cylinder of height 2L, eq. (9)', 'm'),
    physical('rider.J_theta_P', 'J_thetaP, rider inertia about the pitch axis, eq. (9)',
             'kg m^2'),
    physical('rider.J_delta_P', 'J_deltaP, rider inertia about the yaw axis, eq. (10)',
             'kg m^2'),
    physical('wheel.r', 'r, wheel radius', 'm'),
    physical('wheel.m_w', 'm_w, mass of one wheel', 'kg'),
    physical('wheel.J_w', 'J_w, wheel inertia about its axle', 'kg m^2'),
    physical('wheel.D', 'D, distance between the wheels', 'm'),
    physical('drive.rho', 'rho, reduction ratio wheel/motor rotation (rho < 1 for a '
             'reduction)', ''),
    physical('drive.J_m', 'J_m, motor rotor inertia, eq. (12)', 'kg m^2'),
    physical('drive.psi', 'psi, viscous friction coefficient at the motor, eq. (6)',
             'N m s/rad', low_open=False),
)

PRINTED = {
    'balance_poles': [0.0, 2.3267, -2.3315, -0.0167],        # eq. (27)
    'steering_tf': {'gain': 7.2, 'pole': -0.09861},         # eq. (28): 7.2 / (s (s + 0.09861))
}


def _geometry(p: Mapping[str, Any]):
    return dict(m_P=p['rider.m_P'], L=p['rider.height'] / 2, J_th=p['rider.J_theta_P'],
                J_de=p['rider.J_delta_P'], r=p['wheel.r'], m_w=p['wheel.m_w'],
                J_w=p['wheel.J_w'], D=p['wheel.D'], rho=p['drive.rho'],
                J_m=p['drive.J_m'], psi=p['drive.psi'], g=p['g'])


def document_matrices_mck(p: Mapping[str, Any], cos_theta: float = 1.0):
    """``M, C, K`` and the input map of eqs. (19)-(20), coordinates ``[alpha, beta, theta_P]``.

    ``cos_theta = 1`` is the document's upright linearisation (18); ``-1`` the same
    construction about the hanging position (``k_33 = +m_P g L``).
    """
    q = _geometry(p)
    r, D, rho, J_m = q['r'], q['D'], q['rho'], q['J_m']
    m11 = q['m_P'] * r ** 2 / 4 + r ** 2 * q['J_de'] / D ** 2 + q['m_w'] * r ** 2 \
        + q['J_w'] + J_m / rho ** 2
    m12 = q['m_P'] * r ** 2 / 4 - r ** 2 * q['J_de'] / D ** 2 + q['m_w'] * r ** 2 + q['J_w']
    m13 = q['m_P'] * q['L'] * r * cos_theta / 2 - J_m / rho ** 2
    m33 = q['m_P'] * q['L'] ** 2 + 2 * J_m / rho ** 2 + q['J_th']
    c11 = q['psi'] / rho ** 2
    k33 = -q['m_P'] * q['g'] * q['L'] * cos_theta
    M = np.array([[m11, m12, m13], [m12, m11, m13], [m13, m13, m33]])
    C = c11 * np.array([[1.0, 0, -1], [0, 1, -1], [-1, -1, 2]])
    K = np.zeros((3, 3))
    K[2, 2] = k33
    U = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, -1.0]]) / rho        # u in (20)
    return M, C, K, U


def document_linearization(p: Mapping[str, Any], cos_theta: float = 1.0):
    """``(A, B)`` of eq. (21): states ``[alpha, beta, theta, alpha', beta', theta']``."""
    M, C, K, U = document_matrices_mck(p, cos_theta)
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-Minv @ K, -Minv @ C]])
    B = np.vstack([np.zeros((3, 2)), Minv @ U])
    return A, B


def document_decoupling(p: Mapping[str, Any], cos_theta: float = 1.0):
    """Eqs. (22)-(26): change of coordinates, common/differential torques, split.

    Returns
    -------
    A_N, B_N : arrays
        Eq. (25), states ``[X_b, theta_P, X_b', theta_P', delta_doc, delta_doc']``,
        inputs ``[tau_theta, tau_delta] = [tau_L + tau_R, tau_L - tau_R]``.
    """
    q = _geometry(p)
    r, D = q['r'], q['D']
    A, B = document_linearization(p, cos_theta)
    S = np.array([[r / 2, r / 2, 0], [r / D, -r / D, 0], [0, 0, 1]])     # (22)
    T = np.kron(np.eye(2), S)            # [q; q'] -> [q_s; q_s']
    As = T @ A @ np.linalg.inv(T)
    Dm = np.array([[1.0, 1.0], [1.0, -1.0]])                              # (24)
    Bs = T @ B @ np.linalg.inv(Dm)
    order = [0, 2, 3, 5, 1, 4]           # (25): X_b, theta, X_b', theta', delta, delta'
    return As[np.ix_(order, order)], Bs[order, :]


class TwsbtModel(PlantModel):
    """Nonlinear transporter of document 003 in REP-103 coordinates; inputs motor torques.

    Parameters
    ----------
    params : mapping
        Validated parameters of config/twsbt.yaml.
    """

    name = 'twsbt'
    document = 'document 003'
    report_module = 'mip_control.models.twsbt_document'
    input_unit = 'N m'
    PARAMETERS = PARAMETERS

    def __init__(self, params: Mapping[str, Any]):
        self.params = dict(params)
        q = _geometry(self.params)
        self.q = q
        self.wheel_radius = q['r']
        self.track = q['D']
        self.gravity = q['g']
        self.input_limit = self.params['actuator.limit']
        self.center_of_mass_height = q['L']                         # eq. (9): half the height
        r, rho, J_m = q['r'], q['rho'], q['J_m']
        self._Jr = J_m / rho ** 2                                   # J_m / rho^2
        self._c = q['psi'] / rho ** 2                               # c_11 of (19)
        self._mL = q['m_P'] * q['L']
        self._Mxx = q['m_P'] + 4 * (q['m_w'] * r ** 2 + q['J_w']) / r ** 2 \
            + 2 * self._Jr / r ** 2
        self._Mpp = q['m_P'] * q['L'] ** 2 + q['J_th'] + 2 * self._Jr
        self._Jyaw_motor = self._Jr * q['D'] ** 2 / (2 * r ** 2)
        self._mgL = self._mL * q['g']
        self._r, self._D, self._rho = r, q['D'], rho
        self._J_th, self._J_de = q['J_th'], q['J_de']
        self._dJ = q['J_th'] - q['J_de']

    def accelerations(self, xp, x_dot, phi, phi_dot, delta_dot, u_l, u_r):
        """``(x'', phi'', delta'')`` of the Lagrangian (13)-(16) with the friction of (6).

        ``xp`` is ``math`` for Python floats (one robot, the plant's fast path) or
        ``numpy`` for arrays (a batch): the equations are written once for both.
        """
        r, D, rho = self._r, self._D, self._rho
        tau_sum = u_l + u_r
        tau_diff = u_r - u_l
        s, c = xp.sin(phi), xp.cos(phi)
        dJy = 2 * s * c * self._dJ                                  # d J_y / d phi
        slip = x_dot / r - phi_dot                                   # wheel speed vs body
        m12 = self._mL * c - 2 * self._Jr / r
        f1 = tau_sum / (rho * r) - 2 * self._c * slip / r + self._mL * s * (phi_dot * phi_dot)
        f2 = (-tau_sum / rho + 2 * self._c * slip + self._mgL * s
              + 0.5 * dJy * (delta_dot * delta_dot))
        det = self._Mxx * self._Mpp - m12 * m12
        x_dd = (self._Mpp * f1 - m12 * f2) / det
        phi_dd = (self._Mxx * f2 - m12 * f1) / det
        J_yaw = s * s * self._J_th + c * c * self._J_de + self._Jyaw_motor
        delta_dd = (D * tau_diff / (2 * r * rho)
                    - self._c * D * D / (2 * r * r) * delta_dot
                    - dJy * phi_dot * delta_dot) / J_yaw
        return x_dd, phi_dd, delta_dd

    def held_wheel_dynamics(self):
        """Lifted wheel: ``(J_w + J_m/rho^2) alpha'' = tau/rho - psi/rho^2 alpha'`` (eqs. 6, 12)."""
        J = self.q['J_w'] + self._Jr
        return -self._c / J, 1.0 / (self.q['rho'] * J)

    def mechanical_linearization(self, phi0: float):
        q = self.q
        r, D, rho = q['r'], q['D'], q['rho']
        c = math.cos(phi0)
        m12 = self._mL * c - 2 * self._Jr / r
        J_yaw = math.sin(phi0) ** 2 * q['J_th'] + c * c * q['J_de'] + self._Jyaw_motor
        M = np.array([[self._Mxx, m12, 0.0], [m12, self._Mpp, 0.0], [0.0, 0.0, J_yaw]])
        dfdq = np.zeros((3, 3))
        dfdq[1, 1] = self._mgL * c
        cc = self._c
        dfdv = np.array([[-2 * cc / r ** 2, 2 * cc / r, 0.0],
                         [2 * cc / r, -2 * cc, 0.0],
                         [0.0, 0.0, -cc * D ** 2 / (2 * r ** 2)]])
        G = np.array([[1 / (rho * r)] * 2, [-1 / rho] * 2,
                      [-D / (2 * r * rho), D / (2 * r * rho)]])
        return M, dfdq, dfdv, G

    def energy(self, state):
        state = np.asarray(state, float)
        x_dot, phi, phi_dot, delta_dot = (state[..., 1], state[..., 2], state[..., 3],
                                          state[..., 5])
        q = self.q
        s, c = np.sin(phi), np.cos(phi)
        J_yaw = s * s * q['J_th'] + c * c * q['J_de'] + self._Jyaw_motor
        m12 = self._mL * c - 2 * self._Jr / q['r']
        T = (0.5 * self._Mxx * x_dot ** 2 + m12 * x_dot * phi_dot
             + 0.5 * self._Mpp * phi_dot ** 2 + 0.5 * J_yaw * delta_dot ** 2)
        return T + self._mgL * c
