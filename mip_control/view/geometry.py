"""The drawn robot: sizes from the model's parameters, and its frames (REP-103/105; no rclpy).

Sizes: two wheels of radius ``r`` (``model.wheel_radius``) at ``+-D/2`` (``model.track``)
on the axle; the body a box from the axle up to ``2 L`` (``model.center_of_mass_height``:
a uniform body has its centre of mass at mid-height, as document 003 models its rider, a
cylinder of height 2L), as wide as the track less the wheels and ``2 r`` deep (at most
``D/2``). The documents give no body shape beyond these three lengths: the box is a
picture, not a model.

Frames: ``base_link`` at the axle centre, ``r`` above the ground, oriented
``q(yaw, pitch)`` in ``odom`` (:func:`~mip_control.conventions.quaternion_yaw_pitch`);
``left_wheel`` and ``right_wheel`` at ``(0, +-D/2, 0)`` in ``base_link``, turned about
``y`` by the joint angle (relative to the chassis, as ``docs/interface.md`` gives it). The Foxglove
scene, the RViz markers, the URDF and the animation all draw this one description.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mip_control.conventions import WHEEL_JOINTS, chassis_wheel_angles, quaternion_yaw_pitch

__all__ = ['RobotGeometry', 'Pose', 'WHEEL_FRAMES', 'COLORS', 'ONTO_AXLE', 'base_pose',
           'wheel_poses',
           'wheel_joint_angles', 'quaternion_multiply', 'rotate', 'parts_in_odom',
           'side_outline']

#: Wheel link/frame names, in the order of :data:`~mip_control.conventions.WHEEL_JOINTS`.
WHEEL_FRAMES = ('left_wheel', 'right_wheel')

#: RGB of the drawn parts, the same in every view.
COLORS = {'body': (0.15, 0.45, 0.85), 'wheel': (0.12, 0.12, 0.12), 'spoke': (0.95, 0.85, 0.2)}

#: Turns a cylinder's axis (its z) onto the axle (y): the tyre's rotation in its wheel frame.
ONTO_AXLE = (math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4))

#: ``((x, y, z), (qx, qy, qz, qw))``: a child frame's translation and rotation in its parent.
Pose = tuple[tuple[float, float, float], tuple[float, float, float, float]]


@dataclass(frozen=True)
class RobotGeometry:
    """Lengths of the drawn robot (m); see the module docstring."""

    wheel_radius: float
    track: float
    body_height: float
    body_width: float
    body_depth: float
    wheel_width: float

    @classmethod
    def from_model(cls, model) -> 'RobotGeometry':
        """The geometry of a :class:`~mip_control.models.base.PlantModel` (r, D, L)."""
        r, D = float(model.wheel_radius), float(model.track)
        height = 2.0 * float(model.center_of_mass_height)
        w = min(0.3 * r, D / 6)
        return cls(r, D, height, D - 2 * w, min(2 * r, D / 2), w)

    @property
    def body_center(self) -> tuple[float, float, float]:
        """Centre of the body box in ``base_link``."""
        return (0.0, 0.0, self.body_height / 2)

    @property
    def body_size(self) -> tuple[float, float, float]:
        """Body box (depth along x, width along y, height along z)."""
        return (self.body_depth, self.body_width, self.body_height)

    def wheel_offset(self, index: int) -> tuple[float, float, float]:
        """Wheel centre in ``base_link``: index 0 left (+y), 1 right (-y)."""
        return (0.0, (0.5 if index == 0 else -0.5) * self.track, 0.0)

    @property
    def spoke_center(self) -> tuple[float, float, float]:
        """Centre of the spoke (a thin box that shows the wheel turning) in its wheel frame."""
        return (0.0, 0.0, 0.5 * self.wheel_radius)

    @property
    def spoke_size(self) -> tuple[float, float, float]:
        """The spoke box (x, y, z), a little wider than the tyre."""
        return (0.15 * self.wheel_radius, 1.1 * self.wheel_width, 0.9 * self.wheel_radius)

    @property
    def grid_spacing(self) -> float:
        """Spacing of the drawn ground grid: 0.5 m for a small robot, 1 m for a tall one."""
        return 0.5 if self.body_height < 1.0 else 1.0


def _about_y(angle: float) -> tuple[float, float, float, float]:
    return (0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2))


def base_pose(geometry: RobotGeometry, X: float, Y: float, yaw: float, pitch: float) -> Pose:
    """``odom -> base_link``: the axle centre at ``(X, Y, r)``, turned by yaw then pitch."""
    return ((float(X), float(Y), geometry.wheel_radius), quaternion_yaw_pitch(yaw, pitch))


def wheel_poses(geometry: RobotGeometry, left: float, right: float) -> dict[str, Pose]:
    """``base_link -> left_wheel, right_wheel`` for joint angles ``left``, ``right`` (rad)."""
    return {frame: (geometry.wheel_offset(i), _about_y(angle))
            for i, (frame, angle) in enumerate(zip(WHEEL_FRAMES, (left, right)))}


def wheel_joint_angles(geometry: RobotGeometry, distance: float, yaw: float,
                       pitch: float) -> dict[str, float]:
    """Joint angles ``{left_wheel_joint, right_wheel_joint}`` of a robot that rolled
    ``distance`` and turned ``yaw`` from the start without slipping (what the plant's
    encoders measure, before quantisation)."""
    state = np.array([distance, 0.0, pitch, 0.0, yaw, 0.0])
    angles = chassis_wheel_angles(state, geometry.wheel_radius, geometry.track)
    return {j: float(a) for j, a in zip(WHEEL_JOINTS, angles)}


def quaternion_multiply(a, b) -> tuple[float, float, float, float]:
    """Hamilton product ``a * b`` of ``(x, y, z, w)`` quaternions (rotate by b, then a)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def rotate(q, v) -> np.ndarray:
    """``v`` turned by the unit quaternion ``q = (x, y, z, w)``."""
    u, w = np.asarray(q[:3], float), float(q[3])
    v = np.asarray(v, float)
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def parts_in_odom(geometry: RobotGeometry, X: float, Y: float, yaw: float, pitch: float,
                  distance: float) -> dict[str, Pose]:
    """Poses in ``odom`` of the body box's centre (``'body'``) and of each wheel frame
    (turned by its joint angle, :func:`wheel_joint_angles`): what a picture without TF
    needs."""
    (axle, q) = base_pose(geometry, X, Y, yaw, pitch)
    out = {'body': (tuple(np.asarray(axle) + rotate(q, geometry.body_center)), q)}
    joints = wheel_joint_angles(geometry, distance, yaw, pitch)
    for frame, (offset, turn) in wheel_poses(geometry, *joints.values()).items():
        out[frame] = (tuple(np.asarray(axle) + rotate(q, offset)), quaternion_multiply(q, turn))
    return out


def side_outline(geometry: RobotGeometry, distance: float, pitch: float) -> np.ndarray:
    """The body seen from the side: the corners ``(forward distance, height)`` of the box,
    shape (4, 2), for the axle at ``distance``; leaning forward (``pitch > 0``) moves its
    top forward."""
    d, h = geometry.body_depth / 2, geometry.body_height
    corners = np.array([[-d, 0.0], [d, 0.0], [d, h], [-d, h]])
    c, s = math.cos(pitch), math.sin(pitch)
    x = distance + corners[:, 0] * c + corners[:, 1] * s
    z = geometry.wheel_radius - corners[:, 0] * s + corners[:, 1] * c
    return np.stack([x, z], axis=1)
