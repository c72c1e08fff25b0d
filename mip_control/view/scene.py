"""The Foxglove 3D scene of the robot: entities and frame transforms (foxglove-sdk; no rclpy).

The entities are fixed in their frames (``frame_locked``), so the scene is sent once per
subscriber (and again now and then); what moves is the ``FrameTransforms``:
``odom -> base_link -> left_wheel, right_wheel`` of the true state and
``odom -> base_link_estimate`` of the estimate, drawn as a translucent twin of the body.
Sizes and frames: :mod:`mip_control.view.geometry`.
"""
from __future__ import annotations

from foxglove.messages import (
    Color,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    Timestamp,
    Vector3,
)

from mip_control.view.geometry import COLORS, ONTO_AXLE, WHEEL_FRAMES, RobotGeometry
from mip_control.view.geometry import Pose as FramePose

__all__ = ['ESTIMATE_FRAME', 'scene_update', 'frame_transforms']

#: Frame of the estimated pose (child of ``odom``).
ESTIMATE_FRAME = 'base_link_estimate'

_BODY, _WHEEL, _SPOKE = (Color(r=r, g=g, b=b, a=1.0)
                         for r, g, b in (COLORS[k] for k in ('body', 'wheel', 'spoke')))
_ESTIMATE = Color(r=1.0, g=0.55, b=0.1, a=0.35)
_GRID = Color(r=0.6, g=0.6, b=0.6, a=0.6)
_GRID_LINES = 20          # lines each side of the origin


def _pose(translation=(0.0, 0.0, 0.0), quaternion=(0.0, 0.0, 0.0, 1.0)) -> Pose:
    x, y, z = (float(v) for v in translation)
    qx, qy, qz, qw = (float(v) for v in quaternion)
    return Pose(position=Vector3(x=x, y=y, z=z),
                orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))


def _vector(v) -> Vector3:
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _stamp(t_ns: int) -> Timestamp:
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return Timestamp(sec, nsec)


def _body_cube(geometry: RobotGeometry, color: Color) -> CubePrimitive:
    return CubePrimitive(pose=_pose(geometry.body_center), size=_vector(geometry.body_size),
                         color=color)


def _wheel_entity(geometry: RobotGeometry, frame: str) -> SceneEntity:
    r, w = geometry.wheel_radius, geometry.wheel_width
    tyre = CylinderPrimitive(pose=_pose(quaternion=ONTO_AXLE),
                             size=Vector3(x=2 * r, y=2 * r, z=w),
                             bottom_scale=1.0, top_scale=1.0, color=_WHEEL)
    spoke = CubePrimitive(pose=_pose(geometry.spoke_center), size=_vector(geometry.spoke_size),
                          color=_SPOKE)
    return SceneEntity(frame_id=frame, id=frame, frame_locked=True, cylinders=[tyre],
                       cubes=[spoke])


def _ground(geometry: RobotGeometry) -> SceneEntity:
    step = geometry.grid_spacing
    n = _GRID_LINES
    points = []
    for k in range(-n, n + 1):
        a, b = k * step, n * step
        points += [Point3(x=a, y=-b, z=0.0), Point3(x=a, y=b, z=0.0),
                   Point3(x=-b, y=a, z=0.0), Point3(x=b, y=a, z=0.0)]
    line = LinePrimitive(type=LinePrimitiveLineType.LineList, pose=_pose(), thickness=1.0,
                         scale_invariant=True, points=points, color=_GRID)
    return SceneEntity(frame_id='odom', id='ground', frame_locked=True, lines=[line])


def scene_update(geometry: RobotGeometry) -> SceneUpdate:
    """Every entity: the body in ``base_link``, the wheels in theirs, the estimate's twin of
    the body and the ground grid in ``odom``."""
    body = SceneEntity(frame_id='base_link', id='body', frame_locked=True,
                       cubes=[_body_cube(geometry, _BODY)])
    estimate = SceneEntity(frame_id=ESTIMATE_FRAME, id='estimate', frame_locked=True,
                           cubes=[_body_cube(geometry, _ESTIMATE)])
    wheels = [_wheel_entity(geometry, f) for f in WHEEL_FRAMES]
    return SceneUpdate(entities=[body, *wheels, estimate, _ground(geometry)])


def _transform(t_ns: int, parent: str, child: str, pose: FramePose) -> FrameTransform:
    translation, q = pose
    return FrameTransform(timestamp=_stamp(t_ns), parent_frame_id=parent, child_frame_id=child,
                          translation=_vector(translation),
                          rotation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]),
                                              w=float(q[3])))


def frame_transforms(t_ns: int, base: FramePose, wheels: dict[str, FramePose],
                     estimate: FramePose | None = None) -> FrameTransforms:
    """``odom -> base_link``, ``base_link -> wheels`` and, when given,
    ``odom -> base_link_estimate``, stamped ``t_ns``."""
    out = [_transform(t_ns, 'odom', 'base_link', base)]
    out += [_transform(t_ns, 'base_link', frame, pose) for frame, pose in wheels.items()]
    if estimate is not None:
        out.append(_transform(t_ns, 'odom', ESTIMATE_FRAME, estimate))
    return FrameTransforms(transforms=out)
