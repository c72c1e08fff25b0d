"""state_estimator: imu + joint_states of the same stamp -> odom (``docs/interface.md``).

A shell around :class:`mip_control.control.estimator.StateEstimator`: pairs the two
sensor streams by ``header.stamp`` (:class:`~mip_control.control.pairing.StampPairer`,
exact match), runs one filter update per pair and publishes ``odom`` stamped ``t_k``
from the callback that completed the pair. Diagnostics say ``stale`` when no pair
completed for ``stale_timeout`` seconds of node time (sim time under ``use_sim_time``: a
paused simulation does not age the estimate).
"""
from __future__ import annotations

import math
import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState

from mip_control.control.estimator import StateEstimator
from mip_control.control.estimator_config import estimator_config
from mip_control.control.pairing import StampPairer
from mip_control.conventions import WHEEL_JOINTS, quaternion_yaw_pitch
from mip_control.models.registry import make_model
from mip_control.parameters.tables import STATE_ESTIMATOR
from mip_control.ros.cdr import OdometryWriter, read_imu, read_joint_state
from mip_control.ros.diagnostics import (
    ThrottledWarning,
    decoded,
    diagnostic_array,
    pair_checked,
    sibling_id,
    status_values,
)
from mip_control.ros.lifecycle import node_usage, run_node
from mip_control.ros.parameters import ParameterTable
from mip_control.ros.qos import COMMAND_QOS, DIAGNOSTICS_DEPTH, SENSOR_QOS
from mip_control.ros.sim_clock import clock_values, guard_sim_clock
from mip_control.ros.taps import Tap

__all__ = ['StateEstimatorNode', 'odometry_of', 'main']


def odometry_of(est, stamp: int, writer: OdometryWriter) -> bytes:
    """The ``odom`` message (bytes) of an :class:`~mip_control.control.estimator.Estimate`."""
    return writer.write(stamp, est.X, est.Y, quaternion_yaw_pitch(est.delta, est.phi),
                        est.x_dot, est.phi_dot, est.delta_dot, est.pose_cov, est.twist_cov)


