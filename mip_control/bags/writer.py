"""Writing rosbag2 bags with ``rosbags`` (no rclpy).

Bags are written in rosbag2 format version 9 (Jazzy), MCAP or SQLite 3 storage, with the
message definitions embedded, so ``ros2 bag info/play`` and any rosbags reader open them
(:mod:`mip_control.bags.reader` reads them back; :mod:`mip_control.bags.salvage` reads and
repairs a bag left unclosed). The topics and their types are those of the interface
(``docs/interface.md``).

When the disk fails under a bag being written (full, an I/O error), :class:`BagWriter`
goes back to what its last flush put on disk (:mod:`mip_control.bags.durable`), closes the
bag with that if it can (else leaves it unclosed, for :mod:`mip_control.bags.salvage`),
and raises :class:`BagWriteError`, whose text is the one line to show the user: what was
kept, up to when, what was lost.
"""
from __future__ import annotations

import datetime
import functools
import os
import shutil
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from mip_control.bags import durable
from mip_control.conventions.interface import RECORDED_TOPICS

__all__ = ['STORAGES', 'TOPIC_TYPES', 'typestore', 'unique_bag_path', 'new_bag_path',
           'make_qos', 'BagWriter', 'BagWriteError', 'format_bag_time', 'serialize',
           'header_stamp_ns']

STORAGES = ('mcap', 'sqlite3')
#: The project's topics and their types (:data:`mip_control.conventions.interface.TOPICS`,
#: ``docs/interface.md``): what ``mip record`` records; cmd_vel may be TwistStamped instead.
TOPIC_TYPES = dict(RECORDED_TOPICS)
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
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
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


def format_bag_time(t_ns: int) -> str:
    """A bag timestamp for people: seconds (sim time), or a UTC date and time for the
    timestamps of wall-clock bags (after 2001)."""
    if t_ns >= 10**18:
        t = datetime.datetime.fromtimestamp(t_ns * 1e-9, datetime.timezone.utc)
        return t.strftime('%Y-%m-%d %H:%M:%S.%f')[:-3] + ' UTC'
    return f'{t_ns * 1e-9:.3f} s'


class BagWriteError(OSError):
    """Writing a bag failed (disk full, I/O error); ``str()`` is the line for the user.

    Attributes: ``path`` (bag directory), ``cause`` (the storage's exception), ``kept``
    (messages on disk), ``last_ns`` (bag time of the last message kept, or ``None``),
    ``lost`` (messages received but not on disk), ``closed`` (the bag has its index and
    ``metadata.yaml``; else it is left unclosed, for :mod:`mip_control.bags.salvage`).
    """

    def __init__(self, path: Path, cause: BaseException, kept: int = 0,
                 first_ns: int | None = None, last_ns: int | None = None, lost: int = 0,
                 closed: bool = False, created: bool = True):
        self.path, self.cause, self.kept, self.lost = path, cause, kept, lost
        self.first_ns, self.last_ns, self.closed, self.created = first_ns, last_ns, closed, created
        super().__init__(getattr(cause, 'errno', None), self._line())

    def _line(self) -> str:
        why = durable.reason(self.cause)
        if not self.created:
            return f'{self.path}: cannot create the bag: {why}'
        if self.kept and self.last_ns is not None:
            span = (self.last_ns - self.first_ns) * 1e-9
            kept = (f'kept {self.kept} messages, up to bag time {format_bag_time(self.last_ns)} '
                    f'({span:.2f} s after the first)')
        else:
            kept = 'kept no messages'
        lost = f', lost the last {self.lost} received' if self.lost else ''
        end = ('the bag is closed and reads as any other' if self.closed else
               'the bag is left unclosed (no room for its index): mip analyze reads it, '
               f'mip record --repair {self.path} --out DIR completes it elsewhere')
        return f'{self.path}: {why}: {kept}{lost}; {end}'

    def __str__(self) -> str:
        return self.strerror


