"""Reading and writing rosbag2 bags with ``rosbags`` (no rclpy).

Bags are written in rosbag2 format version 9 (Jazzy), MCAP or SQLite 3 storage, with the
message definitions embedded, so ``ros2 bag info/play`` and any rosbags reader open them.
:func:`read_topics` reads our bags and bags from ``ros2 bag record`` alike.

Topic names: a bag stores fully qualified names (``/imu``, ``/robot2/imu``);
:func:`read_topics` returns them relative to a namespace (``imu``), like SPEC.md names them.

The array converters follow the SPEC.md message layouts; times are in seconds: ``t`` is the
header stamp (when the message has one), ``t_rx`` the bag timestamp (receive time on the
recorder's clock).
"""
from __future__ import annotations

import functools
import math
import os
import time
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import yaml

from mip_control.conventions import WHEEL_JOINTS, stamp_ns, yaw_pitch

__all__ = [
    'STORAGES', 'TOPIC_TYPES', 'BagError', 'typestore', 'unique_bag_path', 'new_bag_path',
    'make_qos', 'BagWriter', 'read_topics', 'read_metadata', 'relative_name',
    'header_stamp_ns', 'odometry_arrays', 'joint_state_arrays', 'wheel_command_arrays',
    'twist_arrays', 'imu_arrays', 'serialize',
]

