"""The checks of ``mip doctor``: samples of a live driver in, one verdict per check out (no rclpy).

The probe (:mod:`mip_control.ros.doctor_probe`) collects what a driver publishes --
``imu`` and ``joint_states`` with their stamps, arrival order and node-clock arrival
times, the graph's topic types, the wheels' answers to short pulses -- into the plain
containers here (:class:`Stream`, :class:`Graph`; the pulses of
:mod:`mip_control.analysis.doctor_wheels`); the functions turn
them into :class:`Check` records, each with its number, its verdict, what is wrong and
the fix. The conventions checked are those of ``docs/interface.md``: REP-103 body axes
(x forward, y left, z up), REP-145 IMU units (rad/s, m/s^2, the specific force ``+g``
on body ``+z`` at rest), the wheel joints of :data:`~mip_control.conventions.WHEEL_JOINTS`
with forward rotation positive, stamps on the node clock's time base.

Each mistake of :mod:`mip_sim.driver_faults` fails exactly one check, which names it;
checks whose reading a failed check makes meaningless (the mount angle of an IMU whose z
points down) are skipped (``ok`` is ``None``) rather than failed twice.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from mip_control.conventions import WHEEL_JOINTS

__all__ = ['Check', 'Stream', 'Graph', 'topic_checks', 'stream_checks',
           'rest_checks', 'tilt_checks', 'MOUNT_OK_DEG', 'MOUNT_TRIM_DEG',
           'RATE_TOLERANCE', 'GRAVITY_TOLERANCE', 'MIN_TILT_DEG', 'IMU_FRAME']

#: Rate tolerance against ``sensor_rate`` (fraction).
RATE_TOLERANCE = 0.10
#: p99 of the stamp intervals' deviation from the period, as a fraction of the period.
JITTER_TOLERANCE = 0.25
#: Specific force at rest along +z within this fraction of g.
GRAVITY_TOLERANCE = 0.03
#: Accelerometer pitch at rest: within this, upright; up to MOUNT_TRIM_DEG a crooked mount
#: (reported as the angle to trim), beyond it a failure.
MOUNT_OK_DEG = 2.0
MOUNT_TRIM_DEG = 10.0
#: The tilt by hand must turn the accelerometer's pitch by at least this.
MIN_TILT_DEG = 10.0
#: The frame the package reads the IMU in (docs/interface.md).
IMU_FRAME = 'base_link'
_DEG = 180.0 / math.pi


@dataclass
class Check:
    """One verdict: ``ok`` True (pass), False (``FAIL``) or None (skipped: another check's
    failure makes this reading meaningless); ``value`` its number in ``unit``."""

    name: str
    ok: bool | None
    value: float | None
    message: str
    fix: str = ''
    unit: str = ''

    def __post_init__(self):
        if self.ok is not None:
            self.ok = bool(self.ok)                 # (numpy comparisons give numpy bools)
        if self.value is not None:
            self.value = float(self.value)

    @property
    def verdict(self) -> str:
        """``'ok'``, ``'FAIL'`` or ``'skip'``."""
        return {True: 'ok', False: 'FAIL', None: 'skip'}[self.ok]

    def line(self) -> str:
        """The one line ``mip doctor`` prints."""
        text = f'{self.verdict:4s} {self.name}: {self.message}'
        return f'{text} -- fix: {self.fix}' if self.fix and self.ok is False else text

    def as_dict(self) -> dict:
        """JSON-ready: every field and the verdict."""
        v = None if self.value is None or not math.isfinite(self.value) else float(self.value)
        return {'name': self.name, 'verdict': self.verdict, 'ok': self.ok, 'value': v,
                'unit': self.unit, 'message': self.message, 'fix': self.fix}


@dataclass
class Stream:
    """The messages of one topic as they arrived: header stamps (ns), arrival order
    (``seq``, shared by the topics of one probe), node-clock arrival times (ns), the
    data rows (imu: gyro xyz, accel xyz; joint_states: the wheel positions
    ``[left, right]`` by name) and the frame ids and joint names seen."""

    stamp: np.ndarray
    seq: np.ndarray
    recv: np.ndarray
    data: np.ndarray
    frame_ids: set = field(default_factory=set)
    names: tuple = ()

    @classmethod
    def of(cls, rows: Sequence[tuple], frame_ids=(), names=()) -> 'Stream':
        """From ``(stamp, seq, recv, *data)`` rows."""
        a = np.array(rows, float) if rows else np.zeros((0, 3))
        return cls(a[:, 0].astype(np.int64), a[:, 1].astype(np.int64),
                   a[:, 2].astype(np.int64), a[:, 3:], set(frame_ids), tuple(names))

    def __len__(self) -> int:
        return len(self.stamp)

    def window(self, start_ns: int, end_ns: int) -> 'Stream':
        """The messages that arrived in ``[start_ns, end_ns)`` (node clock)."""
        k = (self.recv >= start_ns) & (self.recv < end_ns)
        return Stream(self.stamp[k], self.seq[k], self.recv[k], self.data[k],
                      self.frame_ids, self.names)


@dataclass
class Graph:
    """What the ROS graph said: the types of ``imu`` and ``joint_states`` (``[]``: no
    publisher), the types of the other subscribers of ``wheel_cmd``, and the package's
    nodes found (``state_estimator``, ``balance_controller``, ...)."""

    imu: list
    joint_states: list
    wheel_cmd_subscribers: list
    our_nodes: list = field(default_factory=list)


def topic_checks(graph: Graph, imu: Stream, joints: Stream, duration: float) -> list[Check]:
    """``imu``, ``joint_states``, ``wheel_cmd`` present with the right types, the wheel
    joint names."""
    out = []
    for name, types, want, stream in (('imu', graph.imu, 'sensor_msgs/msg/Imu', imu),
                                      ('joint_states', graph.joint_states,
                                       'sensor_msgs/msg/JointState', joints)):
        if not types:
            out.append(Check(f'{name}_topic', False, 0.0, f'nobody publishes {name}',
                             f'the driver must publish {name} ({want}), relative to the '
                             'namespace (--namespace)', 'messages'))
        elif want not in types:
            out.append(Check(f'{name}_topic', False, 0.0, f'{name} is {", ".join(types)}',
                             f'publish {name} as {want}', 'messages'))
        elif not len(stream):
            out.append(Check(f'{name}_topic', False, 0.0, f'no {name} message in '
                             f'{duration:g} s', f'the driver must publish {name} '
                             '(best-effort readers: a reliable-only publisher is fine)',
                             'messages'))
        else:
            out.append(Check(f'{name}_topic', True, float(len(stream)),
                             f'{want}, {len(stream)} messages', unit='messages'))
    if 'sensor_msgs/msg/JointState' in graph.wheel_cmd_subscribers:
        whom = f" (our nodes: {', '.join(graph.our_nodes)})" if graph.our_nodes else ''
        out.append(Check('wheel_cmd_topic', True, float(len(graph.wheel_cmd_subscribers)),
                         f'the driver subscribes wheel_cmd (sensor_msgs/msg/JointState)'
                         f'{whom}', unit='subscribers'))
    else:
        seen = ', '.join(graph.wheel_cmd_subscribers) or 'none'
        out.append(Check('wheel_cmd_topic', False, float(len(graph.wheel_cmd_subscribers)),
                         f'no sensor_msgs/msg/JointState subscriber of wheel_cmd (seen: '
                         f'{seen})', 'the driver must subscribe wheel_cmd and apply '
                         'effort [left, right] by joint name', 'subscribers'))
    if len(joints):
        missing = [j for j in WHEEL_JOINTS if j not in joints.names]
        if missing:
            out.append(Check('joint_names', False, float(len(missing)), f'joint_states names '
                             f'{list(joints.names)} lack {missing}', 'name the wheel joints '
                             f"{' and '.join(WHEEL_JOINTS)} in joint_states", 'missing'))
        else:
            out.append(Check('joint_names', True, 0.0, f"{', '.join(WHEEL_JOINTS)} present",
                             unit='missing'))
    return out


def _intervals(stream: Stream) -> np.ndarray:
    return np.diff(stream.stamp).astype(float) * 1e-9


def stream_checks(imu: Stream, joints: Stream, sensor_rate: float, use_sim_time: bool,
                  tolerance: float) -> list[Check]:
    """Rates against ``sensor_rate``, jitter, the stamps' time base and order, the
    imu/joint_states skew and the imu frame id (``tolerance``: the nodes'
    ``stamp_tolerance``, s)."""
    period = 1.0 / sensor_rate
    streams = [(n, s) for n, s in (('imu', imu), ('joint_states', joints)) if len(s) > 2]
    if not streams:
        return []
    out = []
    rates, jitters, lost, offsets, backwards = {}, {}, {}, {}, {}
    for name, s in streams:
        dt = _intervals(s)
        forward = dt[dt > 0]
        backwards[name] = int(np.sum(dt <= 0))
        step = float(np.median(forward)) if forward.size else math.nan
        rates[name] = 1.0 / step if forward.size else 0.0
        if forward.size:
            k = np.maximum(1, np.round(forward / step))
            jitters[name] = float(np.percentile(np.abs(forward - k * step), 99))
            lost[name] = float(np.sum(k - 1) / (np.sum(k) + 1))
        else:
            jitters[name], lost[name] = math.inf, 0.0
        offsets[name] = float(np.median(s.recv - s.stamp)) * 1e-9
    text = ', '.join(f'{n} {r:.1f} Hz' + (f' ({100 * lost[n]:.0f} % lost)' if lost[n] > 0.005
                                          else '') for n, r in rates.items())
    worst = max(rates.values(), key=lambda r: abs(r / sensor_rate - 1))
    if all(abs(r / sensor_rate - 1) <= RATE_TOLERANCE for r in rates.values()):
        out.append(Check('rate', True, worst, f'{text} (sensor_rate {sensor_rate:g} Hz '
                         f'+-{100 * RATE_TOLERANCE:.0f} %)', unit='Hz'))
    else:
        half = all(abs(2 * r / sensor_rate - 1) <= RATE_TOLERANCE for r in rates.values())
        out.append(Check('rate', False, worst, f'{text} against sensor_rate {sensor_rate:g} '
                         'Hz' + (': the driver publishes at half the rate' if half else ''),
                         f'publish every sample at sensor_rate, or set sensor_rate: '
                         f'{worst:.4g} (--set sensor_rate=...) for every node', 'Hz'))
    jit = max(jitters.values())
    text = ', '.join(f'{n} {1e3 * j:.2f} ms' for n, j in jitters.items())
    out.append(Check('jitter', jit <= JITTER_TOLERANCE * period, 1e3 * jit,
                     f'p99 stamp interval error {text} (bound {1e3 * JITTER_TOLERANCE * period:.2f}'
                     ' ms)', 'stamp each sample when it is measured, from a steady timer',
                     'ms'))
    base = 'sim time (clock)' if use_sim_time else 'wall clock'
    far = max(offsets.values(), key=abs)
    text = ', '.join(f'{n} {o:+.3f} s' for n, o in offsets.items())
    if abs(far) <= tolerance:
        out.append(Check('stamp_clock', True, far, f'stamps on the {base}: arrival - stamp '
                         f'{text}', unit='s'))
    else:
        wall = use_sim_time and abs(far) > 1e8     # stamps of 1970 + decades: the wall clock
        out.append(Check('stamp_clock', False, far, f'stamps are {text} from the node clock '
                         f'({base})' + (': the driver stamps on the wall clock under sim '
                                        'time' if wall else ''),
                         'stamp with the node clock (use_sim_time: true on the driver under '
                         'a simulator, false on a robot); the nodes drop a stamp further '
                         f'than stamp_tolerance ({tolerance:g} s)', 's'))
    bad = {n: b for n, b in backwards.items() if b}
    out.append(Check('stamp_order', not bad, float(sum(bad.values())),
                     'stamps strictly increasing' if not bad else 'stamps repeat or go back: '
                     + ', '.join(f'{n} {b} times' for n, b in bad.items()),
                     'stamp each sample once, from a monotonic clock', 'steps back'))
    if len(imu) > 2 and len(joints) > 2:
        # the newest imu stamp at each joint_states arrival, against its stamp
        k = np.searchsorted(imu.seq, joints.seq) - 1
        ok = k >= 0
        skew = float(np.median(np.abs(imu.stamp[k[ok]] - joints.stamp[ok]))) * 1e-9 \
            if ok.any() else math.inf
        good = skew <= period * 1.001
        out.append(Check('skew', good, 1e3 * skew, f'imu vs joint_states {1e3 * skew:.1f} ms '
                         f'(median; bound one period, {1e3 * period:.1f} ms)' +
                         ('' if good else ': joint_states are late (or early) against the '
                          'imu of the same instant'),
                         'publish imu and joint_states of one instant together, stamped '
                         'with the time they were measured', 'ms'))
    if len(imu):
        frames = sorted(imu.frame_ids)
        good = frames == [IMU_FRAME]
        out.append(Check('imu_frame', good, None, f'imu frame_id {frames[0] if good else frames}'
                         + ('' if good else f", not {IMU_FRAME}: the wrong frame id"),
                         f'publish the imu in {IMU_FRAME} (the estimator reads it on the body '
                         'axes; rotate the data into base_link in the driver)'))
    return out


def _accel_pitch(accel: np.ndarray) -> np.ndarray:
    return np.arctan2(-accel[..., 0], accel[..., 2])


def rest_checks(rest: Stream, gravity: float) -> list[Check]:
    """At rest, held upright: specific force ``+g`` on body ``+z`` (within
    :data:`GRAVITY_TOLERANCE`) and the accelerometer pitch within :data:`MOUNT_OK_DEG` (up
    to :data:`MOUNT_TRIM_DEG` a crooked mount to trim)."""
    if not len(rest):
        return []
    f = rest.data[:, 3:6].mean(axis=0)
    ratio = f[2] / gravity
    norm = float(np.linalg.norm(f))
    out = []
    if abs(ratio - 1) <= GRAVITY_TOLERANCE:
        out.append(Check('gravity', True, f[2], f'specific force z {f[2]:+.3f} m/s^2 at rest '
                         f'({100 * (ratio - 1):+.1f} % of g)', unit='m/s^2'))
    else:
        if ratio < -1 + GRAVITY_TOLERANCE:
            why = ': the IMU z axis is flipped (points down)'
            fix = 'negate the accelerometer and gyro z in the driver (REP-103: z up)'
        elif abs(norm / 1.0 - 1) < 0.05 and norm < 2.0:
            why = ': the accelerometer is in g'
            fix = 'publish linear_acceleration in m/s^2 (REP-145): multiply by g'
        elif abs(norm / gravity - 1) <= GRAVITY_TOLERANCE:
            why = ': gravity is on another axis (the IMU axes are not the body axes)'
            fix = 'rotate the IMU axes into base_link in the driver (x forward, z up)'
        else:
            why = ': the accelerometer scale is off, or the robot is moving'
            fix = 'hold the robot still and upright; check the accelerometer scale'
        out.append(Check('gravity', False, f[2], f'specific force z {f[2]:+.3f} m/s^2 at rest, '
                         f'|f| {norm:.3f}, against +{gravity:g}' + why, fix, 'm/s^2'))
        out.append(Check('mount_pitch', None, None, 'not judged: the gravity check failed',
                         unit='deg'))
        return out
    pitch = float(_accel_pitch(f)) * _DEG
    if abs(pitch) <= MOUNT_OK_DEG:
        out.append(Check('mount_pitch', True, pitch, f'accelerometer pitch {pitch:+.2f} deg '
                         f'at rest (upright within {MOUNT_OK_DEG:g})', unit='deg'))
    elif abs(pitch) <= MOUNT_TRIM_DEG:
        out.append(Check('mount_pitch', True, pitch, f'accelerometer pitch {pitch:+.2f} deg '
                         f'held upright: a crooked mount; trim {-pitch:+.2f} deg '
                         f'({-pitch / _DEG:+.4f} rad) out of the IMU pitch (or re-mount it)',
                         unit='deg'))
    else:
        out.append(Check('mount_pitch', False, pitch, f'accelerometer pitch {pitch:+.2f} deg '
                         f'at rest, beyond {MOUNT_TRIM_DEG:g}', 'hold the robot upright and '
                         'still, or mount the IMU with its z axis along the body', 'deg'))
    return out


def _integral(stamp: np.ndarray, y: np.ndarray) -> float:
    t = stamp.astype(float) * 1e-9
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t))) if len(t) > 1 else 0.0


def tilt_checks(rest: Stream, tilt: Stream, still: float = 0.25) -> list[Check]:
    """A tilt by hand from upright to a held angle: the gyro's pitch-rate integral against
    the accelerometer's pitch change. Their ratio is positive when the IMU x and the gyro y
    agree with REP-103 (``tilt_sign``) and near 1 in rad/s, near 57.3 in deg/s
    (``gyro_units``). ``still``: seconds at each end averaged for the accelerometer."""
    if len(tilt) < 4 or not len(rest):
        return []
    fz = rest.data[:, 5].mean()
    if fz <= 0:
        return [Check(n, None, None, 'not judged: the gravity check failed')
                for n in ('tilt_sign', 'gyro_units')]
    t = (tilt.stamp - tilt.stamp[0]) * 1e-9
    first, last = t <= still, t >= t[-1] - still
    pitch = _accel_pitch(tilt.data[:, 3:6])
    turned = float(np.mean(pitch[last]) - np.mean(pitch[first]))
    bias = float(rest.data[:, 1].mean())
    gyro = _integral(tilt.stamp, tilt.data[:, 1] - bias)
    if abs(turned) * _DEG < MIN_TILT_DEG:
        line = (f'accelerometer pitch turned {turned * _DEG:+.1f} deg (< {MIN_TILT_DEG:g}): '
                'no tilt seen')
        fix = 'tilt the robot by 20 to 45 deg when prompted and hold it there'
        return [Check('tilt_sign', False, turned * _DEG, line, fix, 'deg'),
                Check('gyro_units', None, None, 'not judged: no tilt')]
    ratio = gyro / turned
    out = [Check('tilt_sign', ratio > 0, ratio, f'gyro y integral {gyro:+.3f} over '
                 f'accelerometer pitch {turned:+.3f} rad' + (
                     '' if ratio > 0 else ': they turn opposite ways, the IMU x axis is '
                     'flipped (or the gyro y)'),
                 'negate the accelerometer and gyro x in the driver (REP-103: x forward, a '
                 'forward tilt is a positive pitch rate)')]
    r = abs(ratio)
    if 0.8 <= r <= 1.25:
        out.append(Check('gyro_units', True, r, f'gyro / accelerometer angle {r:.3f} '
                         '(rad/s)'))
    elif abs(r / _DEG - 1) <= 0.2:
        out.append(Check('gyro_units', False, r, f'gyro / accelerometer angle {r:.2f}, near '
                         f'{_DEG:.1f}: the gyro is in deg/s', 'publish angular_velocity in '
                         f'rad/s (REP-145): divide by {_DEG:.2f}'))
    else:
        out.append(Check('gyro_units', False, r, f'gyro / accelerometer angle {r:.3f}: the '
                         'gyro scale is off', f'scale angular_velocity by {1 / r:.4g} to rad/s '
                         '(or tilt more slowly)'))
    return out
