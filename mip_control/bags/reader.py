"""Reading rosbag2 bags with ``rosbags`` (no rclpy): ours and ``ros2 bag record``'s alike.

Topic names: a bag stores fully qualified names (``/imu``, ``/robot2/imu``);
:func:`read_topics` returns them relative to a namespace (``imu``), as the interface
(``docs/interface.md``) names them.

The array converters follow the interface's message layouts; times are in seconds: ``t``
is the header stamp (when the message has one), ``t_rx`` the bag timestamp (receive time
on the recorder's clock).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
import yaml

from mip_control.bags.writer import typestore
from mip_control.conventions import WHEEL_JOINTS, stamp_ns, yaw_pitch

__all__ = ['BagError', 'read_metadata', 'relative_name', 'read_topics', 'odometry_arrays',
           'joint_state_arrays', 'wheel_command_arrays', 'twist_arrays', 'imu_arrays']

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
        The bag cannot be read (the message says why; damaged content included:
        :mod:`mip_control.bags.salvage` reads what it can of such a bag).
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
    except Exception as exc:          # what rosbags raises on damaged content, of any kind
        raise BagError(f'{bag_path}: cannot read the bag ({type(exc).__name__}: {exc})') \
            from None
    return out


def _times(msgs):
    return np.array([t for t, _ in msgs], float) * 1e-9


def odometry_arrays(msgs: Sequence[tuple[int, Any]]) -> dict[str, np.ndarray]:
    """Arrays of ``odom`` / ``ground_truth/odom`` messages from :func:`read_topics`.

    Returns
    -------
    dict
        ``t`` (header stamp, s), ``t_rx`` (bag time, s), ``X``, ``Y`` (m, odom frame),
        ``v`` (forward speed, m/s), ``phi`` (pitch), ``delta`` (yaw), ``yaw_rate``,
        ``phi_dot`` (rad, rad/s) -- the keys :func:`mip_control.analysis.metrics.summary` reads.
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
