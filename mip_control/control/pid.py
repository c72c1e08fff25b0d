"""Cascaded PID balance law: a pitch loop inside a speed loop (no rclpy).

The structure most balancing robots run (librobotcontrol's ``rc_balance`` on a MIP of
document 000's class): an inner loop holds the pitch at a target with a PD law whose D
acts on the gyro rate, an outer loop sets that target from the speed error with a PI law.
On the balance subsystem ``[x, x_dot, phi, phi_dot]`` with the shaped reference of
:mod:`mip_control.control.reference` (speed ``x_dot_r``, lean ``phi_r``, lean rate
``phi_dot_r``, feed-forward ``u_ff``)::

    p       = clamp(p + (x_dot - x_dot_r) dt, +-max_position_error)    (speed integral)
    phi_t   = clamp(phi_r - s_o (kp_v (x_dot - x_dot_r) + ki_v p), +-max_pitch_target)
    u_theta = u_ff + s_i (kp (phi - phi_t) + kd (phi_dot - phi_dot_r))

``s_i = -sign(B_phi_dot)`` and ``s_o = sign(kappa)`` (``kappa``: the lean per m/s^2 of
acceleration) carry the model's signs, so every gain of a stabilising design is positive
(for both robots here the input pitches the body back and a forward acceleration needs a
forward lean: ``s_i = s_o = 1``). Anti-windup: the speed integral stops while the pitch
target is held at its limit by an error of the same sign (conditional integration), and
it is clamped like the LQR's position error; the inner loop has no integrator (the outer
integral removes a steady pitch offset), so the actuator limit of the mix is its output
limit. Without the clamps the law is the state feedback ``u = u_ff - K_eq e`` on the
LQR's error ``e = [p, x_dot - x_dot_r, phi - phi_r, phi_dot - phi_dot_r]`` with ``K_eq =
-s_i [s_o kp ki_v, s_o kp kp_v, kp, kd]`` (:attr:`PidDesign.closed_loop_poles`: the
poles of that loop on the ZOH model).

Gains by loop shaping at one frequency per loop (:func:`design_pid`, the rule of
``balance.pid.gain_mode: rule``): the inner loop (broken at the plant input, outer loop
open) crosses over at ``omega_i = crossover[0] p`` with phase margin ``phase_margin[0]``
(``p`` the unstable pole of the balance subsystem: a loop around an unstable pole needs
its crossover well above it, one of the fundamental limits in Astrom and Murray's
*Feedback Systems*); the outer loop (broken at the pitch target, inner loop closed) at
``omega_o = omega_i / crossover[1]`` with ``phase_margin[1]``, well below the wheel
speed's non-minimum-phase zero ``1/sqrt(c)`` (4.5 rad/s for the MIP, 2.1 for the
transporter: the defaults put it at 1.2 and 0.7 rad/s). Each condition ``L(e^{j omega dt}) =
-e^{j PM}`` is linear in the loop's two gains (``kp, kd``; ``kp_v, ki_v``), two real
equations solved exactly on the ZOH model (numpy: the nodes need no python-control);
:func:`mip_control.analysis.margins.pid_margins` measures what the loops then have with
python-control.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from mip_control.control.design import BalanceDesign, DesignError
from mip_control.control.laws import BalanceLaw
from mip_control.control.ops import full
from mip_control.models.base import PlantModel

__all__ = ['PidDesign', 'design_pid', 'manual_pid', 'pid_loops', 'PidLaw',
           'GAIN_NAMES']

#: The gains of ``balance.pid.gains``, in order.
GAIN_NAMES = ('kp', 'kd', 'kp_v', 'ki_v')


@dataclass(frozen=True)
class PidDesign:
    """Gains of the cascade and what they give on the ZOH model (module docstring).

    Attributes
    ----------
    kp, kd : float
        Inner loop: model units per rad, per rad/s.
    kp_v, ki_v : float
        Outer loop: rad of pitch target per m/s of speed error, per m of its integral.
    s_i, s_o : float
        The model's signs (module docstring).
    max_pitch_target : float
        Output limit of the outer loop (rad).
    K_eq : (4,) array
        The equivalent state feedback on the LQR's error.
    closed_loop_poles : array
        Eigenvalues of the cascade on the ZOH model as the law runs it (the speed
        integral summed per sample; :func:`pid_loops` ``'plant_input'`` closed).
    spectral_radius : float
    dt : float
    Ad, Bd : arrays
        The ZOH model of ``[x, x_dot, phi, phi_dot]``.
    rule : tuple or None
        ``(omega_i, omega_o, PM_i, PM_o)`` (rad/s, deg) the gains were shaped for; ``None``
        for manual gains.
    """

    kp: float
    kd: float
    kp_v: float
    ki_v: float
    s_i: float
    s_o: float
    max_pitch_target: float
    K_eq: np.ndarray
    closed_loop_poles: np.ndarray
    spectral_radius: float
    dt: float
    Ad: np.ndarray
    Bd: np.ndarray
    rule: tuple | None = None

    @property
    def gains(self) -> tuple[float, float, float, float]:
        """``(kp, kd, kp_v, ki_v)`` (the order of ``balance.pid.gains``)."""
        return (self.kp, self.kd, self.kp_v, self.ki_v)


def _signs(design: BalanceDesign) -> tuple[float, float]:
    b = float(design.Bd[3, 0])
    if b == 0.0 or design.lean_per_accel == 0.0:
        raise DesignError('PID design: the input does not act on the pitch, or a lean '
                          'gives no acceleration')
    return -math.copysign(1.0, b), math.copysign(1.0, design.lean_per_accel)


def _equivalent(kp, kd, kp_v, ki_v, s_i, s_o) -> np.ndarray:
    return -s_i * np.array([s_o * kp * ki_v, s_o * kp * kp_v, kp, kd])


def _build(design: BalanceDesign, gains, max_pitch_target, rule=None) -> PidDesign:
    s_i, s_o = _signs(design)
    kp, kd, kp_v, ki_v = (float(g) for g in gains)
    K = _equivalent(kp, kd, kp_v, ki_v, s_i, s_o)
    out = PidDesign(kp, kd, kp_v, ki_v, s_i, s_o, float(max_pitch_target), K, np.zeros(4),
                    0.0, design.dt, design.Ad, design.Bd, rule)
    A, B, C = pid_loops(out)['plant_input']
    poles = np.linalg.eigvals(A - B @ C)
    return dataclasses.replace(out, closed_loop_poles=poles,
                               spectral_radius=float(np.max(np.abs(poles))))


def pid_loops(d: PidDesign) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The three broken loops as discrete ``(A, B, C)``, ``L(z) = C (zI - A)^-1 B``.

    ``'inner'``: at the plant input with the outer loop open (state ``[x_dot, phi,
    phi_dot]``); ``'outer'``: at the pitch target with the inner loop closed (state
    ``[x_dot, phi, phi_dot, p]``, ``p`` the speed integral before this sample);
    ``'plant_input'``: at the plant input with both closed (the loop
    :mod:`mip_control.analysis.margins` measures for the LQR). Negative feedback ``u = -C x``
    closes each.
    """
    A3, B3, dt = d.Ad[1:, 1:], d.Bd[1:], d.dt
    Ki = -d.s_i * np.array([0.0, d.kp, d.kd])
    Ai = A3 - B3 @ Ki[None, :]
    Bt = -d.s_i * d.kp * B3                             # the pitch target's way in

    def integral(A, B):
        A4 = np.zeros((4, 4))
        A4[:3, :3], A4[3] = A, [dt, 0.0, 0.0, 1.0]      # p+ = p + x_dot dt
        return A4, np.vstack([B, [[0.0]]])

    Ao, Bo = integral(Ai, Bt)
    Co = d.s_o * np.array([d.kp_v + d.ki_v * dt, 0.0, 0.0, d.ki_v])
    Ap, Bp = integral(A3, B3)
    K = d.K_eq
    Cp = np.array([K[0] * dt + K[1], K[2], K[3], K[0]])
    return {'inner': (A3, B3, Ki[None, :]), 'outer': (Ao, Bo, Co[None, :]),
            'plant_input': (Ap, Bp, Cp[None, :])}


