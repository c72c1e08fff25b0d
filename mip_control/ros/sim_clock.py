"""A node's sim time, guarded: ``/clock`` messages that cannot be right are dropped.

rclpy's time source subscribes ``/clock`` itself when ``use_sim_time`` is true and sets
the node clock from every message. :func:`guard_sim_clock` puts a
:class:`~mip_control.control.time_line.TimeLine` in front of it: the time source's
subscription keeps its topic and QoS, but its callback first asks the time line, and a
message further than ``stamp_tolerance`` from the clock (an hour ahead, ten seconds back)
is dropped and counted unless it starts a consistent new time line (a restarted
simulation). ``use_sim_time`` itself cannot change at run time
(:class:`~mip_control.ros.parameters.ParameterTable` refuses it), so the guarded
subscription is the node's only one for its life.
"""
from __future__ import annotations

from typing import Callable

from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from mip_control.control.time_line import TimeLine

__all__ = ['ClockGuard', 'guard_sim_clock', 'clock_values']


class ClockGuard:
    """The guarded ``/clock`` callback of one node (:func:`guard_sim_clock`).

    Attributes
    ----------
    time_line : TimeLine
        What was believed and dropped.
    """

    def __init__(self, node: Node, subscription, tolerance_ns: int,
                 warn: Callable[..., None]):
        self.node = node
        self.time_line = TimeLine(tolerance_ns)
        self._set = subscription.callback           # the time source's: sets the clock
        self._warn = warn
        subscription.callback = self._on_clock

    def _on_clock(self, msg: Clock) -> None:
        t = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
        verdict = self.time_line.check(t)
        if verdict == 'ok':
            self._set(msg)
            return
        if verdict == 'restart':
            self.node.get_logger().warning(
                f'/clock: a new time line from {t * 1e-9:.3f} s (the simulation restarted); '
                'the clock follows it')
            self._set(msg)
            return
        line = self.time_line
        where = 'ahead of' if verdict == 'future' else 'behind'
        self._warn(f'/clock: {t * 1e-9:.3f} s is {abs(t - line.last) * 1e-9:.3f} s {where} '
                   f'the clock ({line.last * 1e-9:.3f} s; more than stamp_tolerance): dropped',
                   cause=f'clock {verdict}')

    def diagnostics(self) -> dict[str, int]:
        """``dropped_clock_future``, ``dropped_clock_past``, ``clock_restarts``."""
        line = self.time_line
        return {'dropped_clock_future': line.dropped['future'],
                'dropped_clock_past': line.dropped['past'], 'clock_restarts': line.restarts}


def guard_sim_clock(node: Node, tolerance_ns: int, warn: Callable[..., None]
                    ) -> ClockGuard | None:
    """Guard the ``/clock`` subscription of ``node``'s time source (module docstring);
    ``None`` when the node is not on sim time (it has no such subscription)."""
    if not node.get_parameter('use_sim_time').value:
        return None
    for sub in node.subscriptions:
        if sub.msg_type is Clock:
            return ClockGuard(node, sub, tolerance_ns, warn)
    return None


def clock_values(guard: ClockGuard | None) -> dict[str, int]:
    """The diagnostics values of a guard (zeros for a node not on sim time)."""
    if guard is None:
        return {'dropped_clock_future': 0, 'dropped_clock_past': 0, 'clock_restarts': 0}
    return guard.diagnostics()
