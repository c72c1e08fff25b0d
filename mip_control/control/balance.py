"""The balance controller without ROS: safety, soft start, law, mixing, saturation.

:class:`BalanceController` is what the ``balance_controller`` node runs once per odom
sample (the node only converts messages) and what the ROS-free closed loop of
:mod:`mip_sim.closed_loop` runs; both get their settings from the node's parameter
table (:data:`mip_control.parameters.tables.BALANCE_CONTROLLER`). Settings and state are
apart: :func:`balance_config` turns a parameter snapshot into an immutable
:class:`BalanceConfig` (validating it: a gain that does not stabilise the model is an
error), :meth:`BalanceController.apply` swaps it in at run time and keeps the state
(armed or not, integrator, reference motion). The speed reference is shaped by
:class:`~mip_control.control.reference.ShapedReference` with the feed-forward of the
model. ``robots=N`` makes it the controller of a batch of ``N`` robots (one design, each
robot's own state as ``(N,)`` arrays; the same lines, :mod:`mip_control.control.ops`).
No rclpy.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from mip_control.control.compensation import (
    Compensation,
    CompensationConfig,
    compensation_config,
)
from mip_control.control.design import (
    BalanceDesign,
    bryson,
    design_balance,
    lean_acceleration,
    manual_balance,
)
from mip_control.control.law_choice import law_designs, make_law
from mip_control.control.laws import CommandFilter, ReinitWatch, mix
from mip_control.control.mpc import MpcDesign
from mip_control.control.ops import namespace
from mip_control.control.pid import PidDesign
from mip_control.control.reference import ReferenceLimits, ShapedReference, reference_limits
from mip_control.control.safety import SafetyMonitor, SafetyState
from mip_control.control.traction import traction_accel
from mip_control.models.base import PlantModel

__all__ = ['BalanceConfig', 'balance_config', 'balance_weights', 'BalanceOutput',
           'BalanceController']


@dataclass(frozen=True)
class BalanceConfig:
    """Settings of the balance controller built from one parameter snapshot.

    ``design``: the linear state feedback the law applies where no limit binds (the LQR
    for ``law`` 'lqr' and 'mpc', the cascade's equivalent gain for 'pid'), on the model
    the reference and the gap prediction use; ``pid``, ``mpc``: the design of that law
    (``None`` for the others).
    """

    design: BalanceDesign
    dt: float
    max_position_error: float
    limits: ReferenceLimits
    params: Mapping[str, Any]
    law: str = 'lqr'
    pid: PidDesign | None = None
    mpc: MpcDesign | None = None
    compensation: CompensationConfig | None = None


def balance_weights(model: PlantModel, params: Mapping[str, Any]):
    """``(Q diagonal, R)`` of the balance LQR for ``gain_mode`` 'bryson' or 'lqr'.

    Bryson: ``balance.max_deviation`` and the common-mode range ``2 actuator.limit``.
    """
    if params['balance.gain_mode'] == 'bryson':
        return bryson(params['balance.max_deviation'], 2.0 * model.input_limit)
    return params['balance.Q'], params['balance.R']


def balance_config(model: PlantModel, params: Mapping[str, Any]) -> BalanceConfig:
    """Validate a balance_controller parameter snapshot and design the gains.

    Raises
    ------
    DesignError
        The weights or manual gains give no stabilising controller, or the chosen law's
        design is not possible (the reason says why).
    ParameterError
        An unknown ``balance.law`` (with the nearest names).
    """
    dt = 1.0 / params['sensor_rate']
    if params['balance.gain_mode'] == 'manual':
        design = manual_balance(model, params['balance.K'], dt)
    else:
        design = design_balance(model, *balance_weights(model, params), dt)
    pid, mpc = law_designs(model, params, design)
    if pid is not None:
        design = dataclasses.replace(design, K=pid.K_eq, closed_loop_poles=pid.closed_loop_poles,
                                     spectral_radius=pid.spectral_radius, Q=None, R=None)
    max_accel = min(params['max_accel'],
                    traction_accel(params['compensation.traction_grip'],
                                   params['compensation.traction_accel_share'], model.gravity))
    limits = reference_limits(design, max_accel, params['max_jerk'],
                              lean_acceleration(model, params['max_lean']),
                              params['max_rollback'], params['reference_smoothing'])
    return BalanceConfig(design, dt, params['max_position_error'], limits, dict(params),
                         params['balance.law'], pid, mpc,
                         compensation_config(model.subsystems('upright')[0].eigenvalues,
                                             design, params, model))


@dataclass(frozen=True)
class BalanceOutput:
    """One period's command and what happened.

    Attributes
    ----------
    left, right : float
        Per-wheel actuator command (model units: V or N m).
    saturated : bool
        The balance share hit the actuator limit.
    state : SafetyState
    valid : bool
        False when the estimate was not finite (the command is then zero).
    """

    left: float
    right: float
    saturated: bool
    state: SafetyState
    valid: bool = True


class BalanceController:
    """Reference-tracking balance LQR with shaped speed command, steering mix and safety.

    Parameters
    ----------
    model : PlantModel
        The design model.
    params : mapping
        A balance_controller parameter snapshot (every key of its table).
    robots : int, optional
        A batch of this many robots (one design, each robot's own state; no
        :meth:`coast`).
    """

    def __init__(self, model: PlantModel, params: Mapping[str, Any],
                 robots: int | None = None):
        self.model = model
        self.robots = robots
        self.xp = namespace(robots)
        self.config = balance_config(model, params)
        self.law = make_law(self.config, robots)
        self.safety = SafetyMonitor(robots=robots)
        self.compensation = Compensation(self.config.compensation, robots)
        # the filter limits and times out the target; the shaped reference moves to it
        self.speed = CommandFilter(params['max_speed'], math.inf, params['cmd_vel_timeout'],
                                   robots)
        self.reference = ShapedReference(self.config.limits, robots)
        self.apply(self.config)
        self.time: float | None = None     # stamp (s) of the last odom: the time base
        self.phi: float | None = None      # last finite pitch estimate
        self.pitch_std: float | None = None
        self.last_command = (0.0, 0.0)
        self.saturated = False
        self.commands = 0
        self.restarts = 0                  # estimator re-initialisations seen
        self._watch = ReinitWatch(robots=robots)
        self._last = None                  # (v, phi, phi_dot, u_theta, u_delta) of the last step
        self._coast = None                 # prediction during a gap in odom

    @property
    def dt(self) -> float:
        """Control period (s)."""
        return self.config.dt

    def apply(self, config: BalanceConfig) -> None:
        """Take new settings; the state (armed, integrator, reference motion) is kept.

        Another ``balance.law`` starts that law afresh (the node allows it only while
        disarmed).
        """
        p = config.params
        self.config = config
        if config.law != self.law.name:
            self.law = make_law(config, self.robots)
        else:
            self.law.configure(config)
        self.reference.limits = config.limits
        self.compensation.configure(config.compensation)
        self.safety.configure(p)
        self.speed.max_value = p['max_speed']
        self.speed.timeout = p['cmd_vel_timeout']

    # -- inputs between periods --------------------------------------------------------
    def now(self, fallback: float) -> float:
        """The controller's time base: the last odom stamp, ``fallback`` before any."""
        return fallback if self.time is None else self.time

    def set_speed_target(self, value: float, now: float) -> bool:
        """A ``cmd_vel.linear.x``; False (ignored) when not finite."""
        return self.speed.set_target(value, now)

    def request_arm(self, arm: bool, now: float, clock: float | None = None, robots=None):
        """The ``arm`` service: ``(success, message)``; ``clock``: the node's clock now, to
        refuse arming on an estimate older than ``stale_timeout``. ``robots``: which
        robots of a batch ask (a mask; default all); success is then a mask."""
        xp = self.xp
        if arm and clock is not None and self.time is not None and \
                clock - self.time > self.config.params['stale_timeout']:
            return xp.where(robots, False, False), (
                f'no recent state estimate (the last odom is {clock - self.time:.2f} s old)')
        if arm and self._coast is not None:
            # armed, but bridging a gap in odom: "armed" now would be disarmed by the
            # staleness a moment later (a restarting estimator), so say how it stands
            return False, (f'odom is late (bridging a gap since t = {self.time:.3f} s); arm '
                           'again once it flows')
        was = self.safety.armed
        ok, message = self.safety.request_arm(arm, self.phi, now, self.pitch_std, robots,
                                              *self._trim_ready())
        if arm:
            self.law.reset(ok & xp.not_(was))
            self.compensation.arm(ok & xp.not_(was))
        return ok, message

    def _trim_ready(self):
        """``(ready, why not)``: with ``compensation.trim_at_rest`` a robot at rest arms once
        its trim has learnt from ``arm_hold_time`` of rest (the hold automatic arming asks
        for)."""
        comp = self.compensation
        ready = comp.ready()
        if self.xp.batch or ready:
            return ready, ''
        return ready, (f'the trim is learning the balance point at rest ({comp.trim_samples:.0f}'
                       f' of {comp.config.rest_samples:.0f} samples: arm_hold_time '
                       f"{self.config.params['arm_hold_time']:g} s)")

    def set_battery(self, voltage) -> bool:
        """A ``battery_state`` voltage (V) for ``compensation.battery_nominal`` (a batch:
        one for all or an ``(N,)`` array); False (ignored) unless finite and positive."""
        return self.compensation.set_battery(voltage)

    def mark_stale(self, now: float) -> None:
        """No odom for too long: disarm (if armed)."""
        if self.safety.state is SafetyState.ARMED:
            self.safety.update(self.phi or 0.0, now, stale=True)

    def restart(self, now: float, reason: str) -> None:
        """The time base started over (a restarted plant): disarmed, state forgotten."""
        self.safety.restart(now, reason)
        self.law.reset()
        self.compensation.reset()
        self.speed.reset()
        self.reference.reset()
        self.time = None
        self._last = self._coast = None
        self._watch = ReinitWatch(robots=self.robots)

    def coast(self, now: float) -> BalanceOutput | None:
        """A command for a period without odom (the node calls it from a timer).

        ``None`` while odom is on time. During a gap of up to ``prediction_horizon`` the
        last estimate is propagated with the design model (one ZOH period per control
        period, with the commands given meanwhile) and the law balances on the
        prediction; then the last command decays with ``command_decay``; beyond
        ``stale_timeout`` the controller disarms (and the command is zero).
        """
        p = self.config.params
        if self.time is None or self._last is None or self.safety.state is not SafetyState.ARMED:
            return None
        gap = now - self.time
        if gap < 1.5 * self.dt:
            return None
        if gap > p['stale_timeout']:
            self.safety.update(self.phi or 0.0, now, stale=True)
            return self._out(0.0, 0.0, False)
        v, phi, phi_dot, u_theta, u_delta = self._last
        if self._coast is None:
            self._coast = [np.array([0.0, v, phi, phi_dot]), u_theta, 0]
        state, u_theta, done = self._coast
        design = self.config.design
        periods = min(int(round(gap / self.dt)), int(round(p['prediction_horizon'] / self.dt)))
        while done < periods:
            state = design.Ad @ state + design.Bd[:, 0] * u_theta
            done += 1
            target = self.speed.step(self.time + done * self.dt, self.dt)
            u_theta = self.law.command(float(state[1]), float(state[2]), float(state[3]),
                                       self.reference.step(target, self.dt), self.dt)
        self._coast = [state, u_theta, done]
        decay = math.exp(-max(0.0, gap - p['prediction_horizon']) / p['command_decay'])
        comp = self.compensation
        limit = comp.limit(self.model.input_limit * self.safety.limit_scale(now, float(state[2])),
                           self.model.input_limit)
        m = mix(u_theta * decay, u_delta * decay, limit)
        left, right = comp.wheels(m.left, m.right, self.model.input_limit)
        return self._out(left, right, m.balance_saturated)

    # -- one period --------------------------------------------------------------------
    def step(self, stamp: float, dt: float, v, phi, phi_dot, u_delta,
             pitch_var=None, clock: float | None = None) -> BalanceOutput:
        """The command for the odom sample stamped ``stamp`` (s), ``dt`` after the last.

        ``v, phi, phi_dot`` as read from ``odom``, ``pitch_var`` its pitch variance (the
        odom pose covariance); ``u_delta = u_R - u_L`` from the steering controller.
        Arming (on a converged estimate), tip-over and saturation are supervised; the
        soft start limits the output after arming; steering gets what balance leaves. When
        the estimator has started over (its covariance jumped back to the prior: the
        robot was moved or reset), the position integrator and the reference motion
        restart from the present. ``clock``: the node clock (s); an estimate older than
        ``stale_timeout`` on it never arms automatically.
        """
        xp = self.xp
        self.time = stamp
        self._coast = None
        valid = xp.isfinite(v) & xp.isfinite(phi) & xp.isfinite(phi_dot)
        if not xp.any(valid):
            return self._out(0.0, 0.0, False, valid=False)
        self.phi = phi
        if pitch_var is not None:
            self.pitch_std = xp.sqrt(xp.maximum(pitch_var, 0.0))
        restart = self._watch.update(pitch_var)
        if xp.any(restart):
            self.restarts = self.restarts + restart
            self.law.reset(restart)
            self.compensation.reset(restart)
            self.reference.reset(v, restart)
        before = self.safety.armed
        fresh = clock is None or clock - stamp <= self.config.params['stale_timeout']
        self.safety.update(phi, stamp, stale=False, pitch_std=self.pitch_std, fresh=fresh,
                           ready=self.compensation.ready())
        armed = self.safety.armed & valid
        target = self.speed.step(stamp, dt)
        comp = self.compensation
        if not xp.any(armed):
            comp.rest(stamp, v, phi, phi_dot)   # compensation.trim_at_rest
            self.speed.reset()
            self.reference.reset()
            self._last = None
            return self._out(0.0, 0.0, False)
        self.law.reset(armed & xp.not_(before))
        if xp.any(restart):
            comp.restarted(stamp, restart & before)
        comp.arm(armed & xp.not_(before))
        ref = self.reference.step(target, dt)
        if comp.config.trim_at_rest and xp.batch:   # the disarmed robots of a batch: at rest
            backoff = comp.observe(stamp, v, phi, phi_dot, xp.where(armed, ref.x_dot, 0.0),
                                   xp.not_(armed))
        else:
            backoff = comp.observe(stamp, v, phi, phi_dot, ref.x_dot)   # trim, slip
        phi_c = comp.pitch(phi)                 # the pitch of the trimmed balance point
        limit = comp.limit(self.model.input_limit * self.safety.limit_scale(stamp, phi),
                           self.model.input_limit)
        u_theta = comp.command(self.law.command(v, phi_c, phi_dot, ref, dt))
        u_theta, capped = comp.traction(u_theta, v, phi_c, phi_dot)   # traction_grip
        if backoff is not None:                 # a slip: back off (compensation.slip_*)
            u_theta, u_delta = u_theta * backoff, u_delta * backoff
            limit = limit * backoff             # the command as sent: that many times less
        m = mix(u_theta, u_delta, limit, xp)
        full = mix(u_theta, u_delta, comp.limit(self.model.input_limit, self.model.input_limit),
                   xp)
        self.safety.report_saturation(full.balance_saturated, stamp)
        comp.update(self.law.position_error, full.balance_saturated, armed, v, phi, phi_dot,
                    m.left + m.right, capped)
        left, right = comp.wheels(m.left, m.right, self.model.input_limit)
        if not xp.all(armed):               # some robots of a batch are not armed
            idle = xp.not_(armed)
            self.speed.reset(idle)
            self.reference.reset(0.0, idle)
        on = self.safety.armed & valid
        if not xp.any(on):
            self._last = None
            return self._out(0.0, 0.0, full.balance_saturated)
        self._last = (v, phi_c, phi_dot, u_theta, u_delta)
        if xp.all(on):
            return self._out(left, right, full.balance_saturated)
        return self._out(xp.where(on, left, 0.0), xp.where(on, right, 0.0),
                         full.balance_saturated, valid)

    def _out(self, left, right, saturated, valid=True) -> BalanceOutput:
        self.last_command = (left, right)
        self.saturated = saturated
        self.commands += 1
        return BalanceOutput(left, right, saturated, self.safety.state, valid)
