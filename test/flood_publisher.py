"""A cmd_vel flood for the fault tests: ``python flood_publisher.py SECONDS [SPEED [TOPIC]]``.

Publishes one pre-serialised Twist (linear.x = SPEED) on TOPIC (``cmd_vel``) as fast as
rclpy goes, for SECONDS after two subscribers matched (at most 5 s of waiting), on the
environment's domain; prints ``<count> <seconds>`` when done. Two of them keep the two
cores of the test machine busy too (as two busy loops would).
"""
from __future__ import annotations

import sys
import time

import rclpy
from geometry_msgs.msg import Twist
from rclpy.serialization import serialize_message

from mip_control.ros.qos import COMMAND_QOS


def main() -> None:
    seconds = float(sys.argv[1])
    speed = float(sys.argv[2]) if len(sys.argv) > 2 else 0.0
    topic = sys.argv[3] if len(sys.argv) > 3 else 'cmd_vel'
    rclpy.init()
    node = rclpy.create_node('cmd_vel_flood')
    pub = node.create_publisher(Twist, topic, COMMAND_QOS)
    msg = Twist()
    msg.linear.x = speed
    raw = serialize_message(msg)
    deadline = time.monotonic() + 5.0
    while (topic == 'cmd_vel' and pub.get_subscription_count() < 2
           and time.monotonic() < deadline):
        time.sleep(0.01)
    print('matched', flush=True)
    start = time.monotonic()
    end, n = start + seconds, 0
    while time.monotonic() < end:
        for _ in range(100):
            pub.publish(raw)
        n += 100
    print(n, time.monotonic() - start, flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
