"""The hot topics on the wire: CDR bytes read and written without message objects.

Every period the loop moves about ten messages. rclpy turns each received message into
a tree of Python objects (an ``Odometry`` is 45 of them and 72 doubles copied into numpy
arrays: about 35 us) and each published one back into C structures; the nodes use a
handful of fields. So the hot topics (``imu``, ``joint_states``, ``odom``,
``ground_truth/odom``, ``steering_cmd``, ``wheel_cmd``, ``clock``) are subscribed with
``raw=True`` and published as bytes, read and written here with :mod:`struct`.

The format is the one rmw serialises: an encapsulation header (``00 01``: CDR, little
endian; 2 option bytes) and the payload in XCDR1 -- every primitive aligned to its size
from the start of the payload, strings as ``uint32`` length (with the NUL) and bytes,
sequences as ``uint32`` count and elements. Readers parse the strings and sequences of
any sender (other frame ids, joint names in any order); a payload in another
representation (big endian, XCDR2) is handed to ``rclpy.serialization`` instead, so
nothing is refused for its encoding. Writers start from a template serialised by rclpy
itself and patch the changing numbers in place: only the stamp and the doubles change,
so their offsets are fixed.

The test oracle is ``rclpy.serialization`` (``test/test_cdr.py``, generated messages).
"""
from __future__ import annotations

import struct
from typing import NamedTuple

import numpy as np

from mip_control.conventions import yaw_pitch_of

__all__ = ['CdrError', 'OdomFields', 'ImuFields', 'JointFields', 'read_odometry', 'read_imu',
           'read_joint_state', 'odometry_table', 'OdometryWriter', 'ImuWriter',
           'JointStateWriter', 'ClockWriter', 'stamp_of', 'TwistFields', 'read_twist']

_LE = b'\x00\x01'
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
_STAMP_BE = struct.Struct('>iI')
_D3 = struct.Struct('<3d')
_D7 = struct.Struct('<7d')
_ODOM_BLOCK = struct.Struct('<85d')   # pose (7), its covariance (36), twist (6), covariance
_IMU_BLOCK = struct.Struct('<37d')    # orientation (4) + cov (9), gyro (3) + cov, accel + cov
_COV = struct.Struct('<36d')
_TWIST = struct.Struct('<6d')         # linear (3), angular (3)


class CdrError(ValueError):
    """Bytes that are not a message of the expected type (truncated, malformed)."""


class OdomFields(NamedTuple):
    """What the nodes read of a ``nav_msgs/Odometry``."""

    stamp_ns: int
    X: float
    Y: float
    qx: float
    qy: float
    qz: float
    qw: float
    v: float            # twist.linear.x
    phi_dot: float      # twist.angular.y
    delta_dot: float    # twist.angular.z
    pitch_var: float    # pose.covariance[4 * 6 + 4] (rot_y, rot_y)

    def state(self) -> tuple[float, float, float, float, float]:
        """``(v, phi, phi_dot, delta, delta_dot)`` as
        :func:`mip_control.conventions.odom_state` reads them from a message."""
        delta, phi = yaw_pitch_of(self.qx, self.qy, self.qz, self.qw)
        return self.v, phi, self.phi_dot, delta, self.delta_dot


class ImuFields(NamedTuple):
    """What the estimator reads of a ``sensor_msgs/Imu``."""

    stamp_ns: int
    gyro: tuple
    accel: tuple


class TwistFields(NamedTuple):
    """What the controllers read of a ``geometry_msgs/Twist`` or ``TwistStamped``."""

    stamp_ns: int | None    # header.stamp of a TwistStamped; None for a Twist
    linear_x: float
    angular_z: float


class JointFields(NamedTuple):
    """A ``sensor_msgs/JointState``: names and the three arrays, as tuples."""

    stamp_ns: int
    name: tuple
    position: tuple
    velocity: tuple
    effort: tuple


# -- reading -----------------------------------------------------------------------------

def _start(buf) -> int:
    if len(buf) < 12:
        raise CdrError(f'{len(buf)} bytes: too short for a stamped message')
    return 4


def _align(pos: int, n: int) -> int:
    r = (pos - 4) % n
    return pos + n - r if r else pos


def _u32(buf, pos: int) -> tuple[int, int]:
    pos = _align(pos, 4)
    return _U32.unpack_from(buf, pos)[0], pos + 4


