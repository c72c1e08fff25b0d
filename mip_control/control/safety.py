"""The balance controller's safety state machine: arming, tip-over, saturation, staleness.

No rclpy. Every method takes the time explicitly (seconds on the controller's clock).
The thresholds' defaults are those of the balance_controller table
(:data:`mip_control.parameters.tables.BALANCE_CONTROLLER`).
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field

from mip_control.parameters.spec import defaults
from mip_control.parameters.tables import BALANCE_CONTROLLER

__all__ = ['SAFETY_KEYS', 'SafetyState', 'SafetyMonitor']

#: The balance_controller parameters the safety monitor reads.
SAFETY_KEYS = ('tip_over_angle', 'arm_max_angle', 'auto_arm', 'arm_hold_angle',
               'arm_hold_time', 'saturation_timeout', 'soft_start_time')
_D = defaults(BALANCE_CONTROLLER)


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

    tip_over_angle: float = _D['tip_over_angle']
    arm_max_angle: float = _D['arm_max_angle']
    auto_arm: bool = _D['auto_arm']
    arm_hold_angle: float = _D['arm_hold_angle']
    arm_hold_time: float = _D['arm_hold_time']
    saturation_timeout: float = _D['saturation_timeout']
    soft_start_time: float = _D['soft_start_time']
    state: SafetyState = SafetyState.DISARMED
    reason: str = 'start-up'
    armed_at: float | None = None
    _upright_since: float | None = field(default=None, repr=False)
    _saturated_since: float | None = field(default=None, repr=False)

    def configure(self, params) -> None:
        """Take the thresholds of a parameter snapshot (keys :data:`SAFETY_KEYS`); the
        state (armed or not, timers) is kept."""
        for key in SAFETY_KEYS:
            if key in params:
                setattr(self, key, params[key])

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
