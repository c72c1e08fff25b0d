"""Compensations of a real robot's non-idealities around the balance law (no rclpy).

:class:`Compensation` sits between the balance controller's inputs and its law, and
between the law and the wheels (:class:`~mip_control.control.balance.BalanceController`
calls it every period, so the node, the ROS-free closed loop and a batch of ``N`` robots
run it alike; every quantity a float or an ``(N,)`` array, :mod:`mip_control.control.ops`).
Each part is a ``compensation.*`` parameter of the balance_controller table:

- **balance-point trim** (``compensation.trim``): the robot finds its true upright from
  its own motion. The pitch the law balances on is the estimate less a trim ``theta``,
  an observer of a constant pitch offset on the design model: each sample's speed and
  pitch rate against their one-period ZOH prediction (rows ``x_dot`` and ``phi_dot`` of
  ``Ad, Bd``, from the last sample with its trimmed pitch and the command given) leave a
  residual ``r = a (theta - b)`` (``a``: the pitch columns of those rows, ``b`` the true
  offset), and ``theta -= gamma_k a.r / a.a``: after the ``k``-th sample since arming
  ``gamma_k = max(dt / tau_trim, 1 / (k + k0))``, the mean of the offsets seen so far
  with a prior of ``k0`` samples at 0, until the memory reaches ``tau_trim``, then a
  forgetting time ``tau_trim``. The trim's error then goes as ``prod (1 - gamma_k)``
  (``k0 / (k0 + k)`` at first) whatever the loop does, and on the linear model the
  closed-loop poles are the design's and ``1 - dt / tau_trim``
  (``test/test_compensation.py``). The trim learns only while the reference stands
  and the robot is near upright (:data:`TRIM_STILL_SPEED`, :data:`TRIM_PITCH_BAND`).
  A crooked IMU (offset ``b``) and an off-centre mass (the robot at rest leans where the
  body torque is balanced) both look like such an offset. ``compensation.trim_prior``
  (s) sets ``k0 dt`` instead of the rule below (a drive with stiction: its first samples'
  residuals are far from the model's).
- **input offset** (``compensation.input_offset``, a part of the trim): the same observer
  also estimates a constant offset ``d`` of the common-mode input, predicting with the
  command given plus ``d``: the residual is ``r = a (theta - b) + B (e - d)`` (``B``: the
  input column of the two rows, ``e`` the true offset), and both are solved from its two
  rows (the 2x2 system ``[a B]``) and follow the same ``gamma_k`` recursion. The command
  is given less ``d`` (clamped to ``compensation.input_offset_limit``). Without it an
  input error (the drive's friction or deadzone, a slope's pull along x) leaves the
  residual along ``B``, and its projection on ``a`` throws the pitch offset; with it a
  slope is held at its lean (``theta`` its lean, ``d`` its holding torque) with no
  position error. Rule: ``tau_trim =
  compensation.trim_slowdown`` (10) times the time constant ``1 / p`` of the model's
  unstable open-loop pole ``p`` (the fall the balance loop masters), so the trim is ten
  times slower than the fastest thing the loop must do, and its memory starts at ``k0 dt
  = 1 / (slowdown p)``, ten times faster: one sample's residual is noisy (the pitch
  rate's noise over ``|a|``, some 0.07 rad for the transporter), and the prior keeps
  the first ones from throwing the trim, while a large offset is still found before the
  position error it causes reaches ``max_position_error``.
- **trim at rest** (``compensation.trim_at_rest``, a part of the trim): the observer also
  learns while the robot is disarmed and at rest (its speed below
  :data:`TRIM_STILL_SPEED`, the trimmed pitch within :data:`TRIM_REST_BAND`), predicting
  with the zero command given. A free robot that stands still stands at its balance point
  (as one held there by hand or on a stand), so the residual is ``a (theta - b)`` with
  ``b`` the estimate's offset at rest, the input's part zero, and after ``n`` samples at
  rest the trim is ``b n / (n + k0)``: the prior's pull ``k0 / (n + k0)`` is all that is
  left of the offset (``test/test_trim_at_rest.py``). Armed on request or automatically,
  a robot at rest waits until ``n`` reaches ``arm_hold_time`` of samples (the hold
  automatic arming asks for; with the transporter's prior of 20 samples the pull is then
  9 %, 0.27 deg of a 3 deg crooked IMU) and keeps the trim, the input offset and the last
  sample. Without it the trim starts at 0 at arming, the law answers the whole offset at
  once (the first commands saturate, the trim learns nothing from them) and the reference
  slides at the ``max_position_error`` clamp while the trim catches up: that arming
  transient is the drift. A robot in motion (rolling down a slope) is armed at once (there
  is nothing to learn by waiting), and its trim, learnt from too little rest, starts
  afresh as without.
- **integral action** (``compensation.integral``): a command ``u_i' = -(K_x / T_i) e_x``
  in the input's unit, clamped to ``compensation.integral_limit``: a constant force along
  x (a slope) is then held with no position error (a type-1 loop in position). ``T_i``:
  ``compensation.integral_time``, or by default the one that makes the slowest pole of
  the loop with the integrator fastest (:func:`integral_time`; a faster integral is not
  faster: the slow pair it makes with the position mode gets slower, then unstable).
- **deadzone compensation** (``compensation.deadzone``, volts): each wheel's command gets
  ``u0 s(u)``, ``s(u) = sign(u)`` for ``|u| >= band`` and ``u / band`` inside
  (``compensation.deadzone_band``), so that through a deadzone of ``u0`` the delivered
  command is the designed one outside the band, and it does not chatter about zero.
- **battery compensation** (``compensation.battery_nominal``, volts): from the last
  ``battery_state`` voltage ``V``, the wheel commands are scaled by ``V_nom / V`` (the
  driver's duty cycle referred to ``V_nom`` then delivers the designed volts) and the
  limit the law and the mixing work to is at most ``actuator limit V / V_nom`` (a duty
  above 1 is impossible).
- **traction control** (``compensation.traction_grip``): the common-mode command clamped
  so that the contact force it asks of the tyres on the design model stays within ``mu
  m_t g``, and the reference's acceleration within ``compensation.traction_accel_share``
  of ``mu g`` (:mod:`mip_control.control.traction`).
- **slip detection** (``compensation.slip_threshold``, m/s^2): the wheel speed of each
  sample against the one-period prediction of the design model from the last sample and
  the command given (ZOH, the :class:`~mip_control.control.design.BalanceDesign`'s ``Ad,
  Bd``): the residual over the period, as an acceleration, low-passed with
  ``compensation.slip_filter``, beyond the threshold is a slip (wheels spinning or locked
  without the body following: no IMU-consistent motion does that), from unsaturated
  armed periods (a push is as unexplained as a slip, and saturates the command at
  once: from saturated periods the ideal transporter's largest recoverable push trips
  it). The estimator starting over while the robot is armed is a slip too: it does so
  when its encoder travel stays outside its innovation gate against its inertial
  prediction (wheels spinning or locked, or the robot lifted: the encoders against the
  IMU, which a push does not separate), and its speed follows the body, not the wheels,
  so the residual alone misses a slip (the transporter's at grip 0.1: never detected).
  A restart that keeps the pitch (``filter.slip_keeps_pitch``) keeps its variance: the
  controller does not see it, and the residual is then the only detector.
  While a slip is detected and for ``compensation.slip_hold`` after it, the commands as
  sent are scaled by ``compensation.slip_backoff`` (the law's command and the limit both:
  a saturated command is backed off too).

Every part is off at its zero value and then leaves the command untouched (bit for bit).
The settings and their rules (``tau_trim``, ``k0``, ``T_i``) are
:mod:`mip_control.control.compensation_config`'s.
"""
from __future__ import annotations

