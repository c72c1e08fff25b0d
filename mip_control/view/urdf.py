"""A URDF of the robot from the params file, for robot_state_publisher (no rclpy).

``base_link`` (the axle centre) carries the body box; ``left_wheel_joint`` and
``right_wheel_joint`` are continuous joints about ``y`` at ``+-D/2``, so the
``joint_states`` of plant_sim (wheel angles relative to the chassis, ``docs/interface.md``) turn the
wheels; ``odom -> base_link`` comes from plant_sim's ``tf`` (``publish_markers``) or from
the estimator's ``odom``. Visual only: the documents' masses and inertias are the
model's business, not the picture's. Sizes: :mod:`mip_control.view.geometry`.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET

from mip_control.conventions import WHEEL_JOINTS
from mip_control.view.geometry import COLORS, WHEEL_FRAMES, RobotGeometry

__all__ = ['urdf']

_COLORS = {part: ' '.join(f'{c:g}' for c in (*COLORS[part], 1)) for part in ('body', 'wheel')}


def _numbers(*values: float) -> str:
    return ' '.join(f'{v:.6g}' for v in values)


def _visual(link, material: str, shape: str, origin: dict, **size) -> None:
    visual = ET.SubElement(link, 'visual')
    ET.SubElement(visual, 'origin', origin)
    ET.SubElement(ET.SubElement(visual, 'geometry'), shape, size)
    ET.SubElement(visual, 'material', name=material)


def urdf(geometry: RobotGeometry, name: str = 'mip_balance') -> str:
    """The URDF document (a string, XML declaration first)."""
    g = geometry
    robot = ET.Element('robot', name=name)
    for material, rgba in _COLORS.items():
        ET.SubElement(ET.SubElement(robot, 'material', name=material), 'color', rgba=rgba)
    base = ET.SubElement(robot, 'link', name='base_link')
    _visual(base, 'body', 'box', {'xyz': _numbers(*g.body_center), 'rpy': '0 0 0'},
            size=_numbers(*g.body_size))
    for i, (frame, joint_name) in enumerate(zip(WHEEL_FRAMES, WHEEL_JOINTS)):
        wheel = ET.SubElement(robot, 'link', name=frame)
        _visual(wheel, 'wheel', 'cylinder', {'xyz': '0 0 0',
                                             'rpy': _numbers(math.pi / 2, 0.0, 0.0)},
                radius=_numbers(g.wheel_radius), length=_numbers(g.wheel_width))
        joint = ET.SubElement(robot, 'joint', name=joint_name, type='continuous')
        ET.SubElement(joint, 'parent', link='base_link')
        ET.SubElement(joint, 'child', link=frame)
        ET.SubElement(joint, 'origin', xyz=_numbers(*g.wheel_offset(i)), rpy='0 0 0')
        ET.SubElement(joint, 'axis', xyz='0 1 0')
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding='unicode') + '\n'
