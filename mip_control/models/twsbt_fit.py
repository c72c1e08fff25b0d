"""Closed-form fit of the transporter's unknown parameters to eqs. (27) and (28) (no rclpy).

Document 003 gives only the rider (80 kg, 1.80 m, a cylinder of height ``2L``) and the
results (27), (28). With the balance subsystem ``M q'' + C q' + K q = G tau`` of (19) in
``q = [x, phi]`` (``M = [[a, b], [b, d]]``, ``C = c [[2/r^2, -2/r], [-2/r, 2]]``,
``K = diag(0, -k)``, ``k = m_P g L``) the characteristic polynomial is
``s (det(M) s^3 + 2 c E / r^2 s^2 - a k s - 2 c k / r^2)`` with
``E = a r^2 + 2 b r + d = m_P (r + L)^2 + 4 (m_w r^2 + J_w) + J_thetaP`` (the inertia about
the contact line, independent of the motor inertia). Matching its coefficients to the
three non-zero poles ``p_i`` of (27) gives, with ``S1 = -sum p``, ``S2 = sum p_i p_j``,
``S3 = prod p``:

    E = k S1 / S3                       -> J_thetaP
    det(M) = -a k / S2                  -> J_m / rho^2 (linear in it)
    c = -S3 r^2 a / (2 S2)              -> psi / rho^2

The steering subsystem is ``delta'' = -c D^2 / (2 r^2 J_yaw) delta' + D / (2 r rho J_yaw)
tau_delta`` with ``J_yaw = J_deltaP + J_m D^2 / (2 rho^2 r^2)``: its gain (28) fixes ``rho``,
and its pole fixes ``J_deltaP`` -- which comes out negative for every Segway-sized wheel
(the pole can be at most ``c rho^2 / J_m``). :func:`fit_twsbt` therefore takes
``J_delta_P`` either as an assumption (then the steering pole is a result) or fits it to
the pole and refuses a non-physical value.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

__all__ = ['fit_twsbt', 'TWSBT_POLES_27', 'STEERING_28']

TWSBT_POLES_27 = (2.3267, -2.3315, -0.0167)        # eq. (27), without the pole at 0
STEERING_28 = (7.2, 0.09861)                       # eq. (28): 7.2 / (s (s + 0.09861))


def fit_twsbt(assumed: Mapping[str, Any], J_delta_P: float | None = None,
              poles=TWSBT_POLES_27, steering=STEERING_28) -> dict[str, float]:
    """Fit ``J_thetaP, J_m, psi, rho`` (and optionally ``J_deltaP``) to (27) and (28).

    Parameters
    ----------
    assumed : mapping
        ``g, rider.m_P, rider.height, wheel.r, wheel.m_w, wheel.J_w, wheel.D``.
    J_delta_P : float, optional
        Rider yaw inertia (kg m^2). ``None`` fits it to the steering pole of (28).
    poles : three floats
        Non-zero balance poles, (27).
    steering : (gain, pole)
        Steering transfer function ``gain / (s (s + pole))``, (28).

    Returns
    -------
    dict
        ``rider.J_theta_P, rider.J_delta_P, drive.J_m, drive.psi, drive.rho``.

    Raises
    ------
    ValueError
        If the targets need a non-positive inertia for these assumed values.
    """
    g, m_P, L = assumed['g'], assumed['rider.m_P'], assumed['rider.height'] / 2
    r, m_w, J_w, D = (assumed['wheel.r'], assumed['wheel.m_w'], assumed['wheel.J_w'],
                      assumed['wheel.D'])
    p = np.asarray(poles, float)
    S1, S3 = -p.sum(), p.prod()
    S2 = p[0] * p[1] + p[0] * p[2] + p[1] * p[2]
    k = m_P * g * L
    W = m_w * r ** 2 + J_w
    E = k * S1 / S3
    J_th = E - m_P * (r + L) ** 2 - 4 * W
    A0 = m_P + 4 * W / r ** 2                 # a without the motor term
    d0 = m_P * L ** 2 + J_th                  # d without the motor term
    k_ = -k / S2
    # det M = A0 d0 - (m_P L)^2 + 2 J_r E / r^2 must equal (A0 + 2 J_r / r^2) k_
    J_r = r ** 2 * (A0 * (k_ - d0) + (m_P * L) ** 2) / (2 * (E - k_))
    a = A0 + 2 * J_r / r ** 2
    c = -S3 * r ** 2 * a / (2 * S2)
    gain, pole = steering
    if J_delta_P is None:
        J_yaw = c * D ** 2 / (2 * r ** 2 * pole)
        J_delta_P = J_yaw - J_r * D ** 2 / (2 * r ** 2)
    else:
        J_yaw = J_delta_P + J_r * D ** 2 / (2 * r ** 2)
    for name, value in (('rider.J_theta_P', J_th), ('J_m / rho^2', J_r),
                        ('rider.J_delta_P', J_delta_P)):
        if not value > 0:
            raise ValueError(f'fitting (27)/(28) needs {name} = {value:.4g} <= 0 for these '
                             f'assumed values')
    rho = D / (2 * r * gain * J_yaw)
    return {'rider.J_theta_P': float(J_th), 'rider.J_delta_P': float(J_delta_P),
            'drive.J_m': float(J_r * rho ** 2), 'drive.psi': float(c * rho ** 2),
            'drive.rho': float(rho)}
