"""State estimation from the IMU and the wheel encoders (no rclpy).

The estimator turns one synchronised sample ``k`` of

- the gyro ``omega`` (body frame ``base_link``, rad/s),
- the accelerometer ``f`` (specific force at the IMU mount, body frame, m/s^2; upright at
  rest ``(0, 0, +g)``),
- the two wheel angles relative to the chassis ``[theta_L, theta_R]`` (rad),

into the state ``[x, x_dot, phi, phi_dot, delta, delta_dot]`` (``docs/interface.md``) plus the world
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

One estimator filters one robot on Python floats (what the node runs) or, with
``robots=N``, a batch: every sample component and every filter entry an ``(N,)`` array,
the gate and the re-initialisation per robot as masks (:mod:`mip_control.control.ops`),
the same lines.

Conventions (REP-103): orientation ``R = R_z(delta) R_y(phi)``; positive ``phi`` leans
forward; positive ``delta`` is counter-clockwise. Body angular velocity
``omega_x = -delta_dot sin(phi)``, ``omega_y = phi_dot``, ``omega_z = delta_dot cos(phi)``.
"""
from __future__ import annotations

import math

import numpy as np

from mip_control.control import filter_arrays as _arrays
from mip_control.control.estimate import Estimate
from mip_control.control.estimator_config import EstimatorConfig
from mip_control.control.filter_algebra import diag as _diag
from mip_control.control.filter_algebra import kf_update as _kf_update
from mip_control.control.filter_algebra import pitch_covariance_predict as _pitch_covariance_predict
from mip_control.control.filter_algebra import zeros as _zeros
from mip_control.control.ops import FLOAT, namespace

__all__ = ['Estimate', 'StateEstimator', 'accel_pitch', 'GATE_REPEATS']

#: Consecutive samples outside the innovation gate that re-initialise the filters (one
#: alone is an outlier and is only left out).
GATE_REPEATS = 2



def accel_pitch(f_x: float, f_z: float, a_f: float = 0.0, G: float = 9.81, xp=FLOAT):
    """Pitch from the accelerometer once the IMU's own acceleration is known.

    The specific force at the IMU (:func:`mip_sim.sensors.specific_force`) is ``(a_f,
    G)`` -- the IMU's forward acceleration and ``g`` minus its vertical acceleration, in
    the heading frame -- rotated by ``+phi`` in the x-z plane, so ``(f_x, f_z)``, so
    ``phi = atan2(f_z, f_x) - atan2(G, a_f)`` (wrapped to (-pi, pi]).
    At rest (``a_f = 0``, ``G = g``) this is ``atan2(-f_x, f_z)``: leaning forward the
    accelerometer's x axis points partly down and reads ``f_x = -g sin(phi)``.
    """
    return _wrap(xp.atan2(f_z, f_x) - xp.atan2(G, a_f))


def _wrap(angle):
    return (angle + math.pi) % (2 * math.pi) - math.pi


