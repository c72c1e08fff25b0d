"""The CDR readers and writers of the hot topics against rclpy's own serialisation.

Generated messages (hypothesis): any frame ids and joint names, any array lengths, any
doubles (NaN and infinities included) -- what :mod:`mip_control.ros.cdr` reads must be
what ``rclpy.serialization.deserialize_message`` reads, and what it writes must
deserialise to the values written.
"""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState

from mip_control.ros import cdr

doubles = st.floats(allow_nan=True, allow_infinity=True, width=64)
texts = st.text(st.characters(codec='utf-8', exclude_characters='\x00'), max_size=40)  # C strings
stamps = st.tuples(st.integers(-2**31, 2**31 - 1), st.integers(0, 999_999_999))
SETTINGS = settings(max_examples=150, deadline=None)


def same(a, b) -> bool:
    return all((math.isnan(x) and math.isnan(y)) or x == y for x, y in zip(a, b, strict=True))


def stamp_ns(sec, nsec):
    return sec * 1_000_000_000 + nsec


def odometry(stamp, frame, child, d):
    """An Odometry with these stamp and frame ids: pose, its covariance, twist and its
    covariance from the 85 values ``d`` in that order."""
    m = Odometry()
    m.header.stamp.sec, m.header.stamp.nanosec = stamp
    m.header.frame_id, m.child_frame_id = frame, child
    p, q = m.pose.pose.position, m.pose.pose.orientation
    p.x, p.y, p.z, q.x, q.y, q.z, q.w = d[:7]
    m.pose.covariance = d[7:43]
    t = m.twist.twist
    t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z = d[43:49]
    m.twist.covariance = d[49:85]
    return m


@SETTINGS
@given(stamps, texts, texts, st.lists(doubles, min_size=85, max_size=85))
def test_read_odometry_matches_rclpy(stamp, frame, child, d):
    f = cdr.read_odometry(serialize_message(odometry(stamp, frame, child, d)))
    assert f.stamp_ns == stamp_ns(*stamp)
    assert same(f[1:], (d[0], d[1], d[3], d[4], d[5], d[6], d[43], d[47], d[48], d[7 + 28]))


@SETTINGS
@given(stamps, texts, st.lists(doubles, min_size=37, max_size=37))
def test_read_imu_matches_rclpy(stamp, frame, d):
    m = Imu()
    m.header.stamp.sec, m.header.stamp.nanosec = stamp
    m.header.frame_id = frame
    o = m.orientation
    o.x, o.y, o.z, o.w = d[:4]
    m.orientation_covariance = d[4:13]
    w, a = m.angular_velocity, m.linear_acceleration
    w.x, w.y, w.z = d[13:16]
    m.angular_velocity_covariance = d[16:25]
    a.x, a.y, a.z = d[25:28]
    m.linear_acceleration_covariance = d[28:37]
    f = cdr.read_imu(serialize_message(m))
    assert f.stamp_ns == stamp_ns(*stamp)
    assert same(f.gyro, d[13:16]) and same(f.accel, d[25:28])


@SETTINGS
@given(stamps, texts, st.lists(texts, max_size=5), st.lists(doubles, max_size=6),
       st.lists(doubles, max_size=6), st.lists(doubles, max_size=6))
def test_read_joint_state_matches_rclpy(stamp, frame, names, pos, vel, eff):
    m = JointState(name=names, position=pos, velocity=vel, effort=eff)
    m.header.stamp.sec, m.header.stamp.nanosec = stamp
    m.header.frame_id = frame
    f = cdr.read_joint_state(serialize_message(m))
    assert f.stamp_ns == stamp_ns(*stamp) and f.name == tuple(names)
    assert same(f.position, pos) and same(f.velocity, vel) and same(f.effort, eff)


@SETTINGS
@given(st.integers(0, (2**31 - 1) * 10**9), st.lists(doubles, min_size=7, max_size=7),
       st.lists(doubles, min_size=36, max_size=36))
def test_odometry_writer_is_what_rclpy_reads(stamp, d, cov):
    w = cdr.OdometryWriter(twist_cov=[0.5] * 36)
    raw = w.write(stamp, d[0], d[1], d[2:6], d[6], 0.25, -0.75, pose_cov=cov)
    m = deserialize_message(raw, Odometry)
    assert m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec == stamp
    assert (m.header.frame_id, m.child_frame_id) == ('odom', 'base_link')
    p, q, t = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
    assert same((p.x, p.y, p.z, q.x, q.y, q.z, q.w), (d[0], d[1], 0.0, *d[2:6]))
    assert same((t.linear.x, t.angular.y, t.angular.z), (d[6], 0.25, -0.75))
    assert same(m.pose.covariance, cov) and list(m.twist.covariance) == [0.5] * 36


