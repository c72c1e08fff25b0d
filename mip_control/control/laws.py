"""Control laws, command shaping and mixing (no rclpy).

The controllers (:mod:`mip_control.control.balance`, :mod:`mip_control.control.steering`)
call these once per control period; every method takes the time explicitly (node clock,
seconds) so the same code runs under sim time, bag replay and tests.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mip_control.control.design import BalanceDesign, SteeringDesign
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
    """

    def __init__(self, max_value: float, max_rate: float, timeout: float):
        self.max_value = max_value
        self.max_rate = max_rate
        self.timeout = timeout
        self.target = 0.0
        self.target_time: float | None = None
        self.value = 0.0
        self.timed_out = False

    def set_target(self, value: float, now: float) -> bool:
        """Accept a new target; returns False (and changes nothing) for NaN/inf."""
        if not math.isfinite(value):
            return False
        self.target = max(-self.max_value, min(self.max_value, float(value)))
        self.target_time = now
        return True

    def step(self, now: float, dt: float) -> float:
        """Advance the ramp by ``dt`` and return the shaped reference."""
        target = self.target
        self.timed_out = (self.timeout > 0 and self.target_time is not None
                          and now - self.target_time > self.timeout)
        if self.timed_out or self.target_time is None:
            target = 0.0
        step = self.max_rate * dt
        self.value += max(-step, min(step, target - self.value))
        return self.value

    def reset(self):
        """Drop the target and the ramp state."""
        self.target, self.target_time, self.value = 0.0, None, 0.0


@dataclass(frozen=True)
class Mixed:
    """Per-wheel command after mixing and what the saturation took away."""

    left: float
    right: float
    balance_saturated: bool
    steering_limited: bool


def mix(u_theta: float, u_delta: float, limit: float) -> Mixed:
    """Mix common and differential commands per wheel with balance priority.

    ``u_L = (u_theta - u_delta)/2``, ``u_R = (u_theta + u_delta)/2`` (inverse of eq. 24
    with the REP-103 yaw sign). The balance share ``u_theta/2`` is clamped to the limit
    first; the steering share gets what is left.
    """
    half = u_theta / 2
    bal = max(-limit, min(limit, half))
    room = max(0.0, limit - abs(bal))
    st = max(-room, min(room, u_delta / 2))
    return Mixed(bal - st, bal + st, bal != half, st != u_delta / 2)


class BalanceLaw:
    """Reference-tracking LQR for the balance subsystem (see :class:`BalanceDesign`).

    The reference is a :class:`~mip_control.control.reference.Reference` (speed, pitch,
    pitch rate and feed-forward of the shaped motion). The position error is the
    integral of the speed error, clamped to ``max_position_error`` so that a long
    saturation is not caught up as a large overshoot.
    """

    def __init__(self, design: BalanceDesign, max_position_error: float = 0.1):
        self.design = design
        self.max_position_error = max_position_error
        self.position_error = 0.0

    def reset(self):
        """Forget the accumulated position error."""
        self.position_error = 0.0

    def command(self, v: float, phi: float, phi_dot: float, ref: Reference,
                dt: float) -> float:
        """Common-mode command ``u_theta`` for one period."""
        e = self.position_error + (v - ref.x_dot) * dt
        self.position_error = max(-self.max_position_error, min(self.max_position_error, e))
        return self.design.command((self.position_error, v, phi, phi_dot),
                                   (0.0, ref.x_dot, ref.phi, ref.phi_dot), ref.u_ff)


class SteeringLaw:
    """Yaw-rate tracking with integral action and feed-forward (see :class:`SteeringDesign`)."""

    def __init__(self, design: SteeringDesign, integral_limit: float = 0.5):
        self.design = design
        self.integral_limit = integral_limit
        self.integral = 0.0

    def reset(self):
        """Forget the integral state."""
        self.integral = 0.0

    def command(self, yaw_rate: float, r_ref: float, dt: float,
                r_accel: float = 0.0) -> float:
        """Differential command ``u_delta = u_R - u_L`` for one period.

        ``r_accel``: the slope of the yaw-rate reference (rad/s^2), fed forward.
        """
        d = self.design
        err = yaw_rate - r_ref
        u = float(-d.K @ np.array([err, self.integral]) + d.feedforward * r_ref
                  + d.accel_feedforward * r_accel)
        z = self.integral + err * dt
        self.integral = max(-self.integral_limit, min(self.integral_limit, z))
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

    def __init__(self, ratio: float = 2.0):
        self.ratio = ratio
        self.variance: float | None = None

    def update(self, variance: float | None) -> bool:
        """Take this sample's pitch variance; True when the estimator has started over."""
        if variance is None or not math.isfinite(variance):
            return False
        previous, self.variance = self.variance, variance
        return previous is not None and variance > self.ratio * max(previous, 1e-300)