def _response(A, B, C, omega: float, dt: float) -> complex:
    z = complex(math.cos(omega * dt), math.sin(omega * dt))
    return complex((C @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B.astype(complex)))[0, 0])


def _two_gains(a: complex, b: complex, pm_deg: float) -> tuple[float, float]:
    """``(g1, g2)`` with ``g1 a + g2 b = -e^{j PM}``: unit gain, phase ``PM - 180 deg``."""
    target = -complex(math.cos(math.radians(pm_deg)), math.sin(math.radians(pm_deg)))
    M = np.array([[a.real, b.real], [a.imag, b.imag]])
    try:
        g = np.linalg.solve(M, [target.real, target.imag])
    except np.linalg.LinAlgError:
        raise DesignError('PID rule: the two gains do not shape the loop at this '
                          'frequency') from None
    return float(g[0]), float(g[1])


def design_pid(model: PlantModel, design: BalanceDesign, crossover, phase_margin,
               max_pitch_target: float) -> PidDesign:
    """Gains by the rule of the module docstring.

    Parameters
    ----------
    model : PlantModel
    design : BalanceDesign
        Its ZOH model and flat output (the LQR gains are not used).
    crossover : (2,) sequence
        ``[omega_i / p, omega_i / omega_o]``.
    phase_margin : (2,) sequence
        ``[PM_i, PM_o]`` in degrees.

    Raises
    ------
    DesignError
        No unstable pole to scale the crossover by, a gain of the wrong sign (the loop
        cannot have that margin there), or a closed loop that is not stable.
    """
    balance, _, _ = model.subsystems('upright')
    p = float(np.max(np.linalg.eigvals(balance.A).real))
    if not p > 0:
        raise DesignError('PID rule: the balance subsystem has no unstable pole to place '
                          'the inner crossover by; give balance.pid.gains (gain_mode manual)')
    s_i, s_o = _signs(design)
    dt = design.dt
    w_i = float(crossover[0]) * p
    w_o = w_i / float(crossover[1])
    if not w_i < math.pi / dt:
        raise DesignError(f'PID rule: the inner crossover {w_i:.4g} rad/s is beyond the '
                          f'Nyquist frequency {math.pi / dt:.4g} rad/s')
    A3, B3 = design.Ad[1:, 1:], design.Bd[1:]
    e = np.eye(3)
    kp, kd = _two_gains(-s_i * _response(A3, B3, e[1:2], w_i, dt),
                        -s_i * _response(A3, B3, e[2:3], w_i, dt), phase_margin[0])
    Ki = -s_i * np.array([0.0, kp, kd])
    Ai, Bt = A3 - B3 @ Ki[None, :], -s_i * kp * B3
    P = s_o * _response(Ai, Bt, e[0:1], w_o, dt)
    z = complex(math.cos(w_o * dt), math.sin(w_o * dt))
    kp_v, ki_v = _two_gains(P, P * dt * z / (z - 1.0), phase_margin[1])
    gains = (kp, kd, kp_v, ki_v)
    if min(gains) <= 0:
        raise DesignError('PID rule: the loops cannot have these phase margins at these '
                          f'crossovers (gains {", ".join(f"{g:.4g}" for g in gains)}: '
                          'each must be positive); change balance.pid.crossover or '
                          'balance.pid.phase_margin')
    out = _build(design, gains, max_pitch_target,
                 (w_i, w_o, float(phase_margin[0]), float(phase_margin[1])))
    if not out.spectral_radius < 1.0:
        raise DesignError(f'PID rule: the cascade is not stable (closed-loop spectral '
                          f'radius {out.spectral_radius:.4f}); change balance.pid.crossover')
    return out


