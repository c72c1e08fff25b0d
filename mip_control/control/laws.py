"""Control laws, command shaping and mixing (no rclpy).

The controllers (:mod:`mip_control.control.balance`, :mod:`mip_control.control.steering`)
call these once per control period; every method takes the time explicitly (node clock,
seconds) so the same code runs under sim time, bag replay and tests. Each block serves one
robot (floats) or, with ``robots=N``, a batch whose state is ``(N,)`` arrays
(:mod:`mip_control.control.ops`); ``reset(mask)`` starts over where ``mask`` holds.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mip_control.control.design import BalanceDesign, SteeringDesign
from mip_control.control.ops import FLOAT, full, namespace
from mip_control.control.reference import Reference

__all__ = ['CommandFilter', 'BalanceLaw', 'SteeringLaw', 'mix', 'Mixed', 'ReinitWatch']


class CommandFilter:
    """Shape one ``cmd_vel`` component: limits, timeout, ramp.

    Parameters
    ----------
    max_value : float
        Magnitude limit of the reference (m/s or rad/s).
    max_rate : float
        Acceleration limit of the reference (per second); ``inf`` for none.
    timeout : float
        A target older than this (s) is replaced by 0, reached through the ramp;
        0 disables the timeout.
    robots : int, optional
        A batch: the target is given to all, the ramp and a reset are each robot's.
    """

    def __init__(self, max_value: float, max_rate: float, timeout: float,
                 robots: int | None = None):
        self.max_value = max_value
        self.max_rate = max_rate
        self.timeout = timeout
        self.xp = namespace(robots)
        self.target = full(robots, 0.0)
        self.target_time = full(robots, math.nan)       # NaN: no target yet
        self.value = full(robots, 0.0)
        self.timed_out = False

    def set_target(self, value: float, now: float) -> bool:
        """Accept a new target; returns False (and changes nothing) for NaN/inf."""
        if not math.isfinite(value):
            return False
        self.target = max(-self.max_value, min(self.max_value, float(value)))
        self.target_time = now
        return True

    def step(self, now: float, dt: float):
        """Advance the ramp by ``dt`` and return the shaped reference."""
        xp = self.xp
        self.timed_out = (self.timeout > 0) & (now - self.target_time > self.timeout)
        target = xp.where(self.timed_out | xp.isnan(self.target_time), 0.0, self.target)
        step = self.max_rate * dt
        self.value = self.value + xp.maximum(-step, xp.minimum(step, target - self.value))
        return self.value

    def reset(self, mask=None):
        """Drop the target and the ramp state (where ``mask``; default everywhere)."""
        self.xp.assign(self, mask, target=0.0, target_time=math.nan, value=0.0)


@dataclass(frozen=True)
class Mixed:
    """Per-wheel command after mixing and what the saturation took away."""

    left: float
    right: float
    balance_saturated: bool
    steering_limited: bool


def mix(u_theta, u_delta, limit, xp=FLOAT) -> Mixed:
    """Mix common and differential commands per wheel with balance priority.

    ``u_L = (u_theta - u_delta)/2``, ``u_R = (u_theta + u_delta)/2`` (inverse of eq. 24
    with the REP-103 yaw sign). The balance share ``u_theta/2`` is clamped to the limit
    first; the steering share gets what is left.
    """
    half = u_theta / 2
    bal = xp.maximum(-limit, xp.minimum(limit, half))
    room = xp.maximum(0.0, limit - xp.abs(bal))
    st = xp.maximum(-room, xp.minimum(room, u_delta / 2))
    return Mixed(bal - st, bal + st, bal != half, st != u_delta / 2)


class BalanceLaw:
    """Reference-tracking LQR for the balance subsystem (see :class:`BalanceDesign`).

    The reference is a :class:`~mip_control.control.reference.Reference` (speed, pitch,
    pitch rate and feed-forward of the shaped motion). The position error is the
    integral of the speed error, clamped to ``max_position_error`` so that a long
    saturation is not caught up as a large overshoot.
    """

    #: ``balance.law`` of this law (:mod:`mip_control.control.law_choice` has the others).
    name = 'lqr'

    def __init__(self, design: BalanceDesign, max_position_error: float = 0.1,
                 robots: int | None = None):
        self.design = design
        self.max_position_error = max_position_error
        self.robots = robots
        self.xp = namespace(robots)
        self.position_error = full(robots, 0.0)

    def configure(self, config) -> None:
        """Take the design and limits of a new :class:`~mip_control.control.balance.BalanceConfig`
        of the same law (the state is kept)."""
        self.design = config.design
        self.max_position_error = config.max_position_error

    def reset(self, mask=None):
        """Forget the accumulated position error (where ``mask``)."""
        self.xp.assign(self, mask, position_error=0.0)

    def diagnostics(self) -> dict:
        """The law's entries of the balance controller's diagnostics."""
        return {'law': self.name, 'K': np.round(self.design.K, 4).tolist()}

    def command(self, v, phi, phi_dot, ref: Reference, dt: float):
        """Common-mode command ``u_theta`` for one period."""
        xp, limit = self.xp, self.max_position_error
        e = self.position_error + (v - ref.x_dot) * dt
        self.position_error = xp.maximum(-limit, xp.minimum(limit, e))
        return self.design.command((self.position_error, v, phi, phi_dot),
                                   (0.0, ref.x_dot, ref.phi, ref.phi_dot), ref.u_ff)


class SteeringLaw:
    """Yaw-rate tracking with integral action and feed-forward (see :class:`SteeringDesign`)."""

    def __init__(self, design: SteeringDesign, integral_limit: float = 0.5,
                 robots: int | None = None):
        self.design = design
        self.integral_limit = integral_limit
        self.xp = namespace(robots)
        self.integral = full(robots, 0.0)

    def reset(self, mask=None):
        """Forget the integral state (where ``mask``)."""
        self.xp.assign(self, mask, integral=0.0)

    def command(self, yaw_rate, r_ref, dt: float, r_accel=0.0):
        """Differential command ``u_delta = u_R - u_L`` for one period.

        ``r_accel``: the slope of the yaw-rate reference (rad/s^2), fed forward.
        """
        d, xp, limit = self.design, self.xp, self.integral_limit
        err = yaw_rate - r_ref
        k0, k1 = d.gains
        u = -(k0 * err + k1 * self.integral) + d.feedforward * r_ref \
            + d.accel_feedforward * r_accel
        z = self.integral + err * dt
        self.integral = xp.maximum(-limit, xp.minimum(limit, z))
        return u


class ReinitWatch:
    """Notice from the estimate's covariance that the estimator started over.

    A (re-)initialised filter reports its prior again: the pitch variance jumps up by
    much more than it ever grows between two consistent samples. A controller that sees
    this resets its integrators and its reference ramp (the robot was moved: what they
    accumulated belongs to another situation).

    Parameters
    ----------
    ratio : float
        Variance growth between two samples that counts as a restart. Between two
        consistent samples the pitch variance grows by under 1 % (gyro noise over one
        period); a restart brings it back to ``filter.initial_pitch_std`` squared, seven
        times the converged value of the shipped configs (std 0.01 against 0.0037 rad).
    """

    def __init__(self, ratio: float = 2.0, robots: int | None = None):
        self.ratio = ratio
        self.xp = namespace(robots)
        self.variance = full(robots, math.nan)           # NaN: none yet

    def update(self, variance):
        """Take this sample's pitch variance; True when the estimator has started over."""
        if variance is None:
            return False
        xp = self.xp
        finite = xp.isfinite(variance)
        previous = self.variance
        self.variance = xp.where(finite, variance, previous)
        return finite & (variance > self.ratio * xp.maximum(previous, 1e-300))
