"""``mip record``: record the project's topics to a rosbag2 bag (node ``mip_record``).

The recorder subscribes with ``raw=True``, so the serialized CDR bytes go into the bag
unchanged (no deserialisation, no re-serialisation), and writes them through
:class:`mip_control.bag.BagWriter`. Bag timestamps are the node clock at reception (sim time
when ``use_sim_time`` is true, as ``ros2 bag record --use-sim-time``). Each topic is added
to the bag when its first message arrives, with the QoS its publishers offer (from the ROS
graph), as ``ros2 bag record`` does.

Loop latency in wall time: the recorder also notes the wall-clock (monotonic) arrival of
the first ``imu``/``joint_states`` message of each stamp and of the ``wheel_cmd`` answering
that stamp (same ``header.stamp``, SPEC.md); the percentiles of the difference are stored
in the bag's ``custom_data`` (``mip_record.loop_latency_wall``, JSON, milliseconds), since
under lockstep the sim-time latency is zero by construction.

rclpy is imported only when :class:`BagRecorder` or :func:`record_main` is used, so the
``mip`` CLI can build its parser (:func:`add_record_arguments`) without ROS.
"""
from __future__ import annotations

import argparse
import functools
import importlib
import json
import os
import signal
import sys
import time
from collections import OrderedDict
from pathlib import Path
from typing import Sequence

import numpy as np

from mip_control.tools.metrics import percentiles
from mip_control.tools.bag import STORAGES, TOPIC_TYPES, BagWriter, header_stamp_ns, unique_bag_path

__all__ = ['BagRecorder', 'DEFAULT_TOPICS', 'add_record_arguments', 'record_main', 'main',
           'qos_to_dict']

DEFAULT_TOPICS = tuple(TOPIC_TYPES)
SENSOR_TOPICS = ('imu', 'joint_states', 'ground_truth/odom')     # best effort (SENSOR_QOS)
_DEPTH = 1000                # deep queues: the recorder must not drop what it is sent
_LATENCY_FROM = ('imu', 'joint_states')


def qos_to_dict(q) -> dict:
    """An rclpy QoS profile as the mapping :func:`mip_control.bag.make_qos` takes."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, ReliabilityPolicy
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
    """Matches the publishers of SPEC.md: SENSOR_QOS (best effort) or reliable."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    rel = ReliabilityPolicy.BEST_EFFORT if topic in SENSOR_TOPICS else ReliabilityPolicy.RELIABLE
    return QoSProfile(depth=_DEPTH, reliability=rel, history=HistoryPolicy.KEEP_LAST)


def _spec_publisher_qos(topic: str):
    """What the SPEC.md publishers offer (stored when the graph no longer shows them)."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    if topic in SENSOR_TOPICS:
        return qos_profile_sensor_data
    return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_LAST)


def parse_topics(items: Sequence[str] | None, cmd_vel_stamped: bool = False) -> dict[str, str]:
    """``{relative name: msgtype}``; an item is ``name`` (a SPEC.md topic) or ``name:pkg/msg/T``."""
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
            raise ValueError(f"topic '{name}' is not a topic of SPEC.md; give its type as "
                             f"'{name}:pkg/msg/Type'")
        out[name] = msgtype.strip() or types[name]
    return out


@functools.lru_cache(maxsize=1)
def _recorder_class():
    from rclpy.node import Node

    class BagRecorder(Node):
        """Node ``mip_record``: raw subscriptions to ``topics``, written to a new bag.

        Parameters
        ----------
        bag_path : str or Path
            New bag directory (see :func:`mip_control.bag.unique_bag_path`).
        storage : {'mcap', 'sqlite3'}
        topics : sequence of str, optional
            Relative names (default: every topic of SPEC.md); ``name:pkg/msg/Type`` for
            others.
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

        def _offered_qos(self, name: str) -> list[dict]:
            infos = self.get_publishers_info_by_topic(self._subs[name].topic_name)
            if infos:
                return [qos_to_dict(i.qos_profile) for i in infos]
            return [qos_to_dict(_spec_publisher_qos(name))]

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

        def loop_latency_wall(self) -> dict | None:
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
            lat = self.loop_latency_wall()
            if lat is not None:
                self.bag.set_custom_data('mip_record.loop_latency_wall', json.dumps(lat))
            self.bag.close()

        def destroy_node(self):
            self.close()
            return super().destroy_node()

    BagRecorder.__qualname__ = 'BagRecorder'
    return BagRecorder


def __getattr__(name):                 # PEP 562: BagRecorder is built on first use
    if name == 'BagRecorder':
        return _recorder_class()
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


# --------------------------------------------------------------------------- mip record

