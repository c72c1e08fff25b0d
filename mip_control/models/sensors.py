"""The sensor description of a robot: the ``sensors.*`` parameter group (no rclpy).

The plant simulates these sensors (:mod:`mip_sim.sensors`) and the estimator models them
(:mod:`mip_control.control.estimator`); both read this one description, whose defaults
are those of :data:`mip_control.parameters.tables.SENSORS`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from mip_control.parameters.spec import defaults
from mip_control.parameters.tables import SENSORS

__all__ = ['SensorConfig']

_D = {k.removeprefix('sensors.'): v for k, v in defaults(SENSORS).items()}


@dataclass(frozen=True)
class SensorConfig:
    """Sensor settings (SI units).

    Attributes
    ----------
    imu_height : float
        IMU height above the wheel axis along body z (m).
    gyro_noise_std, accel_noise_std : float
        White noise standard deviation per sample (rad/s, m/s^2), every axis.
    gyro_bias, accel_bias : sequence of 3 floats
        Constant bias per body axis (rad/s, m/s^2).
    gyro_bias_random_walk : float
        Bias random walk (rad/s per sqrt(s)); 0 keeps the bias constant.
    encoder_ticks_per_rev : float
        Encoder resolution at the wheel (counts per wheel revolution); 0 = no quantisation.
    latency : float
        Measurement delay (s), rounded to whole sample periods.
    imu_misalignment : sequence of 2 floats
        ``[roll, pitch]`` of the IMU frame in ``base_link`` (rad, Z-Y-X angles).
    gyro_scale_error, accel_scale_error : sequence of 3 floats
        Scale-factor error per IMU axis (the reading is ``1 + e`` times the signal).
    gyro_range : float
        Gyro saturation per axis (rad/s); 0 = unlimited.
    drop_rate : float
        Fraction of IMU samples lost (seeded draws); 0 = none.
    gyro_lowpass_hz, accel_lowpass_hz : float
        Corner frequency of the IMU's on-chip first-order low-pass (Hz), the noise
        entering before it (:mod:`mip_sim.sensors`); 0 = off.
    """

    imu_height: float = _D['imu_height']
    gyro_noise_std: float = _D['gyro_noise_std']
    accel_noise_std: float = _D['accel_noise_std']
    gyro_bias: Sequence[float] = tuple(_D['gyro_bias'])
    accel_bias: Sequence[float] = tuple(_D['accel_bias'])
    gyro_bias_random_walk: float = _D['gyro_bias_random_walk']
    encoder_ticks_per_rev: float = _D['encoder_ticks_per_rev']
    latency: float = _D['latency']
    imu_misalignment: Sequence[float] = tuple(_D['imu_misalignment'])
    gyro_scale_error: Sequence[float] = tuple(_D['gyro_scale_error'])
    accel_scale_error: Sequence[float] = tuple(_D['accel_scale_error'])
    gyro_range: float = _D['gyro_range']
    drop_rate: float = _D['drop_rate']
    gyro_lowpass_hz: float = _D['gyro_lowpass_hz']
    accel_lowpass_hz: float = _D['accel_lowpass_hz']

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> 'SensorConfig':
        """From a node's parameter snapshot (``sensors.*`` keys; missing ones default)."""
        values = {k: params[f'sensors.{k}'] for k in _D if f'sensors.{k}' in params}
        for k in ('gyro_bias', 'accel_bias', 'imu_misalignment', 'gyro_scale_error',
                  'accel_scale_error'):
            if k in values:
                values[k] = tuple(values[k])
        return cls(**values)
