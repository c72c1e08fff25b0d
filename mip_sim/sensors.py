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

Ground slope (``ground.slope`` ``alpha``, :mod:`mip_sim.ground`): ``H`` is then the slope
frame (pitched by ``-alpha``), ``x`` runs along the slope and the state's ``phi`` is the
pitch against the vertical, so the body is pitched by ``psi = phi + alpha`` in ``H``. The
kinematic terms above take ``psi`` (the gyro too: ``omega_b = (-delta' sin psi, phi',
delta' cos psi)``, the yaw turning about the slope normal) and gravity in ``H`` is
``(-g sin alpha, 0, -g cos alpha)``: ``a_1`` gains ``g sin alpha`` and ``a_3`` has ``g cos
alpha`` for ``g``, so at rest upright on the slope (``phi = 0``) ``f_b = (0, 0, g)``.
The encoders keep ``x / r - phi``: the wheel against the chassis up to the constant
``alpha`` (an incremental encoder's zero); with a traction limit they read the wheel's
own ``s, s'`` for ``x, x'`` (:class:`~mip_sim.simulator.Simulator`).

IMU non-idealities (``sensors.*``, each off by default), in the order they act: the
mounting misalignment ``[roll, pitch]`` rotates both readings into the IMU frame,
``v_imu = R_x(roll)^T R_y(pitch)^T v_b`` (at rest upright the accelerometer then reads
``(-g sin pitch, g cos pitch sin roll, g cos pitch cos roll)``: its pitch is the offset);
each axis reads ``(1 + e)`` times that (scale errors); bias and noise are added; the gyro
is clipped at ``+-gyro_range``. A sample is lost with probability ``drop_rate``
(:attr:`Measurement.imu_lost`), drawn from a generator of its own (seeded from the noise
seed, so the noise is the same with or without drops).

On-chip low-pass (``sensors.gyro_lowpass_hz``, ``sensors.accel_lowpass_hz``: the digital
low-pass filter, "DLPF", of MEMS IMUs such as the MPU-6050/6500, ICM-20948, BMI088 and
LSM6DS3, 5-260 Hz by a register; 0 = off): after the saturation, each axis passes a
first-order low-pass of corner ``f_c`` discretised at the sample period ``T``, as a chip's
decimated filter runs at its output rate::

    y_k = y_{k-1} + a (x_k - y_{k-1}),   a = 1 - exp(-2 pi f_c T)

(``H(z) = a / (1 - (1 - a) z^-1)``; a unit step reads ``1 - (1 - a)^k`` after ``k``
samples). The state starts at the first sample's value (no start transient) and again
after each plant reset (:meth:`Sensors.reset_history`). The noise enters before the filter,
as a chip filters its own sensor noise: ``sensors.*_noise_std`` is the standard deviation
before it, white noise of std ``sigma`` reads ``sigma sqrt(a / (2 - a))`` after it. The
filter runs on lost samples too (the chip does not know the host missed one); the latency
delays its output. A corner above the Nyquist frequency ``sensor_rate / 2`` is refused
(:func:`check_lowpass`).

Latency: measurements are delayed by ``round(latency / period)`` samples (a ring buffer);
the consumer receives them stamped with the delivery time, unaware of the delay.

:class:`Sensors` measures one robot on Python floats or ``N`` robots on numpy arrays (each
its own settings, seed and latency) with the same lines (``xp``:
:mod:`mip_control.control.ops`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mip_control.control.ops import namespace
from mip_control.conventions import wheel_angles, wheel_rates
from mip_control.models.sensors import SensorConfig
from mip_control.parameters.spec import ParameterError

__all__ = ['SensorConfig', 'Measurement', 'body_rates', 'specific_force', 'quantise',
           'misalignment_matrix', 'lowpass_gain', 'check_lowpass', 'Sensors']

#: The on-chip low-pass corners of ``sensors.*`` (Hz; 0 = off).
LOWPASS_KEYS = ('gyro_lowpass_hz', 'accel_lowpass_hz')


@dataclass
class Measurement:
    """One sample: gyro (3), accel (3), chassis-relative wheel angle and rate (2 each),
    as tuples of floats (one robot) or of ``(N,)`` arrays (``N`` robots); ``imu_lost``:
    the IMU part did not arrive (``sensors.drop_rate``; a bool, or an ``(N,)`` mask)."""

    t_ns: int
    gyro: tuple
    accel: tuple
    wheel_pos: tuple
    wheel_vel: tuple
    imu_lost: object = False


# The equations once, on components, for ``xp`` = FLOAT (one robot, Python floats) or
# ARRAY or numpy (arrays of robots or samples); the public functions below are the array form.

def _body_rates(xp, phi, phi_dot, delta_dot):
    return -delta_dot * xp.sin(phi), phi_dot, delta_dot * xp.cos(phi)


def _specific_force(xp, x_dot, phi, phi_dot, delta_dot, x_dd, phi_dd, delta_dd, h, g):
    s, c = xp.sin(phi), xp.cos(phi)
    a1 = x_dd + h * phi_dd * c - h * (phi_dot * phi_dot) * s - h * (delta_dot * delta_dot) * s
    a2 = x_dot * delta_dot + h * delta_dd * s + 2 * h * delta_dot * phi_dot * c
    a3 = -h * phi_dd * s - h * (phi_dot * phi_dot) * c + g
    return c * a1 - s * a3, a2, s * a1 + c * a3


def _specific_force_slope(xp, x_dot, psi, phi_dot, delta_dot, x_dd, phi_dd, delta_dd, h, g,
                          sin_a, cos_a):
    s, c = xp.sin(psi), xp.cos(psi)
    a1 = (x_dd + h * phi_dd * c - h * (phi_dot * phi_dot) * s - h * (delta_dot * delta_dot) * s
          + g * sin_a)
    a2 = x_dot * delta_dot + h * delta_dd * s + 2 * h * delta_dot * phi_dot * c
    a3 = -h * phi_dd * s - h * (phi_dot * phi_dot) * c + g * cos_a
    return c * a1 - s * a3, a2, s * a1 + c * a3


def _rotate(r, v):
    """``R v`` for a 3x3 ``r`` of components (floats or arrays) and a 3-vector ``v``."""
    return [row[0] * v[0] + row[1] * v[1] + row[2] * v[2] for row in r]


def misalignment_matrix(roll, pitch, xp=np):
    """``R_x(roll)^T R_y(pitch)^T``: a ``base_link`` vector in the IMU frame (rows of
    components; floats, or arrays of robots)."""
    cr, sr, cp, sp = xp.cos(roll), xp.sin(roll), xp.cos(pitch), xp.sin(pitch)
    return [[cp, 0.0 * cp, -sp], [sr * sp, cr, sr * cp], [cr * sp, -sr, cr * cp]]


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


def lowpass_gain(corner_hz: float, period: float) -> float:
    """The gain ``a = 1 - exp(-2 pi f_c T)`` of the sampled first-order low-pass (module
    docstring) of corner ``corner_hz`` at sample period ``period`` (s); 1 (a pass-through)
    for a corner of 0 (off)."""
    if corner_hz <= 0:
        return 1.0
    return 1.0 - math.exp(-2.0 * math.pi * corner_hz * period)


def check_lowpass(params, source: str = 'plant_sim') -> None:
    """Refuse a low-pass corner below 0 or above the Nyquist frequency ``sensor_rate / 2``
    of a plant_sim snapshot, in one line (:class:`ParameterError`)."""
    nyquist = 0.5 * float(params['sensor_rate'])
    for key in LOWPASS_KEYS:
        fc = float(params.get(f'sensors.{key}', 0.0))
        if not 0.0 <= fc <= nyquist:
            raise ParameterError(f"{source}: parameter 'sensors.{key}' ({fc:g} Hz) must be 0 "
                                 f"(off) or within (0, {nyquist:g}] Hz, the Nyquist frequency "
                                 f"of sensor_rate {2 * nyquist:g} Hz")


class Sensors:
    """Seeded sensor suite of one robot, or of ``N`` robots.

    Robot ``k`` of ``N`` measures what one robot with ``config[k]`` and ``seed[k]``
    measures: the same equations on numpy, the same normal draws in the same order (each
    robot's generator draws ``block`` samples' worth at a time; the numbers do not depend
    on it), delayed by its own latency.

    Parameters
    ----------
    config : SensorConfig, or a sequence of ``N``
        ``encoder_ticks_per_rev`` and ``gyro_bias_random_walk`` are common to ``N`` robots.
    wheel_radius, track, gravity : float or (N,) array
        From the model (``model.wheel_radius``, ``model.track``, ``model.gravity``).
    period : float
        Sample period (s).
    seed : int, or a sequence of ``N``
        Seed of each robot's ``numpy.random.Generator`` (same seed, same noise).
    block : int
        Samples of noise drawn at a time.
    slope : float or (N,) array
        Ground slope ``ground.slope`` (rad; module docstring).
    """

    def __init__(self, config, wheel_radius, track, gravity, period: float, seed=0,
                 block: int = 64, slope=0.0):
        one = isinstance(config, SensorConfig)
        configs, seeds = ([config], [seed]) if one else (list(config), list(seed))
        if len(seeds) != len(configs):
            raise ValueError(f'{len(configs)} sensor configs but {len(seeds)} seeds')
        for name in ('encoder_ticks_per_rev', 'gyro_bias_random_walk'):
            if len({getattr(c, name) for c in configs}) > 1:
                raise ValueError(f'sensors.{name} must be the same for every robot of a batch')
        self.robots = None if one else len(configs)
        self.xp = namespace(self.robots)

        def each(values):
            return float(values[0]) if one else np.array(values, float)
        self.ticks = configs[0].encoder_ticks_per_rev
        self.walk = configs[0].gyro_bias_random_walk
        self.h, self.g_std, self.a_std = (each([getattr(c, name) for c in configs]) for name in
                                          ('imu_height', 'gyro_noise_std', 'accel_noise_std'))
        self.gyro_bias = [each([c.gyro_bias[i] for c in configs]) for i in range(3)]
        self.accel_bias = [each([c.accel_bias[i] for c in configs]) for i in range(3)]
        self.r, self.D, self.g = (float(v) if one else v for v in (wheel_radius, track, gravity))
        self.period = float(period)
        self.rngs = [np.random.default_rng(s) for s in seeds]
        delay = np.maximum(0, np.round(np.array([c.latency for c in configs]) / self.period))
        self.delay = int(delay[0]) if one else delay.astype(int)
        self.block, self._draws, self._drawn = int(block), (9 if self.walk > 0 else 6), 0
        self._history = int(np.max(self.delay)) + 1
        self._imu_options(configs, each, seeds, slope)
        self.reset_history()

    def _imu_options(self, configs, each, seeds, slope) -> None:
        """The slope and the IMU non-idealities, each ``None`` where no robot has it."""
        slope = np.broadcast_to(np.asarray(slope, float), (len(configs),))
        self.slope = None if not slope.any() else each(list(slope))
        if self.slope is not None:
            self._sin_a, self._cos_a = self.xp.sin(self.slope), self.xp.cos(self.slope)
        tilt = [list(c.imu_misalignment) for c in configs]
        self.mount = None if not np.any(tilt) else misalignment_matrix(
            each([t[0] for t in tilt]), each([t[1] for t in tilt]), self.xp)

        def scale(name):
            e = np.array([getattr(c, name) for c in configs], float)
            return None if not e.any() else [each(list(1.0 + e[:, i])) for i in range(3)]
        self.gyro_scale, self.accel_scale = scale('gyro_scale_error'), scale('accel_scale_error')
        rng = np.array([c.gyro_range for c in configs], float)
        self.gyro_range = None if not rng.any() else each(list(np.where(rng > 0, rng, np.inf)))
        rate = np.array([c.drop_rate for c in configs], float)
        self.drop_rate = None if not rate.any() else each(list(rate))
        self._drop_rngs = [np.random.default_rng([int(s), 0x64726F70]) for s in seeds]
        self.lowpass = {key: self._lowpass_gains([getattr(c, key) for c in configs], each)
                        for key in LOWPASS_KEYS}

    def _lowpass_gains(self, corners, each):
        """``(a, off)`` of one filter: the gains (module docstring) and, in a batch with
        some robots unfiltered, their mask (they read the input itself); ``None`` where
        no robot has it."""
        fc = np.array(corners, float)
        if not fc.any():
            return None
        gains = [lowpass_gain(float(f), self.period) for f in fc]
        off = None if self.robots is None or fc.all() else fc <= 0
        return each(gains), off

    def reset_history(self) -> None:
        """Forget the encoder history, the low-pass states and the latency buffer (after a
        plant reset)."""
        self._prev_pos = None
        self._filtered: dict = {}           # the low-pass states (module docstring)
        self._ring: list = []
        self._count = 0

    def _noise(self):
        """This sample's standard normal draws: floats (one robot) or ``(draws, N)``."""
        i = self._drawn % self.block
        if i == 0:
            draws = [rng.standard_normal((self.block, self._draws)) for rng in self.rngs]
            self._block = draws[0].tolist() if self.robots is None else np.stack(draws, -1)
        self._drawn += 1
        return self._block[i]

    def sample(self, t_ns: int, state, accel, imu_state=None) -> Measurement:
        """Measure the true ``state``/``accel`` at ``t_ns``; return the delivered sample.

        The delivered sample is the one measured ``delay`` samples ago (the oldest
        available while the buffer fills), with ``t_ns`` set to the delivery time.
        ``imu_state`` (default ``state``) is the body motion the IMU sees, when it differs
        from the wheels' (a held body). ``state`` ``(..., >=6)``, ``accel`` ``(..., 6)``.
        """
        xp = self.xp
        noise = self._noise()
        if self.walk > 0:
            step = self.walk * math.sqrt(self.period)
            self.gyro_bias = [b + step * n for b, n in zip(self.gyro_bias, noise[:3])]
            noise = noise[3:]
        x, v, phi, phi_dot, delta, delta_dot = xp.unstack(state)[:6]
        body = (v, phi, phi_dot, delta_dot)
        if imu_state is not None:
            body = tuple(xp.unstack(imu_state)[i] for i in (1, 2, 3, 5))
        _, x_dd, _, phi_dd, _, delta_dd = xp.unstack(accel)[:6]
        if self.slope is None:
            rate = _body_rates(xp, *body[1:])
            force = _specific_force(xp, *body, x_dd, phi_dd, delta_dd, self.h, self.g)
        else:
            tilted = (body[0], body[1] + self.slope, body[2], body[3])
            rate = _body_rates(xp, *tilted[1:])
            force = _specific_force_slope(xp, *tilted, x_dd, phi_dd, delta_dd, self.h,
                                          self.g, self._sin_a, self._cos_a)
        rate, force = self._imu_frame(rate, force)
        gyro = [w + b + self.g_std * n for w, b, n in
                zip(rate, self.gyro_bias, noise[:3])]
        if self.gyro_range is not None:
            gyro = [xp.minimum(xp.maximum(w, -self.gyro_range), self.gyro_range) for w in gyro]
        acc = [f + b + self.a_std * n for f, b, n in zip(force, self.accel_bias, noise[3:6])]
        gyro = self._lowpass('gyro_lowpass_hz', gyro)
        acc = self._lowpass('accel_lowpass_hz', acc)
        pos = [_quantise(xp, a, self.ticks) for a in
               wheel_angles(x, phi, delta, self.r, self.D)]
        if self._prev_pos is None:
            vel = list(wheel_rates(v, phi_dot, delta_dot, self.r, self.D))
        else:
            vel = [(p - q) / self.period for p, q in zip(pos, self._prev_pos)]
        self._prev_pos = pos
        out = self._delayed((*gyro, *acc, *pos, *vel))
        return Measurement(t_ns, out[0:3], out[3:6], out[6:8], out[8:10], self._lost())

    def _imu_frame(self, rate, force):
        """True rate and specific force in the IMU frame, scaled (module docstring)."""
        if self.mount is not None:
            rate, force = _rotate(self.mount, rate), _rotate(self.mount, force)
        if self.gyro_scale is not None:
            rate = [k * w for k, w in zip(self.gyro_scale, rate)]
        if self.accel_scale is not None:
            force = [k * f for k, f in zip(self.accel_scale, force)]
        return rate, force

    def _lowpass(self, key, x):
        """The on-chip low-pass of ``x`` (3 axes), its state started at the first sample."""
        gains = self.lowpass[key]
        if gains is None:
            return x
        a, off = gains
        y = self._filtered.get(key)
        y = list(x) if y is None else [p + a * (v - p) for p, v in zip(y, x)]
        if off is not None:
            y = [np.where(off, v, w) for v, w in zip(x, y)]
        self._filtered[key] = y
        return y

    def _lost(self):
        """Whether this sample's IMU part is lost (a bool, or a mask of robots)."""
        if self.drop_rate is None:
            return False if self.robots is None else np.zeros(self.robots, bool)
        draws = [rng.random() for rng in self._drop_rngs]
        if self.robots is None:
            return draws[0] < self.drop_rate
        return np.array(draws) < self.drop_rate

    def _delayed(self, sample: tuple) -> tuple:
        """The sample of ``delay`` samples ago (each robot its own), from a ring buffer."""
        ring, k = self._ring, self._count
        self._count += 1
        if self._history == 1:
            return sample
        if not ring:
            ring.extend([sample] * self._history)    # the oldest kept while it fills
        ring[k % self._history] = sample
        if self.robots is None:
            return ring[(k - min(k, self.delay)) % self._history]
        back = (k - np.minimum(k, self.delay)) % self._history
        if (back == back[0]).all():
            return ring[back[0]]
        return tuple(np.choose(back, column) for column in zip(*ring))