class StateEstimator:
    """Pitch/travel and yaw Kalman filters fed one synchronised sample at a time.

    Parameters
    ----------
    config : EstimatorConfig
    max_gap : float
        A gap between samples (s) beyond which :meth:`update_at` starts over.
    robots : int, optional
        A batch of this many robots: :meth:`update` takes each component as an ``(N,)``
        array (not checked for finiteness: a robot gone to NaN stays NaN alone).

    Examples
    --------
    >>> est = StateEstimator(EstimatorConfig(wheel_radius=0.093, track=0.35, imu_height=0.1))
    >>> e = est.update([0, 0, 0], [0, 0, 9.81], [0, 0], dt=None)
    >>> round(e.phi, 6)
    0.0
    """

    def __init__(self, config: EstimatorConfig, max_gap: float = 0.5,
                 robots: int | None = None):
        self.config = config
        self.max_gap = max_gap
        self.robots = robots
        self.xp = namespace(robots)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget everything; the next :meth:`update` initialises the filters."""
        self.initialised = False
        self.count = 0
        # Python floats and lists throughout: the matrices are 4x4 and 2x2, where numpy's
        # call overhead costs more than the arithmetic (the estimator runs every period)
        self._z = [0.0] * 4                    # [phi, b_y, w, p] (module docstring)
        self._P = _zeros(4)
        self._yaw = [0.0, 0.0]                 # [delta, b_z]
        self._yaw_P = _zeros(2)
        self._XY = [0.0, 0.0]
        self._XY_P = _zeros(2)
        self._x = 0.0
        self._prev_gyro = (0.0, 0.0, 0.0)
        self._prev_af = 0.0
        self._prev_phi_dot = 0.0
        self._last: Estimate | None = None
        self.last_stamp: int | None = None
        self._violations = 0
        self._gyro_lost = False                 # the gyro reached its range since the start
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
            try:                                                       # of the old state
                est = self.update(gyro, accel, wheel_angles, dt)
            finally:                   # (a sample refused as not finite keeps it pending)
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
        batch = self.xp.batch
        gyro, accel, wheels = (_components(v, batch) for v in (gyro, accel, wheel_angles))
        if len(gyro) != 3 or len(accel) != 3 or len(wheels) != 2:
            raise ValueError('expected gyro (3), accel (3), wheel_angles (2); got '
                             f'{len(gyro)}, {len(accel)}, {len(wheels)}')
        if not batch and not all(map(math.isfinite, gyro + accel + wheels)):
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

    def _initialise(self, gyro, accel, wheels, pitch_std: float | None = None,
                    biases=None, pitch=None) -> Estimate:
        xp, cfg = self.xp, self.config
        r, D, h = cfg.wheel_radius, cfg.track, cfg.imu_height
        sd = cfg.initial_pitch_std if pitch_std is None else pitch_std
        # the gyro biases belong to the sensor, not to the robot's state: a re-initialisation
        # keeps what the filter has learnt of them
        if biases is None:
            biases = self._biases() if self.initialised else (
                0.0, cfg.initial_bias_std ** 2, 0.0, cfg.initial_bias_std ** 2)
        b_y, var_by, b_z, var_bz = biases
        phi0 = accel_pitch(accel[0], accel[2], 0.0, cfg.gravity, xp)
        s0 = r * 0.5 * (wheels[0] + wheels[1])
        c, s = xp.cos(phi0), xp.sin(phi0)
        self._z = [phi0, b_y, 0.0, s0 + r * phi0 + h * s]
        sp = (r + h) * sd
        self._P = _diag([sd ** 2, var_by, cfg.initial_speed_std ** 2, sp * sp])
        self._P[0][3] = self._P[3][0] = (r + h * c) * sd ** 2
        if pitch is not None:                  # a slip: the gyro's pitch (_slip_pitch)
            self._keep_pitch(*pitch, s0)
            c, s = xp.cos(self._z[0]), xp.sin(self._z[0])
            phi0 = self._z[0]
        self._x = s0 + r * phi0
        self._yaw = [r * (wheels[1] - wheels[0]) / D, b_z]
        self._yaw_P = _diag([self._yaw_R(), var_bz])
        # X, Y (and their covariance) survive a re-initialisation: only reset() clears them
        self._prev_gyro = gyro
        self._prev_phi_dot = gyro[1]
        self._prev_af = c * accel[0] + s * accel[2]
        self.initialised = True
        self._violations = 0
        self._gyro_lost = False
        self._pending_reason = None
        est = self._estimate(gyro, 0.0, 0.0)
        est.reinitialised = True
        return est

    def _biases(self):
        """``(b_y, var b_y, b_z, var b_z)``: what a re-initialisation keeps."""
        return self._z[1], self._P[1][1], self._yaw[1], self._yaw_P[1][1]

    def _reinitialise(self, gyro, accel, wheels, reason: str, pitch=None) -> Estimate:
        self.reinitialisations += 1
        self.reinit_reason = reason
        return self._initialise(gyro, accel, wheels, self.config.reinit_pitch_std,
                                pitch=pitch)

    def _keep_pitch(self, inertial, P, use, s0) -> None:
        """Where ``use``: the inertial part ``[phi, b_y, w]`` and its covariance ``P``
        (this sample's prediction) instead of a fresh start; the travel ``p`` from the
        encoders ``s0``: ``p = s0 + r phi + h sin(phi)``, so ``cov(p, .) = (r + h
        cos(phi)) cov(phi, .)`` (document 003, eq. 1).
        """
        xp, cfg = self.xp, self.config
        r, h = cfg.wheel_radius, cfg.imu_height
        phi, b_y, w = inertial
        j = r + h * xp.cos(phi)
        z = [phi, b_y, w, s0 + r * phi + h * xp.sin(phi)]
        kept = [[P[i][k] for k in range(3)] + [j * P[i][0]] for i in range(3)]
        kept.append([j * P[0][0], j * P[0][1], j * P[0][2], j * j * P[0][0]])
        self._z, self._P = xp.tree_where(use, (z, kept), (self._z, self._P))

    def _slip_pitch(self, phi, P):
        """What a restart by the encoder gate keeps: ``((phi, b_y, w), P, use)``, this
        sample's inertial prediction and its covariance, kept where ``use``; ``None``: a
        fresh start.

        The gate trips when the wheels' travel leaves the inertial prediction: the tyres
        slipped, or the robot was lifted or pushed. That says nothing against the gyro's
        integral ``phi = integral(omega_y - b_y)``: the IMU is fixed to the body and did
        not slip. The accelerometer, read as if at rest, is what a slip fools (a tyre
        spinning on ice accelerates the base: the pitch is off by about ``a / g``). With
        ``filter.slip_keeps_pitch`` the restart keeps the pitch, the gyro bias, the IMU's
        forward velocity (the accelerometer's integral) and their covariance (the pitch
        rate is the gyro's less that bias) and starts over only the travel and the yaw,
        which the encoders define (:meth:`_keep_pitch`); unless
        the gyro has reached ``sensors.gyro_range`` (98 %) since the filters started: a
        clipped rate has lost pitch, and the accelerometer starts it as before. The pitch
        variance then does not jump back to a prior: a controller watching it
        (:class:`~mip_control.control.laws.ReinitWatch`) carries on.
        """
        cfg = self.config
        if not cfg.slip_keeps_pitch:
            return None
        return (_wrap(phi), self._z[1], self._z[2]), P, self.xp.not_(self._gyro_lost)

    def _outside_gate(self, innovation, S):
        gate = self.config.innovation_gate
        return (gate > 0) & (innovation * innovation > gate * gate * S)

    def _yaw_R(self) -> float:
        cfg = self.config
        # two independent quantisation errors (q^2 / 12 each) scaled by r / D, plus slip
        q = cfg.encoder_resolution
        return (cfg.wheel_radius / cfg.track) ** 2 * 2 * q * q / 12 + cfg.yaw_encoder_std ** 2

    def _step(self, gyro, accel, wheels, dt) -> Estimate:
        xp, cfg = self.xp, self.config
        r, D, h, g = cfg.wheel_radius, cfg.track, cfg.imu_height, cfg.gravity
        sg2 = cfg.gyro_noise_std ** 2
        pg = self._prev_gyro
        # trapezoidal rate over (t_{k-1}, t_k]
        gm1, gm2 = 0.5 * (gyro[1] + pg[1]), 0.5 * (gyro[2] + pg[2])
        phi0, b_y, w0, p0 = self._z
        if cfg.gyro_range > 0:                      # a clipped gyro loses pitch
            self._gyro_lost = self._gyro_lost | (xp.abs(gyro[1]) >= 0.98 * cfg.gyro_range)

        # --- pitch/travel predict. phi' = omega_y - b_y;
        # w' = a_f + h sin(phi) delta'^2 with (a_f, a_v + g) = R(-phi) (f_x, f_z)
        # (the forward velocity of the IMU in the heading frame, see accel_pitch);
        # p' = w.
        phi = phi0 + (gm1 - b_y) * dt
        c, s = xp.cos(phi), xp.sin(phi)
        c_safe = xp.maximum(c, 0.1)

        # --- yaw first (its rate enters the centripetal term): omega_z = delta' cos(phi)
        f = -dt / c_safe                              # Fy = [[1, f], [0, 1]]
        yaw0, yaw1 = self._yaw
        yaw0 = yaw0 + f * yaw1 + gm2 * dt / c_safe
        Q0 = 0.5 * sg2 * dt * dt / (c_safe * c_safe) + cfg.pitch_process_noise * dt
        (p00, p01), (p10, p11) = self._yaw_P      # F P F^T + Q
        a0, a1 = p00 + f * p10, p01 + f * p11
        YP = [[a0 + f * a1 + Q0, a1], [p10 + f * p11, p11 + cfg.bias_random_walk * dt]]
        yaw = [yaw0, yaw1]
        delta_meas = r * (wheels[1] - wheels[0]) / D
        innov = _wrap(delta_meas - yaw0)
        S_y = YP[0][0] + self._yaw_R()
        yaw_out = self._outside_gate(innov, S_y)
        self._yaw, self._yaw_P = xp.tree_where(
            yaw_out, (yaw, YP), _kf_update(yaw, YP, [YP[0][0], YP[1][0]], S_y, innov))
        self._yaw = [_wrap(self._yaw[0]), self._yaw[1]]
        delta_dot = (gyro[2] - self._yaw[1]) / c_safe

        a_f = c * accel[0] + s * accel[2]
        G_k = -s * accel[0] + c * accel[2]              # d a_f / d phi
        centripetal = h * s * (delta_dot * delta_dot)
        w = w0 + (0.5 * (self._prev_af + a_f) + centripetal) * dt
        p = p0 + 0.5 * (w0 + w) * dt
        self._z = [phi, b_y, w, p]
        F20 = 0.5 * dt * G_k
        F21 = -0.5 * dt * dt * G_k
        excess = xp.abs(xp.sqrt(accel[0] * accel[0] + accel[1] * accel[1] + accel[2] * accel[2])
                        - g)
        var_a = (cfg.accel_noise_std ** 2 + cfg.accel_floor ** 2
                 + (cfg.adaptive_gain * excess) * (cfg.adaptive_gain * excess))
        # (a batch: on stacked arrays, mip_control.control.filter_arrays)
        P = (_arrays.pitch_covariance_predict if xp.batch else _pitch_covariance_predict)(
            self._P, dt, F20, F21)
        # Q = 0.5 sg2 g g^T + var_a a a^T + diag(pitch, bias random walks), with the gyro
        # column g = [dt, 0, 0, 0] and the accelerometer column a = [0, 0, dt, dt^2 / 2]
        a2, a3 = dt, 0.5 * dt * dt
        P[0][0] = P[0][0] + (0.5 * sg2 * dt * dt + cfg.pitch_process_noise * dt)
        P[1][1] = P[1][1] + cfg.bias_random_walk * dt
        P[2][2] = P[2][2] + var_a * a2 * a2
        P[2][3] = P[2][3] + var_a * a2 * a3
        P[3][2] = P[3][2] + var_a * a3 * a2
        P[3][3] = P[3][3] + var_a * a3 * a3
        self._P = P

        # --- encoder travel: r mean(theta) = p - r phi - h sin(phi)  (document 003, eq. 1)
        s_meas = r * 0.5 * (wheels[0] + wheels[1])
        s_pred = p - r * phi - h * s
        h0 = -(r + h * c)                               # H = [h0, 0, 0, 1]
        q = cfg.encoder_resolution
        R_s = r * r * q * q / 24 + cfg.travel_encoder_std ** 2
        innov_s = s_meas - s_pred
        PH = P[:, 0] * h0 + P[:, 3] if xp.batch else [row[0] * h0 + row[3] for row in P]
        S_s = h0 * PH[0] + PH[3] + R_s
        travel_out = self._outside_gate(innov_s, S_s)
        # the encoders disagree with the inertial prediction: an outlier is left out,
        # a lasting disagreement means the robot was moved: start over from here
        out = yaw_out | travel_out
        self.gated = self.gated + out
        self._violations = xp.where(out, self._violations + 1, 0)
        restart = self._violations >= GATE_REPEATS
        if not xp.batch and restart:
            which = ' and '.join(n for n, o in (('yaw', yaw_out), ('travel', travel_out)) if o)
            return self._reinitialise(gyro, accel, wheels, self._gate_reason(which),
                                      self._slip_pitch(phi, P))
        biases = self._biases() if xp.batch else None   # what a restart keeps (a batch)
        slip_pitch = self._slip_pitch(phi, P) if xp.batch else None
        self._z, self._P = xp.tree_where(travel_out, (self._z, P),
                                         (_arrays.kf_update if xp.batch else _kf_update)(
                                             self._z, P, PH, S_s, innov_s))
        self._z[0] = _wrap(self._z[0])
        phi = self._z[0]
        c, s = xp.cos(phi), xp.sin(phi)
        self._prev_af = c * accel[0] + s * accel[2]

        # --- world position: dX = dx cos(delta), dY = dx sin(delta)  (document 003, eq. 4)
        x_new = self._z[3] - h * s
        dx = x_new - self._x
        self._x = x_new
        delta_mid = self._yaw[0] - 0.5 * delta_dot * dt
        cd, sd = xp.cos(delta_mid), xp.sin(delta_mid)
        world = (self._XY, self._XY_P)
        self._XY = [self._XY[0] + dx * cd, self._XY[1] + dx * sd]
        # XY_P += J diag(var_dx, var_delta) J^T, J = [[cd, -dx sd], [sd, dx cd]]
        var_dx, var_d = self._P[2][2] * dt * dt, self._yaw_P[0][0]
        j00, j01, j10, j11 = cd, -dx * sd, sd, dx * cd
        (x00, x01), (x10, x11) = self._XY_P
        self._XY_P = [[x00 + (j00 * j00 * var_dx + j01 * j01 * var_d),
                       x01 + (j00 * j10 * var_dx + j01 * j11 * var_d)],
                      [x10 + (j10 * j00 * var_dx + j11 * j01 * var_d),
                       x11 + (j10 * j10 * var_dx + j11 * j11 * var_d)]]

        self._prev_gyro = gyro
        est = self._estimate(gyro, innov_s, dt)
        self._prev_phi_dot = est.phi_dot
        if xp.batch and xp.any(restart):
            est = self._restart_some(restart, gyro, accel, wheels, biases, world, est,
                                     slip_pitch)
        return est

    def _gate_reason(self, which: str) -> str:
        return (f'encoder {which} outside the {self.config.innovation_gate:g}-sigma '
                f'innovation gate for {GATE_REPEATS} samples')

    _FILTER = ('_z', '_P', '_x', '_yaw', '_yaw_P', '_prev_gyro', '_prev_phi_dot', '_prev_af',
               '_violations', '_gyro_lost')

    def _restart_some(self, restart, gyro, accel, wheels, biases, world, stepped: Estimate,
                      pitch=None) -> Estimate:
        """A batch: the robots of ``restart`` start over from this sample, as one robot's
        filter does (:meth:`_reinitialise`, the biases of before the travel update, the
        world position of before this sample); the others keep their step."""
        where = self.xp.tree_where
        kept = [getattr(self, name) for name in self._FILTER]
        moved = (self._XY, self._XY_P)
        self._XY, self._XY_P = world
        fresh = self._initialise(gyro, accel, wheels, self.config.reinit_pitch_std, biases,
                                 pitch)
        for name, old in zip(self._FILTER, kept):
            setattr(self, name, where(restart, getattr(self, name), old))
        self._XY, self._XY_P = where(restart, world, moved)
        self.reinitialisations = self.reinitialisations + restart
        self.reinit_reason = self._gate_reason('yaw or travel')
        out = {k: where(restart, getattr(fresh, k), getattr(stepped, k))
               for k in stepped.__dataclass_fields__ if k != 'reinitialised'}
        return Estimate(**out, reinitialised=restart)

    def _estimate(self, gyro, innovation, dt: float) -> Estimate:
        xp, cfg = self.xp, self.config
        sg2 = cfg.gyro_noise_std ** 2
        h = cfg.imu_height
        phi, b_y, w, _ = self._z
        delta, b_z = self._yaw
        c, s = xp.cos(phi), xp.sin(phi)
        c_safe = xp.maximum(c, 0.1)
        phi_dot = gyro[1] - b_y
        delta_dot = (gyro[2] - b_z) / c_safe
        # axle speed: the IMU moves at w = x' + h cos(phi) phi'
        x_dot = w - h * c * phi_dot
        phi_ddot = (phi_dot - self._prev_phi_dot) / dt if dt > 0 else 0.0
        x_ddot = (self._prev_af + h * s * (delta_dot * delta_dot)
                  - h * (c * phi_ddot - s * (phi_dot * phi_dot)))
        P, YP, XP = self._P, self._yaw_P, self._XY_P
        var_rate = sg2 + P[1][1]
        pose = [0.0] * 36
        pose[0], pose[1], pose[6], pose[7] = XP[0][0] + 1e-12, XP[0][1], XP[1][0], XP[1][1] + 1e-12
        pose[14] = 1e-9                         # z: planar robot, the axle stays at 0
        pose[21] = 1e-9                         # roll: planar model, none
        pose[28] = P[0][0]
        pose[35] = YP[0][0]
        twist = [0.0] * 36
        twist[0] = P[2][2] + (h * c) * (h * c) * var_rate
        twist[7] = 1e-9                         # no side slip (nonholonomic)
        twist[14] = 1e-9
        twist[21] = sg2 + YP[1][1]              # roll rate: from the gyro x, not estimated
        twist[28] = var_rate
        twist[35] = (sg2 + YP[1][1]) / (c_safe * c_safe)
        return Estimate(
            x=self._x, X=self._XY[0], Y=self._XY[1], phi=phi, delta=delta, x_dot=x_dot,
            phi_dot=phi_dot, delta_dot=delta_dot, x_ddot=x_ddot, gyro_bias=(b_y, b_z),
            travel_innovation=innovation, pose_cov=pose, twist_cov=twist)


def _components(values, batch: bool) -> tuple:
    """A sample's components: a tuple of floats (one robot: tuples and lists directly,
    anything else through numpy) or of ``(N,)`` arrays (a batch)."""
    if batch:
        return tuple(values)
    if type(values) in (tuple, list):
        try:
            return tuple(map(float, values))
        except TypeError:
            pass
    return tuple(float(v) for v in np.ravel(values))
