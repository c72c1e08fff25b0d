"""mip_control.ros.recorder: raw recording in one executor, and clean stop on SIGINT/SIGTERM."""
from __future__ import annotations

import contextlib
import json
import os
import re
import selectors
import signal
import subprocess
import sys
import time

import pytest

from mip_control.bags import reader
from mip_control.conventions import WHEEL_JOINTS

pytestmark = pytest.mark.slow
WHEELS = list(WHEEL_JOINTS)


def _spin_until(executor, cond, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    return cond()


class Publisher:
    """imu (sensor QoS), odom and wheel_cmd (reliable), cmd_vel, clock, with known stamps."""

    def __init__(self, context, topics=('imu', 'odom', 'wheel_cmd'), depth=10):
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Imu, JointState

        from mip_control.ros.qos import SENSOR_QOS
        COMMAND_QOS = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        self.node = Node('test_publisher', context=context)
        types = {'imu': (Imu, SENSOR_QOS), 'odom': (Odometry, COMMAND_QOS),
                 'wheel_cmd': (JointState, COMMAND_QOS), 'cmd_vel': (Twist, COMMAND_QOS),
                 'clock': (Clock, COMMAND_QOS)}
        self.pubs = {t: self.node.create_publisher(types[t][0], t, types[t][1]) for t in topics}
        self.types = {t: types[t][0] for t in topics}

    def matched(self):
        return all(p.get_subscription_count() > 0 for p in self.pubs.values())

    def publish(self, topic, k):
        """Message number ``k``: stamp k * 5 ms, payload k."""
        m = self.types[topic]()
        stamp = m.clock if topic == 'clock' else m.header.stamp if hasattr(m, 'header') else None
        if stamp is not None:
            stamp.sec, stamp.nanosec = divmod(5_000_000 * k, 1_000_000_000)
        if topic == 'imu':
            m.angular_velocity.y = float(k)
        elif topic == 'odom':
            m.twist.twist.linear.x = float(k)
        elif topic == 'wheel_cmd':
            m.name, m.effort = WHEELS, [float(k), -float(k)]
        elif topic == 'cmd_vel':
            m.linear.x = float(k)
        self.pubs[topic].publish(m)


@pytest.mark.parametrize('kind', ['single', 'events'])
def test_records_in_one_executor_with_sim_time(ros_context, tmp_path, kind):
    from rclpy.parameter import Parameter

    from mip_control.ros.lifecycle import make_executor
    from mip_control.ros.recorder import BagRecorder
    topics = ('imu', 'odom', 'wheel_cmd', 'cmd_vel', 'clock')
    pub = Publisher(ros_context, topics)
    rec = BagRecorder(tmp_path / 'bag', topics=list(topics), context=ros_context,
                      parameter_overrides=[Parameter('use_sim_time', value=True)])
    ex = make_executor(kind, ros_context)
    ex.add_node(pub.node)
    ex.add_node(rec)
    assert _spin_until(ex, pub.matched)
    n = 30
    for k in range(1, n + 1):
        pub.publish('clock', k)                     # the recorder's clock is now k * 5 ms
        assert _spin_until(ex, lambda: rec.get_clock().now().nanoseconds == 5_000_000 * k)
        for t in topics[:-1]:
            pub.publish(t, k)
        assert _spin_until(ex, lambda: rec.message_count == 5 * k), rec.counts()
    rec.close()
    ex.shutdown()
    rec.destroy_node()
    pub.node.destroy_node()

    meta = reader.read_metadata(tmp_path / 'bag')
    assert meta['custom_data']['mip_record.clock'] == 'sim'
    lat = json.loads(meta['custom_data']['mip_record.sensor_to_command_wall'])
    assert lat['count'] == n and 0 <= lat['p50'] < 1000
    qos = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles'][0]
           for t in meta['topics_with_message_count']}
    assert qos['/imu']['reliability'] == 'best_effort'        # what the publisher offers
    assert qos['/odom']['reliability'] == 'reliable'

    data = reader.read_topics(tmp_path / 'bag')
    assert {t: len(v) for t, v in data.items()} == {t: n for t in topics}
    imu = reader.imu_arrays(data['imu'])
    assert list(imu['gyro'][:, 1]) == list(range(1, n + 1))
    # bag time = the recorder's node clock = sim time of the last /clock
    assert [round(x * 1e3) for x in imu['t_rx']] == [5 * k for k in range(1, n + 1)]
    wc = reader.wheel_command_arrays(data['wheel_cmd'])
    assert list(wc['right']) == [-float(k) for k in range(1, n + 1)]
    assert list(reader.twist_arrays(data['cmd_vel'])['v']) == [float(k) for k in range(1, n + 1)]


