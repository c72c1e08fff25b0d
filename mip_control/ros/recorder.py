"""Node ``mip_record``: the project's topics to a rosbag2 bag, bytes as they came.

The recorder subscribes with ``raw=True``, so the serialized CDR bytes go into the bag
unchanged (no deserialisation, no re-serialisation), and writes them through
:class:`mip_control.bags.writer.BagWriter`. Bag timestamps are the node clock at reception (sim time
when ``use_sim_time`` is true, as ``ros2 bag record --use-sim-time``). Each topic is added
to the bag when its first message arrives, with the QoS its publishers offer (from the ROS
graph), as ``ros2 bag record`` does.

Sensor to command in wall time: the recorder also notes the wall-clock (monotonic)
arrival of the first ``imu``/``joint_states`` message of each stamp and of the
``wheel_cmd`` answering that stamp (same ``header.stamp``, ``docs/interface.md``); the
percentiles of the difference are stored in the bag's ``custom_data``
(``mip_record.sensor_to_command_wall``, JSON, milliseconds), since under lockstep the
sim-time delay is zero by construction. It is not the loop latency (plant_sim's sample out
-> wheel_cmd back, in its diagnostics, which the bag records): the plant's legs are left
out.

The topics, their types and QoS are the interface's
(:mod:`mip_control.conventions.interface`).

A killed recorder (SIGKILL, power cut of the process) loses at most the last
:data:`FLUSH_PERIOD`: a timer on the steady clock calls
:meth:`mip_control.bags.writer.BagWriter.flush` (MCAP: close the chunk; sqlite3: commit), and
:mod:`mip_control.bags.salvage` reads or repairs the unclosed bag.
"""
from __future__ import annotations

import importlib
import json
import time
from collections import OrderedDict
from pathlib import Path
from typing import Sequence

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

from mip_control.analysis.metrics import percentiles
from mip_control.bags.writer import TOPIC_TYPES, BagWriter, header_stamp_ns
from mip_control.conventions import interface
from mip_control.ros.qos import topic_qos

__all__ = ['BagRecorder', 'DEFAULT_TOPICS', 'SENSOR_TOPICS', 'FLUSH_PERIOD', 'parse_topics',
           'qos_to_dict']

DEFAULT_TOPICS = tuple(TOPIC_TYPES)
SENSOR_TOPICS = interface.SENSOR_TOPICS     # best effort (SENSOR_QOS)
_DEPTH = 1000                # deep queues: the recorder must not drop what it is sent
_LATENCY_FROM = ('imu', 'joint_states')
FLUSH_PERIOD = 0.5           # s of wall time between flushes: what a SIGKILL may lose


def qos_to_dict(q) -> dict:
    """An rclpy QoS profile as the mapping :func:`mip_control.bags.writer.make_qos` takes."""
    return {'history': HistoryPolicy(q.history).name, 'depth': int(q.depth),
            'reliability': ReliabilityPolicy(q.reliability).name,
            'durability': DurabilityPolicy(q.durability).name,
            'deadline': q.deadline.nanoseconds, 'lifespan': q.lifespan.nanoseconds,
            'liveliness': LivelinessPolicy(q.liveliness).name,
            'liveliness_lease_duration': q.liveliness_lease_duration.nanoseconds,
            'avoid_ros_namespace_conventions': bool(q.avoid_ros_namespace_conventions)}


def _message_class(msgtype: str):
    pkg, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def _subscription_qos(topic: str):
    """Matches the interface's publishers: best effort on the sensor topics, else reliable."""
    rel = ReliabilityPolicy.BEST_EFFORT if topic in SENSOR_TOPICS else ReliabilityPolicy.RELIABLE
    return QoSProfile(depth=_DEPTH, reliability=rel, history=HistoryPolicy.KEEP_LAST)


def _interface_publisher_qos(topic: str):
    """What the interface's publishers offer (stored when the graph no longer shows them);
    reliable, depth 10, for a topic outside it."""
    try:
        return topic_qos(topic)
    except KeyError:
        return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_LAST)


def parse_topics(items: Sequence[str] | None, cmd_vel_stamped: bool = False) -> dict[str, str]:
    """``{relative name: msgtype}``; an item is ``name`` (a topic of the interface) or
    ``name:pkg/msg/T``."""
    types = dict(TOPIC_TYPES)
    if cmd_vel_stamped:
        types['cmd_vel'] = 'geometry_msgs/msg/TwistStamped'
    out = {}
    for item in items if items is not None else DEFAULT_TOPICS:
        name, _, msgtype = item.strip().partition(':')
        name = name.strip().lstrip('/')
        if not name:
            continue
        if not msgtype and name not in types:
            raise ValueError(f"topic '{name}' is not a recorded topic of docs/interface.md; "
                             f"give its type as "
                             f"'{name}:pkg/msg/Type'")
        out[name] = msgtype.strip() or types[name]
    return out