import math

import numpy as np

from mip_control.control.compensation_config import (
    TRIM_PITCH_BAND,
    TRIM_REST_BAND,
    TRIM_STILL_SPEED,
    CompensationConfig,
    compensation_config,
    integral_loop,
    integral_time,
    trim_time,
)
from mip_control.control.ops import full, namespace

__all__ = ['TRIM_STILL_SPEED', 'TRIM_PITCH_BAND', 'TRIM_REST_BAND', 'CompensationConfig',
           'compensation_config', 'trim_time', 'integral_time', 'integral_loop', 'Compensation']


class Compensation:
    """The compensations' state for one robot or ``robots`` (module docstring)."""

    def __init__(self, config: CompensationConfig, robots: int | None = None):
        self.config = config
        self.robots = robots
        self.xp = namespace(robots)
        self.trim = full(robots, 0.0)              # rad, subtracted from the pitch
        self.trim_samples = full(robots, 0.0)      # samples the trim has seen since a reset
        self.input_offset = full(robots, 0.0)      # input units, the constant input offset
        self.integral = full(robots, 0.0)          # input units, added to u_theta
        self.voltage = full(robots, math.nan)      # last battery_state voltage (NaN: none)
        self.slip_accel = full(robots, 0.0)        # low-passed speed residual (m/s^2)
        self.slip_until = full(robots, -math.inf)  # backing off until this time (s)
        self.slipping = full(robots, 0.0) > 0.0
        self.slips = full(robots, 0.0)             # slips detected (onsets)
        self.at_rest = full(robots, 1.0) > 0.0     # the last disarmed sample was at rest
        self.capped = full(robots, 0.0)            # periods held to the traction limit
        self.armed_periods = full(robots, 0.0)     # ... of the armed periods
        self._previous = None                      # (v, phi, phi_dot, u) of the last period
        self._valid = full(robots, 0.0) > 0.0      # where _previous is this run's

    def configure(self, config: CompensationConfig) -> None:
        """New settings, the state kept."""
        self.config = config

    def reset(self, mask=None) -> None:
        """Forget the trim, the integral, the slip residual and the last sample (where
        ``mask``); the battery voltage is kept."""
        self.xp.assign(self, mask, trim=0.0, trim_samples=0.0, input_offset=0.0, integral=0.0,
                       slip_accel=0.0, _valid=False, at_rest=True)

    def arm(self, mask=None) -> None:
        """The robot arms (where ``mask``): :meth:`reset`, or with
        ``compensation.trim_at_rest`` only the integral and the slip residual (the trim,
        the input offset and the last sample, learnt at rest, are kept)."""
        if not self.config.trim_at_rest:
            self.reset(mask)
            return
        xp = self.xp
        learnt = self.trim_samples >= self.config.rest_samples
        self.reset(mask & xp.not_(learnt))
        xp.assign(self, mask & learnt, integral=0.0, slip_accel=0.0)

    def ready(self):
        """Where arming need not wait for the trim: ``compensation.trim_at_rest`` off, the
        robot not at rest (moving: nothing to learn by waiting), or the trim has learnt
        from ``rest_samples`` of rest (a mask, or True)."""
        if not self.config.trim_at_rest:
            return True
        return self.xp.not_(self.at_rest) | (self.trim_samples >= self.config.rest_samples)

    def rest(self, t: float, v, phi, phi_dot) -> None:
        """A disarmed sample (no command given): with ``compensation.trim_at_rest`` the
        trim's observer learns from it where the robot is at rest (:meth:`observe`), and
        keeps it for the next prediction with a zero command."""
        if not self.config.trim_at_rest:
            return
        self.observe(t, v, phi, phi_dot, 0.0, disarmed=True)
        self._previous = (v, phi, phi_dot, 0.0 * v)
        self._valid = full(self.robots, 1.0) > 0.0

    # -- the law's inputs ----------------------------------------------------------------
    def set_battery(self, voltage) -> bool:
        """A ``battery_state`` voltage (V; a batch: one for all or an ``(N,)`` array, one
        each); False where it is not finite and positive (that robot's is then kept)."""
        if not self.xp.batch:
            if not (math.isfinite(voltage) and voltage > 0.0):
                return False
            self.voltage = float(voltage)
            return True
        v = np.broadcast_to(np.asarray(voltage, float), (self.robots,))
        good = np.isfinite(v) & (v > 0.0)
        self.voltage = np.where(good, v, self.voltage)
        return bool(good.all())

    def _battery_ratio(self):
        """``V / V_nom`` (1 without a reading)."""
        xp = self.xp
        return xp.where(xp.isnan(self.voltage), 1.0, self.voltage / self.config.battery_nominal)

    def limit(self, limit, full_scale):
        """``limit`` (designed units), at most what the battery can deliver: the driver's
        full scale ``full_scale`` (duty 1) times ``V / V_nom``."""
        if self.config.battery_nominal <= 0.0:
            return limit
        return self.xp.minimum(limit, full_scale * self._battery_ratio())

    def observe(self, t: float, v, phi, phi_dot, ref_speed=0.0, disarmed=False):
        """This sample against the prediction from the last: update the trim and the slip
        detection; returns the factor on the commands (``None`` with slip detection off;
        else 1, or ``slip_backoff`` while a slip is detected and ``slip_hold`` after).
        ``ref_speed``: the reference's speed; the trim learns only where it is below
        :data:`TRIM_STILL_SPEED` and the trimmed pitch within :data:`TRIM_PITCH_BAND`;
        where ``disarmed`` (a mask) only at rest, the speed ``v`` below
        :data:`TRIM_STILL_SPEED` too."""
        c, xp = self.config, self.xp
        if not c.predicts:
            return None
        if self._previous is not None and xp.any(self._valid):
            (a1, a2, a3, b1), (c1, c2, c3, d1) = c.rows
            pv, pphi, pphi_dot, pu = self._previous
            if c.input_offset:                  # the plant had the offset besides the command
                pu = pu + self.input_offset
            r_v = v - (a1 * pv + a2 * (pphi - self.trim) + a3 * pphi_dot + b1 * pu)
            r_w = phi_dot - (c1 * pv + c2 * (pphi - self.trim) + c3 * pphi_dot + d1 * pu)
            if c.trim_gain:
                band = xp.abs(pphi - self.trim)
                learn = self._valid & (xp.abs(ref_speed) < TRIM_STILL_SPEED) & (
                    band < TRIM_PITCH_BAND)
                if c.trim_at_rest:
                    rest = disarmed & (xp.abs(v) < TRIM_STILL_SPEED) & (band < TRIM_REST_BAND)
                    self.at_rest = rest
                    learn = xp.where(disarmed, self._valid & rest, learn)
                lim = c.trim_limit
                # a growing-memory mean of the offset seen, then forgetting at tau_trim
                self.trim_samples = self.trim_samples + learn
                gain = xp.maximum(c.trim_gain, 1.0 / (self.trim_samples + c.trim_prior))
                if c.input_offset:
                    # r = a (theta - b) + B (d - d_hat): both from the two rows
                    det = a2 * d1 - b1 * c2
                    step = gain * (d1 * r_v - b1 * r_w) / det
                    d_lim = c.input_offset_limit
                    offset = self.input_offset + gain * (a2 * r_w - c2 * r_v) / det
                    offset = xp.maximum(-d_lim, xp.minimum(d_lim, offset))
                    self.input_offset = xp.where(learn, offset, self.input_offset)
                else:
                    step = gain * (a2 * r_v + c2 * r_w) / (a2 * a2 + c2 * c2)
                trim = xp.maximum(-lim, xp.minimum(lim, self.trim - step))
                self.trim = xp.where(learn, trim, self.trim)
            if c.slip_threshold > 0.0:
                alpha = c.dt / (c.dt + c.slip_filter)
                accel = self.slip_accel + alpha * (r_v / c.dt - self.slip_accel)
                armed = self._valid & xp.not_(disarmed) if c.trim_at_rest else self._valid
                self.slip_accel = xp.where(armed, accel, self.slip_accel)
                now = armed & (xp.abs(self.slip_accel) > c.slip_threshold)
                self.slips = self.slips + (now & xp.not_(self.slipping))
                self.slip_until = xp.where(now, t + c.slip_hold, self.slip_until)
        if c.slip_threshold <= 0.0:
            return None
        self.slipping = self.slip_until >= t
        return xp.where(self.slipping, c.slip_backoff, 1.0)

    def restarted(self, t: float, mask) -> None:
        """The estimator started over (where ``mask``) while the robot is armed: with slip
        detection on, a slip (its encoders disagreed with its inertial prediction for
        :data:`~mip_control.control.estimator.GATE_REPEATS` samples in a row: wheels
        spinning or locked, or the robot lifted), backed off for ``slip_hold``."""
        c, xp = self.config, self.xp
        if c.slip_threshold <= 0.0:
            return
        self.slips = self.slips + (mask & xp.not_(self.slip_until >= t))
        self.slip_until = xp.where(mask, t + c.slip_hold, self.slip_until)

    def pitch(self, phi):
        """The pitch the law balances on: the estimate less the trim."""
        return phi - self.trim if self.config.trim_gain else phi

    # -- the law's output -------------------------------------------------------------------
    def traction(self, u_theta, v, phi, phi_dot):
        """``(u_theta, capped)``: the common-mode command clamped to the contact force
        ``compensation.traction_grip`` carries (:mod:`mip_control.control.traction`; ``phi``
        the trimmed pitch), and where it was; unchanged (and False) with it off."""
        c, xp = self.config, self.xp
        if not c.traction:
            return u_theta, False
        f_v, f_phi, f_w, f_u = c.force_map
        f0 = f_v * v + f_phi * phi + f_w * phi_dot
        lo, hi = (-c.traction_force - f0) / f_u, (c.traction_force - f0) / f_u
        lo, hi = xp.minimum(lo, hi), xp.maximum(lo, hi)
        out = xp.maximum(lo, xp.minimum(hi, u_theta))
        held = out != u_theta
        self.capped = self.capped + held
        self.armed_periods = self.armed_periods + 1.0
        return out, held

    def command(self, u_theta):
        """The law's common-mode command with the integral action, less the input offset
        the trim's observer found (``compensation.input_offset``)."""
        if self.config.integral_gain:
            u_theta = u_theta + self.integral
        if self.config.input_offset:
            u_theta = u_theta - self.input_offset
        return u_theta

    def update(self, position_error, saturated, armed, v, phi, phi_dot, u_theta,
               capped=False) -> None:
        """After the period's law and mixing: integrate the position error (not while
        saturated, held to the traction limit (``capped``) or disarmed) and keep the sample
        for the prediction (``phi``: the estimate; ``u_theta``: the common-mode command
        given, designed units). The prediction is used only from an unsaturated, armed
        period."""
        c, xp = self.config, self.xp
        run = armed & xp.not_(saturated)
        if c.integral_gain and xp.any(run):
            lim = c.integral_limit
            integral = xp.maximum(-lim, xp.minimum(lim, self.integral
                                                   + c.integral_gain * position_error * c.dt))
            grow = run & xp.not_(capped) if c.traction else run
            self.integral = xp.where(grow, integral, self.integral)
        if c.predicts:
            if c.trim_at_rest:                  # a disarmed robot of a batch: at rest
                u_theta = xp.where(armed, u_theta, 0.0)
                run = run | xp.not_(armed)
            self._previous = (v, phi, phi_dot, u_theta)
            self._valid = run

    def wheels(self, left, right, limit):
        """Per-wheel commands as sent: deadzone compensation, then the battery scaling,
        clamped to ``limit`` (the driver's request range)."""
        c, xp = self.config, self.xp
        if c.deadzone <= 0.0 and c.battery_nominal <= 0.0:
            return left, right
        if c.deadzone > 0.0:
            left, right = self._deadzone(left), self._deadzone(right)
        if c.battery_nominal > 0.0:
            scale = 1.0 / self._battery_ratio()
            left, right = left * scale, right * scale
        return (xp.maximum(-limit, xp.minimum(limit, left)),
                xp.maximum(-limit, xp.minimum(limit, right)))

    def _deadzone(self, u):
        c, xp = self.config, self.xp
        band = c.deadzone_band
        s = xp.sign(u) if band <= 0.0 else xp.maximum(-1.0, xp.minimum(1.0, u / band))
        return u + c.deadzone * s

    def diagnostics(self) -> dict:
        """The compensations' entries of the balance controller's diagnostics (one robot)."""
        c, out = self.config, {}
        if c.trim_gain:
            out['pitch_trim'] = f'{float(np.mean(self.trim)):.4f}'
        if c.input_offset:
            out['input_offset'] = f'{float(np.mean(self.input_offset)):.3f}'
        if c.integral_gain:
            out['integral_command'] = f'{float(np.mean(self.integral)):.3f}'
        if c.battery_nominal > 0.0:
            v = float(np.mean(self.voltage))
            out['battery_voltage'] = 'none' if math.isnan(v) else f'{v:.2f}'
        if c.slip_threshold > 0.0:
            out['slip'] = bool(np.any(self.slipping))
            out['slips'] = int(np.sum(self.slips))
            out['slip_accel'] = f'{float(np.max(np.abs(self.slip_accel))):.2f}'
        if c.traction:
            out['traction_held'] = int(np.sum(self.capped))
        return out
