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

Before the first ``/clock`` (``use_sim_time`` on) the node clock reads 0, the same as a
clock that says 0: a message then has no time to be stamped with. The recorder listens to
``/clock`` itself (as the node's time source does, remapped alike) and holds what comes
before the first one (at most :data:`HOLD_BYTES`; past that the oldest are dropped and
counted), then writes it, in the order it came, stamped with that first clock time; if no
``/clock`` ever comes, with 0 when the bag is closed. From then on a message is stamped
with the node clock, or the last ``/clock`` heard if the time source has not taken it in
yet, so the bag time never goes back. Header stamps are left alone: the bag time stays the
recorder's clock. (The header stamp in place of the clock was the other way; it was not
taken: ``cmd_vel`` and other unstamped types have none, and the bag time would mix the
senders' clocks with the recorder's.) ``mip run``'s plant starts its clock at 0, so there
the held messages get 0, their true time; a recorder that joins a running simulation
(``mip record --use-sim-time``) wrote them at 0 before, seconds before the rest.

When the disk fails (full, an I/O error) the bag keeps what its last flush put on disk
(:class:`mip_control.bags.writer.BagWriteError`): the recorder stops recording, keeps the
error's line in :attr:`BagRecorder.failure` and hands it to ``on_failure`` (default: the
node's error log); later messages are ignored.
"""
from __future__ import annotations

import importlib
import json
import time
from collections import OrderedDict, deque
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
from rosgraph_msgs.msg import Clock as RosClock

from mip_control.analysis.metrics import percentiles
from mip_control.bags.writer import (
    TOPIC_TYPES,
    BagWriteError,
    BagWriter,
    header_stamp_ns,
    typestore,
)
from mip_control.conventions import interface
from mip_control.ros.qos import PROFILES, topic_qos

__all__ = ['BagRecorder', 'DEFAULT_TOPICS', 'SENSOR_TOPICS', 'FLUSH_PERIOD', 'HOLD_BYTES',
           'parse_topics', 'qos_to_dict']

DEFAULT_TOPICS = tuple(TOPIC_TYPES)
SENSOR_TOPICS = interface.SENSOR_TOPICS     # best effort (SENSOR_QOS)
_DEPTH = 1000                # deep queues: the recorder must not drop what it is sent
_LATENCY_FROM = ('imu', 'joint_states')
FLUSH_PERIOD = 0.5           # s of wall time between flushes: what a SIGKILL may lose
HOLD_BYTES = 64 * 2**20      # messages held before the first /clock, at most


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
    on_failure : callable, optional
        ``on_failure(line)`` when the disk fails under the bag (default: the error log).
    **kwargs
        For :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ``cli_args``).

    Call :meth:`close` (or ``destroy_node``) to finish the bag.

    Raises
    ------
    BagWriteError
        The bag cannot be created (the disk is full).
    """

    def __init__(self, bag_path: str | Path, *, storage: str = 'mcap',
                 topics: Sequence[str] | None = None,
                 cmd_vel_stamped: bool | None = None, on_failure=None, **kwargs):
        super().__init__('mip_record', **kwargs)
        self.declare_parameter('cmd_vel_stamped', False)
        if cmd_vel_stamped is None:
            cmd_vel_stamped = bool(self.get_parameter('cmd_vel_stamped').value)
        self.topics = parse_topics(topics, cmd_vel_stamped)
        self.bag = BagWriter(bag_path, storage).open()
        self.path = self.bag.path
        typestore()              # loaded now, not at the first message (a stall past a flush)
        self.message_count = 0
        self.failure: str | None = None
        self._on_failure = on_failure
        self._held: deque[tuple[str, bytes]] = deque()
        self._held_bytes = 0
        self.dropped_before_clock = 0
        self._clock_ns: int | None = None            # the last /clock heard
        #: the recorder's own /clock listener, subscribed as rclpy's time source does
        self.clock_listener = self.create_subscription(
            RosClock, '/clock', self._on_clock, PROFILES['time_source'], raw=True)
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
        self._flush_timer = self.create_timer(FLUSH_PERIOD, self._flush,
                                              clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _offered_qos(self, name: str) -> list[dict]:
        infos = self.get_publishers_info_by_topic(self._subs[name].topic_name)
        if infos:
            return [qos_to_dict(i.qos_profile) for i in infos]
        return [qos_to_dict(_interface_publisher_qos(name))]

    def _stamp(self) -> int | None:
        """Bag time for a message arriving now; ``None`` before the first /clock."""
        clock = self.get_clock()
        now = clock.now().nanoseconds
        if not clock.ros_time_is_active:
            return now
        return None if self._clock_ns is None else max(now, self._clock_ns)

    def _on_clock(self, data: bytes) -> None:
        t = header_stamp_ns(data)
        if t is None:
            return
        self._clock_ns = t
        if self._held and self.bag.is_open:
            try:
                self._release(self._stamp())
            except BagWriteError as exc:
                self._failed(exc)

    def _on_message(self, name: str, data: bytes) -> None:
        if not self.bag.is_open:
            return
        t = self._stamp()
        if t is None:                               # before the first /clock: hold it
            self._hold(name, data)
            return
        try:
            if self._held:
                self._release(t)
            self._write(name, t, data)
        except BagWriteError as exc:
            self._failed(exc)

    def _write(self, name: str, t: int, data: bytes) -> None:
        topic = self._subs[name].topic_name
        if not self.bag.has_topic(topic):
            self.bag.add_topic(topic, self.topics[name], self._offered_qos(name))
        self.bag.write(topic, t, data)
        self.message_count += 1
        if name in _LATENCY_FROM or name == 'wheel_cmd':
            self._note_latency(name, data)

    def _hold(self, name: str, data: bytes) -> None:
        self._held.append((name, bytes(data)))
        self._held_bytes += len(data)
        while self._held_bytes > HOLD_BYTES and len(self._held) > 1:
            self._held_bytes -= len(self._held.popleft()[1])
            self.dropped_before_clock += 1

    def _release(self, t: int) -> None:
        """Write the held messages, in order, at node-clock time ``t``."""
        held, self._held, self._held_bytes = self._held, deque(), 0
        for name, data in held:
            self._write(name, t, data)

    def _flush(self) -> None:
        if not self.bag.is_open:
            return
        try:
            t = self._stamp()
            if self._held and t is not None:
                self._release(t)
            self.bag.flush()
        except BagWriteError as exc:
            self._failed(exc)

    def _failed(self, exc: BagWriteError) -> None:
        self._held, self._held_bytes = deque(), 0
        if self.failure is not None:
            return
        self.failure = str(exc)
        self.message_count = exc.kept
        if self._on_failure is not None:
            self._on_failure(self.failure)
        else:
            self.get_logger().error(self.failure)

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

    @property
    def held(self) -> int:
        """Messages waiting for the first ``/clock`` (module docstring)."""
        return len(self._held)

    def counts(self) -> dict[str, int]:
        """Messages written per bag topic so far."""
        return dict(self.bag.counts)

    def sensor_to_command_wall(self) -> dict | None:
        """Percentiles (ms) of wall time sensor arrival -> wheel_cmd arrival, or None."""
        if not self._latency_ns:
            return None
        return percentiles(np.asarray(self._latency_ns, float) * 1e-6)

    def close(self) -> None:
        """Finish the bag (index, ``metadata.yaml``); later messages are ignored. A disk
        failure ends in :attr:`failure`, never raises."""
        if not self.bag.is_open:
            return
        use_sim = bool(self.get_parameter('use_sim_time').value)
        self.bag.set_custom_data('mip_record.clock', 'sim' if use_sim else 'wall')
        lat = self.sensor_to_command_wall()
        if lat is not None:
            self.bag.set_custom_data('mip_record.sensor_to_command_wall', json.dumps(lat))
        try:
            if self._held:                                # no /clock ever came: 0
                self._release(self._stamp() or 0)
            self.bag.close()
        except BagWriteError as exc:
            self._failed(exc)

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
