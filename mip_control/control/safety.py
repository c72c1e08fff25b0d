"""The balance controller's safety state machine: arming, tip-over, saturation, staleness.

No rclpy. Every method takes the time explicitly (seconds on the controller's clock).
The thresholds' defaults are those of the balance_controller table
(:data:`mip_control.parameters.tables.BALANCE_CONTROLLER`). One monitor supervises one
robot (floats and bools) or, with ``robots=N``, a batch (every input and the state
``(N,)`` arrays, each decision a mask; :mod:`mip_control.control.ops`): the same lines.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from mip_control.control.ops import namespace
from mip_control.parameters.spec import defaults
from mip_control.parameters.tables import BALANCE_CONTROLLER

__all__ = ['SAFETY_KEYS', 'SafetyState', 'SafetyMonitor', 'STATE_CODES']

#: The balance_controller parameters the safety monitor reads.
SAFETY_KEYS = ('tip_over_angle', 'arm_max_angle', 'arm_max_pitch_std', 'auto_arm',
               'arm_hold_angle', 'arm_hold_time', 'saturation_timeout', 'soft_start_time',
               'soft_start_angle')
_D = defaults(BALANCE_CONTROLLER)


class SafetyState(enum.Enum):
    """Arming state of the balance controller."""

    DISARMED = 'disarmed'
    ARMED = 'armed'
    TIPPED = 'tipped'


#: The states by code: a batch keeps each robot's state as an integer code.
STATE_CODES = (SafetyState.DISARMED, SafetyState.ARMED, SafetyState.TIPPED)
_DISARMED, _ARMED, _TIPPED = range(3)
_NONE = math.nan                        # no time yet (arming, upright hold, saturation)


@dataclass
class SafetyMonitor:
    """Arming, tip-over, saturation and staleness supervision with a soft start.

    Disarmed at start. Arms on :meth:`request_arm` (if ``|phi| < arm_max_angle``) or
    automatically when held within ``arm_hold_angle`` of upright for ``arm_hold_time``
    (``auto_arm``) -- either only on a converged estimate, pitch std at most
    ``arm_max_pitch_std`` (a (re-)initialised estimator starts at its prior std and comes
    below it after a few tenths of a second of consistent samples), and where the balance
    controller says it is ``ready`` (a trim still learning at rest is not:
    ``compensation.trim_at_rest``). An explicit disarm
    holds: automatic arming resumes only after an explicit arm. Automatic arming needs a
    fresh estimate too (``fresh``: recent on the node clock): while the cause of a
    staleness disarm persists, the hold does not even start, so after a fault the robot
    re-arms at the earliest ``arm_hold_time`` after the first fresh, converged, upright
    sample. Disarms when
    ``|phi| > tip_over_angle`` (state TIPPED), when the balance command stays saturated for
    ``saturation_timeout`` or when the estimate is stale. After arming, the output limit
    ramps from 0 to full over ``soft_start_time`` while the body is within
    ``soft_start_angle`` (0: ``arm_hold_angle``) of upright; further out the full limit is
    given at once (limiting a robot that is already falling would only drop it).

    Every change of state is kept in :attr:`events` as ``(time, state, reason)``, so the
    node logs it once (one robot; a batch keeps no reasons: :attr:`state` is then the
    array of codes of :data:`STATE_CODES`).
    """

    tip_over_angle: float = _D['tip_over_angle']
    arm_max_angle: float = _D['arm_max_angle']
    arm_max_pitch_std: float = _D['arm_max_pitch_std']
    auto_arm: bool = _D['auto_arm']
    arm_hold_angle: float = _D['arm_hold_angle']
    arm_hold_time: float = _D['arm_hold_time']
    saturation_timeout: float = _D['saturation_timeout']
    soft_start_time: float = _D['soft_start_time']
    soft_start_angle: float = _D['soft_start_angle']
    robots: int | None = None
    reason: str = 'start-up'
    events: list = field(default_factory=list, repr=False)

    def __post_init__(self):
        self.xp = namespace(self.robots)
        batch = self.robots is not None
        self.code = np.zeros(self.robots, int) if batch else _DISARMED
        self.held_disarmed = np.zeros(self.robots, bool) if batch else False
        self.armed_at = np.full(self.robots, _NONE) if batch else _NONE
        self._upright_since = self.armed_at + 0.0
        self._saturated_since = self.armed_at + 0.0

    @property
    def state(self):
        """The :class:`SafetyState` (one robot) or the codes of :data:`STATE_CODES`."""
        return self.code if self.xp.batch else STATE_CODES[self.code]

    @property
    def armed(self):
        """True where armed."""
        return self.code == _ARMED

    def configure(self, params) -> None:
        """Take the thresholds of a parameter snapshot (keys :data:`SAFETY_KEYS`); the
        state (armed or not, timers) is kept."""
        for key in SAFETY_KEYS:
            if key in params:
                setattr(self, key, params[key])

    def _converged(self, pitch_std):
        return True if pitch_std is None else pitch_std <= self.arm_max_pitch_std

    def request_arm(self, arm: bool, phi, now: float, pitch_std=None, robots=None,
                    ready=True, waiting: str = ''):
        """Service request; returns ``(success, message)``.

        ``robots``: which robots of a batch ask (a mask; default all); their success is
        a mask and the message empty. ``ready``: False (where) the controller still waits
        at rest (the trim learning, ``compensation.trim_at_rest``), ``waiting`` then says
        why.
        """
        xp = self.xp
        asking = True if robots is None else robots
        if not arm:
            self.held_disarmed = xp.where(asking, True, self.held_disarmed)
            self._disarm(asking, _DISARMED, 'disarm requested', now)
            return asking, 'disarmed (automatic arming off until the next arm request)'
        self.held_disarmed = xp.where(asking, False, self.held_disarmed)
        if phi is None:
            return xp.where(asking, False, False), 'no state estimate yet'
        beyond = xp.abs(phi) >= self.arm_max_angle
        converged = self._converged(pitch_std)
        ok = asking & xp.not_(beyond) & converged & (ready | self.armed)
        self._arm(ok & xp.not_(self.armed), now, 'armed on request')
        if xp.batch or ok:
            return ok, ('' if xp.batch else 'armed')
        if beyond:
            return False, (f'pitch {phi:.3f} rad is beyond arm_max_angle '
                           f'{self.arm_max_angle:.3f} rad')
        if not converged:
            return False, (f'state estimate not converged (pitch std {pitch_std:.4f} rad > '
                           f'arm_max_pitch_std {self.arm_max_pitch_std:.4f} rad)')
        return False, waiting

    def _note(self, state: int, reason, now) -> None:
        if self.xp.batch:
            return
        reason = reason() if callable(reason) else reason
        changed = state != self.code or reason != self.reason
        self.reason = reason
        if changed:
            self.events.append((now, STATE_CODES[state], reason))

    def _arm(self, mask, now, reason):
        if not self.xp.any(mask):
            return
        self._note(_ARMED, reason, now)
        self.xp.assign(self, mask, code=_ARMED, armed_at=now, _saturated_since=_NONE)

    def _disarm(self, mask, state, reason, now):
        if not self.xp.any(mask):
            return
        self._note(state, reason, now)
        self.xp.assign(self, mask, code=state, armed_at=_NONE, _upright_since=_NONE,
                       _saturated_since=_NONE)

    def restart(self, now: float, reason: str) -> None:
        """The time base started over (a restarted plant): disarm, forget the timers."""
        self._disarm(True, _DISARMED, reason, now)

    def update(self, phi, now: float, stale: bool, pitch_std=None, fresh: bool = True,
               ready=True):
        """Supervise one period given the pitch estimate (and its std, for arming);
        ``fresh``: the estimate is recent on the node clock (else no automatic arming);
        ``ready``: as for :meth:`request_arm` (automatic arming waits for it too)."""
        xp = self.xp
        armed = self.armed
        tipped = armed & (xp.abs(phi) > self.tip_over_angle)
        self._disarm(tipped, _TIPPED, lambda: f'tipped over (|pitch| {abs(phi):.2f} rad)', now)
        if stale:
            self._disarm(armed & xp.not_(tipped), _DISARMED, 'state estimate stale', now)
        if stale or not fresh:                   # the hold starts again on fresh samples
            self._upright_since = xp.where(xp.not_(self.armed), _NONE, self._upright_since)
        elif self.auto_arm:
            waiting = xp.not_(armed) & xp.not_(self.held_disarmed)
            if xp.any(waiting):
                upright = waiting & (xp.abs(phi) < self.arm_hold_angle) \
                    & self._converged(pitch_std)
                since = self._upright_since
                new = upright & xp.isnan(since)
                due = upright & (now - since >= self.arm_hold_time) & ready
                self._upright_since = xp.where(new, now, xp.where(
                    waiting & xp.not_(upright), _NONE, since))
                self._arm(due, now, f'armed: held upright for {self.arm_hold_time:g} s')
        return self.state

    def limit_scale(self, now: float, phi=0.0):
        """Fraction of the actuator limit available (soft start), 0 when not armed."""
        xp = self.xp
        if self.soft_start_time <= 0:
            return xp.where(self.armed, 1.0, 0.0)
        ramp = xp.minimum(1.0, xp.maximum(0.0, (now - self.armed_at) / self.soft_start_time))
        band = self.soft_start_angle if self.soft_start_angle > 0 else self.arm_hold_angle
        scale = xp.where(xp.abs(phi) > band, 1.0, ramp)
        return xp.where(self.armed, scale, 0.0)

    def report_saturation(self, saturated, now: float):
        """Disarm after ``saturation_timeout`` of continuous balance saturation."""
        xp = self.xp
        on = self.armed & saturated
        since = xp.where(on, xp.where(xp.isnan(self._saturated_since), now,
                                      self._saturated_since), _NONE)
        self._saturated_since = since
        self._disarm(on & (now - since > self.saturation_timeout), _DISARMED,
                     f'saturated for more than {self.saturation_timeout:.2f} s', now)
