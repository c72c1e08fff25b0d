"""The model interface shared by both documents, and the model factory (no rclpy).

State (``docs/interface.md``, REP-103): ``[x, x_dot, phi, phi_dot, delta, delta_dot]``
with ``x`` the distance rolled forward (m), ``phi`` the pitch (rad, 0 upright, positive
leaning forward, a rotation about +y) and ``delta`` the yaw (rad, counter-clockwise
positive seen from above). Inputs: ``[left, right]`` per-wheel actuator command, volts
for the voltage-driven model of document 000 and motor torque (N m) for document 003.

Every array argument may carry leading batch dimensions: ``x`` of shape ``(..., 6)`` and
``u`` of shape ``(..., 2)`` give a derivative of shape ``(..., 6)``, so one robot is the
``N = 1`` case of a batch of ``N``.
"""
from __future__ import annotations

import abc
import importlib
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

__all__ = [
    'STATE_NAMES', 'BALANCE_IDX', 'STEERING_IDX', 'COMMON_DIFF', 'PlantModel',
    'Subsystem', 'numerical_jacobian', 'world_rates',
    'mechanical_to_state', 'decouple',
]

STATE_NAMES = ('x', 'x_dot', 'phi', 'phi_dot', 'delta', 'delta_dot')
BALANCE_IDX = [0, 1, 2, 3]
STEERING_IDX = [4, 5]
# Per-wheel [left, right] = COMMON_DIFF @ [u_theta, u_delta]: the common-mode input
# u_theta = u_L + u_R drives balance, the differential u_delta = u_R - u_L drives yaw
# (document 003, eq. 24, with the yaw sign of REP-103).
COMMON_DIFF = np.array([[0.5, -0.5], [0.5, 0.5]])


@dataclass(frozen=True)
class Subsystem:
    """A decoupled linear subsystem ``x' = A x + B u`` (document 003, eq. 26)."""

    A: np.ndarray
    B: np.ndarray
    states: tuple[str, ...]
    input_name: str

    @property
    def eigenvalues(self) -> np.ndarray:
        """Open-loop poles, sorted by real part (descending)."""
        ev = np.linalg.eigvals(self.A)
        return ev[np.argsort(-ev.real, kind='stable')]


