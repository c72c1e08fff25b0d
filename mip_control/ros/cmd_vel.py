"""The ``cmd_vel`` input of both controllers, taken by the control loop itself.

A controller uses one command per control period, whatever arrives. So ``cmd_vel`` is not
dispatched by the executor: :class:`CmdVelInbox` owns a subscription that no executor
sees, and the control step takes what is queued for it (at most the queue depth,
:data:`~mip_control.ros.qos.COMMAND_QOS`) just before it runs. A flood then costs the
loop nothing but the middleware's receive thread: a subscription on the executor would
queue an event per message in front of the next ``odom`` (two publishers at 10-14 kHz
stretch the 5 ms period to 330 ms gaps and drop the robot, and the queue drains for
seconds after the flood ends). Messages beyond the queue depth within one period are
replaced by the middleware unseen; :attr:`CmdVelInbox.counts` says how often the queue was
found full.

Each message is a Twist or a TwistStamped (``cmd_vel_stamped``), read from its bytes
(:func:`mip_control.ros.cdr.read_twist`). Dropped, counted and warned about: bytes that
are no such message, a value that is not finite, and a TwistStamped stamped further in
the past than ``cmd_vel_timeout`` or further in the future than ``stamp_tolerance``
against the node clock (a zero stamp is taken as the arrival time). Of the valid messages
of one period the newest wins; the others are counted as ``superseded``.
"""
from __future__ import annotations

from typing import Callable

from geometry_msgs.msg import Twist, TwistStamped
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

from mip_control.ros.cdr import CdrError, read_twist
from mip_control.ros.qos import COMMAND_QOS

__all__ = ['CmdVelInbox', 'COUNTS']

#: The keys of :attr:`CmdVelInbox.counts` (diagnostics ``cmd_vel_<key>``).
COUNTS = ('taken', 'used', 'superseded', 'full_queue', 'malformed', 'not_finite',
          'stale_stamp', 'future_stamp')


def _never_called(_msg) -> None:        # the subscription is on no executor
    raise AssertionError('cmd_vel is taken by the control loop, not by an executor')


class CmdVelInbox:
    """``cmd_vel`` of one controller, taken once per control period (module docstring).

    Parameters
    ----------
    node : Node
    component : {'linear.x', 'angular.z'} or None
        What the controller takes; ``None``: both, as ``(linear.x, angular.z)``.
    stamped : bool
        geometry_msgs/TwistStamped instead of Twist (``cmd_vel_stamped``).
    target : callable
        ``target(value, now) -> bool`` of the pure controller (False: not finite).
    timeout : callable
        The controller's ``cmd_vel_timeout`` now (s; 0: none), for stamped commands.
    tolerance_ns : int
        ``stamp_tolerance`` (ns): how far in the future a stamp may be.
    warn : callable
        Throttled warning for a dropped command (counts it).
    """

    def __init__(self, node: Node, component: str, stamped: bool,
                 target: Callable[[float, float], bool], timeout: Callable[[], float],
                 tolerance_ns: int, warn: Callable[..., None]):
        self.component, self.stamped = component, stamped
        self._target, self._timeout, self._tolerance_ns = target, timeout, tolerance_ns
        self._warn = warn
        self.depth = COMMAND_QOS.depth
        self.counts = dict.fromkeys(COUNTS, 0)
        self.kind = TwistStamped if stamped else Twist
        self.subscription = node.create_subscription(
            self.kind, 'cmd_vel', _never_called, COMMAND_QOS, raw=True,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        # executors (the events executor and the wait-set ones alike) dispatch what
        # node.subscriptions lists (rclpy 7: the node's _subscriptions): off that list,
        # the subscription only queues (and replaces) messages for take()
        node._subscriptions.remove(self.subscription)
        self._handle = self.subscription.handle

    def take(self, now: float, clock_ns: int) -> int:
        """Take what is queued: the newest valid command goes to the controller with time
        ``now`` (its time base, s) less its age. ``clock_ns``: the node clock, for stamps.
        Returns the number of messages taken."""
        counts = self.counts
        taken = valid = 0
        while taken < self.depth:
            got = self._handle.take_message(self.kind, True)
            if got is None:
                break
            taken += 1
            value = self._check(got[0], clock_ns)
            if value is not None:
                if valid:
                    counts['superseded'] += 1
                valid += 1
                latest = value
        if not taken:
            return 0
        counts['taken'] += taken
        if taken == self.depth:
            counts['full_queue'] += 1
            self._warn(f'cmd_vel: {self.depth} or more messages in one control period '
                       '(a flood): the newest is used, the rest dropped', cause='flood',
                       count=False)
        if valid:
            counts['used'] += 1
            value, age = latest
            self._target(value, now - age)
        return taken

    def _check(self, raw: bytes, clock_ns: int):
        """``(value, age s)`` of one message, or ``None`` (dropped, counted, warned)."""
        counts = self.counts
        try:
            fields = read_twist(raw, self.stamped)
        except CdrError as exc:
            counts['malformed'] += 1
            self._warn(f'cmd_vel: {exc}', cause='malformed')
            return None
        if self.component is None:
            value = fields.linear_x, fields.angular_z
            finite = value[0] - value[0] == 0.0 and value[1] - value[1] == 0.0
        else:
            value = fields.linear_x if self.component == 'linear.x' else fields.angular_z
            finite = value - value == 0.0                # False for NaN and inf
        if not finite:
            counts['not_finite'] += 1
            self._warn(f"cmd_vel.{self.component or 'linear.x/angular.z'} = {value} is not "
                       'finite: ignored', cause='not finite')
            return None
        age = 0.0
        stamp = fields.stamp_ns
        if stamp:                                        # None (Twist) or 0: arrival time
            timeout = self._timeout()
            age_ns = clock_ns - stamp
            if timeout > 0 and age_ns > timeout * 1e9:
                counts['stale_stamp'] += 1
                self._warn(f'cmd_vel stamped {stamp * 1e-9:.3f} s is {age_ns * 1e-9:.3f} s '
                           f'old on the clock (cmd_vel_timeout {timeout:g} s): dropped',
                           cause='stale stamp')
                return None
            if -age_ns > self._tolerance_ns:
                counts['future_stamp'] += 1
                self._warn(f'cmd_vel stamped {stamp * 1e-9:.3f} s is {-age_ns * 1e-9:.3f} s '
                           'ahead of the clock (more than stamp_tolerance): dropped',
                           cause='future stamp')
                return None
            age = max(0.0, age_ns * 1e-9)
        return value, age

    def diagnostics(self) -> dict[str, int]:
        """The counts as diagnostics values (``cmd_vel_<key>``)."""
        return {f'cmd_vel_{k}': n for k, n in self.counts.items()}

    def close(self) -> None:
        """Destroy the subscription (the node does not know it)."""
        self.subscription.destroy()