STORAGES = ('mcap', 'sqlite3')
# The project's topics (SPEC.md) and their types; cmd_vel may be TwistStamped instead.
TOPIC_TYPES = {
    'cmd_vel': 'geometry_msgs/msg/Twist',
    'imu': 'sensor_msgs/msg/Imu',
    'joint_states': 'sensor_msgs/msg/JointState',
    'odom': 'nav_msgs/msg/Odometry',
    'ground_truth/odom': 'nav_msgs/msg/Odometry',
    'wheel_cmd': 'sensor_msgs/msg/JointState',
    'steering_cmd': 'sensor_msgs/msg/JointState',
    'disturbance': 'geometry_msgs/msg/WrenchStamped',
    'clock': 'rosgraph_msgs/msg/Clock',
    'diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}
_INFINITE = (2147483647, 4294967295)        # how rosbag2 writes an infinite QoS duration


@functools.lru_cache(maxsize=1)
def typestore():
    """The rosbags type store of ROS 2 Jazzy (message definitions, CDR codec)."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def unique_bag_path(base_dir: str | Path, stem: str) -> Path:
    """A bag directory ``base_dir/stem`` that does not exist yet (``stem_1``, ``stem_2``...).

    Never returns an existing path, so a new recording never overwrites an old one.
    ``base_dir`` is created if needed; the bag directory itself is not.
    """
    base = Path(base_dir)
    base.mkdir(parents=True, exist_ok=True)
    candidate = base / stem
    k = 0
    while candidate.exists():
        k += 1
        candidate = base / f'{stem}_{k}'
    return candidate


def new_bag_path(base_dir: str | Path, prefix: str) -> Path:
    """``base_dir/<prefix>_<date>_<time>_<pid>``: unique even for two processes started in
    the same second (:func:`unique_bag_path` adds ``_N`` within one process)."""
    return unique_bag_path(base_dir, f"{prefix}_{time.strftime('%Y%m%d_%H%M%S')}_{os.getpid()}")


def _qos_time(value) -> Any:
    from rosbags.interfaces import QosTime
    if value is None:
        return QosTime(*_INFINITE)
    if isinstance(value, Mapping):
        return QosTime(int(value['sec']), int(value['nsec']))
    ns = int(value)
    if ns < 0 or ns >= _INFINITE[0] * 10**9:
        return QosTime(*_INFINITE)
    return QosTime(ns // 10**9, ns % 10**9)


def make_qos(reliability: str = 'reliable', durability: str = 'volatile',
             history: str = 'keep_last', depth: int = 10, deadline=None, lifespan=None,
             liveliness: str = 'automatic', liveliness_lease_duration=None,
             avoid_ros_namespace_conventions: bool = False):
    """A ``rosbags.interfaces.Qos`` from names as in a rosbag2 v9 ``metadata.yaml``.

    Durations are ``None`` (infinite), integer nanoseconds or ``{'sec', 'nsec'}``.
    Enum names are case-insensitive (``'best_effort'``, ``'keep_last'``, ``'unknown'``).
    """
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability)
    return Qos(QosHistory[history.upper()], int(depth), QosReliability[reliability.upper()],
               QosDurability[durability.upper()], _qos_time(deadline), _qos_time(lifespan),
               QosLiveliness[liveliness.upper()], _qos_time(liveliness_lease_duration),
               bool(avoid_ros_namespace_conventions))


def _as_qos(profile):
    from rosbags.interfaces import Qos
    if isinstance(profile, Qos):
        return profile
    if isinstance(profile, Mapping):
        return make_qos(**profile)
    raise TypeError(f'offered QoS must be a rosbags Qos or a mapping, got {profile!r}')


class BagWriter:
    """Context manager writing serialized (CDR) messages to a new rosbag2 bag.

    Parameters
    ----------
    path : str or Path
        Bag directory; must not exist (see :func:`unique_bag_path`).
    storage : {'mcap', 'sqlite3'}
    version : int
        rosbag2 metadata version (9 = Jazzy).

    Examples
    --------
    >>> with BagWriter(unique_bag_path('runs', 'demo')) as bag:       # doctest: +SKIP
    ...     bag.add_topic('/imu', 'sensor_msgs/msg/Imu', [make_qos('best_effort', depth=5)])
    ...     bag.write('/imu', t_ns, cdr_bytes)
    """

    def __init__(self, path: str | Path, storage: str = 'mcap', version: int = 9):
        from rosbags.rosbag2 import StoragePlugin, Writer
        if storage not in STORAGES:
            raise ValueError(f'storage must be one of {STORAGES}, got {storage!r}')
        self.path = Path(path)
        self.storage = storage
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        self._writer = Writer(self.path, version=version, storage_plugin=plugin)
        self._typestore = None
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self._open = False

    def open(self) -> 'BagWriter':
        """Create the bag directory and storage file (its header on disk)."""
        self._writer.open()
        self._open = True
        self.flush()
        return self

    @property
    def is_open(self) -> bool:
        """True between :meth:`open` and :meth:`close`."""
        return self._open

    def add_topic(self, name: str, msgtype: str,
                  offered_qos_profiles: Sequence[Any] = ()) -> None:
        """Register topic ``name`` of ``msgtype`` (e.g. ``'sensor_msgs/msg/Imu'``).

        ``offered_qos_profiles`` lists the publishers' QoS (rosbags ``Qos`` or mappings for
        :func:`make_qos`); it is stored in the bag as ``ros2 bag record`` does.
        """
        if name in self._connections:
            raise ValueError(f'topic {name!r} already added')
        if self._typestore is None:
            self._typestore = typestore()
        self._connections[name] = self._writer.add_connection(
            name, msgtype, typestore=self._typestore,
            offered_qos_profiles=[_as_qos(p) for p in offered_qos_profiles])
        self.counts[name] = 0

    def has_topic(self, name: str) -> bool:
        """Whether :meth:`add_topic` was called for ``name``."""
        return name in self._connections

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Append one serialized message received at ``timestamp_ns``."""
        self._writer.write(self._connections[topic], int(timestamp_ns), data)
        self.counts[topic] += 1

    def flush(self) -> None:
        """Put what was written so far on disk, so that a killed process loses nothing older.

        MCAP: close the pending chunk (rosbags closes one only past 1 MiB) and flush the
        file buffer; the file then ends in complete chunks, which
        :mod:`mip_control.tools.bag_salvage` reads without the footer. SQLite 3: commit the
        transaction (rosbags commits only on close). Uses the storage objects of rosbags
        0.11 (``Writer.storage``: ``McapWriter.chunk``, ``close_chunk``, ``bio``;
        ``Sqlite3Writer.conn``), pinned in setup.py; test_bag checks the behaviour.
        """
        if not self._open:
            return
        store = self._writer.storage
        if self.storage == 'mcap':
            if store.chunk.msgs:                # schema/channel records wait for a message
                store.close_chunk()
            store.bio.flush()
        else:
            store.conn.commit()

    def set_custom_data(self, key: str, value: str) -> None:
        """A ``custom_data`` entry of ``metadata.yaml`` (written on close)."""
        self._writer.set_custom_data(key, str(value))

    def close(self) -> None:
        """Write the index and ``metadata.yaml``; idempotent."""
        if self._open:
            self._open = False
            self._writer.close()

    def __enter__(self) -> 'BagWriter':
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()           # keep what was written, even after an exception


class BagError(ValueError):
    """A bag that cannot be read (missing, not a rosbag2 bag, damaged)."""


def _bag_errors():
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag2 import ReaderError
    return (AnyReaderError, ReaderError, OSError, yaml.YAMLError, KeyError, TypeError)