class BagWriter:
    """Context manager writing serialized (CDR) messages to a new rosbag2 bag.

    Parameters
    ----------
    path : str or Path
        Bag directory; must not exist (see :func:`unique_bag_path`).
    storage : {'mcap', 'sqlite3'}
    version : int
        rosbag2 metadata version (9 = Jazzy).

    When the disk fails (full, I/O error), :meth:`write`, :meth:`flush` or :meth:`close`
    raise :class:`BagWriteError` once the bag holds what the last flush put on disk (closed
    if the disk leaves room for that); ``failure`` keeps it and the writer is closed.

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
        self.failure: BagWriteError | None = None
        self._times = [None, None]                  # first, last bag time written
        self._mark = durable.Mark()
        self._mark_times = [None, None]

    def open(self) -> 'BagWriter':
        """Create the bag directory and storage file (its header on disk).

        Raises
        ------
        BagWriteError
            The disk has no room for the storage file (the directory is removed again).
        """
        try:
            self._writer.open()
            if self.storage == 'mcap':
                store = self._writer.storage
                offset = store.bio.tell()
                store.bio.flush()
                fd = os.dup(store.bio.fileno())
                store.bio.close()
                store.bio = durable.DurableFile(fd, offset)
        except durable.STORAGE_ERRORS as exc:
            if self._writer.storage is not None:
                self._writer.abort()
            shutil.rmtree(self.path, ignore_errors=True)
            raise BagWriteError(self.path, exc, created=False) from None
        self._open = True
        self.flush()
        return self

    @property
    def is_open(self) -> bool:
        """True between :meth:`open` and :meth:`close` (or a failure)."""
        return self._open

    def add_topic(self, name: str, msgtype: str,
                  offered_qos_profiles: Sequence[Any] = ()) -> None:
        """Register topic ``name`` of ``msgtype`` (e.g. ``'sensor_msgs/msg/Imu'``).

        ``offered_qos_profiles`` lists the publishers' QoS (rosbags ``Qos`` or mappings for
        :func:`make_qos`); it is stored in the bag as ``ros2 bag record`` does.
        """
        if name in self._connections:
            raise ValueError(f'topic {name!r} already added')
        self._check()
        if self._typestore is None:
            self._typestore = typestore()
        try:
            self._connections[name] = self._writer.add_connection(
                name, msgtype, typestore=self._typestore,
                offered_qos_profiles=[_as_qos(p) for p in offered_qos_profiles])
        except durable.STORAGE_ERRORS as exc:
            self._fail(exc)
        self.counts[name] = 0

    def has_topic(self, name: str) -> bool:
        """Whether :meth:`add_topic` was called for ``name``."""
        return name in self._connections

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Append one serialized message received at ``timestamp_ns``."""
        self._check()
        t = int(timestamp_ns)
        try:
            self._writer.write(self._connections[topic], t, data)
        except durable.STORAGE_ERRORS as exc:
            self._fail(exc)
        self.counts[topic] += 1
        first, last = self._times
        self._times = [t if first is None else min(first, t), t if last is None else max(last, t)]

    def flush(self) -> None:
        """Put what was written so far on disk, so that a killed process loses nothing older.

        MCAP: close the pending chunk (rosbags closes one only past 1 MiB) and write the
        file's bytes (:class:`mip_control.bags.durable.DurableFile`); the file then ends in
        complete chunks, which :mod:`mip_control.bags.salvage` reads without the footer.
        SQLite 3: commit the transaction (rosbags commits only on close). Uses the storage
        objects of rosbags 0.11 (``Writer.storage``: ``McapWriter.chunk``, ``close_chunk``,
        ``bio``; ``Sqlite3Writer.conn``), pinned in setup.py; test_bag checks the behaviour.
        """
        if not self._open:
            return
        store = self._writer.storage
        try:
            if self.storage == 'mcap':
                if store.chunk.msgs:                # schema/channel records wait for a message
                    store.close_chunk()
                store.bio.flush()
            else:
                store.conn.commit()
        except durable.STORAGE_ERRORS as exc:
            self._fail(exc)
        self._mark = durable.take_mark(self._writer, self.counts)
        self._mark_times = list(self._times)

    def set_custom_data(self, key: str, value: str) -> None:
        """A ``custom_data`` entry of ``metadata.yaml`` (written on close)."""
        self._writer.set_custom_data(key, str(value))

    def close(self) -> None:
        """Write the index and ``metadata.yaml``; idempotent.

        Raises
        ------
        BagWriteError
            The disk failed (the bag is closed, or left unclosed, with what was on disk).
        """
        if not self._open:
            return
        self.flush()
        self._open = False
        try:
            self._writer.close()
        except durable.STORAGE_ERRORS as exc:
            self._open = True
            self._fail(exc)

    def _check(self) -> None:
        if self.failure is not None:
            raise self.failure
        if not self._open:
            raise ValueError(f'{self.path}: the bag is not open')

    def _fail(self, exc: BaseException) -> None:
        """Back to the last flush, close with that if the disk lets us, raise BagWriteError."""
        written = sum(self.counts.values())
        self._open = False
        closed = False
        if self._writer.storage is None:           # storage file complete, metadata.yaml not
            self._abandon()
        else:
            durable.restore(self._writer, self._mark)
            self.counts = {t: self._mark.counts.get(t, 0) for t in self.counts}
            self._times = list(self._mark_times)
            try:
                self._writer.close()
                closed = True
            except durable.STORAGE_ERRORS:
                self._abandon()
        kept = sum(self.counts.values())
        first, last = self._times
        self.failure = BagWriteError(self.path, exc, kept, first, last, written - kept, closed)
        raise self.failure from None

    def _abandon(self) -> None:
        """After a failed close: the storage file as the last flush left it, no metadata."""
        store = self._writer.storage
        self._writer.storage = None
        if store is not None:
            if self.storage == 'mcap':
                store.bio.truncate(self._mark.offset)
                store.bio.abandon()
            else:
                try:
                    store.abort()
                except durable.STORAGE_ERRORS:
                    pass
        for name in ('metadata.yaml.tmp', 'metadata.yaml'):
            (self.path / name).unlink(missing_ok=True)

    def __enter__(self) -> 'BagWriter':
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()           # keep what was written, even after an exception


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