class BagRecorder(Node):
    """Node ``mip_record``: raw subscriptions to ``topics``, written to a new bag.

    Parameters
    ----------
    bag_path : str or Path
        New bag directory (see :func:`mip_control.bags.writer.unique_bag_path`).
    storage : {'mcap', 'sqlite3'}
    topics : sequence of str, optional
        Relative names (default: every recorded topic of ``docs/interface.md``);
        ``name:pkg/msg/Type`` for others.
    cmd_vel_stamped : bool, optional
        Record ``cmd_vel`` as TwistStamped; default the ``cmd_vel_stamped`` parameter.
    **kwargs
        For :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ``cli_args``).

    Call :meth:`close` (or ``destroy_node``) to finish the bag.
    """

    def __init__(self, bag_path: str | Path, *, storage: str = 'mcap',
                 topics: Sequence[str] | None = None,
                 cmd_vel_stamped: bool | None = None, **kwargs):
        super().__init__('mip_record', **kwargs)
        self.declare_parameter('cmd_vel_stamped', False)
        if cmd_vel_stamped is None:
            cmd_vel_stamped = bool(self.get_parameter('cmd_vel_stamped').value)
        self.topics = parse_topics(topics, cmd_vel_stamped)
        self.bag = BagWriter(bag_path, storage).open()
        self.path = self.bag.path
        self.message_count = 0
        self._sensor_wall: OrderedDict[int, int] = OrderedDict()
        self._latency_ns: list[int] = []
        self._subs = {}
        for name, msgtype in self.topics.items():
            sub = self.create_subscription(
                _message_class(msgtype), name,
                lambda data, n=name: self._on_message(n, data), _subscription_qos(name),
                raw=True)
            self._subs[name] = sub
        # steady clock: flushes also while sim time stands still (paused plant, no /clock)
        self._flush_timer = self.create_timer(FLUSH_PERIOD, self.bag.flush,
                                              clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _offered_qos(self, name: str) -> list[dict]:
        infos = self.get_publishers_info_by_topic(self._subs[name].topic_name)
        if infos:
            return [qos_to_dict(i.qos_profile) for i in infos]
        return [qos_to_dict(_interface_publisher_qos(name))]

    def _on_message(self, name: str, data: bytes) -> None:
        if not self.bag.is_open:
            return
        t = self.get_clock().now().nanoseconds
        topic = self._subs[name].topic_name
        if not self.bag.has_topic(topic):
            self.bag.add_topic(topic, self.topics[name], self._offered_qos(name))
        self.bag.write(topic, t, data)
        self.message_count += 1
        if name in _LATENCY_FROM or name == 'wheel_cmd':
            self._note_latency(name, data)

    def _note_latency(self, name: str, data: bytes) -> None:
        stamp = header_stamp_ns(data)
        wall = time.monotonic_ns()
        if name == 'wheel_cmd':
            start = self._sensor_wall.get(stamp)
            if start is not None:
                self._latency_ns.append(wall - start)
        elif stamp not in self._sensor_wall:
            self._sensor_wall[stamp] = wall
            if len(self._sensor_wall) > 1000:
                self._sensor_wall.popitem(last=False)

    def counts(self) -> dict[str, int]:
        """Messages written per bag topic so far."""
        return dict(self.bag.counts)

    def sensor_to_command_wall(self) -> dict | None:
        """Percentiles (ms) of wall time sensor arrival -> wheel_cmd arrival, or None."""
        if not self._latency_ns:
            return None
        return percentiles(np.asarray(self._latency_ns, float) * 1e-6)

    def close(self) -> None:
        """Finish the bag (index, ``metadata.yaml``); later messages are ignored."""
        if not self.bag.is_open:
            return
        use_sim = bool(self.get_parameter('use_sim_time').value)
        self.bag.set_custom_data('mip_record.clock', 'sim' if use_sim else 'wall')
        lat = self.sensor_to_command_wall()
        if lat is not None:
            self.bag.set_custom_data('mip_record.sensor_to_command_wall', json.dumps(lat))
        self.bag.close()

    def drain(self, executor, bound: float = 1.0) -> int:
        """Take what is already queued: spin ``executor`` until two idle rounds (at most
        ``bound`` wall seconds); returns the messages taken."""
        start = self.message_count
        deadline = time.monotonic() + bound
        idle = 0
        while idle < 2 and time.monotonic() < deadline:
            before = self.message_count
            executor.spin_once(timeout_sec=0.02)
            idle = idle + 1 if self.message_count == before else 0
        return self.message_count - start

    def destroy_node(self):
        self.close()
        return super().destroy_node()