def read_metadata(bag_path: str | Path) -> dict:
    """The ``rosbag2_bagfile_information`` mapping of a bag's ``metadata.yaml``.

    Raises
    ------
    BagError
    """
    try:
        doc = yaml.safe_load((Path(bag_path) / 'metadata.yaml').read_text())
        return doc['rosbag2_bagfile_information']
    except _bag_errors() as exc:
        raise BagError(f'{bag_path}: cannot read metadata.yaml: {exc}') from None


def relative_name(name: str, namespace: str) -> str | None:
    """``/ns/imu`` relative to ``ns`` (``imu``); ``None`` outside the namespace."""
    ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
    if ns:
        if not name.startswith(ns + '/'):
            return None
        name = name[len(ns):]
    return name.lstrip('/')


def read_topics(bag_path: str | Path, topics: Iterable[str] | None = None,
                namespace: str = '') -> dict[str, list[tuple[int, Any]]]:
    """Deserialized messages per topic, in bag order.

    Parameters
    ----------
    bag_path : str or Path
        A rosbag2 directory (ours or from ``ros2 bag record``).
    topics : iterable of str, optional
        Relative names to read (default: all).
    namespace : str
        Robot namespace the names are relative to (``''`` or ``'robot2'``).

    Returns
    -------
    dict
        ``{relative topic: [(bag timestamp ns, message), ...]}``; a requested topic absent
        from the bag maps to ``[]``.

    Raises
    ------
    BagError
        The bag cannot be read (the message says why).
    """
    from rosbags.highlevel import AnyReader
    wanted = None if topics is None else {t.lstrip('/') for t in topics}
    out: dict[str, list[tuple[int, Any]]] = {t: [] for t in wanted or ()}
    try:
        with AnyReader([Path(bag_path)], default_typestore=typestore()) as reader:
            conns = []
            for c in reader.connections:
                rel = relative_name(c.topic, namespace)
                if rel is not None and (wanted is None or rel in wanted):
                    conns.append(c)
                    out.setdefault(rel, [])
            # rosbags reads every connection when given none
            for conn, t_ns, raw in reader.messages(connections=conns) if conns else ():
                out[relative_name(conn.topic, namespace)].append(
                    (t_ns, reader.deserialize(raw, conn.msgtype)))
    except _bag_errors() as exc:
        raise BagError(f'{bag_path}: cannot read the bag: {exc}') from None
    return out


def _to_rosbags(ts, msg):
    mod = type(msg).__module__.split('.')
    cls = ts.types[f'{mod[0]}/{mod[1]}/{type(msg).__name__}']
    kwargs = {}
    for field, ftype in msg.get_fields_and_field_types().items():
        v = getattr(msg, field)
        base = ftype.split('<')[-1].split('[')[0].rstrip('>').split(',')[0]
        if hasattr(v, 'get_fields_and_field_types'):
            v = _to_rosbags(ts, v)
        elif base in _DTYPES and not isinstance(v, (int, float, bool, bytes)):
            v = np.asarray(v if not isinstance(v, (bytes, bytearray)) else list(v),
                           dtype=_DTYPES[base])              # array of primitives
        elif isinstance(v, bytes) and len(v) == 1:
            v = v[0]                                          # a single byte
        elif isinstance(v, (list, tuple)) and v and hasattr(v[0], 'get_fields_and_field_types'):
            v = [_to_rosbags(ts, e) for e in v]
        kwargs[field] = v
    return cls(**kwargs)


_DTYPES = {'double': np.float64, 'float': np.float32, 'int8': np.int8, 'uint8': np.uint8,
           'int16': np.int16, 'uint16': np.uint16, 'int32': np.int32, 'uint32': np.uint32,
           'int64': np.int64, 'uint64': np.uint64, 'octet': np.uint8, 'byte': np.uint8,
           'boolean': np.bool_}


def serialize(msg) -> bytes:
    """CDR bytes of an rclpy message, serialized by the rosbags typestore.

    For writing bags from Python objects. (``rclpy.serialization.serialize_message`` of the
    PyPI rclpy 7.1 wheels appends stray bytes to messages with sequences, e.g.
    JointState, which strict readers such as rosbags refuse; the wire bytes a ``raw=True``
    subscription delivers are exact.)
    """
    ts = typestore()
    obj = _to_rosbags(ts, msg)
    return bytes(ts.serialize_cdr(obj, obj.__msgtype__))


# --------------------------------------------------------------------------- converters

def header_stamp_ns(data: bytes | memoryview) -> int | None:
    """Header stamp of a serialized message whose first field is ``std_msgs/Header``.

    Reads the CDR bytes directly (encapsulation header, then ``int32 sec``, ``uint32
    nanosec``); ``None`` if the buffer is too short. Only meaningful for stamped types.
    """
    if len(data) < 12:
        return None
    order = 'little' if bytes(data[1:2]) == b'\x01' else 'big'
    sec = int.from_bytes(bytes(data[4:8]), order, signed=True)
    nsec = int.from_bytes(bytes(data[8:12]), order)
    return sec * 1_000_000_000 + nsec