def _read_until(proc, sel, pattern, timeout):
    """Read the recorder's stdout until a line matches; returns the match."""
    deadline = time.monotonic() + timeout
    lines = []
    while time.monotonic() < deadline:
        if not sel.select(timeout=max(0.0, deadline - time.monotonic())):
            break
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        m = re.search(pattern, line)
        if m:
            return m
    raise AssertionError(f'no {pattern!r} in recorder output: {lines}')


@contextlib.contextmanager
def recording(ros_context, domain_id, out, storage, topics):
    """A ``mip record`` process on ``topics`` and a :class:`Publisher` matched to it, in
    the test's context; yields ``(proc, sel, bag_path, pub, ex)`` and ends both."""
    from mip_control.ros.lifecycle import make_executor
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED='1')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'mip_control.cli.main', 'record', '--out', str(out), '--storage',
         storage, '--topics', ','.join(topics), '--no-use-sim-time'],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    ex = pub = None
    try:
        bag_path = _read_until(proc, sel, r'-> (\S+) \(', 30).group(1)
        pub = Publisher(ros_context, tuple(topics), depth=1000)  # a burst stays until acked
        ex = make_executor('single', ros_context)
        ex.add_node(pub.node)
        assert _spin_until(ex, pub.matched, 20)
        yield proc, sel, bag_path, pub, ex
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if ex is not None:
            ex.shutdown()
        if pub is not None:
            pub.node.destroy_node()


@pytest.mark.faults
@pytest.mark.parametrize('sig, storage', [(signal.SIGINT, 'mcap'), (signal.SIGTERM, 'sqlite3')])
def test_signal_keeps_every_message(ros_context, domain_id, tmp_path, sig, storage):
    from rclpy.duration import Duration

    with recording(ros_context, domain_id, tmp_path, storage,
                   ('imu', 'odom', 'wheel_cmd')) as (proc, sel, bag_path, pub, ex):
        # phase 1: K rounds on all three topics, until the recorder's log says it has the
        # reliable ones and some imu (best effort: samples sent before the recorder's reader
        # knows the writer may be dropped, under load; then another round of imu)
        k1 = 20
        for k in range(k1):
            for t in ('imu', 'odom', 'wheel_cmd'):
                pub.publish(t, k)
        imu_sent = k1
        deadline = time.monotonic() + 20
        while int(_read_until(proc, sel, r'recorded (\d+) messages', 20).group(1)) <= 2 * k1:
            assert time.monotonic() < deadline, 'the recorder never got an imu sample'
            for k in range(imu_sent, imu_sent + k1):
                pub.publish('imu', k)
            imu_sent += k1
        # phase 2: reliable topics, acknowledged by the recorder's readers, then the signal
        # at once: these are received but (mostly) not yet taken by the callbacks.
        k2 = 400
        for k in range(k1, k1 + k2):
            pub.publish('odom', k)
            pub.publish('wheel_cmd', k)
        for t in ('odom', 'wheel_cmd'):
            assert pub.pubs[t].wait_for_all_acked(Duration(seconds=10))
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=30)
        assert proc.returncode == 0, out
        assert f'stopped by {sig.name}' in out

    data = reader.read_topics(bag_path)
    imu = [m.angular_velocity.y for _, m in data['imu']]
    assert imu and imu == sorted(set(imu)) and set(imu) <= set(map(float, range(imu_sent)))
    for t, field in (('odom', 'v'), ('wheel_cmd', 'left')):
        arr = (reader.odometry_arrays if t == 'odom' else reader.wheel_command_arrays)(data[t])
        assert list(arr[field]) == [float(k) for k in range(k1 + k2)], t
    assert reader.read_metadata(bag_path)['message_count'] == len(imu) + 2 * (k1 + k2)


