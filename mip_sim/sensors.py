"""Sensor models: gyro, accelerometer at the IMU mount, wheel encoders (no rclpy).

Frames (REP-103): ``base_link`` x forward, y left, z up along the body; the body
orientation is ``R = R_z(delta) R_y(phi)``. Let ``H`` be the heading frame (yawed by
``delta``, not pitched), ``s, c = sin phi, cos phi`` and ``h`` the IMU height above the
wheel axis along body z (``sensors.imu_height``).

Gyro: body angular velocity ``R^T omega``::

    omega_b = (-delta' s, phi', delta' c)

Accelerometer (specific force ``f = a - g_vec``, ``g_vec = (0, 0, -g)``). The IMU sits at
``r = h (s, 0, c)`` in ``H``; ``H`` turns at ``delta'`` and its origin (the axle) moves
at ``x'`` along its x axis, so the IMU acceleration in ``H`` is
``a_axle + alpha x r + omega x (omega x r) + 2 omega x v_rel + a_rel``::

    a_1 = x''  + h phi'' c - h phi'^2 s - h delta'^2 s
    a_2 = x' delta' + h delta'' s + 2 h delta' phi' c
    a_3 =      - h phi'' s - h phi'^2 c

and ``f_b = R_y(phi)^T (a + (0, 0, g))``: ``f_x = c a_1 - s (a_3 + g)``, ``f_y = a_2``,
``f_z = s a_1 + c (a_3 + g)``. At rest upright ``f_b = (0, 0, g)``; at rest pitched
forward by ``phi``, ``f_b = (-g sin phi, 0, g cos phi)``.

Encoders (document 003, eq. 1, yaw sign of REP-103): ground-referenced wheel angles
``alpha = (x - D delta / 2) / r`` (left), ``beta = (x + D delta / 2) / r`` (right); the
encoder reads the angle relative to the chassis, ``alpha - phi``, quantised to
``ticks_per_rev``; the velocity is the quantised difference over the sample period.

Latency: measurements are delayed by ``round(latency / period)`` samples (a ring buffer);
the consumer receives them stamped with the delivery time, unaware of the delay.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from mip_control.conventions import wheel_angles, wheel_rates
from mip_control.models.sensors import SensorConfig

__all__ = ['SensorConfig', 'Measurement', 'body_rates', 'specific_force',
           'quantise', 'Sensors', 'SensorBatch']


@dataclass
class Measurement:
    """One sample: gyro (3), accel (3), chassis-relative wheel angle and rate (2 each),
    as tuples of floats."""

    t_ns: int
    gyro: tuple
    accel: tuple
    wheel_pos: tuple
    wheel_vel: tuple


# The equations once, on components, for ``xp`` = math (one robot, Python floats) or
# numpy (arrays of robots or samples); the public functions below are the array form.

def _body_rates(xp, phi, phi_dot, delta_dot):
    return -delta_dot * xp.sin(phi), phi_dot, delta_dot * xp.cos(phi)


def _specific_force(xp, x_dot, phi, phi_dot, delta_dot, x_dd, phi_dd, delta_dd, h, g):
    s, c = xp.sin(phi), xp.cos(phi)
    a1 = x_dd + h * phi_dd * c - h * phi_dot ** 2 * s - h * delta_dot ** 2 * s
    a2 = x_dot * delta_dot + h * delta_dd * s + 2 * h * delta_dot * phi_dot * c
    a3 = -h * phi_dd * s - h * phi_dot ** 2 * c + g
    return c * a1 - s * a3, a2, s * a1 + c * a3


def _quantise(xp, angle, ticks_per_rev):
    if ticks_per_rev <= 0:
        return angle
    step = 2 * math.pi / ticks_per_rev
    return xp.floor(angle / step + 1e-9) * step


def body_rates(state) -> np.ndarray:
    """Body-frame angular velocity ``(-delta' sin phi, phi', delta' cos phi)``, (..., 3)."""
    state = np.asarray(state, float)
    return np.stack(_body_rates(np, state[..., 2], state[..., 3], state[..., 5]), axis=-1)


def specific_force(state, accel, h: float, g: float) -> np.ndarray:
    """Specific force at the IMU, body frame (module docstring), shape (..., 3).

    Parameters
    ----------
    state : (..., >=6) array
        ``[x, x', phi, phi', delta, delta', ...]``.
    accel : (..., 6) array
        State derivative (``x''`` at index 1, ``phi''`` at 3, ``delta''`` at 5).
    h : float
        IMU height above the wheel axis (m).
    g : float
        Gravity (m/s^2).
    """
    state = np.asarray(state, float)
    accel = np.asarray(accel, float)
    return np.stack(_specific_force(np, state[..., 1], state[..., 2], state[..., 3],
                                    state[..., 5], accel[..., 1], accel[..., 3],
                                    accel[..., 5], h, g), axis=-1)


def quantise(angle, ticks_per_rev: float) -> np.ndarray:
    """Angle as an incremental encoder counts it (floor to whole ticks); 0 = exact."""
    return _quantise(np, np.asarray(angle, float), ticks_per_rev)


class _Normals:
    """Standard normal draws of a ``numpy.random.Generator``, drawn in blocks.

    ``Generator.standard_normal`` gives the same numbers drawn k at a time or all at once,
    so :meth:`take` returns exactly what ``rng.standard_normal(k)`` would have, at a
    fraction of the cost of a call per sample.
    """

    def __init__(self, rng: np.random.Generator, block: int = 768):
        self.rng, self.block = rng, block
        self._values: list[float] = []
        self._next = 0

    def take(self, k: int) -> list[float]:
        if self._next + k > len(self._values):
            self._values = self._values[self._next:] + self.rng.standard_normal(
                self.block).tolist()
            self._next = 0
        out = self._values[self._next:self._next + k]
        self._next += k
        return out


class Sensors:
    """Seeded sensor suite of one robot.

    Parameters
    ----------
    config : SensorConfig
    wheel_radius, track, gravity : float
        From the model (``model.wheel_radius``, ``model.track``, ``model.gravity``).
    period : float
        Sample period (s).
    seed : int
        Seed of the ``numpy.random.Generator`` (same seed, same noise).
    """

    def __init__(self, config: SensorConfig, wheel_radius: float, track: float,
                 gravity: float, period: float, seed: int = 0):
        self.config = config
        self.r, self.D, self.g = float(wheel_radius), float(track), float(gravity)
        self.period = float(period)
        self.rng = np.random.default_rng(seed)
        self._normals = _Normals(self.rng)
        self.gyro_bias = np.array(config.gyro_bias, float).reshape(3)
        self.accel_bias = np.array(config.accel_bias, float).reshape(3)
        self.delay = max(0, int(round(config.latency / self.period)))
        self.reset_history()

    def reset_history(self) -> None:
        """Forget the encoder history and the latency buffer (after a plant reset)."""
        self._prev_pos: Optional[tuple] = None
        self._buffer: collections.deque = collections.deque(maxlen=self.delay + 1)

    def sample(self, t_ns: int, state, accel, imu_state=None) -> Measurement:
        """Measure the true ``state``/``accel`` at ``t_ns``; return the delivered sample.

        The delivered sample is the one measured ``delay`` samples ago (the oldest
        available while the buffer fills), with ``t_ns`` set to the delivery time.
        ``imu_state`` (default ``state``) is the body motion the IMU sees, when it differs
        from the wheels' (a held body). One robot: the sums on Python floats, the noise
        drawn as numpy draws it (the same seed, the same numbers).
        """
        cfg = self.config
        x, v, phi, phi_dot, delta, delta_dot = (float(a) for a in state[:6])
        if imu_state is None:
            b_v, b_phi, b_phi_dot, b_delta_dot = v, phi, phi_dot, delta_dot
        else:
            _, b_v, b_phi, b_phi_dot, _, b_delta_dot = (float(a) for a in imu_state[:6])
        normals = self._normals
        if cfg.gyro_bias_random_walk > 0:
            self.gyro_bias = self.gyro_bias + cfg.gyro_bias_random_walk * math.sqrt(
                self.period) * np.array(normals.take(3))
        g_std, a_std = cfg.gyro_noise_std, cfg.accel_noise_std
        gyro = tuple(w + b + g_std * n for w, b, n in zip(
            _body_rates(math, b_phi, b_phi_dot, b_delta_dot), self.gyro_bias.tolist(),
            normals.take(3)))
        _, x_dd, _, phi_dd, _, delta_dd = (float(a) for a in accel[:6])
        acc = tuple(f + b + a_std * n for f, b, n in zip(
            _specific_force(math, b_v, b_phi, b_phi_dot, b_delta_dot, x_dd, phi_dd, delta_dd,
                            cfg.imu_height, self.g),
            self.accel_bias.tolist(), normals.take(3)))
        ticks = cfg.encoder_ticks_per_rev
        pos = tuple(_quantise(math, a, ticks) for a in
                    wheel_angles(x, phi, delta, self.r, self.D))
        if self._prev_pos is None:
            vel = wheel_rates(v, phi_dot, delta_dot, self.r, self.D)
        else:
            vel = tuple((p - q) / self.period for p, q in zip(pos, self._prev_pos))
        self._prev_pos = pos
        self._buffer.append((gyro, acc, pos, vel))
        gyro, acc, pos, vel = self._buffer[0]
        return Measurement(t_ns, gyro, acc, pos, vel)


class SensorBatch:
    """The sensors of ``N`` robots, each with its own seeded noise, as arrays.

    Robot ``k`` measures what :class:`Sensors` with ``configs[k]`` and ``seeds[k]``
    measures (the same equations on numpy, the same normal draws in the same order: each
    robot's generator fills ``block`` samples at a time), delayed by its own latency.
    The IMU sees the wheels' motion (no held body) and the encoder rates are not formed
    (the estimator reads angles).

    Parameters
    ----------
    configs : sequence of SensorConfig
        One per robot; ``encoder_ticks_per_rev`` and ``gyro_bias_random_walk > 0`` are
        common to all.
    wheel_radius, track, gravity : float or (N,) array
    period : float
        Sample period (s).
    seeds : sequence of int
    block : int
        Samples of noise drawn per robot at a time.
    """

    def __init__(self, configs, wheel_radius, track, gravity, period: float, seeds,
                 block: int = 50):
        n = len(configs)
        if len(seeds) != n:
            raise ValueError(f'{n} sensor configs but {len(seeds)} seeds')
        for name in ('encoder_ticks_per_rev', 'gyro_bias_random_walk'):
            if len({getattr(c, name) for c in configs}) > 1:
                raise ValueError(f'sensors.{name} must be the same for every robot of a batch')
        def col(name):
            return np.array([getattr(c, name) for c in configs], float)
        self.ticks = configs[0].encoder_ticks_per_rev
        self.walk = configs[0].gyro_bias_random_walk
        self.h, self.g_std, self.a_std = col('imu_height'), col('gyro_noise_std'), \
            col('accel_noise_std')
        self.gyro_bias = np.array([c.gyro_bias for c in configs], float).T       # (3, N)
        self.accel_bias = np.array([c.accel_bias for c in configs], float).T
        self.r, self.D, self.g = wheel_radius, track, gravity
        self.period = float(period)
        self.rngs = [np.random.default_rng(int(seed)) for seed in seeds]
        self.delay = np.maximum(0, np.round(col('latency') / self.period)).astype(int)
        self.block = int(block)
        self._draws = 9 if self.walk > 0 else 6
        self._noise = np.empty((0, self._draws, n))
        self._history = np.zeros((int(self.delay.max()) + 1, 8, n))
        self._count = 0
        self._robots = np.arange(n)

    def _next_noise(self):
        if self._count % self.block == 0:
            self._noise = np.stack([rng.standard_normal((self.block, self._draws))
                                    for rng in self.rngs], axis=-1)
        return self._noise[self._count % self.block]

    def sample(self, state, accel):
        """Measure ``state`` (N, 8) and ``accel`` (N, 6); the delivered samples as
        ``(gyro, accel, wheel angles)``, tuples of (N,) arrays."""
        noise = self._next_noise()
        if self.walk > 0:
            self.gyro_bias = self.gyro_bias + self.walk * math.sqrt(self.period) * noise[:3]
            noise = noise[3:]
        x, v, phi, phi_dot, delta, delta_dot = (state[:, i] for i in range(6))
        rates = _body_rates(np, phi, phi_dot, delta_dot)
        force = _specific_force(np, v, phi, phi_dot, delta_dot, accel[:, 1], accel[:, 3],
                                accel[:, 5], self.h, self.g)
        slot = self._history[self._count % len(self._history)]
        for i in range(3):
            slot[i] = rates[i] + self.gyro_bias[i] + self.g_std * noise[i]
            slot[3 + i] = force[i] + self.accel_bias[i] + self.a_std * noise[3 + i]
        for i, angle in enumerate(wheel_angles(x, phi, delta, self.r, self.D)):
            slot[6 + i] = _quantise(np, angle, self.ticks)
        k = self._count
        self._count += 1
        if len(self._history) == 1:
            out = slot.copy()                   # the slot is written again next sample
        else:
            idx = (k - np.minimum(k, self.delay)) % len(self._history)
            out = self._history[idx, :, self._robots].T
        return tuple(out[:3]), tuple(out[3:6]), tuple(out[6:8])