def _string(buf, pos: int) -> tuple[str, int]:
    n, pos = _u32(buf, pos)
    if n == 0 or pos + n > len(buf):
        raise CdrError('string runs past the end')
    return bytes(buf[pos:pos + n - 1]).decode('utf-8', 'replace'), pos + n


def _skip_string(buf, pos: int) -> int:
    n, pos = _u32(buf, pos)
    if pos + n > len(buf):
        raise CdrError('string runs past the end')
    return pos + n


def _doubles(buf, pos: int) -> tuple[tuple, int]:
    n, pos = _u32(buf, pos)
    if n == 0:
        return (), pos
    pos = _align(pos, 8)
    if pos + 8 * n > len(buf):
        raise CdrError('sequence runs past the end')
    return struct.unpack_from(f'<{n}d', buf, pos), pos + 8 * n


def _header(buf) -> tuple[int, int]:
    """``(stamp_ns, position after frame_id)``."""
    pos = _start(buf)
    sec, nsec = _STAMP.unpack_from(buf, pos)
    return sec * 1_000_000_000 + nsec, _skip_string(buf, pos + 8)


def stamp_of(buf) -> int:
    """The ``header.stamp`` (ns) of any stamped message's bytes (it opens the payload)."""
    if len(buf) < 12:
        raise CdrError(f'{len(buf)} bytes: too short for a stamped message')
    sec, nsec = (_STAMP if buf[1] & 1 else _STAMP_BE).unpack_from(buf, 4)
    return sec * 1_000_000_000 + nsec


def _fallback(buf, kind):
    from rclpy.serialization import deserialize_message
    try:
        return deserialize_message(bytes(buf), kind)
    except Exception as exc:                      # noqa: BLE001 (rclpy raises bare errors)
        raise CdrError(f'not a {kind.__name__}: {exc}') from None


def odometry_table(raws) -> tuple[np.ndarray, np.ndarray]:
    """Many serialised Odometry messages at once: ``(stamp_ns, values)``.

    ``stamp_ns`` is ``(n,)`` int64, ``values`` ``(n, 10)``: the fields of
    :class:`OdomFields` after the stamp. Messages of one sender share a layout (the same
    header bytes: frame ids and padding): those are read with one numpy view of their
    bytes; anything else message by message (:func:`read_odometry`).
    """
    raws = list(raws)
    n = len(raws)
    if n and all(len(r) == len(raws[0]) for r in raws) and bytes(raws[0][:2]) == _LE:
        first, size = raws[0], len(raws[0])
        try:
            _, pos = _header(first)
            block = _align(_skip_string(first, pos), 8)
        except (struct.error, CdrError):
            block = size
        if block + _ODOM_BLOCK.size <= size:
            b = np.frombuffer(b''.join(raws), np.uint8).reshape(n, size)
            if (b[:, :2] == b[0, :2]).all() and (b[:, 12:block] == b[0, 12:block]).all():
                stamp = (b[:, 4:8].copy().view('<i4')[:, 0].astype(np.int64) * 1_000_000_000
                         + b[:, 8:12].copy().view('<u4')[:, 0])
                d = b[:, block:block + _ODOM_BLOCK.size].copy().view('<f8')
                return stamp, d[:, [0, 1, 3, 4, 5, 6, 43, 47, 48, 35]]
    fields = [read_odometry(r) for r in raws]
    return (np.array([f.stamp_ns for f in fields], np.int64),
            np.array([f[1:] for f in fields], float).reshape(n, 10))


def read_odometry(buf) -> OdomFields:
    """:class:`OdomFields` of a serialised ``nav_msgs/Odometry``.

    Raises
    ------
    CdrError
        Not an Odometry (too short, a string or the doubles past the end).
    """
    if bytes(buf[:2]) != _LE:
        from nav_msgs.msg import Odometry
        m = _fallback(buf, Odometry)
        p, q, t = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
        return OdomFields(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                          p.x, p.y, q.x, q.y, q.z, q.w, t.linear.x, t.angular.y, t.angular.z,
                          float(m.pose.covariance[28]))
    try:
        stamp, pos = _header(buf)
        pos = _align(_skip_string(buf, pos), 8)           # child_frame_id
        d = _ODOM_BLOCK.unpack_from(buf, pos)
    except struct.error as exc:
        raise CdrError(f'not an Odometry: {exc}') from None
    return OdomFields(stamp, d[0], d[1], d[3], d[4], d[5], d[6], d[43], d[47], d[48], d[7 + 28])


