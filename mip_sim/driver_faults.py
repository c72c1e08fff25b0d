"""A faulty robot driver: the classic first-day mistakes, committed on the messages (no rclpy).

plant_sim's ``driver_faults`` parameter names the mistakes its simulated driver makes;
:class:`DriverFaults` applies them to the fields of the outgoing ``imu`` and
``joint_states`` samples and to their timing (which samples go out, their stamps, a
delay), so the physics (:mod:`mip_sim.integrator`) and the sensor models
(:mod:`mip_sim.sensors`) stay those of the ideal robot. ``mip doctor``
(:mod:`mip_control.analysis.doctor_checks`) must name each one in one line.

Conventions broken (``docs/interface.md``; REP-103 body axes x forward, y left, z up;
REP-145 IMU data in SI units, the specific force ``+g`` on body ``+z`` at rest):

- ``imu_z_flipped``: accelerometer and gyro z negated (the chip's z taken as down);
- ``imu_x_flipped``: accelerometer and gyro x negated (the chip's x taken as backward);
- ``gyro_deg_per_s``: the gyro in deg/s instead of rad/s;
- ``wheels_swapped``: the left encoder published as the right joint and vice versa;
- ``left_encoder_reversed``: the left encoder counts backwards (position and velocity);
- ``wall_clock_stamps``: stamps on the wall clock (its reading at start-up plus the sim
  time: the samples keep their spacing, only the time base is wrong) while ``clock``
  gives the sim time;
- ``half_rate``: only every other sample goes out (``sensor_rate / 2``);
- ``joint_states_late``: ``joint_states`` goes out 20 ms after the ``imu`` of the same
  stamp (whole sample periods, at least one);
- ``wrong_frame_id``: ``imu`` in frame ``imu_link`` instead of ``base_link``.
"""
from __future__ import annotations

import collections
import difflib
import math
from typing import Iterable, Sequence

from mip_control.parameters.spec import ParameterError

__all__ = ['FAULTS', 'JOINT_STATES_DELAY', 'WRONG_IMU_FRAME', 'check_faults', 'DriverFaults']

#: Fault name -> what the driver does wrong (the parameter's description lists them).
FAULTS = {
    'imu_z_flipped': 'accelerometer and gyro z negated',
    'imu_x_flipped': 'accelerometer and gyro x negated',
    'gyro_deg_per_s': 'gyro in deg/s',
    'wheels_swapped': 'left and right encoders swapped',
    'left_encoder_reversed': 'left encoder counts backwards',
    'wall_clock_stamps': 'imu and joint_states stamped on the wall clock under sim time',
    'half_rate': 'imu and joint_states at half sensor_rate',
    'joint_states_late': 'joint_states 20 ms after the imu of its stamp',
    'wrong_frame_id': 'imu frame_id imu_link',
}

#: How late ``joint_states_late`` publishes (s).
JOINT_STATES_DELAY = 0.020
#: The frame id ``wrong_frame_id`` gives the imu.
WRONG_IMU_FRAME = 'imu_link'


def check_faults(names: Iterable[str], source: str = 'plant_sim') -> list[str]:
    """The fault names, checked: an unknown one raises :class:`ParameterError` naming it
    and the nearest known names."""
    names = list(names)
    for name in names:
        if name not in FAULTS:
            near = difflib.get_close_matches(name, sorted(FAULTS), n=3, cutoff=0.5)
            hint = f"; did you mean {', '.join(near)}?" if near else ''
            raise ParameterError(f"{source}: parameter 'driver_faults': unknown fault "
                                 f"{name!r}{hint} (known: {', '.join(FAULTS)})")
    return names


class DriverFaults:
    """The named mistakes of one simulated driver (module docstring).

    Parameters
    ----------
    names : sequence of str
        Fault names (:data:`FAULTS`); unknown ones raise :class:`ParameterError`.
    period_ns : int
        Sensor sample period.
    wall_offset_ns : int
        The wall clock (``time.time_ns()``) at sim time 0, for ``wall_clock_stamps``.
    """

    def __init__(self, names: Sequence[str], period_ns: int, wall_offset_ns: int = 0):
        self.names = frozenset(check_faults(names))
        self.period_ns = int(period_ns)
        self.wall_offset_ns = int(wall_offset_ns)
        self.imu_frame = WRONG_IMU_FRAME if 'wrong_frame_id' in self.names else 'base_link'
        self.joint_delay = (max(1, round(JOINT_STATES_DELAY * 1e9 / self.period_ns))
                            if 'joint_states_late' in self.names else 0)
        self._late: collections.deque = collections.deque()

    def __bool__(self) -> bool:
        return bool(self.names)

    def reset(self) -> None:
        """Forget the delayed samples."""
        self._late.clear()

    def stamp(self, t_ns: int) -> int:
        """The stamp the driver puts on the sample of sim time ``t_ns``."""
        if 'wall_clock_stamps' in self.names:
            return self.wall_offset_ns + t_ns
        return t_ns

    def publishes(self, t_ns: int) -> bool:
        """Whether the sample of ``t_ns`` goes out at all (``half_rate``: every other)."""
        if 'half_rate' in self.names:
            return (t_ns // self.period_ns) % 2 == 0
        return True

    def imu(self, gyro: Sequence[float], accel: Sequence[float]) -> tuple[tuple, tuple]:
        """``(gyro, accel)`` as the driver publishes them."""
        gx, gy, gz = gyro
        ax, ay, az = accel
        if 'imu_z_flipped' in self.names:
            gz, az = -gz, -az
        if 'imu_x_flipped' in self.names:
            gx, ax = -gx, -ax
        if 'gyro_deg_per_s' in self.names:
            k = 180.0 / math.pi
            gx, gy, gz = gx * k, gy * k, gz * k
        return (gx, gy, gz), (ax, ay, az)

    def wheels(self, position: Sequence[float], velocity: Sequence[float]
               ) -> tuple[tuple, tuple]:
        """``(position, velocity)`` ``[left, right]`` as the driver publishes them."""
        (pl, pr), (vl, vr) = position, velocity
        if 'left_encoder_reversed' in self.names:
            pl, vl = -pl, -vl
        if 'wheels_swapped' in self.names:
            pl, pr, vl, vr = pr, pl, vr, vl
        return (pl, pr), (vl, vr)

    def late(self, joints):
        """The ``joint_states`` message to publish now, given this sample's: the one of
        ``joint_delay`` samples ago (``None`` while the delay line fills)."""
        if not self.joint_delay:
            return joints
        self._late.append(joints)
        if len(self._late) <= self.joint_delay:
            return None
        return self._late.popleft()
