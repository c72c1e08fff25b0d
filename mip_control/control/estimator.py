"""State estimation from the IMU and the wheel encoders (no rclpy).

The estimator turns one synchronised sample ``k`` of

- the gyro ``omega`` (body frame ``base_link``, rad/s),
- the accelerometer ``f`` (specific force at the IMU mount, body frame, m/s^2; upright at
  rest ``(0, 0, +g)``),
- the two wheel angles relative to the chassis ``[theta_L, theta_R]`` (rad),

into the state of SPEC.md ``[x, x_dot, phi, phi_dot, delta, delta_dot]`` plus the world
position ``(X, Y)`` and covariances for ``nav_msgs/Odometry``. Two small Kalman filters:

1. pitch/travel, an extended Kalman filter on ``[phi, b_y, w, p]``: the gyro y minus its
   bias ``b_y`` drives the pitch ``phi``; the accelerometer, rotated by ``phi`` into the
   heading frame with gravity removed, drives the forward velocity ``w`` and position
   ``p`` of the IMU mount; the encoders measure ``p`` through
   ``r mean(theta) = p - r phi - h sin(phi)`` (document 003, eqs. 1-2: ground wheel angle
   = pitch + encoder angle). A pitch error ``e`` makes the integrated velocity drift at
   ``g e``, which the encoders see: the base acceleration never has to be differentiated
   out of the encoders, and the accelerometer is not an inclinometer that a base
   acceleration fools. Its noise is inflated when ``| |f| - g |`` is large.
2. yaw ``[delta, b_z]``: the gyro z (``delta_dot cos(phi)`` for a pitched body) drives
   ``delta``; the encoder yaw ``r (theta_R - theta_L) / D`` measures it (REP-103 sign of
   document 003's eq. 2).

World position integrates the travel increment along the heading (document 003, eq. 4).

Conventions (REP-103): orientation ``R = R_z(delta) R_y(phi)``; positive ``phi`` leans
forward; positive ``delta`` is counter-clockwise. Body angular velocity
``omega_x = -delta_dot sin(phi)``, ``omega_y = phi_dot``, ``omega_z = delta_dot cos(phi)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mip_control.control.estimator_config import EstimatorConfig

__all__ = ['Estimate', 'StateEstimator', 'accel_pitch', 'GATE_REPEATS']

#: Consecutive samples outside the innovation gate that re-initialise the filters (one
#: alone is an outlier and is only left out).
GATE_REPEATS = 2



@dataclass
class Estimate:
    """One estimate at sample ``k`` (SI units, SPEC.md state and Odometry layout).

    ``pose_covariance`` and ``twist_covariance`` are 6x6 in the ``nav_msgs/Odometry``
    order ``(x, y, z, rot_x, rot_y, rot_z)`` and ``(v_x, v_y, v_z, w_x, w_y, w_z)``.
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
    pose_covariance: np.ndarray = field(repr=False)
    twist_covariance: np.ndarray = field(repr=False)
    reinitialised: bool = False             # the filters started over at this sample

    @property
    def state(self) -> np.ndarray:
        """``[x, x_dot, phi, phi_dot, delta, delta_dot]``."""
        return np.array([self.x, self.x_dot, self.phi, self.phi_dot, self.delta,
                         self.delta_dot])


