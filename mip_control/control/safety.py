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
SAFETY_KEYS = ('tip_over_angle', 'arm_max_angle', 'arm_max_pitch_std', 'auto_arm',
               'arm_hold_angle', 'arm_hold_time', 'saturation_timeout', 'soft_start_time')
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
    (``auto_arm``) -- either only on a converged estimate, pitch std at most
    ``arm_max_pitch_std`` (a (re-)initialised estimator starts at its prior std and comes
    below it after a few tenths of a second of consistent samples). An explicit disarm
    holds: automatic arming resumes only after an explicit arm. Disarms when
    ``|phi| > tip_over_angle`` (state TIPPED), when the balance command stays saturated for
    ``saturation_timeout`` or when the estimate is stale. After arming, the output limit
    ramps from 0 to full over ``soft_start_time`` while the body is within
    ``arm_hold_angle`` of upright; further out the full limit is given at once (limiting a
    robot that is already falling would only drop it).

    Every change of state is kept in :attr:`events` as ``(time, state, reason)``, so the
    node logs it once.
    """

    tip_over_angle: float = _D['tip_over_angle']
    arm_max_angle: float = _D['arm_max_angle']
    arm_max_pitch_std: float = _D['arm_max_pitch_std']
    auto_arm: bool = _D['auto_arm']
    arm_hold_angle: float = _D['arm_hold_angle']
    arm_hold_time: float = _D['arm_hold_time']
    saturation_timeout: float = _D['saturation_timeout']
    soft_start_time: float = _D['soft_start_time']
    state: SafetyState = SafetyState.DISARMED
    reason: str = 'start-up'
    armed_at: float | None = None
    held_disarmed: bool = False
    events: list = field(default_factory=list, repr=False)
    _upright_since: float | None = field(default=None, repr=False)
    _saturated_since: float | None = field(default=None, repr=False)

    def configure(self, params) -> None:
        """Take the thresholds of a parameter snapshot (keys :data:`SAFETY_KEYS`); the
        state (armed or not, timers) is kept."""
        for key in SAFETY_KEYS:
            if key in params:
                setattr(self, key, params[key])

    def _converged(self, pitch_std: float | None) -> bool:
        return pitch_std is None or pitch_std <= self.arm_max_pitch_std

    def request_arm(self, arm: bool, phi: float | None, now: float,
                    pitch_std: float | None = None) -> tuple[bool, str]:
        """Service request; returns ``(success, message)``."""
        if not arm:
            self.held_disarmed = True
            self._disarm(SafetyState.DISARMED, 'disarm requested', now)
            return True, 'disarmed (automatic arming off until the next arm request)'
        self.held_disarmed = False
        if phi is None:
            return False, 'no state estimate yet'
        if abs(phi) >= self.arm_max_angle:
            return False, (f'pitch {phi:.3f} rad is beyond arm_max_angle '
                           f'{self.arm_max_angle:.3f} rad')
        if not self._converged(pitch_std):
            return False, (f'state estimate not converged (pitch std {pitch_std:.4f} rad > '
                           f'arm_max_pitch_std {self.arm_max_pitch_std:.4f} rad)')
        if self.state is not SafetyState.ARMED:
            self._arm(now, 'armed on request')
        return True, 'armed'

    def _arm(self, now, reason):
        self.state = SafetyState.ARMED
        self.reason = reason
        self.armed_at = now
        self._saturated_since = None
        self.events.append((now, self.state, reason))

    def _disarm(self, state, reason, now):
        changed = state is not self.state or reason != self.reason
        self.state = state
        self.reason = reason
        self.armed_at = None
        self._upright_since = None
        self._saturated_since = None
        if changed:
            self.events.append((now, state, reason))

    def restart(self, now: float, reason: str) -> None:
        """The time base started over (a restarted plant): disarm, forget the timers."""
        self._disarm(SafetyState.DISARMED, reason, now)

    def update(self, phi: float, now: float, stale: bool,
               pitch_std: float | None = None) -> SafetyState:
        """Supervise one period given the pitch estimate (and its std, for arming)."""
        if self.state is SafetyState.ARMED:
            if abs(phi) > self.tip_over_angle:
                self._disarm(SafetyState.TIPPED, f'tipped over (|pitch| {abs(phi):.2f} rad)',
                             now)
            elif stale:
                self._disarm(SafetyState.DISARMED, 'state estimate stale', now)
        elif self.auto_arm and not stale and not self.held_disarmed:
            if abs(phi) < self.arm_hold_angle and self._converged(pitch_std):
                if self._upright_since is None:
                    self._upright_since = now
                elif now - self._upright_since >= self.arm_hold_time:
                    self._arm(now, f'armed: held upright for {self.arm_hold_time:g} s')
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
                         f'saturated for more than {self.saturation_timeout:.2f} s', now)