def _times(msgs):
    return np.array([t for t, _ in msgs], float) * 1e-9


def odometry_arrays(msgs: Sequence[tuple[int, Any]]) -> dict[str, np.ndarray]:
    """Arrays of ``odom`` / ``ground_truth/odom`` messages from :func:`read_topics`.

    Returns
    -------
    dict
        ``t`` (header stamp, s), ``t_rx`` (bag time, s), ``X``, ``Y`` (m, odom frame),
        ``v`` (forward speed, m/s), ``phi`` (pitch), ``delta`` (yaw), ``yaw_rate``,
        ``phi_dot`` (rad, rad/s) -- the keys :func:`mip_control.metrics.summary` reads.
    """
    a = np.zeros((len(msgs), 10))
    for i, (_, m) in enumerate(msgs):
        p, q, tw = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
        a[i] = (stamp_ns(m.header.stamp) * 1e-9, p.x, p.y, q.x, q.y, q.z, q.w,
                tw.linear.x, tw.angular.y, tw.angular.z)
    delta, phi = yaw_pitch(a[:, 3], a[:, 4], a[:, 5], a[:, 6])
    return {'t': a[:, 0], 't_rx': _times(msgs), 'X': a[:, 1], 'Y': a[:, 2], 'v': a[:, 7],
            'phi': phi, 'delta': delta, 'yaw_rate': a[:, 9], 'phi_dot': a[:, 8]}


def _by_name(names, values, order):
    d = dict(zip(names, values))
    return [float(d.get(n, math.nan)) for n in order]


def joint_state_arrays(msgs: Sequence[tuple[int, Any]],
                       names: Sequence[str] = WHEEL_JOINTS) -> dict[str, np.ndarray]:
    """``t``, ``t_rx`` and ``position``, ``velocity``, ``effort`` of shape ``(n, len(names))``.

    Columns follow ``names`` whatever the message order; a missing value is NaN.
    """
    k = len(names)
    out = {f: np.full((len(msgs), k), np.nan) for f in ('position', 'velocity', 'effort')}
    t = np.zeros(len(msgs))
    for i, (_, m) in enumerate(msgs):
        t[i] = stamp_ns(m.header.stamp) * 1e-9
        for f in out:
            vals = getattr(m, f)
            if len(vals):
                out[f][i] = _by_name(m.name, vals, names)
    return {'t': t, 't_rx': _times(msgs), **out}


def wheel_command_arrays(msgs: Sequence[tuple[int, Any]]) -> dict[str, np.ndarray]:
    """``wheel_cmd`` as ``t`` (stamp = the odom it answers), ``t_rx``, ``left``, ``right``."""
    js = joint_state_arrays(msgs)
    return {'t': js['t'], 't_rx': js['t_rx'], 'left': js['effort'][:, 0],
            'right': js['effort'][:, 1]}


def twist_arrays(msgs: Sequence[tuple[int, Any]]) -> dict[str, np.ndarray]:
    """``cmd_vel`` (Twist or TwistStamped) as ``t``, ``t_rx``, ``v`` (linear.x), ``w`` (angular.z).

    A plain Twist has no stamp: ``t`` is then the bag time.
    """
    t, v, w = [], [], []
    for t_ns, m in msgs:
        if hasattr(m, 'twist'):
            t.append(stamp_ns(m.header.stamp) * 1e-9)
            m = m.twist
        else:
            t.append(t_ns * 1e-9)
        v.append(m.linear.x)
        w.append(m.angular.z)
    return {'t': np.array(t, float), 't_rx': _times(msgs), 'v': np.array(v, float),
            'w': np.array(w, float)}


def imu_arrays(msgs: Sequence[tuple[int, Any]]) -> dict[str, np.ndarray]:
    """``t``, ``t_rx``, ``gyro`` and ``accel`` (``(n, 3)``, body frame) of Imu messages."""
    g = np.array([(m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z)
                  for _, m in msgs], float).reshape(-1, 3)
    a = np.array([(m.linear_acceleration.x, m.linear_acceleration.y,
                   m.linear_acceleration.z) for _, m in msgs], float).reshape(-1, 3)
    t = np.array([stamp_ns(m.header.stamp) * 1e-9 for _, m in msgs], float)
    return {'t': t, 't_rx': _times(msgs), 'gyro': g, 'accel': a}
