"""Messages of the interface (``docs/interface.md``) built from the pure blocks' values
(and read back)."""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Twist, TwistStamped, WrenchStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState

from mip_control.conventions import WHEEL_JOINTS, quaternion_yaw_pitch

__all__ = ['odometry', 'wheel_message', 'push_message', 'stamp_msg', 'cmd_vel_message']


def stamp_msg(stamp_ns: int, msg_stamp) -> None:
    """Set a ``builtin_interfaces/Time`` from nanoseconds (in place)."""
    msg_stamp.sec, msg_stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)


def cmd_vel_message(speed: float, yaw_rate: float, stamp=None, frame_id: str = 'base_link'):
    """``cmd_vel``: a Twist, or with ``stamp`` (a ``builtin_interfaces/Time``) a
    TwistStamped in ``frame_id``."""
    if stamp is None:
        msg = twist = Twist()
    else:
        msg = TwistStamped()
        msg.header.stamp, msg.header.frame_id = stamp, frame_id
        twist = msg.twist
    twist.linear.x, twist.angular.z = float(speed), float(yaw_rate)
    return msg


def odometry(stamp_ns: int, X: float, Y: float, delta: float, phi: float, x_dot: float,
             phi_dot: float, delta_dot: float, pose_covariance=None,
             twist_covariance=None, out: Odometry | None = None) -> Odometry:
    """``odom`` layout (``docs/interface.md``): frame odom, child base_link, pose (X, Y,
    q(yaw, pitch)), twist in base_link (linear.x, angular.y pitch rate, angular.z yaw rate).

    Covariances are 36 floats row-major (a 6x6 array or a flat sequence). ``out``: a
    message made by this function before, filled again in place (a node's one message per
    topic: building a nested message costs more than filling it).
    """
    msg = out
    if msg is None:
        msg = Odometry()
        msg.header.frame_id = 'odom'
        msg.child_frame_id = 'base_link'
    stamp_msg(stamp_ns, msg.header.stamp)
    pose = msg.pose.pose
    pose.position.x, pose.position.y = float(X), float(Y)
    q = pose.orientation
    q.x, q.y, q.z, q.w = quaternion_yaw_pitch(delta, phi)
    twist = msg.twist.twist
    twist.linear.x = float(x_dot)
    twist.angular.y = float(phi_dot)
    twist.angular.z = float(delta_dot)
    if pose_covariance is not None:
        msg.pose.covariance = np.ravel(pose_covariance)
    if twist_covariance is not None:
        msg.twist.covariance = np.ravel(twist_covariance)
    return msg


def wheel_message(stamp, left: float, right: float, out: JointState | None = None
                  ) -> JointState:
    """Per-wheel ``effort`` [left, right] (``wheel_cmd`` / ``steering_cmd``), frame base_link;
    ``out``: one made here before, filled again in place."""
    if out is None:
        out = JointState(name=list(WHEEL_JOINTS))
        out.header.frame_id = 'base_link'
    out.header.stamp = stamp
    out.effort = [float(left), float(right)]
    return out


def push_message(stamp, push) -> WrenchStamped:
    """``disturbance`` for a scenario push ``(force_x N, torque_y, torque_z N m)``."""
    w = WrenchStamped()
    w.header.stamp = stamp
    w.header.frame_id = 'base_link'
    w.wrench.force.x, w.wrench.torque.y, w.wrench.torque.z = (float(v) for v in push)
    return w