def read_imu(buf) -> ImuFields:
    """:class:`ImuFields` of a serialised ``sensor_msgs/Imu``."""
    if bytes(buf[:2]) != _LE:
        from sensor_msgs.msg import Imu
        m = _fallback(buf, Imu)
        w, a = m.angular_velocity, m.linear_acceleration
        return ImuFields(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                         (w.x, w.y, w.z), (a.x, a.y, a.z))
    try:
        stamp, pos = _header(buf)
        d = _IMU_BLOCK.unpack_from(buf, _align(pos, 8))
    except struct.error as exc:
        raise CdrError(f'not an Imu: {exc}') from None
    return ImuFields(stamp, d[13:16], d[25:28])


def read_twist(buf, stamped: bool = False) -> TwistFields:
    """:class:`TwistFields` of a serialised ``geometry_msgs/Twist`` (``stamped``:
    ``TwistStamped``)."""
    if bytes(buf[:2]) != _LE:
        from geometry_msgs.msg import Twist, TwistStamped
        m = _fallback(buf, TwistStamped if stamped else Twist)
        if not stamped:
            return TwistFields(None, m.linear.x, m.angular.z)
        return TwistFields(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                           m.twist.linear.x, m.twist.angular.z)
    try:
        if stamped:
            stamp, pos = _header(buf)
            pos = _align(pos, 8)
        else:
            stamp, pos = None, 4
        d = _TWIST.unpack_from(buf, pos)
    except struct.error as exc:
        raise CdrError(f"not a {'TwistStamped' if stamped else 'Twist'}: {exc}") from None
    return TwistFields(stamp, d[0], d[5])


# the name sequence of the JointStates read last, by where it starts: senders repeat it, so
# a message whose bytes there are the same has the same names (no string decoding)
_JOINT_NAMES: dict[int, tuple[bytes, tuple]] = {}


def read_joint_state(buf) -> JointFields:
    """:class:`JointFields` of a serialised ``sensor_msgs/JointState``."""
    if bytes(buf[:2]) != _LE:
        from sensor_msgs.msg import JointState
        m = _fallback(buf, JointState)
        return JointFields(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                           tuple(m.name), tuple(m.position), tuple(m.velocity),
                           tuple(m.effort))
    try:
        stamp, pos = _header(buf)
        known = _JOINT_NAMES.get(pos)
        if known is not None and buf[pos:pos + len(known[0])] == known[0]:
            names, pos = known[1], pos + len(known[0])      # the same bytes, the same names
        else:
            start = pos
            count, pos = _u32(buf, pos)
            if count > len(buf):
                raise CdrError('name sequence longer than the message')
            names = []
            for _ in range(count):
                name, pos = _string(buf, pos)
                names.append(name)
            names = tuple(names)
            if len(_JOINT_NAMES) > 16:
                _JOINT_NAMES.clear()
            _JOINT_NAMES[start] = (bytes(buf[start:pos]), names)
        position, pos = _doubles(buf, pos)
        velocity, pos = _doubles(buf, pos)
        effort, pos = _doubles(buf, pos)
    except struct.error as exc:
        raise CdrError(f'not a JointState: {exc}') from None
    return JointFields(stamp, names, position, velocity, effort)


# -- writing -----------------------------------------------------------------------------

class _Writer:
    """A template message serialised by rclpy; :meth:`_bytes` after patching.

    ``serialize_message`` may leave bytes past the last field (its buffer, not the
    message: what DDS carries ends at the last field, and strict readers such as rosbags'
    compare the length); :meth:`_end` cuts them off.
    """

    def __init__(self, msg):
        from rclpy.serialization import serialize_message
        self.buf = bytearray(serialize_message(msg))

    def _end(self, pos: int) -> None:
        del self.buf[pos:]

    def _stamp(self, stamp_ns: int) -> None:
        _STAMP.pack_into(self.buf, 4, *divmod(int(stamp_ns), 1_000_000_000))

    def _bytes(self) -> bytes:
        return bytes(self.buf)


class ClockWriter(_Writer):
    """``rosgraph_msgs/Clock`` bytes."""

    def __init__(self):
        from rosgraph_msgs.msg import Clock
        super().__init__(Clock())
        self._end(12)

    def write(self, stamp_ns: int) -> bytes:
        self._stamp(stamp_ns)
        return self._bytes()