@pytest.mark.parametrize('kind', ['events', 'single'])
def test_drain_takes_what_is_queued(ros_context, domain_id, tmp_path, kind):
    """What a signal handler leaves in the DDS queues is taken by the final drain."""
    import rclpy
    from rclpy.context import Context
    from rclpy.duration import Duration

    from mip_control.ros.lifecycle import make_executor
    from mip_control.ros.recorder import BagRecorder
    other = Context()
    rclpy.init(context=other, domain_id=domain_id)
    try:
        pub = Publisher(other, ('odom', 'wheel_cmd'), depth=1000)
        pub_ex = make_executor('single', other)
        pub_ex.add_node(pub.node)
        rec = BagRecorder(tmp_path / 'bag', topics=['odom', 'wheel_cmd'], context=ros_context)
        ex = make_executor(kind, ros_context)
        ex.add_node(rec)
        deadline = time.monotonic() + 20
        while not pub.matched() and time.monotonic() < deadline:
            pub_ex.spin_once(timeout_sec=0.02)
            ex.spin_once(timeout_sec=0.02)
        assert pub.matched()
        n = 300
        for k in range(n):
            pub.publish('odom', k)
            pub.publish('wheel_cmd', k)
        for p in pub.pubs.values():
            assert p.wait_for_all_acked(Duration(seconds=10))
        assert rec.message_count == 0            # received by DDS, not taken: never spun
        rec.drain(ex, bound=30.0)
        rec.destroy_node()
        ex.shutdown()
        pub_ex.shutdown()
        pub.node.destroy_node()
    finally:
        rclpy.try_shutdown(context=other)
    data = reader.read_topics(tmp_path / 'bag')
    assert list(reader.odometry_arrays(data['odom'])['v']) == [float(k) for k in range(n)]
    assert len(data['wheel_cmd']) == n


@pytest.mark.parametrize('first', [10, 0])
def test_messages_before_the_first_clock_get_its_time(ros_context, tmp_path, first):
    """Under sim time the node clock reads 0 until the first /clock: what comes before is
    written at that first clock's time, in order (was: at 0 whatever the clock then said);
    a first clock of 0 (mip run's plant) leaves them at 0, their true time."""
    from rclpy.parameter import Parameter

    from mip_control.ros.lifecycle import make_executor
    from mip_control.ros.recorder import BagRecorder
    pub = Publisher(ros_context, ('imu', 'clock'))
    rec = BagRecorder(tmp_path / 'bag', topics=['imu'], context=ros_context,
                      parameter_overrides=[Parameter('use_sim_time', value=True)])
    ex = make_executor('single', ros_context)
    ex.add_node(pub.node)
    ex.add_node(rec)
    assert _spin_until(ex, pub.matched)
    for k in (1, 2, 3):                              # no /clock yet: the node clock is 0
        pub.publish('imu', k)
    assert _spin_until(ex, lambda: rec.held == 3)
    assert rec.message_count == 0
    pub.publish('clock', first)                      # first * 5 ms: the held are written
    assert _spin_until(ex, lambda: rec.message_count == 3 and rec.held == 0)
    pub.publish('imu', 4)
    assert _spin_until(ex, lambda: rec.message_count == 4)
    pub.publish('clock', first + 1)
    assert _spin_until(ex, lambda: rec.get_clock().now().nanoseconds == 5_000_000 * (first + 1))
    pub.publish('imu', 5)
    assert _spin_until(ex, lambda: rec.message_count == 5)
    rec.close()
    ex.shutdown()
    rec.destroy_node()
    pub.node.destroy_node()
    imu = reader.imu_arrays(reader.read_topics(tmp_path / 'bag')['imu'])
    assert list(imu['gyro'][:, 1]) == [1.0, 2.0, 3.0, 4.0, 5.0]        # arrival order
    t0 = 5 * first
    assert [round(t * 1e3) for t in imu['t_rx']] == [t0, t0, t0, t0, t0 + 5]
    assert [round(t * 1e3) for t in imu['t']] == [5, 10, 15, 20, 25]  # stamps untouched
