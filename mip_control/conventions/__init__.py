"""The message conventions in one place (REP-103/REP-105; no rclpy), as
``docs/interface.md`` states them; the interface itself (topics, services, frames, QoS,
diagnostics keys) is tabled in :mod:`mip_control.conventions.interface`.

- Wheel joints ``left_wheel_joint``, ``right_wheel_joint``.
- ``odom`` orientation: the quaternion of ``R = R_z(delta) R_y(phi)`` (yaw, then pitch;
  no roll), :func:`quaternion_yaw_pitch` and its inverse :func:`yaw_pitch` (arrays) or
  :func:`yaw_pitch_of` (one quaternion).
- Stamps: ``builtin_interfaces/Time`` <-> integer nanoseconds.
- Wheel joint angles are relative to the chassis (what an encoder on the body reads): the
  wheel's angle over the ground minus the pitch, :func:`wheel_angles` (floats or arrays)
  and :func:`chassis_wheel_angles` (states).

Every function works on rclpy messages and rosbags' deserialised messages alike (they
only read attributes), so the nodes, the bag tools and the ROS-free closed loop share
them.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ['WHEEL_JOINTS', 'stamp_ns', 'yaw_pitch', 'yaw_pitch_of', 'quaternion_yaw_pitch',
           'odom_state', 'odom_readback', 'wheel_angles', 'wheel_rates', 'chassis_wheel_angles',
           'chassis_wheel_rates']

WHEEL_JOINTS = ('left_wheel_joint', 'right_wheel_joint')


def stamp_ns(stamp) -> int:
    """``builtin_interfaces/Time`` (any object with ``sec``, ``nanosec``) to nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def yaw_pitch(qx, qy, qz, qw):
    """``(delta, phi)`` of ``q = q_z(delta) q_y(phi)`` (ZYX Euler angles without roll).

    Vectorised (arrays in, arrays out); the inverse of :func:`quaternion_yaw_pitch`.
    """
    qx, qy, qz, qw = (np.asarray(a, float) for a in (qx, qy, qz, qw))
    delta = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    phi = np.arcsin(np.clip(2 * (qw * qy - qz * qx), -1.0, 1.0))
    return delta, phi


def yaw_pitch_of(qx: float, qy: float, qz: float, qw: float, xp=math) -> tuple[float, float]:
    """:func:`yaw_pitch` of one quaternion on Python floats (a control period's cost), or of
    ``(N,)`` arrays with ``xp`` the array namespace of :mod:`mip_control.control.ops`
    (``batch`` true; libm's ``atan2`` and ``asin`` per element: robot by robot the same
    numbers)."""
    delta = xp.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    return delta, _pitch_of(qx, qy, qz, qw, xp)


def _pitch_of(qx, qy, qz, qw, xp):
    s = 2 * (qw * qy - qz * qx)
    return xp.asin(np.clip(s, -1.0, 1.0) if getattr(xp, 'batch', False)
                   else min(1.0, max(-1.0, s)))


def quaternion_yaw_pitch(delta: float, phi: float, xp=math) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of ``q_z(delta) * q_y(phi)``: the inverse of :func:`yaw_pitch`
    (``xp``: as :func:`yaw_pitch_of`'s)."""
    cz, sz = xp.cos(delta / 2), xp.sin(delta / 2)
    cy, sy = xp.cos(phi / 2), xp.sin(phi / 2)
    return (-sz * sy, cz * sy, sz * cy, cz * cy)


def odom_state(msg) -> tuple[float, float, float, float, float]:
    """``(v, phi, phi_dot, delta, delta_dot)`` of one ``nav_msgs/Odometry`` (``odom``)."""
    q = msg.pose.pose.orientation
    delta, phi = yaw_pitch_of(q.x, q.y, q.z, q.w)
    tw = msg.twist.twist
    return (float(tw.linear.x), phi, float(tw.angular.y), delta, float(tw.angular.z))


def odom_readback(x_dot: float, phi: float, phi_dot: float, delta: float,
                  delta_dot: float, xp=math, yaw: bool = True
                  ) -> tuple[float, float, float, float, float]:
    """What a controller reads from an ``odom`` built from these values.

    The pitch and yaw go through the orientation quaternion and back (a rounding of
    order 1e-16), exactly as :func:`odom_state` of the message would give them; the
    ROS-free closed loop uses this so that it reproduces the graph bit for bit (``xp``:
    of ``N`` robots' arrays, :func:`yaw_pitch_of`; ``yaw=False``: the yaw as given, for a
    reader that does not use it).
    """
    q = quaternion_yaw_pitch(delta, phi, xp)
    d, p = yaw_pitch_of(*q, xp) if yaw else (delta, _pitch_of(*q, xp))
    if getattr(xp, 'batch', False):
        return x_dot, p, phi_dot, d, delta_dot
    return float(x_dot), p, float(phi_dot), d, float(delta_dot)


def wheel_angles(x, phi, delta, r, D):
    """Chassis-relative ``(left, right)`` wheel angles (rad) of travel ``x``, pitch ``phi``
    and yaw ``delta`` (REP-103: ``delta = r (theta_R - theta_L) / D``), wheel radius ``r``
    and track ``D`` (m); floats or arrays."""
    return (x - 0.5 * D * delta) / r - phi, (x + 0.5 * D * delta) / r - phi


def wheel_rates(v, phi_dot, w, r, D):
    """Time derivative of :func:`wheel_angles` (speed, pitch rate, yaw rate in)."""
    return (v - 0.5 * D * w) / r - phi_dot, (v + 0.5 * D * w) / r - phi_dot


def chassis_wheel_angles(state, r: float, D: float) -> np.ndarray:
    """Encoder angles ``[left, right]`` (rad) of plant states ``[x, x', phi, phi', delta,
    ...]``, shape (..., 2)."""
    state = np.asarray(state, float)
    return np.stack(wheel_angles(state[..., 0], state[..., 2], state[..., 4], r, D), axis=-1)


def chassis_wheel_rates(state, r: float, D: float) -> np.ndarray:
    """Time derivative of :func:`chassis_wheel_angles`, (..., 2)."""
    state = np.asarray(state, float)
    return np.stack(wheel_rates(state[..., 1], state[..., 3], state[..., 5], r, D), axis=-1)
