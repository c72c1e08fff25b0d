"""mip_control.bags (writer, reader): rosbag2 write/read round trip, naming, metadata (no
ROS graph)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mip_control.bags import reader, writer
from mip_control.conventions import WHEEL_JOINTS, odom_state


def _odom(t_ns, delta, phi, v=0.0, w=0.0, x=0.0, y=0.0):
    from nav_msgs.msg import Odometry
    m = Odometry()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    m.header.frame_id, m.child_frame_id = 'odom', 'base_link'
    cz, sz, cy, sy = math.cos(delta / 2), math.sin(delta / 2), math.cos(phi / 2), math.sin(phi / 2)
    q = m.pose.pose.orientation
    q.x, q.y, q.z, q.w = -sz * sy, cz * sy, sz * cy, cz * cy       # q_z(delta) q_y(phi)
    m.pose.pose.position.x, m.pose.pose.position.y = x, y
    m.twist.twist.linear.x, m.twist.twist.angular.z = v, w
    m.twist.twist.angular.y = 0.5 * phi
    return m


def _wheel(t_ns, left, right, reverse=False):
    from sensor_msgs.msg import JointState
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    m.name = list(WHEEL_JOINTS)
    m.effort = [left, right]
    if reverse:
        m.name, m.effort = m.name[::-1], m.effort[::-1]
    return m


def test_unique_bag_path_never_overwrites(tmp_path):
    first = writer.unique_bag_path(tmp_path / 'runs', 'rec')
    assert first == tmp_path / 'runs' / 'rec' and not first.exists()
    first.mkdir()
    second = writer.unique_bag_path(tmp_path / 'runs', 'rec')
    assert second.name == 'rec_1'
    second.mkdir()
    (tmp_path / 'runs' / 'rec_2').write_text('a file counts too')
    assert writer.unique_bag_path(tmp_path / 'runs', 'rec').name == 'rec_3'


@pytest.mark.parametrize('storage', writer.STORAGES)
def test_round_trip_and_metadata(tmp_path, storage):
    path = tmp_path / 'bag'
    stamps = [1_000_000_000 + 5_000_000 * k for k in range(20)]
    phis = np.linspace(-0.3, 0.3, 20)
    deltas = np.linspace(-3.0, 3.0, 20)
    sensor_qos = writer.make_qos('best_effort', depth=5)
    with writer.BagWriter(path, storage) as bag:
        bag.add_topic('/ground_truth/odom', 'nav_msgs/msg/Odometry', [sensor_qos])
        bag.add_topic('/wheel_cmd', 'sensor_msgs/msg/JointState',
                      [{'reliability': 'reliable', 'depth': 10}])
        for k, t in enumerate(stamps):
            bag.write('/ground_truth/odom', t + 1000,
                      writer.serialize(_odom(t, deltas[k], phis[k], v=0.1 * k, x=k)))
            bag.write('/wheel_cmd', t + 2000,
                      writer.serialize(_wheel(t, -k, 2.0 * k, reverse=k % 2 == 1)))
        with pytest.raises(ValueError):
            bag.add_topic('/wheel_cmd', 'sensor_msgs/msg/JointState')
    assert not bag.is_open

    meta = reader.read_metadata(path)
    assert meta['version'] == 9
    assert meta['storage_identifier'] == storage
    assert meta['message_count'] == 40
    topics = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    assert topics['/wheel_cmd']['message_count'] == 20
    odom_meta = topics['/ground_truth/odom']['topic_metadata']
    assert odom_meta['type'] == 'nav_msgs/msg/Odometry'
    assert odom_meta['offered_qos_profiles'][0]['reliability'] == 'best_effort'
    assert odom_meta['offered_qos_profiles'][0]['depth'] == 5
    # the hash rclpy reports for this type (ros2 bag play checks it)
    assert odom_meta['type_description_hash'].startswith('RIHS01_3cc97dc7')

    data = reader.read_topics(path)
    assert set(data) == {'ground_truth/odom', 'wheel_cmd'}
    od = reader.odometry_arrays(data['ground_truth/odom'])
    np.testing.assert_allclose(od['t'], np.array(stamps) * 1e-9)
    np.testing.assert_allclose(od['t_rx'] - od['t'], 1e-6, rtol=1e-6)
    np.testing.assert_allclose(od['phi'], phis, atol=1e-12)
    np.testing.assert_allclose(od['delta'], deltas, atol=1e-12)
    np.testing.assert_allclose(od['v'], 0.1 * np.arange(20))
    np.testing.assert_allclose(od['X'], np.arange(20))
    np.testing.assert_allclose(od['phi_dot'], 0.5 * phis)
    wc = reader.wheel_command_arrays(data['wheel_cmd'])
    np.testing.assert_allclose(wc['left'], -np.arange(20))      # by name, not by position
    np.testing.assert_allclose(wc['right'], 2.0 * np.arange(20))

    only = reader.read_topics(path, ['wheel_cmd', 'imu'])
    assert len(only['wheel_cmd']) == 20 and only['imu'] == []
    assert 'ground_truth/odom' not in only


def test_namespace_and_existing_path(tmp_path):
    path = tmp_path / 'ns'
    with writer.BagWriter(path) as bag:
        bag.add_topic('/robot2/wheel_cmd', 'sensor_msgs/msg/JointState')
        bag.add_topic('/wheel_cmd', 'sensor_msgs/msg/JointState')
        bag.write('/robot2/wheel_cmd', 5, writer.serialize(_wheel(5, 1.0, 2.0)))
        bag.write('/wheel_cmd', 6, writer.serialize(_wheel(6, 3.0, 4.0)))
    got = reader.read_topics(path, namespace='robot2')
    assert list(got) == ['wheel_cmd']
    assert reader.wheel_command_arrays(got['wheel_cmd'])['left'][0] == 1.0
    with pytest.raises(Exception, match='exists'):
        writer.BagWriter(path)


def test_header_stamp_from_cdr():
    t = 12 * 1_000_000_000 + 345
    assert writer.header_stamp_ns(writer.serialize(_wheel(t, 0.0, 0.0))) == t
    assert writer.header_stamp_ns(writer.serialize(_odom(t, 0.1, 0.2))) == t


def test_odom_state_matches_layout():
    v, phi, phi_dot, delta, delta_dot = odom_state(_odom(0, 2.5, -0.4, v=0.3, w=-1.0))
    assert (v, delta_dot) == (0.3, -1.0)
    assert phi == pytest.approx(-0.4, abs=1e-12) and delta == pytest.approx(2.5, abs=1e-12)
    assert phi_dot == pytest.approx(-0.2)
