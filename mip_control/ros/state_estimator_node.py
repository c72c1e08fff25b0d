"""state_estimator: imu + joint_states of the same stamp -> odom (SPEC.md).

A thin shell around :class:`mip_control.estimator.StateEstimator`: pairs the two sensor
streams by ``header.stamp`` (exact match), runs one filter update per pair with
``dt = t_k - t_{k-1}`` and publishes ``odom`` stamped ``t_k`` from the callback that
completed the pair. Diagnostics say ``stale`` when no pair completed for
``stale_timeout`` seconds of node time (sim time under ``use_sim_time``: a paused
simulation does not age the estimate).
"""
from __future__ import annotations

import math
import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState

from mip_control.control.estimator import EstimatorConfig, StateEstimator as Filter
from mip_control.parameters.spec import ParameterError
from mip_control.ros.common import (COMMAND_QOS, SENSOR_QOS, WHEEL_JOINTS, ThrottledWarning, declare,
                         declare_model, declare_sensor_config, diagnostic_array,
                         quaternion_yaw_pitch,
                         refuse_runtime_changes, run_node, stamp_to_ns)

# filter tuning: parameter name (under state_estimator) -> (EstimatorConfig field, help)
_TUNING = {
    'filter.initial_bias_std': ('initial_bias_std', 'prior std of each gyro bias (rad/s)'),
    'filter.initial_pitch_std': ('initial_pitch_std', 'prior std of the first pitch (rad)'),
    'filter.initial_speed_std': ('initial_speed_std', 'prior std of the first speed (m/s)'),
    'filter.bias_random_walk': ('bias_random_walk', 'gyro bias random walk (rad^2/s^3)'),
    'filter.pitch_process_noise': ('pitch_process_noise',
                                   'extra pitch/yaw random walk (rad^2/s)'),
    'filter.accel_floor': ('accel_floor', 'unmodelled accelerometer error (m/s^2)'),
    'filter.adaptive_gain': ('adaptive_gain', 'extra accelerometer noise per m/s^2 of '
                             '| |f| - g |'),
    'filter.yaw_encoder_std': ('yaw_encoder_std', 'encoder yaw noise for slip (rad)'),
    'filter.travel_encoder_std': ('travel_encoder_std', 'encoder travel noise for slip (m)'),
}