def accel_pitch(f_x: float, f_z: float, a_f: float = 0.0, G: float = 9.81) -> float:
    """Pitch from the accelerometer once the IMU's own acceleration is known.

    The specific force at the IMU (:func:`mip_sim.sensors.specific_force`) is ``(a_f,
    G)`` -- the IMU's forward acceleration and ``g`` minus its vertical acceleration, in
    the heading frame -- rotated by ``+phi`` in the x-z plane, so ``(f_x, f_z)``, so ``phi = atan2(f_z, f_x) - atan2(G, a_f)`` (wrapped to (-pi, pi]).
    At rest (``a_f = 0``, ``G = g``) this is ``atan2(-f_x, f_z)``: leaning forward the
    accelerometer's x axis points partly down and reads ``f_x = -g sin(phi)``.
    """
    return _wrap(math.atan2(f_z, f_x) - math.atan2(G, a_f))


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class StateEstimator:
    """Pitch/travel and yaw Kalman filters fed one synchronised sample at a time.

    Parameters
    ----------
    config : EstimatorConfig

    Examples
    --------
    >>> est = StateEstimator(EstimatorConfig(wheel_radius=0.093, track=0.35, imu_height=0.1))
    >>> e = est.update([0, 0, 0], [0, 0, 9.81], [0, 0], dt=None)
    >>> round(e.phi, 6)
    0.0
    """

    def __init__(self, config: EstimatorConfig, max_gap: float = 0.5):
        self.config = config
        self.max_gap = max_gap
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget everything; the next :meth:`update` initialises the filters."""
        self.initialised = False
        self.count = 0
        self._z = np.zeros(4)                  # [phi, b_y, w, p] (module docstring)
        self._P = np.zeros((4, 4))
        self._yaw = np.zeros(2)                # [delta, b_z]
        self._yaw_P = np.zeros((2, 2))
        self._XY = np.zeros(2)
        self._XY_P = np.zeros((2, 2))
        self._x = 0.0
        self._prev_gyro = np.zeros(3)
        self._prev_af = 0.0
        self._prev_phi_dot = 0.0
        self._last: Estimate | None = None
        self.last_stamp: int | None = None
        self._violations = 0
        self._pending_reason: str | None = None
        self._pending_from: int | None = None
        self.reinitialisations = 0              # re-initialisations after the first one
        self.reinit_reason: str | None = None
        self.gated = 0                          # encoder samples left out by the gate

    @property
    def last(self) -> Estimate | None:
        """The most recent estimate (``None`` before the first update)."""
        return self._last

    # ----------------------------------------------------------------- update
    def request_reinit(self, reason: str, from_stamp: int | None = None) -> None:
        """Re-initialise at the first sample stamped ``from_stamp`` (ns) or later -- the
        first one of the new state, for a reset notification from the plant; ``None``:
        at the next sample."""
        self._pending_reason = reason
        self._pending_from = from_stamp

    def update_at(self, stamp_ns: int, gyro, accel, wheel_angles) -> Estimate:
        """Process the sample stamped ``stamp_ns``: ``dt`` from the previous stamp.

        A gap of more than ``max_gap`` seconds (or a first sample) re-initialises the
        filters from this sample (:meth:`update` with ``dt = None``).
        """
        dt = None if self.last_stamp is None else (stamp_ns - self.last_stamp) * 1e-9
        if dt is not None and dt > self.max_gap:
            dt = None
        if (self._pending_reason is not None and self._pending_from is not None
                and stamp_ns < self._pending_from):
            reason, self._pending_reason = self._pending_reason, None   # not yet: a sample
            est = self.update(gyro, accel, wheel_angles, dt)           # of the old state
            self._pending_reason = reason
        else:
            est = self.update(gyro, accel, wheel_angles, dt)
        self.last_stamp = stamp_ns
        return est

    def update(self, gyro, accel, wheel_angles, dt: float | None) -> Estimate:
        """Process sample ``k``; ``dt = t_k - t_{k-1}`` (s), ``None`` for the first.

        Parameters
        ----------
        gyro : sequence of 3 floats
            Body angular velocity (rad/s).
        accel : sequence of 3 floats
            Body specific force at the IMU (m/s^2).
        wheel_angles : sequence of 2 floats
            ``[theta_L, theta_R]`` relative to the chassis (rad), positive rolling forward.
        dt : float or None
            Time since the previous sample (s); ``None`` or ``<= 0`` re-initialises the
            filters from this sample (pitch from the accelerometer as if at rest, travel
            and yaw from the encoders); the world position ``X, Y`` is kept.

        Returns
        -------
        Estimate

        Raises
        ------
        ValueError
            Wrong lengths or a non-finite value (the filters are left untouched).
        """
        gyro = np.asarray(gyro, float).reshape(-1)
        accel = np.asarray(accel, float).reshape(-1)
        wheels = np.asarray(wheel_angles, float).reshape(-1)
        if gyro.size != 3 or accel.size != 3 or wheels.size != 2:
            raise ValueError('expected gyro (3), accel (3), wheel_angles (2); got '
                             f'{gyro.size}, {accel.size}, {wheels.size}')
        if not (np.all(np.isfinite(gyro)) and np.all(np.isfinite(accel))
                and np.all(np.isfinite(wheels))):
            raise ValueError('non-finite sensor value')
        if dt is not None and not math.isfinite(dt):
            raise ValueError(f'dt must be finite, got {dt!r}')
        if self._pending_reason is not None and self.initialised:
            est = self._reinitialise(gyro, accel, wheels, self._pending_reason)
        elif not self.initialised or dt is None or dt <= 0:
            est = self._initialise(gyro, accel, wheels)
        else:
            est = self._step(gyro, accel, wheels, float(dt))
        self.count += 1
        self._last = est
        return est

    def _initialise(self, gyro, accel, wheels, pitch_std: float | None = None) -> Estimate:
        cfg = self.config
        r, D, h = cfg.wheel_radius, cfg.track, cfg.imu_height
        sd = cfg.initial_pitch_std if pitch_std is None else pitch_std
        # the gyro biases belong to the sensor, not to the robot's state: a re-initialisation
        # keeps what the filter has learnt of them
        keep = self.initialised
        b_y, var_by = (self._z[1], self._P[1, 1]) if keep else (0.0, cfg.initial_bias_std ** 2)
        b_z, var_bz = ((self._yaw[1], self._yaw_P[1, 1]) if keep
                       else (0.0, cfg.initial_bias_std ** 2))
        phi0 = accel_pitch(accel[0], accel[2], 0.0, cfg.gravity)
        s0 = r * 0.5 * (wheels[0] + wheels[1])
        self._z = np.array([phi0, b_y, 0.0, s0 + r * phi0 + h * math.sin(phi0)])
        sp = (r + h) * sd
        self._P = np.diag([sd ** 2, var_by, cfg.initial_speed_std ** 2, sp * sp])
        self._P[0, 3] = self._P[3, 0] = (r + h * math.cos(phi0)) * sd ** 2
        self._x = s0 + r * phi0
        self._yaw = np.array([r * (wheels[1] - wheels[0]) / D, b_z])
        self._yaw_P = np.diag([self._yaw_R(), var_bz])
        # X, Y (and their covariance) survive a re-initialisation: only reset() clears them
        self._prev_gyro = gyro.copy()
        self._prev_phi_dot = gyro[1]
        c, s = math.cos(phi0), math.sin(phi0)
        self._prev_af = c * accel[0] + s * accel[2]
        self.initialised = True
        self._violations = 0
        self._pending_reason = None
        est = self._estimate(gyro, 0.0, 0.0)
        est.reinitialised = True
        return est

    def _reinitialise(self, gyro, accel, wheels, reason: str) -> Estimate:
        self.reinitialisations += 1
        self.reinit_reason = reason
        return self._initialise(gyro, accel, wheels, self.config.reinit_pitch_std)

    def _outside_gate(self, innovation: float, H, P, R: float) -> bool:
        gate = self.config.innovation_gate
        return gate > 0 and innovation * innovation > gate * gate * (float(H @ P @ H) + R)

    def _yaw_R(self) -> float:
        cfg = self.config
        # two independent quantisation errors (q^2 / 12 each) scaled by r / D, plus slip
        q = cfg.encoder_resolution
        return (cfg.wheel_radius / cfg.track) ** 2 * 2 * q * q / 12 + cfg.yaw_encoder_std ** 2

    def _step(self, gyro, accel, wheels, dt) -> Estimate:
        cfg = self.config
        r, D, h, g = cfg.wheel_radius, cfg.track, cfg.imu_height, cfg.gravity
        sg2 = cfg.gyro_noise_std ** 2
        gyro_mid = 0.5 * (gyro + self._prev_gyro)     # trapezoidal rate over (t_{k-1}, t_k]
        phi0, b_y, w0, p0 = self._z

        # --- pitch/travel predict. phi' = omega_y - b_y;
        # w' = a_f + h sin(phi) delta'^2 with (a_f, a_v + g) = R(-phi) (f_x, f_z)
        # (the forward velocity of the IMU in the heading frame, see accel_pitch);
        # p' = w.
        phi = phi0 + (gyro_mid[1] - b_y) * dt
        c, s = math.cos(phi), math.sin(phi)
        c_safe = max(c, 0.1)

        # --- yaw first (its rate enters the centripetal term): omega_z = delta' cos(phi)
        Fy = np.array([[1.0, -dt / c_safe], [0.0, 1.0]])
        self._yaw = Fy @ self._yaw + np.array([gyro_mid[2] * dt / c_safe, 0.0])
        Qy = np.diag([0.5 * sg2 * dt * dt / c_safe ** 2 + cfg.pitch_process_noise * dt,
                      cfg.bias_random_walk * dt])
        self._yaw_P = Fy @ self._yaw_P @ Fy.T + Qy
        delta_meas = r * (wheels[1] - wheels[0]) / D
        innov = _wrap(delta_meas - self._yaw[0])
        H_y = np.array([1.0, 0.0])
        yaw_out = self._outside_gate(innov, H_y, self._yaw_P, self._yaw_R())
        if not yaw_out:
            self._yaw, self._yaw_P = _kf_update(self._yaw, self._yaw_P, H_y,
                                                self._yaw[0] + innov, self._yaw_R())
        self._yaw[0] = _wrap(self._yaw[0])
        delta_dot = (gyro[2] - self._yaw[1]) / c_safe

        a_f = c * accel[0] + s * accel[2]
        G_k = -s * accel[0] + c * accel[2]              # d a_f / d phi
        centripetal = h * s * delta_dot ** 2
        w = w0 + (0.5 * (self._prev_af + a_f) + centripetal) * dt
        p = p0 + 0.5 * (w0 + w) * dt
        self._z = np.array([phi, b_y, w, p])
        F = np.eye(4)
        F[0, 1] = -dt
        F[2, 0] = 0.5 * dt * G_k
        F[2, 1] = -0.5 * dt * dt * G_k
        F[3, 0] = 0.5 * dt * F[2, 0]
        F[3, 1] = 0.5 * dt * F[2, 1]
        F[3, 2] = dt
        excess = abs(float(np.linalg.norm(accel)) - g)
        var_a = (cfg.accel_noise_std ** 2 + cfg.accel_floor ** 2
                 + (cfg.adaptive_gain * excess) ** 2)
        gyro_col = np.array([dt, 0.0, 0.0, 0.0])
        accel_col = np.array([0.0, 0.0, dt, 0.5 * dt * dt])
        Q = (0.5 * sg2 * np.outer(gyro_col, gyro_col) + var_a * np.outer(accel_col, accel_col)
             + np.diag([cfg.pitch_process_noise * dt, cfg.bias_random_walk * dt, 0.0, 0.0]))
        self._P = F @ self._P @ F.T + Q

        # --- encoder travel: r mean(theta) = p - r phi - h sin(phi)  (document 003, eq. 1)
        s_meas = r * 0.5 * (wheels[0] + wheels[1])
        s_pred = p - r * phi - h * s
        H = np.array([-(r + h * c), 0.0, 0.0, 1.0])
        q = cfg.encoder_resolution
        R_s = r * r * q * q / 24 + cfg.travel_encoder_std ** 2
        innov_s = s_meas - s_pred
        travel_out = self._outside_gate(innov_s, H, self._P, R_s)
        if yaw_out or travel_out:
            # the encoders disagree with the inertial prediction: an outlier is left out,
            # a lasting disagreement means the robot was moved: start over from here
            self.gated += 1
            self._violations += 1
            if self._violations >= GATE_REPEATS:
                which = ' and '.join(n for n, out in (('yaw', yaw_out), ('travel', travel_out))
                                     if out)
                return self._reinitialise(gyro, accel, wheels, f'encoder {which} outside the '
                                          f'{self.config.innovation_gate:g}-sigma innovation '
                                          f'gate for {GATE_REPEATS} samples')
        else:
            self._violations = 0
        if not travel_out:
            self._z, self._P = _kf_update(self._z, self._P, H, float(H @ self._z) + innov_s,
                                          R_s)
        self._z[0] = _wrap(self._z[0])
        phi = self._z[0]
        c, s = math.cos(phi), math.sin(phi)
        self._prev_af = c * accel[0] + s * accel[2]

        # --- world position: dX = dx cos(delta), dY = dx sin(delta)  (document 003, eq. 4)
        x_new = self._z[3] - h * s
        dx = x_new - self._x
        self._x = x_new
        delta_mid = self._yaw[0] - 0.5 * delta_dot * dt
        cd, sd = math.cos(delta_mid), math.sin(delta_mid)
        self._XY += dx * np.array([cd, sd])
        J = np.array([[cd, -dx * sd], [sd, dx * cd]])
        var_dx = self._P[2, 2] * dt * dt
        self._XY_P = self._XY_P + J @ np.diag([var_dx, self._yaw_P[0, 0]]) @ J.T

        self._prev_gyro = gyro.copy()
        est = self._estimate(gyro, innov_s, dt)
        self._prev_phi_dot = est.phi_dot
        return est

    def _estimate(self, gyro, innovation: float, dt: float) -> Estimate:
        cfg = self.config
        sg2 = cfg.gyro_noise_std ** 2
        h = cfg.imu_height
        phi, b_y, w, _ = self._z
        delta, b_z = self._yaw
        c, s = math.cos(phi), math.sin(phi)
        c_safe = max(c, 0.1)
        phi_dot = gyro[1] - b_y
        delta_dot = (gyro[2] - b_z) / c_safe
        # axle speed: the IMU moves at w = x' + h cos(phi) phi'
        x_dot = w - h * c * phi_dot
        phi_ddot = (phi_dot - self._prev_phi_dot) / dt if dt > 0 else 0.0
        x_ddot = (self._prev_af + h * s * delta_dot ** 2
                  - h * (c * phi_ddot - s * phi_dot ** 2))
        var_rate = sg2 + self._P[1, 1]
        pose = np.zeros((6, 6))
        pose[:2, :2] = self._XY_P + 1e-12 * np.eye(2)
        pose[2, 2] = 1e-9                       # z: planar robot, the axle stays at 0
        pose[3, 3] = 1e-9                       # roll: planar model, none
        pose[4, 4] = self._P[0, 0]
        pose[5, 5] = self._yaw_P[0, 0]
        twist = np.zeros((6, 6))
        twist[0, 0] = self._P[2, 2] + (h * c) ** 2 * var_rate
        twist[1, 1] = 1e-9                      # no side slip (nonholonomic)
        twist[2, 2] = 1e-9
        twist[3, 3] = sg2 + self._yaw_P[1, 1]   # roll rate: from the gyro x, not estimated
        twist[4, 4] = var_rate
        twist[5, 5] = (sg2 + self._yaw_P[1, 1]) / (c_safe * c_safe)
        return Estimate(
            x=float(self._x), X=float(self._XY[0]), Y=float(self._XY[1]),
            phi=float(phi), delta=float(delta), x_dot=float(x_dot),
            phi_dot=float(phi_dot), delta_dot=float(delta_dot), x_ddot=float(x_ddot),
            gyro_bias=(float(b_y), float(b_z)), travel_innovation=float(innovation),
            pose_covariance=pose, twist_covariance=twist)


def _kf_update(x: np.ndarray, P: np.ndarray, H: np.ndarray, z: float, R: float):
    """Scalar-measurement Kalman update in Joseph form."""
    S = float(H @ P @ H) + R
    K = P @ H / S
    x = x + K * (z - float(H @ x))
    IKH = np.eye(x.size) - np.outer(K, H)
    P = IKH @ P @ IKH.T + R * np.outer(K, K)
    return x, 0.5 * (P + P.T)
