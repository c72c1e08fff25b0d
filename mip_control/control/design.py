"""Controller design on the decoupled subsystems: discrete LQR on the ZOH model (no rclpy).

Balance: state ``[x, x_dot, phi, phi_dot]``, input ``u_theta = u_L + u_R``; a reference
speed ``v`` is tracked with the steady-state feed-forward of the model (the pitch and
input that hold ``x_dot = v`` with zero accelerations), not a hand-tuned pitch offset.
Steering: state ``[delta_dot, integral of (delta_dot - r_ref)]``, input ``u_delta = u_R -
u_L``, i.e. yaw-rate tracking with integral action.

The ZOH discretisation and the Riccati equation use scipy.linalg directly, the same
computations python-control's ``sample_system`` and ``dlqr`` make: importing
python-control (which loads scipy.signal and matplotlib) costs 1.1 s per node process
here, for nothing the nodes need. The tests check both against python-control.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from mip_control.models.base import PlantModel, Subsystem

__all__ = ['DesignError', 'BalanceDesign', 'SteeringDesign', 'design_balance',
           'manual_balance', 'design_steering', 'zoh']


class DesignError(ValueError):
    """The requested design is not possible or not stabilising."""


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation of ``x' = A x + B u`` with period ``dt``.

    Exact: ``expm([[A, B], [0, 0]] dt) = [[A_d, B_d], [0, I]]`` (what
    ``control.sample_system(..., method='zoh')`` computes; test_controller.py checks it).
    """
    A, B = np.asarray(A, float), np.asarray(B, float)
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def _dlqr(Ad, Bd, Q, R, what):
    Q = np.atleast_2d(np.asarray(Q, float))
    R = np.atleast_2d(np.asarray(R, float))
    if Q.shape == (1, Ad.shape[0]) or Q.ndim == 1:
        Q = np.diag(np.ravel(Q))
    if np.any(np.linalg.eigvalsh((Q + Q.T) / 2) < -1e-12) or np.any(np.linalg.eigvalsh(R) <= 0):
        raise DesignError(f'{what}: Q must be positive semi-definite and R positive definite')
    try:
        # the stabilising solution of the discrete algebraic Riccati equation (scipy's
        # solver, which control.dlqr calls too; test_controller.py checks against it)
        P = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f'{what}: discrete LQR failed ({exc})') from None
    K = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    E = np.linalg.eigvals(Ad - Bd @ K)
    rho = float(np.max(np.abs(E)))
    if not rho < 1.0:
        raise DesignError(f'{what}: closed loop not stable (spectral radius {rho:.4f})')
    return K, np.asarray(E), rho


@dataclass(frozen=True)
class BalanceDesign:
    """Balance gains and feed-forward.

    Attributes
    ----------
    K : (4,) array
        ``u_theta = -K (x - x_ref) + u_ff``.
    speed_to_pitch, speed_to_input : float
        Steady state per unit speed: ``phi_ss = speed_to_pitch v``,
        ``u_ss = speed_to_input v``.
    closed_loop_poles : array
        Discrete closed-loop eigenvalues.
    spectral_radius : float
    dt : float
    Ad, Bd : arrays
        The ZOH model the gains were designed on (4x4, 4x1), for the reference model
        of :class:`mip_control.controller.BalanceLaw`.
    """

    K: np.ndarray
    speed_to_pitch: float
    speed_to_input: float
    closed_loop_poles: np.ndarray
    spectral_radius: float
    dt: float
    Ad: np.ndarray
    Bd: np.ndarray

    def command(self, state4: np.ndarray, x_ref: float, v_ref: float) -> float:
        """Common-mode command ``u_theta`` for the balance state and a reference."""
        ref = np.array([x_ref, v_ref, self.speed_to_pitch * v_ref, 0.0])
        return float(-self.K @ (np.asarray(state4, float) - ref)
                     + self.speed_to_input * v_ref)


@dataclass(frozen=True)
class SteeringDesign:
    """Yaw-rate gains: ``u_delta = -K [delta_dot - r, z] + ff r``, ``z' = delta_dot - r``."""

    K: np.ndarray
    feedforward: float
    closed_loop_poles: np.ndarray
    spectral_radius: float
    dt: float


def steady_state_speed(sub: Subsystem) -> tuple[float, float]:
    """Pitch and input per unit speed that make ``x'' = phi'' = 0`` at ``phi' = 0``.

    Solves rows ``x''`` and ``phi''`` of the balance subsystem for ``phi`` and ``u``
    with ``x_dot = 1``.
    """
    A, B = sub.A, sub.B[:, 0]
    M = np.array([[A[1, 2], B[1]], [A[3, 2], B[3]]])
    rhs = -np.array([A[1, 1], A[3, 1]])
    if abs(np.linalg.det(M)) < 1e-12:
        raise DesignError('balance subsystem: no steady state for a constant speed')
    phi, u = np.linalg.solve(M, rhs)
    return float(phi), float(u)


def design_balance(model: PlantModel, Q, R, dt: float) -> BalanceDesign:
    """Discrete LQR for the balance subsystem at the upright point.

    Parameters
    ----------
    model : PlantModel
    Q : array_like
        4 weights (diagonal) or a 4x4 matrix on ``[x, x_dot, phi, phi_dot]``.
    R : float
        Weight on ``u_theta``.
    dt : float
        Control period (s).
    """
    balance, _, _ = model.subsystems('upright')
    Ad, Bd = zoh(balance.A, balance.B, dt)
    K, E, rho = _dlqr(Ad, Bd, Q, R, 'balance design')
    phi_v, u_v = steady_state_speed(balance)
    return BalanceDesign(K.ravel(), phi_v, u_v, E, rho, dt, Ad, Bd)


def manual_balance(model: PlantModel, K, dt: float) -> BalanceDesign:
    """A balance design with given gains ``K`` (``balance.gain_mode: manual``).

    The feed-forward and the ZOH model are those of :func:`design_balance`; ``K`` must
    stabilise that model.

    Raises
    ------
    DesignError
        ``K`` is not 4 finite numbers, or the closed loop is not stable.
    """
    K = np.asarray(K, float)
    if K.shape != (4,) or not np.all(np.isfinite(K)):
        raise DesignError('balance.K must be 4 finite numbers')
    base = design_balance(model, [1.0, 1.0, 1.0, 1.0], 1.0, dt)
    poles = np.linalg.eigvals(base.Ad - base.Bd @ K[None, :])
    rho = float(np.max(np.abs(poles)))
    if not rho < 1.0:
        raise DesignError(f'balance.K does not stabilise the model (closed-loop spectral '
                          f'radius {rho:.4f} >= 1)')
    return dataclasses.replace(base, K=K, closed_loop_poles=poles, spectral_radius=rho)


def design_steering(model: PlantModel, Q, R, dt: float) -> SteeringDesign:
    """Discrete LQR with integral action for the yaw-rate loop.

    Parameters
    ----------
    Q : array_like
        2 weights on ``[delta_dot error, integral of the error]``.
    R : float
        Weight on ``u_delta``.
    """
    _, steering, _ = model.subsystems('upright')
    a, b = steering.A[1, 1], steering.B[1, 0]
    if b == 0:
        raise DesignError('steering design: the yaw is not actuated')
    A = np.array([[a, 0.0], [1.0, 0.0]])
    B = np.array([[b], [0.0]])
    Ad, Bd = zoh(A, B, dt)
    K, E, rho = _dlqr(Ad, Bd, Q, R, 'steering design')
    return SteeringDesign(K.ravel(), -a / b, E, rho, dt)
