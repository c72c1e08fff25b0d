"""Controller design on the decoupled subsystems: discrete LQR on the ZOH model (no rclpy).

Balance: state ``[x, x_dot, phi, phi_dot]``, input ``u_theta = u_L + u_R``. A reference
motion is tracked with the feed-forward of the model's flat output ``y``
(:func:`flat_output`): every state and the input of the linear model are fixed
combinations of ``y`` and its derivatives, so the lean and the input that a speed, an
acceleration and a jerk of the reference need follow from A and B, not from a pitch
offset guessed by hand (:mod:`mip_control.control.reference` shapes the motion).
Steering: state ``[delta_dot, integral of (delta_dot - r_ref)]``, input ``u_delta = u_R -
u_L``, i.e. yaw-rate tracking with integral action.

Weights: by default Bryson's rule (:func:`bryson`), ``Q = diag(1 / e_max^2)`` and ``R =
1 / u_max^2`` from the largest acceptable deviation of each state and the largest input
(:func:`~mip_control.control.balance.balance_weights`,
:func:`~mip_control.control.steering.steering_weights`); explicit ``Q`` and ``R`` with
``gain_mode: lqr``.

The ZOH discretisation and the Riccati equation use scipy.linalg directly, the same
computations python-control's ``sample_system`` and ``dlqr`` make: importing
python-control (which loads scipy.signal and matplotlib) costs 1.1 s per node process
here, for nothing the nodes need. The tests check both against python-control.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from mip_control.models.base import PlantModel, Subsystem

__all__ = ['DesignError', 'FlatOutput', 'BalanceDesign', 'SteeringDesign', 'bryson',
           'flat_output', 'steady_state_speed', 'lean_acceleration', 'design_balance',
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


def bryson(max_deviation, max_input: float) -> tuple[np.ndarray, float]:
    """LQR weights by Bryson's rule: ``Q_ii = 1 / e_i^2``, ``R = 1 / u_max^2``.

    Each state's largest acceptable deviation ``e_i`` and the largest acceptable input
    ``u_max`` then cost the same (Bryson and Ho, *Applied Optimal Control*, 1975;
    Franklin, Powell and Emami-Naeini, *Feedback Control of Dynamic Systems*, the
    section on LQR weights). Returns the diagonal of ``Q`` and ``R``.

    Raises
    ------
    DesignError
        A deviation or the input bound is not a positive finite number.
    """
    e = np.asarray(max_deviation, float)
    if not (np.all(np.isfinite(e)) and np.all(e > 0) and math.isfinite(max_input)
            and max_input > 0):
        raise DesignError('Bryson weights: every maximum deviation and the maximum input '
                          'must be positive')
    return 1.0 / e ** 2, 1.0 / float(max_input) ** 2


@dataclass(frozen=True)
class FlatOutput:
    """The flat output of a single-input linear system and what it determines.

    For a controllable ``x' = A x + B u`` with ``n`` states, ``y = q x`` (``q`` the last
    row of the inverse controllability matrix) and its derivatives up to ``y^(n-1)`` are
    a change of coordinates, ``x = M Y`` with ``Y = [y, y', ..., y^(n-1)]``, and ``u = f Y
    + g y^(n)`` (the controller canonical form; Fliess, Levine, Martin and Rouchon,
    Int. J. Control 61, 1995). ``y`` is scaled so that ``M[0, 0] = 1``: for the balance
    subsystem ``y`` is a position and its derivative the speed of the motion.

    Attributes
    ----------
    M : (n, n) array
    f : (n,) array
    g : float
    """

    M: np.ndarray
    f: np.ndarray
    g: float


def flat_output(A, B) -> FlatOutput:
    """:class:`FlatOutput` of ``x' = A x + B u`` (single input).

    Raises
    ------
    DesignError
        Not controllable, or ``y`` does not contain the first state (cannot be scaled).
    """
    A = np.asarray(A, float)
    b = np.asarray(B, float).reshape(-1)
    n = A.shape[0]
    W = np.column_stack([np.linalg.matrix_power(A, k) @ b for k in range(n)])
    if np.linalg.matrix_rank(W) < n:
        raise DesignError('flat output: the subsystem is not controllable')
    q = np.linalg.solve(W.T, np.eye(n)[-1])          # q A^k b = 0 for k < n-1, 1 for k = n-1
    M = np.linalg.inv(np.vstack([q @ np.linalg.matrix_power(A, k) for k in range(n)]))
    f = -(q @ np.linalg.matrix_power(A, n)) @ M      # y^(n) = q A^n x + u
    scale = M[0, 0]
    if abs(scale) < 1e-12:
        raise DesignError('flat output: the first state is not part of the flat output')
    # y_new = scale y: x = (M / scale) Y_new, u = (f / scale) Y_new + y_new^(n) / scale
    return FlatOutput(M / scale, f / scale, 1.0 / float(scale))


@dataclass(frozen=True)
class BalanceDesign:
    """Balance gains and the model the reference is built on.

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
        The ZOH model the gains were designed on (4x4, 4x1).
    flat : FlatOutput
        Flat output of the (continuous) balance subsystem: the reference state and the
        feed-forward of a motion (:mod:`mip_control.control.reference`).
    Q, R : array, float or None
        Diagonal of the state weight and the input weight (``None`` for manual gains).
    """

    K: np.ndarray
    speed_to_pitch: float
    speed_to_input: float
    closed_loop_poles: np.ndarray
    spectral_radius: float
    dt: float
    Ad: np.ndarray
    Bd: np.ndarray
    flat: FlatOutput
    Q: np.ndarray | None = None
    R: float | None = None

    @property
    def lean_per_accel(self) -> float:
        """``kappa`` (rad per m/s^2): the lean a steady acceleration needs, ``phi = kappa a``."""
        return float(self.flat.M[2, 2])

    @property
    def rollback(self) -> float:
        """``c`` (s^2) in ``x_dot = v - c j`` (``v``, ``j``: speed and jerk of the motion).

        ``c > 0``: the speed has the non-minimum-phase zero ``1/sqrt(c)`` of a balancing
        robot, whose wheels first roll the other way to lean it into an acceleration.
        """
        return float(-self.flat.M[1, 3])

    def __post_init__(self):
        object.__setattr__(self, 'gains', tuple(float(k) for k in np.ravel(self.K)))

    def command(self, state4, ref4, u_ff):
        """Common-mode command ``u_theta = -K (x - x_ref) + u_ff`` (floats, or arrays of
        a batch: the sum written out)."""
        k0, k1, k2, k3 = self.gains
        x0, x1, x2, x3 = state4
        r0, r1, r2, r3 = ref4
        return u_ff - (k0 * (x0 - r0) + k1 * (x1 - r1) + k2 * (x2 - r2) + k3 * (x3 - r3))


@dataclass(frozen=True)
class SteeringDesign:
    """Yaw-rate gains: ``u_delta = -K [delta_dot - r, z] + ff r + ff_a r'``, ``z' =
    delta_dot - r``.

    ``feedforward`` (``ff = -a/b``) and ``accel_feedforward`` (``ff_a = 1/b``) are the input
    that a yaw rate ``r`` and a yaw acceleration ``r'`` need in ``delta'' = a delta' + b
    u_delta``. ``Ad, Bd``: the ZOH model of ``[delta_dot, z]`` the gains were designed
    on; ``Q, R`` the weights.
    """

    K: np.ndarray
    feedforward: float
    accel_feedforward: float
    closed_loop_poles: np.ndarray
    spectral_radius: float
    dt: float
    Ad: np.ndarray | None = None
    Bd: np.ndarray | None = None
    Q: np.ndarray | None = None
    R: float | None = None

    def __post_init__(self):
        object.__setattr__(self, 'gains', tuple(float(k) for k in np.ravel(self.K)))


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


def lean_acceleration(model: PlantModel, phi: float) -> float:
    """Steady acceleration (m/s^2) of the nonlinear model held at the lean ``phi`` (rad).

    The common-mode input that keeps ``phi'' = 0`` at ``phi' = 0`` (the derivative is
    affine in the input), and the ``x''`` it gives: the nonlinear counterpart of ``phi /
    kappa``, so that a lean bound holds on the robot, not only on its linearisation.
    """
    state = np.zeros(6)
    state[2] = phi
    f0 = model.derivative(state, np.zeros(2))
    f1 = model.derivative(state, np.ones(2)) - f0       # per unit of each wheel's command
    if abs(f1[3]) < 1e-12:
        raise DesignError('lean acceleration: the input does not act on the pitch')
    u = -f0[3] / f1[3]
    return float(f0[1] + u * f1[1])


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
    Q = np.asarray(Q, float)
    return BalanceDesign(K.ravel(), phi_v, u_v, E, rho, dt, Ad, Bd,
                         flat_output(balance.A, balance.B),
                         np.diag(Q) if Q.ndim == 2 else Q, float(R))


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
    return dataclasses.replace(base, K=K, closed_loop_poles=poles, spectral_radius=rho,
                               Q=None, R=None)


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
    return SteeringDesign(K.ravel(), -a / b, 1.0 / b, E, rho, dt, Ad, Bd,
                          np.ravel(np.asarray(Q, float)), float(R))
