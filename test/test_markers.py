"""The drawn robot: geometry against scipy's rotations, the URDF, plant_sim's robot_markers."""
from __future__ import annotations

import math
import time
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mip_control.config import load_config
from mip_control.conventions import WHEEL_JOINTS, quaternion_yaw_pitch
from mip_control.view.geometry import RobotGeometry, parts_in_odom, quaternion_multiply, rotate
from mip_control.view.urdf import urdf


@pytest.fixture(scope='module')
def geometry():
    return RobotGeometry.from_model(load_config('mip.yaml').model())


def test_sizes_come_from_the_params_file(geometry):
    # Table 4.1: r = 0.093 m, D = 0.35 m, L = 0.152 m
    assert (geometry.wheel_radius, geometry.track, geometry.body_height) == pytest.approx(
        (0.093, 0.35, 0.304))
    twsbt = RobotGeometry.from_model(load_config('twsbt.yaml').model())
    assert twsbt.body_height == pytest.approx(1.80)          # document 003: the rider, 2L


@pytest.mark.parametrize('yaw, pitch', [(0.0, 0.3), (math.pi / 2, 0.3), (-2.0, -0.7)])
def test_parts_in_odom_against_scipy(geometry, yaw, pitch):
    g = geometry
    R = Rotation.from_euler('ZY', [yaw, pitch])             # yaw, then pitch about the new y
    q = quaternion_yaw_pitch(yaw, pitch)
    np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), R.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(rotate(q, (0.3, -0.2, 0.5)), R.apply((0.3, -0.2, 0.5)),
                               atol=1e-12)
    turn = Rotation.from_euler('Y', 0.4)
    np.testing.assert_allclose(
        Rotation.from_quat(quaternion_multiply(q, turn.as_quat())).as_matrix(),
        (R * turn).as_matrix(), atol=1e-12)
    parts = parts_in_odom(g, 1.0, -2.0, yaw, pitch, distance=0.0)
    axle = np.array([1.0, -2.0, g.wheel_radius])
    np.testing.assert_allclose(parts['body'][0], axle + R.apply((0, 0, g.body_height / 2)),
                               atol=1e-12)
    np.testing.assert_allclose(parts['left_wheel'][0], axle + R.apply((0, g.track / 2, 0)),
                               atol=1e-12)
    if yaw == math.pi / 2:        # by hand: the left wheel is behind, at -x
        np.testing.assert_allclose(parts['left_wheel'][0], (1.0 - g.track / 2, -2.0,
                                                            g.wheel_radius), atol=1e-12)


def test_wheels_turn_as_the_encoders_count(geometry):
    g = geometry
    # rolled 0.5 m straight, leaning 0.1: each wheel turned 0.5 / r over the ground,
    # 0.5 / r - 0.1 relative to the chassis (document 003, eq. 1)
    parts = parts_in_odom(g, 0.0, 0.0, 0.0, 0.1, distance=0.5)
    turned = Rotation.from_quat(parts['left_wheel'][1]).as_euler('ZYX')
    assert turned[1] == pytest.approx(math.remainder(0.5 / g.wheel_radius, 2 * math.pi),
                                      abs=1e-9)


def test_urdf_has_the_joints_of_joint_states(geometry):
    root = ET.fromstring(urdf(geometry).split('\n', 1)[1])
    joints = {j.get('name'): j for j in root.iter('joint')}
    assert sorted(joints) == sorted(WHEEL_JOINTS)
    for name, sign in zip(WHEEL_JOINTS, (1, -1)):
        j = joints[name]
        assert j.get('type') == 'continuous' and j.find('axis').get('xyz') == '0 1 0'
        assert j.find('parent').get('link') == 'base_link'
        y = float(j.find('origin').get('xyz').split()[1])
        assert y == pytest.approx(sign * geometry.track / 2)
    box = root.find("link[@name='base_link']/visual/geometry/box")
    np.testing.assert_allclose([float(v) for v in box.get('size').split()], geometry.body_size,
                               rtol=1e-5)
    cyl = root.find("link[@name='left_wheel']/visual/geometry/cylinder")
    assert float(cyl.get('radius')) == pytest.approx(geometry.wheel_radius)


@pytest.mark.slow
@pytest.mark.parametrize('markers', [True, False])
def test_plant_publishes_robot_markers_when_asked(ros_context, repo_root, geometry, markers):
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from visualization_msgs.msg import Marker, MarkerArray

    from mip_control.conventions import stamp_ns
    from mip_control.ros.lifecycle import make_executor
    from mip_control.ros.markers import TFMessage
    from mip_control.ros.messages import wheel_message
    from mip_control.ros.qos import COMMAND_QOS, SENSOR_QOS
    from mip_sim.plant_sim import PlantSimNode

    plant = PlantSimNode(context=ros_context, cli_args=[
        '--ros-args', '--params-file', str(repo_root / 'config' / 'mip.yaml')],
        parameter_overrides=[Parameter(k, value=v) for k, v in {
            'lockstep': True, 'real_time_factor': 0.0, 'publish_markers': markers,
            'initial_state.phi': 0.2, 'initial_state.X': 1.0, 'initial_state.Y': -0.5,
            'initial_state.delta': 0.7}.items()])
    test = Node('marker_tester', context=ros_context)
    got, truth = [], {}
    cmd = test.create_publisher(JointState, 'wheel_cmd', COMMAND_QOS)
    test.create_subscription(JointState, 'joint_states', lambda m: cmd.publish(
        wheel_message(m.header.stamp, 0.0, 0.0)), SENSOR_QOS)
    test.create_subscription(Odometry, 'ground_truth/odom',
                             lambda m: truth.__setitem__(stamp_ns(m.header.stamp), m),
                             SENSOR_QOS)
    test.create_subscription(MarkerArray, 'robot_markers', got.append, 10)
    ex = make_executor('events', ros_context)
    ex.add_node(plant)
    ex.add_node(test)
    try:
        end = time.monotonic() + 30
        while plant.plant.t < 1.0 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        for _ in range(10):
            ex.spin_once(timeout_sec=0.01)
        assert plant.plant.t >= 1.0
        assert (plant.markers is not None) == markers
        if not markers:
            assert not got and test.count_publishers('robot_markers') == 0
            return
        assert (plant.markers.tf is None) == (TFMessage is None)
        assert 25 <= len(got) <= 32                        # 30 per sim second, not 200
        checked = 0
        for array in got:
            body, left = array.markers[0], array.markers[1]
            assert (body.type, body.header.frame_id, left.type) == (Marker.CUBE, 'odom',
                                                                    Marker.CYLINDER)
            t = stamp_ns(body.header.stamp)
            if t not in truth:
                continue
            pose = truth[t].pose.pose
            q = pose.orientation
            yaw, pitch = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_euler('ZYX')[:2]
            expected = parts_in_odom(geometry, pose.position.x, pose.position.y, yaw, pitch,
                                     distance=0.0)['body']
            p, bq = body.pose.position, body.pose.orientation
            np.testing.assert_allclose([p.x, p.y, p.z], expected[0], atol=1e-9)
            np.testing.assert_allclose([bq.x, bq.y, bq.z, bq.w], [q.x, q.y, q.z, q.w],
                                       atol=1e-9)
            np.testing.assert_allclose([body.scale.x, body.scale.y, body.scale.z],
                                       geometry.body_size)
            checked += 1
        assert checked >= 20
        assert abs(pitch) > 0.3               # it fell (no one balances it): the body moved
    finally:
        ex.shutdown()
        test.destroy_node()
        plant.destroy_node()