class StateEstimatorNode(Node):
    """State estimator node (imu, joint_states -> odom, diagnostics)."""

    def __init__(self, **kwargs):
        super().__init__('state_estimator', **kwargs)
        # every parameter is read at start-up (the table marks them read-only)
        self.params = ParameterTable(self, STATE_ESTIMATOR, self._build, lambda built: None)
        values = self.params.values
        self.config = self.params.built
        self.filter = StateEstimator(self.config, values['max_gap'])
        self.stale_timeout = values['stale_timeout']
        self.pairer = StampPairer(('imu', 'joint_states'), values['buffer_size'],
                                  jump_back_ns=int(values['max_gap'] * 1e9),
                                  tolerance_ns=int(values['stamp_tolerance'] * 1e9))
        self._plant_resets: int | None = None      # plant_sim's reset count, as last heard
        self._reinits_logged = 0
        self._odom = OdometryWriter()
        self._last_odom: bytes | None = None
        self._last_pair_ns = None                  # node-clock time (ns) of the last odom
        self._stale = True
        self.updates = 0
        self.warn = ThrottledWarning(self)
        # /clock an hour ahead (or behind) is dropped, not believed (mip_control.ros.sim_clock)
        self.clock_guard = guard_sim_clock(self, int(values['stamp_tolerance'] * 1e9),
                                           self.warn)

        self.odom_pub = Tap(self.create_publisher(Odometry, 'odom', COMMAND_QOS))
        self.diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', DIAGNOSTICS_DEPTH)
        # the sensor streams as bytes (mip_control.ros.cdr): no message objects per sample
        self.create_subscription(Imu, 'imu', self._on_imu, SENSOR_QOS, raw=True)
        self.create_subscription(JointState, 'joint_states', self._on_joints, SENSOR_QOS,
                                 raw=True)
        # plant_sim announces a reset on diagnostics (resets, reset_first_stamp): the filters
        # start over at the first sample of the new state (the innovation gate would notice
        # it too, two samples later)
        self.create_subscription(DiagnosticArray, 'diagnostics', self._on_diagnostics,
                                 DIAGNOSTICS_DEPTH)
        self._plant_id = sibling_id(self, 'plant_sim')
        self.create_timer(self.stale_timeout / 4, self._check_stale)
        self.create_timer(values['diagnostics_period'], self._publish_diagnostics)

    @staticmethod
    def _build(snapshot):
        try:
            return estimator_config(make_model(snapshot), snapshot)
        except TypeError as exc:                       # a field the filter does not know
            raise ValueError(f'state_estimator: {exc}') from None

    # ------------------------------------------------------------ inputs
    def _on_imu(self, raw: bytes):
        msg = decoded(read_imu, raw, self.warn, 'imu')
        if msg is None:
            return
        gyro, accel = msg.gyro, msg.accel
        if not all(math.isfinite(v) for v in gyro + accel):
            self.warn('imu: non-finite angular_velocity or linear_acceleration')
            return
        self._take('imu', msg.stamp_ns, (gyro, accel))

    def _on_joints(self, raw: bytes):
        msg = decoded(read_joint_state, raw, self.warn, 'joint_states')
        if msg is None:
            return
        names = msg.name
        if len(msg.position) != len(names):
            self.warn(f'joint_states: {len(names)} names but {len(msg.position)} positions')
            return
        if names == WHEEL_JOINTS:                    # (the plant's: in this order)
            wheels = msg.position
        else:
            try:
                wheels = tuple(float(msg.position[names.index(j)]) for j in WHEEL_JOINTS)
            except ValueError:
                self.warn(f'joint_states: expected joints {list(WHEEL_JOINTS)}, got '
                          f'{list(names)}')
                return
        if not all(math.isfinite(v) for v in wheels):
            self.warn('joint_states: non-finite wheel position')
            return
        self._take('joint_states', msg.stamp_ns, wheels)

    def _on_diagnostics(self, msg: DiagnosticArray):
        values = status_values(msg, 'plant_sim', self._plant_id)
        if values is None:
            return
        try:
            resets, first = int(values['resets']), int(values['reset_first_stamp'])
        except (KeyError, ValueError):
            return
        last = self.filter.last_stamp
        if (self._plant_resets is not None and resets > self._plant_resets
                and (last is None or first > last)):     # late: the gate took care of it
            self.filter.request_reinit('plant_sim reset', first)
        self._plant_resets = resets

    def _take(self, stream: str, stamp: int, value) -> None:
        now = self.get_clock().now().nanoseconds
        result = pair_checked(self, self.pairer, self.warn, stream, stamp, value, now)
        if result is None:
            return
        if result.restarted:
            self.get_logger().warning('sensor time jumped back (plant restarted): the '
                                      'filters start over')
            self.filter.reset()
        if result.kind == 'repeat':
            # the lockstep plant re-sends a sample nobody answered (e.g. before discovery
            # completed): answer again with the same estimate, do not filter it twice
            if stream == 'imu' and self._last_odom is not None:
                self.odom_pub.publish(self._last_odom)
        elif result.kind == 'old':
            self.warn('sensor message older than the last update')
        elif result.kind == 'paired':
            self._update(stamp, result.values, now)

    # ------------------------------------------------------------ update
    def _update(self, stamp: int, values: dict, now: int):
        gyro, accel = values['imu']
        est = self.filter.update_at(stamp, gyro, accel, values['joint_states'])
        self.updates += 1
        if self.filter.reinitialisations != self._reinits_logged:
            self._reinits_logged = self.filter.reinitialisations
            self.get_logger().warning(f'estimate re-initialised at t = {stamp * 1e-9:.3f} s: '
                                      f'{self.filter.reinit_reason}')
        self._last_odom = odometry_of(est, stamp, self._odom)
        self.odom_pub.publish(self._last_odom)
        self._last_pair_ns = now
        if self._stale:
            self._stale = False
            if self.updates > 1:          # (at most one line per 5 s, as for going stale)
                self.warn.log('imu/joint_states pairs again: estimate recovered', 'recovered',
                              info=True)
            self._publish_diagnostics()

    # ------------------------------------------------------------ health
    def _age(self) -> float | None:
        if self._last_pair_ns is None:
            return None
        return (self.get_clock().now().nanoseconds - self._last_pair_ns) * 1e-9

    def _check_stale(self):
        age = self._age()
        stale = age is None or age > self.stale_timeout
        if stale and not self._stale:
            self._stale = True
            self.warn.log(f'no imu/joint_states pair for {age:.3f} s: estimate stale', 'stale')
            self._publish_diagnostics()

    def _publish_diagnostics(self):
        est = self.filter.last
        age = self._age()
        values = {'updates': self.updates, 'dropped': self.warn.count,
                  **{f'dropped_{k}': v for k, v in self.pairer.dropped.items()},
                  'time_restarts': self.pairer.restarts,
                  'reinitialisations': self.filter.reinitialisations,
                  'reinit_reason': self.filter.reinit_reason or '',
                  'gated_samples': self.filter.gated,
                  'stale_timeout': self.stale_timeout,
                  'input_age': 'none' if age is None else f'{age:.3f}',
                  **clock_values(self.clock_guard)}
        if est is not None:
            values.update(gyro_bias_y=f'{est.gyro_bias[0]:.5f}',
                          gyro_bias_z=f'{est.gyro_bias[1]:.5f}',
                          pitch_std=f'{math.sqrt(est.pitch_variance):.5f}')
        if self._stale:
            level = DiagnosticStatus.STALE
            message = ('stale: no imu/joint_states pair yet' if age is None else
                       f'stale: no imu/joint_states pair for {age:.3f} s')
        else:
            level, message = DiagnosticStatus.OK, 'ok'
        self.diag_pub.publish(diagnostic_array(self, level, message, values))


USAGE = node_usage(
    'state_estimator', 'state_estimator (mip_balance): imu and joint_states of the same '
    'stamp -> the state estimate\n(odom), one filter update per pair.',
    subscribes=['imu (sensor_msgs/Imu)', 'joint_states (sensor_msgs/JointState)',
                'diagnostics (diagnostic_msgs/DiagnosticArray: plant_sim resets)'],
    publishes=['odom (nav_msgs/Odometry)', 'diagnostics (diagnostic_msgs/DiagnosticArray)'])


def main(args=None):
    """Entry point of ``ros2 run mip_balance state_estimator``."""
    sys.exit(run_node(StateEstimatorNode, args, usage=USAGE))


if __name__ == '__main__':
    main()
