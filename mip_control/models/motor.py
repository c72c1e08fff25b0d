"""DC motor with gearbox, document 000 section 4.1, eqs. (4.1)-(4.14) (no rclpy)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

__all__ = ['MotorConstants', 'motor_constants', 'motor_state_space', 'IDENTIFIED_4_2']

# Section 4.2: identified with RPEM from a PRBS experiment sampled at 0.04 s:
# theta'' = a theta' + b V_a.
IDENTIFIED_4_2 = {'a': -368.9291, 'b': 180.4475, 'sample_time': 0.04}


@dataclass(frozen=True)
class MotorConstants:
    """Lumped constants of one motor + gearbox as seen at the wheel.

    Attributes
    ----------
    torque_per_volt : float
        ``eta_g eta_m K_m K_g / R_a`` (N m/V): stall torque per volt at the output,
        eq. (4.12).
    damping : float
        ``eta_g eta_m K_m K_g^2 K_e / R_a`` (N m s/rad): back-emf braking at the output,
        eq. (4.12).
    J_eq : float
        ``J_l + eta_g K_g^2 J_m`` (kg m^2): equivalent inertia at the output, eq. (4.13),
        with the wheel as load (``J_l = J_W``).
    B_eq : float
        Viscous damping at the output (N m s/rad), eq. (4.13).
    """

    torque_per_volt: float
    damping: float
    J_eq: float
    B_eq: float

    def torque(self, volts, wheel_speed):
        """Output torque (N m) of eq. (4.12) for a terminal voltage and output speed."""
        return self.torque_per_volt * np.asarray(volts) - self.damping * np.asarray(
            wheel_speed)


def motor_constants(p: Mapping[str, Any], J_load: float | None = None) -> MotorConstants:
    """Motor constants from validated document-000 parameters.

    Parameters
    ----------
    p : mapping
        Validated parameters (``motor.*``, ``gear.*``, ``pendulum.J_W``).
    J_load : float, optional
        Load inertia ``J_l`` at the output; default the wheel, ``pendulum.J_W``.
    """
    eta = p['gear.eta_g'] * p['motor.eta_m']
    kg = p['gear.K_g']
    kt = eta * p['motor.K_m'] * kg / p['motor.R_a']
    kb = kt * kg * p['motor.K_e']
    J_l = p['pendulum.J_W'] if J_load is None else J_load
    J_eq = J_l + p['gear.eta_g'] * kg ** 2 * p['motor.J_m']
    return MotorConstants(kt, kb, J_eq, p['motor.B_eq'])


def motor_state_space(c: MotorConstants) -> tuple[np.ndarray, np.ndarray]:
    """The motor's ``(A, B)`` of eq. (4.14), states ``[theta_l, omega_l]``, input volts."""
    a = -(c.B_eq / c.J_eq + c.damping / c.J_eq)
    b = c.torque_per_volt / c.J_eq
    return np.array([[0.0, 1.0], [0.0, a]]), np.array([[0.0], [b]])
