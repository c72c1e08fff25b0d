"""The shaped speed reference of the balance loop and its model feed-forward (no rclpy).

A speed target (``cmd_vel.linear.x``) is turned into a motion ``y(t)`` of the balance
subsystem's flat output (:func:`mip_control.control.design.flat_output`) whose
acceleration and jerk are limited, and the motion into the reference state and input of
the linear model: ``[x, x_dot, phi, phi_dot]_ref = M [y, v, a, j]`` and ``u_ff = f [y, v,
a, j]`` (``v, a, j``: speed, acceleration and jerk of the motion). For the two robots here
that reads

    x_dot_ref = v - c j,   phi_ref = kappa a,   phi_dot_ref = kappa j,

with ``kappa`` the lean a steady acceleration needs (rad per m/s^2) and ``c`` (s^2) the
roll-back of the non-minimum-phase zero ``1/sqrt(c)`` of the wheel speed: to lean
forward the wheels first run backwards. The limits follow from three bounds a user
states, not from tuning:

* acceleration ``a <= min(max_accel, a(max_lean))``, ``a(phi)`` the steady acceleration
  of the nonlinear model at the lean ``phi`` (about ``phi / |kappa|``): the lean stays
  within ``max_lean``;
* jerk, rising: ``c j <= max_rollback + |v - v_0|`` (``v_0`` the speed where the move
  began), so the wheels run against the move by at most ``max_rollback`` (the bound grows
  as the motion gathers speed); always ``|j| <= max_jerk``;
* the approach to the target ``a = e / sqrt(c)`` (``e`` the remaining speed error): the
  reference then has a pole on the minimum-phase zero ``-1/sqrt(c)``, and ``x_dot = v -
  c j`` arrives at the target without overshoot; also ``a <= sqrt(2 max_jerk |e|)`` so
  the acceleration can reach zero in time.

The snap of a jerk-limited motion is impulsive, and ``x_dot_ref = v - c j`` would jump
with the jerk (the wheels cannot): a first-order filter of time constant
``reference_smoothing`` on the motion makes the snap finite, and it is fed forward too
(``u_ff = f [y, v, a, j] + g s``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from mip_control.control.design import BalanceDesign
from mip_control.control.ops import full, namespace

__all__ = ['Reference', 'ReferenceLimits', 'reference_limits', 'ShapedReference']


@dataclass(frozen=True)
class Reference:
    """One sample of the reference: the balance state to track and the feed-forward.

    Attributes
    ----------
    x_dot, phi, phi_dot : float
        Reference speed (m/s), pitch (rad) and pitch rate (rad/s).
    u_ff : float
        Feed-forward of ``u_theta`` (model units).
    speed, accel, jerk : float
        The motion of the flat output (m/s, m/s^2, m/s^3).
    """

    x_dot: float
    phi: float
    phi_dot: float
    u_ff: float
    speed: float = 0.0
    accel: float = 0.0
    jerk: float = 0.0


@dataclass(frozen=True)
class ReferenceLimits:
    """What :class:`ShapedReference` works with, derived by :func:`reference_limits`.

    ``accel`` (m/s^2), ``jerk`` (m/s^3), ``rollback`` (m/s), ``c`` (s^2, 0 without a
    roll-back zero), ``approach_time`` (s, 0: no linear approach), the rows of the
    flat-output map for ``[x_dot, phi, phi_dot]`` and ``u_ff`` over ``[v, a, j, s]`` and
    the ``smoothing`` time constant (s, 0: none).
    """

    accel: float
    jerk: float
    rollback: float
    c: float
    approach_time: float
    rows: tuple[tuple[float, float, float, float], ...]
    smoothing: float = 0.0


def reference_limits(design: BalanceDesign, max_accel: float, max_jerk: float,
                     lean_accel: float, max_rollback: float, smoothing: float = 0.0
                     ) -> ReferenceLimits:
    """The limits of the motion for a design and the stated bounds (module docstring).

    ``lean_accel``: the steady acceleration at ``max_lean``
    (:func:`~mip_control.control.design.lean_acceleration`).
    """
    c = design.rollback
    accel = min(max_accel, abs(lean_accel))
    M, f = design.flat.M, design.flat.f
    # zeros of x_dot / v = 1 + M12 s + M13 s^2: the approach pole sits on the stable one
    a2, a1 = float(M[1, 3]), float(M[1, 2])
    tau = 0.0
    if a2 != 0.0:
        disc = a1 * a1 - 4 * a2
        if disc >= 0:
            roots = [(-a1 + sq) / (2 * a2) for sq in (math.sqrt(disc), -math.sqrt(disc))]
            stable = [z for z in roots if z < 0]
            tau = -1.0 / max(stable) if stable else 0.0
    elif a1 > 0:
        tau = a1
    rows = tuple(tuple(float(v) for v in row[1:]) + (0.0,) for row in (M[1], M[2], M[3]))
    rows += (tuple(float(v) for v in f[1:]) + (float(design.flat.g),),)
    return ReferenceLimits(float(accel), float(max_jerk), float(max_rollback),
                           max(c, 0.0), tau, rows, smoothing)


class ShapedReference:
    """Acceleration- and jerk-limited motion towards a speed target (module docstring).

    Parameters
    ----------
    limits : ReferenceLimits
    robots : int, optional
        A batch: targets and the motion are ``(N,)`` arrays (:mod:`mip_control.control.ops`).
    """

    def __init__(self, limits: ReferenceLimits, robots: int | None = None):
        self.limits = limits
        self.xp = namespace(robots)
        for name in ('speed', 'accel', 'direction', 'origin', 'smooth'):
            setattr(self, name, full(robots, 0.0))
        self.reset()

    def reset(self, speed=0.0, mask=None) -> None:
        """Steady at ``speed`` (default: at rest): acceleration and jerk zero (where
        ``mask``; default everywhere)."""
        speed = speed if self.xp.batch else float(speed)
        self.xp.assign(self, mask, speed=speed, accel=0.0, direction=0, origin=speed,
                       smooth=speed)

    def _jerk(self, target, dt: float):
        xp, lim = self.xp, self.limits
        e = target - self.speed
        sign = xp.sign(e)
        new = sign != self.direction                # a new move begins here
        self.direction = xp.where(new, sign, self.direction)
        self.origin = xp.where(new, self.speed, self.origin)
        accel = self.accel
        if not xp.any(sign):                        # at the target (every robot)
            return self._hold(dt)
        # work in the direction of the move: s_* = sign * *
        err, acc = xp.abs(e), sign * accel
        want = xp.minimum(lim.accel, xp.sqrt(2.0 * lim.jerk * err))
        if lim.approach_time > 0:
            want = xp.minimum(want, err / lim.approach_time)
        rise = lim.jerk
        if lim.c > 0:
            gained = sign * (self.speed - self.origin)
            rise = xp.minimum(rise, (lim.rollback + xp.maximum(gained, 0.0)) / lim.c)
        j = sign * xp.maximum(-lim.jerk, xp.minimum(rise, (want - acc) / dt))
        return j if xp.all(sign) else xp.where(sign == 0, self._hold(dt), j)

    def _hold(self, dt: float):
        """The jerk that brings the acceleration to zero at the target."""
        xp, jerk, accel = self.xp, self.limits.jerk, self.accel
        return xp.where(xp.abs(accel) <= jerk * dt, -accel / dt, -xp.copysign(jerk, accel))

    def step(self, target, dt: float) -> Reference:
        """The reference of this sample for ``target`` (m/s), then advance by ``dt``."""
        j = self._jerk(target if self.xp.batch else float(target), dt)
        v, a = self.speed, self.accel
        T = self.limits.smoothing
        if T > 0:
            # the filtered speed vf' = (v - vf) / T and its derivatives, exactly
            vf = self.smooth
            af = (v - vf) / T
            jf = (a - af) / T
            sf = (j - jf) / T
            Y = (vf, af, jf, sf)
            # advance vf over the sample (v ramps at a): the exact solution of the filter
            decay = math.exp(-dt / T)
            self.smooth = v + a * (dt - T) + (vf - v + a * T) * decay
        else:
            Y = (v, a, j, 0.0)
        out = [c0 * Y[0] + c1 * Y[1] + c2 * Y[2] + c3 * Y[3]
               for c0, c1, c2, c3 in self.limits.rows]
        ref = Reference(out[0], out[1], out[2], out[3], Y[0], Y[1], Y[2])
        self.speed = v + a * dt + 0.5 * j * dt * dt
        self.accel = a + j * dt
        return ref
