"""Control laws, command shaping, mixing and the safety state machine (no rclpy).

The nodes call these once per control period; every method takes the time explicitly
(node clock, seconds) so the same code runs under sim time, bag replay and tests.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from mip_control.control.design import BalanceDesign, SteeringDesign

__all__ = ['CommandFilter', 'SafetyState', 'SafetyMonitor', 'BalanceLaw', 'SteeringLaw',
           'mix', 'Mixed']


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


class SafetyState(enum.Enum):
    """Arming state of the balance controller."""

    DISARMED = 'disarmed'
    ARMED = 'armed'
    TIPPED = 'tipped'


@dataclass
class SafetyMonitor:
    """Arming, tip-over, saturation and staleness supervision with a soft start.

    Disarmed at start. Arms on :meth:`request_arm` (if ``|phi| < arm_max_angle``) or
    automatically when held within ``arm_hold_angle`` of upright for ``arm_hold_time``
    (``auto_arm``). Disarms when ``|phi| > tip_over_angle`` (state TIPPED), when the
    balance command stays saturated for ``saturation_timeout`` or when the estimate is
    stale. After arming, the output limit ramps from 0 to full over ``soft_start_time``
    while the body is within ``arm_hold_angle`` of upright; further out the full limit is
    given at once (limiting a robot that is already falling would only drop it).
    """

    tip_over_angle: float = 0.85
    arm_max_angle: float = 0.5
    auto_arm: bool = True
    arm_hold_angle: float = 0.05
    arm_hold_time: float = 1.0
    saturation_timeout: float = 0.4
    soft_start_time: float = 0.7
    state: SafetyState = SafetyState.DISARMED
    reason: str = 'start-up'
    armed_at: float | None = None
    _upright_since: float | None = field(default=None, repr=False)
    _saturated_since: float | None = field(default=None, repr=False)

    def request_arm(self, arm: bool, phi: float | None, now: float) -> tuple[bool, str]:
        """Service request; returns ``(success, message)``."""
        if not arm:
            self._disarm(SafetyState.DISARMED, 'disarm requested')
            return True, 'disarmed'
        if phi is None:
            return False, 'no state estimate yet'
        if abs(phi) >= self.arm_max_angle:
            return False, (f'pitch {phi:.3f} rad is beyond arm_max_angle '
                           f'{self.arm_max_angle:.3f} rad')
        self._arm(now)
        return True, 'armed'

    def _arm(self, now):
        self.state = SafetyState.ARMED
        self.reason = 'armed'
        self.armed_at = now
        self._saturated_since = None

    def _disarm(self, state, reason):
        self.state = state
        self.reason = reason
        self.armed_at = None
        self._upright_since = None
        self._saturated_since = None

    def update(self, phi: float, now: float, stale: bool) -> SafetyState:
        """Supervise one period given the pitch estimate."""
        if self.state is SafetyState.ARMED:
            if abs(phi) > self.tip_over_angle:
                self._disarm(SafetyState.TIPPED, f'tipped over (|pitch| {abs(phi):.2f} rad)')
            elif stale:
                self._disarm(SafetyState.DISARMED, 'state estimate stale')
        elif self.auto_arm and not stale:
            if abs(phi) < self.arm_hold_angle:
                if self._upright_since is None:
                    self._upright_since = now
                elif now - self._upright_since >= self.arm_hold_time:
                    self._arm(now)
            else:
                self._upright_since = None
        return self.state

    def limit_scale(self, now: float, phi: float = 0.0) -> float:
        """Fraction of the actuator limit available (soft start), 0 when not armed."""
        if self.state is not SafetyState.ARMED:
            return 0.0
        if self.soft_start_time <= 0 or abs(phi) > self.arm_hold_angle:
            return 1.0
        return min(1.0, max(0.0, (now - self.armed_at) / self.soft_start_time))

    def report_saturation(self, saturated: bool, now: float):
        """Disarm after ``saturation_timeout`` of continuous balance saturation."""
        if self.state is not SafetyState.ARMED or not saturated:
            self._saturated_since = None
            return
        if self._saturated_since is None:
            self._saturated_since = now
        elif now - self._saturated_since > self.saturation_timeout:
            self._disarm(SafetyState.DISARMED,
                         f'saturated for more than {self.saturation_timeout:.2f} s')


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

    The position error is the integral of the speed error, clamped to
    ``max_position_error`` so that a long saturation -- or the roll-back a balancing robot
    needs before it can lean into a speed step -- is not caught up as a large overshoot.
    """

    def __init__(self, design: BalanceDesign, max_position_error: float = 0.1):
        self.design = design
        self.max_position_error = max_position_error
        self.position_error = 0.0

    def reset(self):
        """Forget the accumulated position error."""
        self.position_error = 0.0

    def command(self, v: float, phi: float, phi_dot: float, v_ref: float, dt: float) -> float:
        """Common-mode command ``u_theta`` for one period."""
        e = self.position_error + (v - v_ref) * dt
        self.position_error = max(-self.max_position_error, min(self.max_position_error, e))
        return self.design.command(np.array([self.position_error, v, phi, phi_dot]), 0.0,
                                   v_ref)


class SteeringLaw:
    """Yaw-rate tracking with integral action (see :class:`SteeringDesign`)."""

    def __init__(self, design: SteeringDesign, integral_limit: float = 0.5):
        self.design = design
        self.integral_limit = integral_limit
        self.integral = 0.0

    def reset(self):
        """Forget the integral state."""
        self.integral = 0.0

    def command(self, yaw_rate: float, r_ref: float, dt: float) -> float:
        """Differential command ``u_delta = u_R - u_L`` for one period."""
        err = yaw_rate - r_ref
        u = float(-self.design.K @ np.array([err, self.integral])
                  + self.design.feedforward * r_ref)
        z = self.integral + err * dt
        self.integral = max(-self.integral_limit, min(self.integral_limit, z))
        return u