def mechanical_to_state(M: np.ndarray, dfdq: np.ndarray, dfdv: np.ndarray,
                        G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Turn a linearised ``M q'' = f(q, q', u)`` into the 6-state ``(A, B)``.

    Parameters
    ----------
    M : (3, 3) array
        Mass matrix at the operating point, coordinates ``q = [x, phi, delta]``.
    dfdq, dfdv : (3, 3) arrays
        Partial derivatives of the generalised forces with respect to ``q`` and ``q'``.
    G : (3, 2) array
        Partial derivative of the generalised forces with respect to ``[u_L, u_R]``.

    Returns
    -------
    A : (6, 6) array
    B : (6, 2) array
        In the state order of :data:`STATE_NAMES`.
    """
    Minv = np.linalg.inv(M)
    pos, vel = [0, 2, 4], [1, 3, 5]
    A = np.zeros((6, 6))
    B = np.zeros((6, 2))
    A[pos, vel] = 1.0
    A[np.ix_(vel, pos)] = Minv @ dfdq
    A[np.ix_(vel, vel)] = Minv @ dfdv
    B[vel, :] = Minv @ G
    return A, B


def decouple(A: np.ndarray, B: np.ndarray) -> tuple[Subsystem, Subsystem, float]:
    """Split the 6-state model into the balance and steering subsystems.

    The common/differential inputs of document 003 eq. (24) and the reordering of
    eq. (25) give the balance subsystem ``[x, x_dot, phi, phi_dot]`` driven by
    ``u_theta = u_L + u_R`` and the steering subsystem ``[delta, delta_dot]`` driven by
    ``u_delta = u_R - u_L``.

    Returns
    -------
    balance, steering : Subsystem
    coupling : float
        Largest absolute cross term that the split neglects (0 for a symmetric robot
        linearised at rest).
    """
    Bn = B @ COMMON_DIFF
    b, s = BALANCE_IDX, STEERING_IDX
    coupling = max(np.abs(A[np.ix_(b, s)]).max(), np.abs(A[np.ix_(s, b)]).max(),
                   np.abs(Bn[b, 1]).max(), np.abs(Bn[s, 0]).max())
    balance = Subsystem(A[np.ix_(b, b)], Bn[b, :1], tuple(STATE_NAMES[i] for i in b),
                        'u_theta = u_L + u_R')
    steering = Subsystem(A[np.ix_(s, s)], Bn[s, 1:], tuple(STATE_NAMES[i] for i in s),
                         'u_delta = u_R - u_L')
    return balance, steering, float(coupling)


def numerical_jacobian(f, x0: np.ndarray, u0: np.ndarray, rel_step: float = 1e-6
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference Jacobians ``(df/dx, df/du)`` of ``f(x, u)`` at ``(x0, u0)``."""
    x0 = np.asarray(x0, float)
    u0 = np.asarray(u0, float)

    def jac(g, z0):
        cols = []
        for i in range(z0.size):
            h = rel_step * max(1.0, abs(z0[i]))
            zp, zm = z0.copy(), z0.copy()
            zp[i] += h
            zm[i] -= h
            cols.append((g(zp) - g(zm)) / (2 * h))
        return np.stack(cols, axis=-1)

    return jac(lambda z: f(z, u0), x0), jac(lambda z: f(x0, z), u0)


def world_rates(state: np.ndarray) -> np.ndarray:
    """Velocity of the base in the world frame (document 003, eq. 4).

    ``X' = x_dot cos(delta)``, ``Y' = x_dot sin(delta)``; returns shape ``(..., 2)``.
    """
    state = np.asarray(state, float)
    v, delta = state[..., 1], state[..., 4]
    return np.stack([v * np.cos(delta), v * np.sin(delta)], axis=-1)


class PlantModel(abc.ABC):
    """Common interface of the robots' nonlinear models.

    A model is one module in :mod:`mip_control.models` with a subclass of this class;
    :mod:`mip_control.models.registry` finds it by its :attr:`name` (the ``model``
    parameter). Subclasses set the class attributes :attr:`name`, :attr:`document`,
    :attr:`input_unit` and :attr:`PARAMETERS` (the physical parameters, validated before
    the constructor sees them), set :attr:`input_limit`, :attr:`wheel_radius`,
    :attr:`track`, :attr:`gravity` and :attr:`center_of_mass_height` in ``__init__``,
    and implement :meth:`accelerations` (the equations of motion, for floats and arrays),
    :meth:`mechanical_linearization` and :meth:`energy`. :attr:`report_module` names the
    module that compares the model with its source document for ``mip model``
    (:meth:`document_report`).
    """

    name: str
    document: str = ''
    report_module: str = ''
    input_unit: str
    PARAMETERS: tuple = ()
    input_limit: float
    wheel_radius: float
    track: float
    gravity: float
    center_of_mass_height: float
    params: dict[str, Any]

    @abc.abstractmethod
    def accelerations(self, xp, x_dot, phi, phi_dot, delta_dot, u_l, u_r):
        """``(x'', phi'', delta'')`` of the nonlinear model (the equations, written once).

        ``xp`` provides ``sin`` and ``cos``: ``math`` when the arguments are Python floats
        (one robot), ``numpy`` when they are arrays (a batch); only arithmetic otherwise,
        so the same lines serve both.
        """

    def derivative(self, state: np.ndarray, u: np.ndarray) -> np.ndarray:
        """State derivative of the nonlinear model, shape ``(..., 6)``."""
        state = np.asarray(state, float)
        u = np.asarray(u, float)
        x_dot, phi_dot, delta_dot = state[..., 1], state[..., 3], state[..., 5]
        x_dd, phi_dd, delta_dd = self.accelerations(np, x_dot, state[..., 2], phi_dot,
                                                    delta_dot, u[..., 0], u[..., 1])
        return np.stack(np.broadcast_arrays(x_dot, x_dd, phi_dot, phi_dd, delta_dot, delta_dd),
                        axis=-1)

    @abc.abstractmethod
    def mechanical_linearization(self, phi0: float):
        """``(M, df/dq, df/dq', df/du)`` of ``M q'' = f`` at rest with pitch ``phi0``."""

    @abc.abstractmethod
    def energy(self, state: np.ndarray) -> np.ndarray:
        """Mechanical energy (J) with the potential zero at the wheel axis height."""

    def held_wheel_dynamics(self) -> tuple[float, float]:
        """``(a, b)`` of one wheel spinning free with the body held: ``theta'' = a theta' + b u``.

        For document 000 this is the motor model (4.14) with the wheel as load.
        """
        raise NotImplementedError

    def held_derivative(self, state: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Derivative with the body held upright in the air and the wheels spinning free.

        ``x`` and ``delta`` then carry the wheel angles (``x = r (theta_L + theta_R)/2``,
        ``delta = r (theta_R - theta_L)/D``), each wheel following
        :meth:`held_wheel_dynamics`; the pitch stays at rest. Shape ``(..., 6)``.
        """
        state = np.asarray(state, float)
        u = np.asarray(u, float)
        x_dot, delta_dot = state[..., 1], state[..., 5]
        zero = np.zeros_like(x_dot)
        x_dd, delta_dd = self.held_accelerations(x_dot, delta_dot, u[..., 0], u[..., 1])
        return np.stack([x_dot, x_dd, zero, zero, delta_dot, delta_dd], axis=-1)

    def held_accelerations(self, x_dot, delta_dot, u_l, u_r, dynamics=None):
        """``(x'', delta'')`` of :meth:`held_derivative` (floats or arrays); ``dynamics``:
        :meth:`held_wheel_dynamics` when it is known."""
        a, b = dynamics or self.held_wheel_dynamics()
        r, D = self.wheel_radius, self.track
        return a * x_dot + b * r * (u_l + u_r) / 2, a * delta_dot + b * r * (u_r - u_l) / D

    def linearize(self, point: str | float = 'upright') -> tuple[np.ndarray, np.ndarray]:
        """Analytic linearisation at rest, ``point`` = 'upright', 'hanging' or a pitch.

        Returns ``(A, B)`` with ``A`` 6x6 and ``B`` 6x2 in SI units of :attr:`input_unit`.
        """
        phi0 = {'upright': 0.0, 'hanging': math.pi}.get(point, point)
        return mechanical_to_state(*self.mechanical_linearization(float(phi0)))

    def subsystems(self, point: str | float = 'upright'):
        """Balance and steering subsystems of :meth:`linearize` (see :func:`decouple`)."""
        return decouple(*self.linearize(point))

    def generalized_mass(self, phi0: float) -> np.ndarray:
        """Mass matrix ``M(phi)`` of ``q = [x, phi, delta]`` in physical units (kg, kg m,
        kg m^2), to turn external generalised forces into accelerations.

        Default: the ``M`` of :meth:`mechanical_linearization`, for models whose equations
        are written as ``M q'' = f`` with forces and torques on the right.
        """
        return self.mechanical_linearization(phi0)[0]

    def document_report(self, balance: Subsystem, steering: Subsystem) -> dict:
        """Model-specific part of the ``mip model`` report (JSON-ready).

        Computed by the module named in :attr:`report_module` (its ``report(model,
        balance, steering)``), which depends on the model, not the other way round;
        none when the model names none.
        """
        if not self.report_module:
            return {}
        return importlib.import_module(self.report_module).report(self, balance, steering)

    @classmethod
    def format_document(cls, report: Mapping[str, Any]) -> list[str]:
        """Text lines of the model-specific report (``format_lines`` of that module)."""
        if not cls.report_module:
            return []
        return importlib.import_module(cls.report_module).format_lines(report)

    def clamp(self, u: np.ndarray) -> np.ndarray:
        """Saturate a per-wheel command at the actuator limit."""
        return np.clip(u, -self.input_limit, self.input_limit)

    def operating_point(self, point: str | float) -> np.ndarray:
        """Rest state at 'upright' or 'hanging' (or a pitch in rad)."""
        phi0 = {'upright': 0.0, 'hanging': math.pi}.get(point, point)
        x = np.zeros(6)
        x[2] = float(phi0)
        return x
