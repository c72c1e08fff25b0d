"""RViz pictures of the robot: ``robot_markers`` (visualization_msgs/MarkerArray, frame
``odom``) and the ``odom -> base_link`` transform, from the true state.

The markers place the body and both wheels (each with a spoke, so the rolling shows)
in ``odom`` themselves, so RViz shows the robot without any TF; the transform is for a
full ROS install, where ``tf2_msgs`` exists (:data:`TFMessage` is ``None`` where it does
not, as in the pip environment). Sizes and frames: :mod:`mip_control.view.geometry`.
"""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import TransformStamped
from visualization_msgs.msg import Marker, MarkerArray

from mip_control.view.geometry import (
    COLORS,
    ONTO_AXLE,
    WHEEL_FRAMES,
    RobotGeometry,
    base_pose,
    parts_in_odom,
    quaternion_multiply,
    rotate,
)

try:                                   # a full ROS 2 install; not on PyPI
    from tf2_msgs.msg import TFMessage
except ImportError:
    TFMessage = None

__all__ = ['TFMessage', 'NAMESPACE', 'robot_markers', 'odom_transform', 'MarkerPublisher']

NAMESPACE = 'mip_balance'


def _marker(stamp, mid: int, kind: int, part: str, position, orientation, scale) -> Marker:
    m = Marker()
    m.header.stamp = stamp
    m.header.frame_id = 'odom'
    m.ns, m.id, m.type, m.action = NAMESPACE, mid, kind, Marker.ADD
    p, q = m.pose.position, m.pose.orientation
    p.x, p.y, p.z = (float(v) for v in position)
    q.x, q.y, q.z, q.w = (float(v) for v in orientation)
    m.scale.x, m.scale.y, m.scale.z = (float(v) for v in scale)
    m.color.r, m.color.g, m.color.b = COLORS[part]
    m.color.a = 1.0
    return m


def robot_markers(geometry: RobotGeometry, stamp, X: float, Y: float, yaw: float,
                  pitch: float, distance: float) -> MarkerArray:
    """Body (id 0), wheels (1, 2) and their spokes (3, 4) at this state, in ``odom``;
    ``distance`` rolled turns the wheels (:func:`~mip_control.view.geometry.parts_in_odom`)."""
    g, r = geometry, geometry.wheel_radius
    parts = parts_in_odom(g, X, Y, yaw, pitch, distance)
    out = [_marker(stamp, 0, Marker.CUBE, 'body', *parts['body'], g.body_size)]
    for i, frame in enumerate(WHEEL_FRAMES):
        centre, q = parts[frame]
        out.append(_marker(stamp, 1 + i, Marker.CYLINDER, 'wheel', centre,
                           quaternion_multiply(q, ONTO_AXLE), (2 * r, 2 * r, g.wheel_width)))
        spoke = np.asarray(centre) + rotate(q, g.spoke_center)
        out.append(_marker(stamp, 3 + i, Marker.CUBE, 'spoke', spoke, q, g.spoke_size))
    return MarkerArray(markers=out)


def odom_transform(geometry: RobotGeometry, stamp, X: float, Y: float, yaw: float,
                   pitch: float) -> TransformStamped:
    """``odom -> base_link`` (the axle centre, :func:`~mip_control.view.geometry.base_pose`)."""
    (x, y, z), (qx, qy, qz, qw) = base_pose(geometry, X, Y, yaw, pitch)
    tf = TransformStamped()
    tf.header.stamp = stamp
    tf.header.frame_id, tf.child_frame_id = 'odom', 'base_link'
    t, q = tf.transform.translation, tf.transform.rotation
    t.x, t.y, t.z = float(x), float(y), float(z)
    q.x, q.y, q.z, q.w = (float(v) for v in (qx, qy, qz, qw))
    return tf


class MarkerPublisher:
    """``robot_markers`` (and ``tf`` where :data:`TFMessage` exists) of a node, at most
    ``rate`` per second of the stamps it is given (plant_sim's ``publish_markers``)."""

    def __init__(self, node, geometry: RobotGeometry, rate: float = 30.0):
        self.geometry = geometry
        self.period_ns = int(1e9 / rate)
        self.last_ns = None
        self.markers = node.create_publisher(MarkerArray, 'robot_markers', 10)
        self.tf = None if TFMessage is None else node.create_publisher(TFMessage, 'tf', 100)

    def publish(self, stamp, t_ns: int, X: float, Y: float, yaw: float, pitch: float,
                distance: float) -> None:
        """Publish this state unless the last one is less than a period older."""
        if self.last_ns is not None and 0 <= t_ns - self.last_ns < self.period_ns:
            return
        self.last_ns = t_ns
        self.markers.publish(robot_markers(self.geometry, stamp, X, Y, yaw, pitch, distance))
        if self.tf is not None:
            self.tf.publish(TFMessage(transforms=[odom_transform(self.geometry, stamp, X, Y,
                                                                 yaw, pitch)]))
