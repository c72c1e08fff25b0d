"""QoS profiles of the project's topics (SPEC.md), matched on both ends."""
from __future__ import annotations

from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

__all__ = ['SENSOR_QOS', 'COMMAND_QOS', 'CLOCK_QOS', 'DIAGNOSTICS_DEPTH']

#: imu, joint_states, ground_truth/odom: best effort, as sensor streams are.
SENSOR_QOS = qos_profile_sensor_data
#: odom, steering_cmd, wheel_cmd, cmd_vel: reliable, small queue.
COMMAND_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
#: clock: reliable (rclpy's time source subscribes to /clock with a reliable profile).
CLOCK_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       history=HistoryPolicy.KEEP_LAST)
DIAGNOSTICS_DEPTH = 10
