"""The ``cmd_vel`` input of both controllers: Twist or TwistStamped, NaN dropped."""
from __future__ import annotations

from typing import Callable

from geometry_msgs.msg import Twist, TwistStamped
from rclpy.node import Node

from mip_control.ros.qos import COMMAND_QOS

__all__ = ['subscribe_cmd_vel']


def subscribe_cmd_vel(node: Node, component: str, stamped: bool,
                      target: Callable[[float, float], bool], now: Callable[[], float],
                      warn: Callable[[str], None]):
    """Subscribe ``cmd_vel`` and hand one component to a controller.

    Parameters
    ----------
    component : {'linear.x', 'angular.z'}
    stamped : bool
        geometry_msgs/TwistStamped instead of Twist (``cmd_vel_stamped``).
    target : callable
        ``target(value, now) -> bool`` of the pure controller (False: not finite).
    now : callable
        The controller's time base at reception (its last odom stamp).
    warn : callable
        Throttled warning for a dropped (non-finite) command.
    """
    group, axis = component.split('.')

    def on_twist(twist):
        value = getattr(getattr(twist, group), axis)
        if not target(value, now()):
            warn(f'cmd_vel.{component} = {value} is not finite: ignored')

    if stamped:
        return node.create_subscription(TwistStamped, 'cmd_vel', lambda m: on_twist(m.twist),
                                        COMMAND_QOS)
    return node.create_subscription(Twist, 'cmd_vel', on_twist, COMMAND_QOS)