class OdometryWriter(_Writer):
    """``nav_msgs/Odometry`` bytes in the ``odom`` layout (frame odom, child base_link).

    Parameters
    ----------
    pose_cov, twist_cov : sequence of 36 floats, optional
        Covariances fixed once (ground truth); otherwise given to :meth:`write`.
    """

    def __init__(self, pose_cov=None, twist_cov=None, frame_id: str = 'odom',
                 child_frame_id: str = 'base_link'):
        from nav_msgs.msg import Odometry
        msg = Odometry()
        msg.header.frame_id, msg.child_frame_id = frame_id, child_frame_id
        super().__init__(msg)
        _, pos = _header(self.buf)
        self.block = _align(_skip_string(self.buf, pos), 8)
        self._end(self.block + _ODOM_BLOCK.size)
        if pose_cov is not None:
            _COV.pack_into(self.buf, self.block + 7 * 8, *pose_cov)
        if twist_cov is not None:
            _COV.pack_into(self.buf, self.block + 49 * 8, *twist_cov)

    def write(self, stamp_ns: int, X: float, Y: float, q, v: float, phi_dot: float,
              delta_dot: float, pose_cov=None, twist_cov=None) -> bytes:
        """The message of one sample; ``q = (x, y, z, w)`` the orientation."""
        self._stamp(stamp_ns)
        b, buf = self.block, self.buf
        _D7.pack_into(buf, b, X, Y, 0.0, *q)
        _D3.pack_into(buf, b + 43 * 8, v, 0.0, 0.0)
        _D3.pack_into(buf, b + 46 * 8, 0.0, phi_dot, delta_dot)
        if pose_cov is not None:
            _COV.pack_into(buf, b + 7 * 8, *pose_cov)
        if twist_cov is not None:
            _COV.pack_into(buf, b + 49 * 8, *twist_cov)
        return self._bytes()


class ImuWriter(_Writer):
    """``sensor_msgs/Imu`` bytes: no orientation (covariance[0] = -1), fixed covariances."""

    def __init__(self, gyro_var: float, accel_var: float, frame_id: str = 'base_link'):
        from sensor_msgs.msg import Imu
        msg = Imu()
        msg.header.frame_id = frame_id
        msg.orientation_covariance[0] = -1.0
        for i in (0, 4, 8):
            msg.angular_velocity_covariance[i] = gyro_var
            msg.linear_acceleration_covariance[i] = accel_var
        super().__init__(msg)
        _, pos = _header(self.buf)
        self.block = _align(pos, 8)
        self._end(self.block + _IMU_BLOCK.size)

    def write(self, stamp_ns: int, gyro, accel) -> bytes:
        self._stamp(stamp_ns)
        _D3.pack_into(self.buf, self.block + 13 * 8, *gyro)
        _D3.pack_into(self.buf, self.block + 25 * 8, *accel)
        return self._bytes()


class JointStateWriter(_Writer):
    """``sensor_msgs/JointState`` bytes with fixed names and array lengths.

    Parameters
    ----------
    names : sequence of str
    fields : sequence of str
        Which of ``position``, ``velocity``, ``effort`` carry one value per joint (the
        others are empty), e.g. ``('effort',)`` for a command.
    """

    def __init__(self, names, fields=('position', 'velocity', 'effort'),
                 frame_id: str = ''):
        from sensor_msgs.msg import JointState
        n = len(names)
        msg = JointState(name=list(names))
        msg.header.frame_id = frame_id
        for f in fields:
            setattr(msg, f, [0.0] * n)
        super().__init__(msg)
        self.n = n
        self.offsets = {}
        _, pos = _header(self.buf)
        _, pos = _u32(self.buf, pos)
        for _ in range(n):
            pos = _skip_string(self.buf, pos)
        for f in ('position', 'velocity', 'effort'):
            count, after = _u32(self.buf, pos)
            if count:
                self.offsets[f] = _align(after, 8)
                pos = self.offsets[f] + 8 * count
            else:
                pos = after
        self._end(pos)
        self._pack = struct.Struct(f'<{n}d')

    def write(self, stamp_ns: int, **values) -> bytes:
        """``write(stamp, effort=(l, r))`` etc.; a field not given keeps its last values."""
        self._stamp(stamp_ns)
        for f, v in values.items():
            self._pack.pack_into(self.buf, self.offsets[f], *v)
        return self._bytes()
