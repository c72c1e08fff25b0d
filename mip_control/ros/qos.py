"""QoS profiles of the project's topics, matched on both ends.

The rclpy profiles of the profile names of :data:`mip_control.conventions.interface.QOS`
(``docs/interface.md``); :func:`topic_qos` gives a topic's.
"""
from __future__ import annotations

from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

from mip_control.conventions.interface import topic

__all__ = ['SENSOR_QOS', 'COMMAND_QOS', 'CLOCK_QOS', 'DIAGNOSTICS_DEPTH', 'PROFILES',
           'topic_qos']

#: imu, joint_states, ground_truth/odom: best effort, as sensor streams are.
SENSOR_QOS = qos_profile_sensor_data
#: odom, steering_cmd, wheel_cmd, cmd_vel: reliable, small queue.
COMMAND_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
#: clock, as plant_sim publishes it: reliable (rclpy's time source subscribes best effort,
#: depth 1, which a reliable publisher serves; mip record subscribes reliable).
CLOCK_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       history=HistoryPolicy.KEEP_LAST)
DIAGNOSTICS_DEPTH = 10
#: The profile of each name of the interface table.
PROFILES = {'sensor': SENSOR_QOS, 'command': COMMAND_QOS, 'clock': CLOCK_QOS,
            'time_source': QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),
            'default': QoSProfile(depth=DIAGNOSTICS_DEPTH), 'tf': QoSProfile(depth=100)}


def topic_qos(name: str) -> QoSProfile:
    """The profile the interface gives the publishers of topic ``name`` (``KeyError`` for
    another topic)."""
    return PROFILES[topic(name).qos]
