"""The estimator's configuration: geometry and noise from the robot, tuning from its table.

No rclpy. Defaults from the state_estimator table
(:data:`mip_control.parameters.tables.STATE_ESTIMATOR`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from mip_control.models.sensors import SensorConfig
from mip_control.parameters.spec import defaults
from mip_control.parameters.tables import STATE_ESTIMATOR

__all__ = ['EstimatorConfig', 'estimator_config']

_D = defaults(STATE_ESTIMATOR)


@dataclass(frozen=True)
class EstimatorConfig:
    """Geometry and noise levels of the estimator (SI units).

    Attributes
    ----------
    wheel_radius : float
        ``r`` (m).
    track : float
        ``D``, distance between the wheels (m).
    imu_height : float
        ``h``, IMU above the wheel axis along body z (m).
    gravity : float
        ``g`` (m/s^2).
    gyro_noise_std : float
        White noise of one gyro sample (rad/s).
    accel_noise_std : float
        White noise of one accelerometer sample (m/s^2).
    encoder_resolution : float
        One encoder tick (rad); ``2 pi / ticks_per_rev``.
    pitch_process_noise : float
        Extra pitch and yaw random walk (rad^2/s): gyro scale error, latency.
    bias_random_walk : float
        Gyro bias random walk (rad^2/s^3).
    initial_bias_std : float
        Prior standard deviation of each gyro bias (rad/s).
    initial_pitch_std : float
        Prior standard deviation of the first, accelerometer-only pitch (rad).
    initial_speed_std : float
        Prior standard deviation of the speed at (re-)initialisation (m/s).
    accel_floor : float
        Unmodelled accelerometer error per sample (m/s^2): vibration, scale, bias.
    adaptive_gain : float
        Extra accelerometer noise per unit ``| |f| - g |`` (dimensionless): violent
        motion (impacts, bumps) lowers the weight of the accelerometer.
    yaw_encoder_std : float
        Extra yaw measurement noise (rad) for wheel slip on top of quantisation.
    travel_encoder_std : float
        Extra travel measurement noise (m) for wheel slip on top of quantisation.
    innovation_gate : float
        An encoder reading further than this many standard deviations from the
        prediction is not used; :data:`GATE_REPEATS` such samples in a row mean the robot
        was moved (picked up, put down, the simulation reset): the filters re-initialise.
        0 turns the gate off.
    reinit_pitch_std : float
        Prior standard deviation of the pitch at a re-initialisation (rad): the pitch is
        taken from the accelerometer as if at rest, but a robot moved or reset while
        driving may be accelerating (an error of about ``a / g``).
    slip_keeps_pitch : bool
        A restart by the encoder gate keeps the inertial pitch, gyro bias and IMU speed
        instead of starting from the accelerometer (:meth:`StateEstimator._slip_pitch
        <mip_control.control.estimator.StateEstimator._slip_pitch>`).
    gyro_range : float
        The gyro's full-scale range (rad/s; 0: unlimited): a rate within 2 % of it counts
        as clipped.
    """

    wheel_radius: float
    track: float
    imu_height: float
    gravity: float = 9.81
    gyro_noise_std: float = _D['sensors.gyro_noise_std']
    accel_noise_std: float = _D['sensors.accel_noise_std']
    encoder_resolution: float = 2 * math.pi / _D['sensors.encoder_ticks_per_rev']
    pitch_process_noise: float = _D['filter.pitch_process_noise']
    bias_random_walk: float = _D['filter.bias_random_walk']
    initial_bias_std: float = _D['filter.initial_bias_std']
    initial_pitch_std: float = _D['filter.initial_pitch_std']
    initial_speed_std: float = _D['filter.initial_speed_std']
    accel_floor: float = _D['filter.accel_floor']
    adaptive_gain: float = _D['filter.adaptive_gain']
    yaw_encoder_std: float = _D['filter.yaw_encoder_std']
    travel_encoder_std: float = _D['filter.travel_encoder_std']
    innovation_gate: float = _D['filter.innovation_gate']
    reinit_pitch_std: float = _D['filter.reinit_pitch_std']
    slip_keeps_pitch: bool = _D['filter.slip_keeps_pitch']
    gyro_range: float = _D['sensors.gyro_range']

    def __post_init__(self):
        for name in ('wheel_radius', 'track', 'gravity'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be positive and finite, got {value!r}')
        for name in ('imu_height', 'gyro_noise_std', 'accel_noise_std', 'encoder_resolution',
                     'pitch_process_noise', 'bias_random_walk', 'initial_bias_std',
                     'initial_pitch_std', 'initial_speed_std', 'accel_floor',
                     'adaptive_gain', 'yaw_encoder_std', 'travel_encoder_std',
                     'innovation_gate', 'reinit_pitch_std', 'gyro_range'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f'{name} must be >= 0 and finite, got {value!r}')


def estimator_config(model, params) -> EstimatorConfig:
    """The filter's configuration from the robot (``model``) and a state_estimator
    parameter snapshot (``sensors.*`` for geometry and noise, ``filter.*`` for tuning)."""
    sensors = SensorConfig.from_params(params)
    ticks = sensors.encoder_ticks_per_rev
    tuning = {k.removeprefix('filter.'): v for k, v in params.items()
              if k.startswith('filter.')}
    return EstimatorConfig(
        wheel_radius=model.wheel_radius, track=model.track, imu_height=sensors.imu_height,
        gravity=model.gravity, gyro_noise_std=sensors.gyro_noise_std,
        accel_noise_std=sensors.accel_noise_std, gyro_range=sensors.gyro_range,
        encoder_resolution=2 * math.pi / ticks if ticks > 0 else 0.0, **tuning)