def add_record_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mip record`` (``--config`` comes from the CLI's common options)."""
    parser.add_argument('--out', default='runs', metavar='DIR',
                        help='directory for the bag (default: runs/); the bag is a new '
                             'subdirectory mip_record_<date>_<time>[_N], never overwritten')
    parser.add_argument('--storage', choices=STORAGES, default='mcap',
                        help='rosbag2 storage plugin (default: mcap)')
    parser.add_argument('--topics', default=None, metavar='T1,T2',
                        help='comma-separated relative topic names (default: all of SPEC.md: '
                             f"{','.join(DEFAULT_TOPICS)}); name:pkg/msg/Type for others")
    parser.add_argument('--duration', type=float, default=None, metavar='SECONDS',
                        help='stop after this long on the node clock: SIM seconds with '
                             'use_sim_time (counted from the first /clock), else wall '
                             'seconds (default: until Ctrl-C or SIGTERM)')
    parser.add_argument('--use-sim-time', action=argparse.BooleanOptionalAction, default=None,
                        help='stamp messages with /clock time (default: use_sim_time of the '
                             'params file, true in the packaged configs)')
    parser.add_argument('--cmd-vel-stamped', action=argparse.BooleanOptionalAction,
                        default=None, help='record cmd_vel as TwistStamped (default: '
                                           'parameter cmd_vel_stamped, false)')


def _drain(executor, node, bound_s: float = 1.0) -> None:
    """Take what is already queued: spin until two idle rounds (bounded in wall time)."""
    deadline = time.monotonic() + bound_s
    idle = 0
    while idle < 2 and time.monotonic() < deadline:
        before = node.message_count
        executor.spin_once(timeout_sec=0.02)
        idle = idle + 1 if node.message_count == before else 0


def record_main(args: argparse.Namespace) -> int:
    """Handler of ``mip record``: record until ``--duration``, Ctrl-C or SIGTERM.

    On a signal it stops spinning, takes the messages already queued, and closes the bag,
    so every message received before the signal is in it. Returns 0.
    """
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    from mip_control.parameters.paths import config_path
    from mip_control.ros.common import make_executor

    config = getattr(args, 'config', None)
    cli = ['--ros-args', '--params-file', str(config_path(config or 'mip.yaml'))]
    overrides = []
    if args.use_sim_time is not None:
        overrides.append(Parameter('use_sim_time', value=bool(args.use_sim_time)))
    topics = None if not args.topics else [t for t in args.topics.split(',') if t.strip()]
    try:
        parse_topics(topics)
    except ValueError as exc:
        print(f'mip record: error: {exc}', file=sys.stderr)
        return 2
    path = unique_bag_path(args.out, time.strftime('mip_record_%Y%m%d_%H%M%S'))

    stop: list[int] = []
    handler = lambda signum, frame: stop.append(signum)      # noqa: E731
    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = _recorder_class()(path, storage=args.storage, topics=topics,
                           cmd_vel_stamped=args.cmd_vel_stamped, cli_args=cli,
                           parameter_overrides=overrides)
        executor = make_executor('events')   # ~0.14 ms per message; SingleThreaded ~1.8 ms
        executor.add_node(node)
        sim = bool(node.get_parameter('use_sim_time').value)
        print(f'mip record: {len(node.topics)} topics -> {path} ({args.storage}), '
              f"{'sim' if sim else 'wall'} time; Ctrl-C to stop", flush=True)
        t0 = None
        wall0 = next_print = time.monotonic()
        while not stop:
            executor.spin_once(timeout_sec=0.1)
            now = node.get_clock().now().nanoseconds
            if t0 is None and now > 0:
                t0 = now
            elapsed = 0.0 if t0 is None else (now - t0) * 1e-9
            if args.duration is not None and elapsed >= args.duration:
                break
            wall = time.monotonic()
            if wall >= next_print:
                next_print = wall + 1.0
                print(f'  recorded {node.message_count} messages, {elapsed:.1f} s', flush=True)
                if sim and t0 is None and wall - wall0 > 3.0:
                    print('  (use_sim_time is on and no /clock has arrived yet)', flush=True)
        before = node.message_count
        _drain(executor, node)
        node.close()
        counts = node.counts()
        how = f'stopped by {signal.Signals(stop[0]).name}' if stop else 'duration reached'
        print(f'mip record: {node.message_count} messages in {path} ({how}; '
              f'{node.message_count - before} taken from the queues after it)', flush=True)
        for topic, n in counts.items():
            print(f'  {topic:<24} {n}')
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for s, h in previous.items():
            signal.signal(s, h)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m mip_control.recorder`` (the same options as ``mip record``)."""
    parser = argparse.ArgumentParser(prog='mip record',
                                     description="Record the project's topics to a rosbag2 bag.")
    parser.add_argument('--config', default=None, metavar='PATH',
                        help='ROS 2 params file (default: the packaged config/mip.yaml)')
    add_record_arguments(parser)
    return record_main(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