def manual_pid(design: BalanceDesign, gains, max_pitch_target: float) -> PidDesign:
    """A cascade with given ``[kp, kd, kp_v, ki_v]`` (``balance.pid.gain_mode: manual``).

    Raises
    ------
    DesignError
        Not 4 finite non-negative numbers, or the cascade does not stabilise the model.
    """
    g = np.asarray(gains, float)
    if g.shape != (4,) or not np.all(np.isfinite(g)) or np.any(g < 0):
        raise DesignError('balance.pid.gains must be 4 finite numbers >= 0 [kp, kd, kp_v, '
                          'ki_v] (the model signs are applied by the law)')
    out = _build(design, g, max_pitch_target)
    if not out.spectral_radius < 1.0:
        raise DesignError(f'balance.pid.gains do not stabilise the model (closed-loop '
                          f'spectral radius {out.spectral_radius:.4f} >= 1)')
    return out


class PidLaw(BalanceLaw):
    """The cascade of :class:`PidDesign` behind :class:`BalanceLaw`'s interface.

    ``position_error`` is the speed loop's integral ``p``; one robot on floats, a batch of
    ``robots`` on ``(N,)`` arrays (:mod:`mip_control.control.ops`).
    """

    name = 'pid'

    def __init__(self, design: BalanceDesign, pid: PidDesign,
                 max_position_error: float = 0.1, robots: int | None = None):
        super().__init__(design, max_position_error, robots)
        self.pid = pid
        self.pitch_target = full(robots, 0.0)     # the speed loop's output, last period

    def configure(self, config) -> None:
        super().configure(config)
        self.pid = config.pid

    def command(self, v, phi, phi_dot, ref, dt: float):
        """Common-mode command ``u_theta`` for one period."""
        xp, d, limit = self.xp, self.pid, self.max_position_error
        ev = v - ref.x_dot
        before = self.position_error
        e = before + ev * dt
        p = xp.maximum(-limit, xp.minimum(limit, e))
        raw = ref.phi - d.s_o * (d.kp_v * ev + d.ki_v * p)
        top = d.max_pitch_target
        target = xp.maximum(-top, xp.minimum(top, raw))
        # conditional integration: where the target is at its limit and this period's
        # integration drives it further out, the integral holds (and the target is the one
        # of the held integral)
        grow = -d.s_o * d.ki_v * (p - before)
        held = (raw != target) & (grow * (raw - target) > 0)
        if xp.any(held):
            p = xp.where(held, before, p)
            target = xp.maximum(-top, xp.minimum(top, xp.where(held, raw - grow, raw)))
        self.position_error = p
        self.pitch_target = target
        return ref.u_ff + d.s_i * (d.kp * (phi - target) + d.kd * (phi_dot - ref.phi_dot))

    def diagnostics(self) -> dict:
        return {'law': self.name, 'K': np.round(self.pid.K_eq, 4).tolist(),
                'pid_gains': [round(g, 4) for g in self.pid.gains]}