@SETTINGS
@given(st.integers(0, (2**31 - 1) * 10**9), st.lists(doubles, min_size=6, max_size=6))
def test_imu_and_joint_writers_are_what_rclpy_reads(stamp, d):
    imu = deserialize_message(cdr.ImuWriter(1e-4, 4e-4).write(stamp, d[:3], d[3:]), Imu)
    w, a = imu.angular_velocity, imu.linear_acceleration
    assert same((w.x, w.y, w.z, a.x, a.y, a.z), d)
    assert imu.orientation_covariance[0] == -1.0 and imu.angular_velocity_covariance[4] == 1e-4
    assert imu.linear_acceleration_covariance[8] == 4e-4 and imu.header.frame_id == 'base_link'
    names = ('left_wheel_joint', 'right_wheel_joint')
    js = cdr.JointStateWriter(names)
    js.write(stamp, position=d[:2], velocity=d[2:4], effort=d[4:])
    m = deserialize_message(js.write(stamp + 1, effort=(1.5, -2.5)), JointState)
    assert m.header.stamp.nanosec == (stamp + 1) % 1_000_000_000 and tuple(m.name) == names
    assert same(m.position, d[:2]) and same(m.velocity, d[2:4])     # kept from before
    assert list(m.effort) == [1.5, -2.5]
    cmd = deserialize_message(cdr.JointStateWriter(names, ('effort',), 'base_link').write(
        stamp, effort=d[4:]), JointState)
    assert len(cmd.position) == len(cmd.velocity) == 0 and same(cmd.effort, d[4:])


def test_writers_end_at_the_last_field_as_dds_and_rosbags_want():
    """rosbags compares the length: a bag of our bytes must read (rclpy's serialize_message
    leaves 8 bytes past an effort-only JointState)."""
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    names = ('left_wheel_joint', 'right_wheel_joint')
    for raw, kind in ((cdr.JointStateWriter(names, ('effort',), 'base_link').write(
                          5, effort=(1.0, 2.0)), 'sensor_msgs/msg/JointState'),
                      (cdr.JointStateWriter(names).write(5), 'sensor_msgs/msg/JointState'),
                      (cdr.ImuWriter(1.0, 1.0).write(5, (0, 0, 0), (0, 0, 9.8)),
                       'sensor_msgs/msg/Imu'),
                      (cdr.OdometryWriter().write(5, 1.0, 2.0, (0, 0, 0, 1), 0.1, 0.2, 0.3),
                       'nav_msgs/msg/Odometry'),
                      (cdr.ClockWriter().write(5), 'rosgraph_msgs/msg/Clock')):
        assert store.deserialize_cdr(raw, kind) is not None


def test_clock_writer():
    c = deserialize_message(cdr.ClockWriter().write(12_345_000_000_007), Clock)
    assert (c.clock.sec, c.clock.nanosec) == (12345, 7)


@pytest.mark.parametrize('reader', [cdr.read_odometry, cdr.read_imu, cdr.read_joint_state])
def test_truncated_or_foreign_bytes_raise_cdr_error(reader):
    m = JointState(name=['a' * 30], position=[1.0])
    raw = serialize_message(m)
    for cut in (3, 11, 20, 30):            # in the header, the name count, the name
        with pytest.raises(cdr.CdrError):
            reader(raw[:cut])


def test_a_big_endian_payload_is_read_through_rclpy():
    m = JointState(name=['left_wheel_joint'], effort=[2.0])
    m.header.stamp.sec = 3
    raw = bytearray(serialize_message(m))
    raw[1] = 0                                   # 00 00: CDR big endian, rclpy's problem
    with pytest.raises(cdr.CdrError, match='not a JointState'):
        cdr.read_joint_state(bytes(raw))         # (these bytes are little endian: refused)
    assert cdr.read_joint_state(serialize_message(m)).effort == (2.0,)


@SETTINGS
@given(st.lists(st.tuples(stamps, st.lists(doubles, min_size=85, max_size=85)), min_size=1,
                max_size=6), st.booleans())
@pytest.mark.slow
def test_odometry_table_is_read_odometry_row_by_row(messages, mixed_frames):
    raws = []
    for i, (stamp, d) in enumerate(messages):
        # the same total length with other frame ids: the layout check must notice
        frames = ('od', 'base_link__') if mixed_frames and i % 2 else ('odom', 'base_link')
        raws.append(serialize_message(odometry(stamp, *frames, d)))
    stamp, values = cdr.odometry_table(raws)
    for raw, s_ns, row in zip(raws, stamp, values, strict=True):
        f = cdr.read_odometry(raw)
        assert s_ns == f.stamp_ns and same(row, f[1:])
