"""One estimate of :class:`~mip_control.control.estimator.StateEstimator` (no rclpy): the
state, the world position and the ``nav_msgs/Odometry`` covariances of one sample."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ['Estimate']


@dataclass
class Estimate:
    """One estimate at sample ``k`` (SI units; the state and ``odom`` layout of
    ``docs/interface.md``).

    ``pose_cov`` and ``twist_cov`` are 6x6 row-major in the ``nav_msgs/Odometry`` order
    ``(x, y, z, rot_x, rot_y, rot_z)`` and ``(v_x, v_y, v_z, w_x, w_y, w_z)``
    (:attr:`pose_covariance` and :attr:`twist_covariance` as arrays).
    """

    x: float
    X: float
    Y: float
    phi: float
    delta: float
    x_dot: float
    phi_dot: float
    delta_dot: float
    x_ddot: float
    gyro_bias: tuple[float, float]          # (b_y, b_z) rad/s
    travel_innovation: float                # encoder minus predicted wheel travel (m)
    pose_cov: list = field(repr=False)     # 36 floats, row-major 6x6 (the message's layout)
    twist_cov: list = field(repr=False)
    reinitialised: bool = False             # the filters started over at this sample

    @property
    def pose_covariance(self) -> np.ndarray:
        """6x6 pose covariance (a new array)."""
        return np.array(self.pose_cov).reshape(6, 6)

    @property
    def twist_covariance(self) -> np.ndarray:
        """6x6 twist covariance (a new array)."""
        return np.array(self.twist_cov).reshape(6, 6)

    @property
    def pitch_variance(self) -> float:
        """Variance of ``phi`` (rad^2), the pose covariance's ``rot_y`` entry."""
        return self.pose_cov[28]

    @property
    def state(self) -> np.ndarray:
        """``[x, x_dot, phi, phi_dot, delta, delta_dot]``."""
        return np.array([self.x, self.x_dot, self.phi, self.phi_dot, self.delta,
                         self.delta_dot])