class StateEstimator(Node):
    """State estimator node (SPEC.md: imu, joint_states -> odom, diagnostics)."""

    def __init__(self, **kwargs):
        super().__init__('state_estimator', **kwargs)
        model = declare_model(self)
        # the same sensors.* group as plant_sim (one declaration): the filter uses the
        # geometry, the noise levels and the resolution; biases it estimates itself
        sensors = declare_sensor_config(self)
        imu_height, gyro_std = sensors.imu_height, sensors.gyro_noise_std
        accel_std, ticks = sensors.accel_noise_std, sensors.encoder_ticks_per_rev
        self.stale_timeout = declare(self, 'stale_timeout', 0.1, 'no imu+joint_states pair '
                                     'for this long (s, node clock) -> stale', 1e-3, None)
        self.max_gap = declare(self, 'max_gap', 0.5, 'a pair further than this (s) from '
                               'the previous one re-initialises the filters', 1e-3, None)
        self.buffer_size = declare(self, 'buffer_size', 20, 'unpaired messages kept per '
                                   'topic (>= 1)')
        if self.buffer_size < 1:
            raise ParameterError(f"parameter 'buffer_size' must be >= 1, got "
                                 f'{self.buffer_size}')
        diag_period = declare(self, 'diagnostics_period', 1.0,
                              'diagnostics publishing period (s)', 1e-3, None)
        defaults = EstimatorConfig(wheel_radius=1.0, track=1.0, imu_height=0.0)
        tuning = {field: declare(self, name, float(getattr(defaults, field)), text, 0.0, None)
                  for name, (field, text) in _TUNING.items()}
        try:
            self.config = EstimatorConfig(
                wheel_radius=model.wheel_radius, track=model.track, imu_height=imu_height,
                gravity=model.gravity, gyro_noise_std=gyro_std, accel_noise_std=accel_std,
                encoder_resolution=2 * math.pi / ticks if ticks > 0 else 0.0, **tuning)
        except ValueError as exc:
            raise ParameterError(f'state_estimator: {exc}') from None
        self.filter = Filter(self.config)

        self._imu: dict[int, tuple] = {}           # stamp ns -> (gyro, accel)
        self._wheels: dict[int, tuple] = {}        # stamp ns -> (theta_L, theta_R)
        self._last_stamp: int | None = None
        self._last_odom: Odometry | None = None
        self._last_pair_time = None                # node-clock time of the last odom
        self._stale = True
        self.updates = 0
        self.warn = ThrottledWarning(self)
        refuse_runtime_changes(self)      # filters are built from the parameters once

        self.odom_pub = self.create_publisher(Odometry, 'odom', COMMAND_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', 10)
        self.create_subscription(Imu, 'imu', self._on_imu, SENSOR_QOS)
        self.create_subscription(JointState, 'joint_states', self._on_joints, SENSOR_QOS)
        self.create_timer(self.stale_timeout / 4, self._check_stale)
        self.create_timer(diag_period, self._publish_diagnostics)

    # ------------------------------------------------------------ inputs
    def _on_imu(self, msg: Imu):
        w, a = msg.angular_velocity, msg.linear_acceleration
        gyro, accel = (w.x, w.y, w.z), (a.x, a.y, a.z)
        if not all(math.isfinite(v) for v in gyro + accel):
            self.warn('imu: non-finite angular_velocity or linear_acceleration')
            return
        self._store(self._imu, stamp_to_ns(msg.header.stamp), (gyro, accel))

    def _on_joints(self, msg: JointState):
        names = list(msg.name)
        if len(msg.position) != len(names):
            self.warn(f'joint_states: {len(names)} names but {len(msg.position)} positions')
            return
        try:
            wheels = tuple(float(msg.position[names.index(j)]) for j in WHEEL_JOINTS)
        except ValueError:
            self.warn(f'joint_states: expected joints {WHEEL_JOINTS}, got {names}')
            return
        if not all(math.isfinite(v) for v in wheels):
            self.warn('joint_states: non-finite wheel position')
            return
        self._store(self._wheels, stamp_to_ns(msg.header.stamp), wheels)

    def _store(self, buffer: dict, stamp: int, value):
        last = self._last_stamp
        if stamp == last and buffer is self._imu and self._last_odom is not None:
            # the lockstep plant re-sends a sample nobody answered (e.g. before discovery
            # completed): answer again with the same estimate, do not filter it twice
            self.odom_pub.publish(self._last_odom)
            return
        if stamp == last:
            return
        if last is not None and stamp < last:
            if last - stamp > self.max_gap * 1e9:
                # time went back (simulation restarted): start over
                self.get_logger().warning('sensor time jumped back: estimator reset')
                self._reset()
            else:
                self.warn('sensor message older than the last update')
                return
        buffer[stamp] = value
        while len(buffer) > self.buffer_size:
            del buffer[min(buffer)]
        if stamp in self._imu and stamp in self._wheels:
            self._update(stamp)

    def _reset(self):
        self.filter.reset()
        self._imu.clear()
        self._wheels.clear()
        self._last_stamp = None
        self._last_odom = None

    # ------------------------------------------------------------ update
    def _update(self, stamp: int):
        gyro, accel = self._imu.pop(stamp)
        wheels = self._wheels.pop(stamp)
        for buffer in (self._imu, self._wheels):          # older halves never pair now
            for old in [t for t in buffer if t < stamp]:
                del buffer[old]
        dt = None if self._last_stamp is None else (stamp - self._last_stamp) * 1e-9
        if dt is not None and dt > self.max_gap:
            dt = None                                     # long gap: re-initialise
        est = self.filter.update(gyro, accel, wheels, dt)
        self._last_stamp = stamp
        self.updates += 1
        self._last_odom = self._odometry(est, stamp)
        self.odom_pub.publish(self._last_odom)
        self._last_pair_time = self.get_clock().now()
        if self._stale:
            self._stale = False
            self._publish_diagnostics()

    @staticmethod
    def _odometry(est, stamp: int) -> Odometry:
        msg = Odometry()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        msg.header.frame_id = 'odom'
        msg.child_frame_id = 'base_link'
        pose = msg.pose.pose
        pose.position.x, pose.position.y = est.X, est.Y
        q = pose.orientation
        q.x, q.y, q.z, q.w = quaternion_yaw_pitch(est.delta, est.phi)
        msg.pose.covariance = [float(v) for v in est.pose_covariance.ravel()]
        twist = msg.twist.twist
        twist.linear.x = est.x_dot
        twist.angular.y = est.phi_dot
        twist.angular.z = est.delta_dot
        msg.twist.covariance = [float(v) for v in est.twist_covariance.ravel()]
        return msg

    # ------------------------------------------------------------ health
    def _age(self) -> float | None:
        if self._last_pair_time is None:
            return None
        return (self.get_clock().now() - self._last_pair_time).nanoseconds * 1e-9

    def _check_stale(self):
        age = self._age()
        stale = age is None or age > self.stale_timeout
        if stale and not self._stale:
            self._stale = True
            self._publish_diagnostics()

    def _publish_diagnostics(self):
        est = self.filter.last
        age = self._age()
        values = {'updates': self.updates, 'dropped': self.warn.count,
                  'stale_timeout': self.stale_timeout,
                  'input_age': 'none' if age is None else f'{age:.3f}'}
        if est is not None:
            values.update(gyro_bias_y=f'{est.gyro_bias[0]:.5f}',
                          gyro_bias_z=f'{est.gyro_bias[1]:.5f}',
                          pitch_std=f'{math.sqrt(est.pose_covariance[4, 4]):.5f}')
        if self._stale:
            level = DiagnosticStatus.STALE
            message = ('stale: no imu/joint_states pair yet' if age is None else
                       f'stale: no imu/joint_states pair for {age:.3f} s')
        else:
            level, message = DiagnosticStatus.OK, 'ok'
        self.diag_pub.publish(diagnostic_array(self, level, message, values))


def main(args=None):
    sys.exit(run_node(StateEstimator, args))


if __name__ == '__main__':
    main()
