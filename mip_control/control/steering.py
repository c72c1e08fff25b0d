"""The steering controller without ROS: yaw-rate tracking of ``cmd_vel.angular.z``.

:class:`SteeringController` is what the ``steering_controller`` node runs once per odom
sample and what the ROS-free closed loop runs; settings from the node's parameter table
(:data:`mip_control.parameters.tables.STEERING_CONTROLLER`), rebuilt by
:func:`steering_config` and swapped in by :meth:`SteeringController.apply` (the
integrator and the reference ramp are kept). ``robots=N`` makes it the controller of a
batch of ``N`` robots (every per-robot value an ``(N,)`` array; the same lines,
:mod:`mip_control.control.ops`). No rclpy.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from mip_control.control.design import SteeringDesign, bryson, design_steering
from mip_control.control.laws import CommandFilter, ReinitWatch, SteeringLaw
from mip_control.control.ops import namespace
from mip_control.models.base import PlantModel

__all__ = ['SteeringConfig', 'steering_config', 'steering_weights', 'SteeringController',
           'wheel_split']


@dataclass(frozen=True)
class SteeringConfig:
    """Settings of the steering controller built from one parameter snapshot."""

    design: SteeringDesign
    dt: float
    params: Mapping[str, Any]


def steering_weights(model: PlantModel, params: Mapping[str, Any]):
    """``(Q diagonal, R)`` of the yaw-rate LQR for ``gain_mode`` 'bryson' or 'lqr'.

    Bryson: ``steering.max_deviation`` and ``u_delta`` up to ``actuator.limit`` (half
    the differential range: balance has priority in the mix).
    """
    if params['steering.gain_mode'] == 'bryson':
        return bryson(params['steering.max_deviation'], model.input_limit)
    return params['steering.Q'], params['steering.R']


def steering_config(model: PlantModel, params: Mapping[str, Any]) -> SteeringConfig:
    """Validate a steering_controller parameter snapshot and design the gains.

    Raises
    ------
    DesignError
        The weights give no stabilising controller.
    """
    dt = 1.0 / params['sensor_rate']
    design = design_steering(model, *steering_weights(model, params), dt)
    return SteeringConfig(design, dt, dict(params))


def wheel_split(u_delta: float) -> tuple[float, float]:
    """Per-wheel differential effort ``[-u/2, +u/2]`` of ``steering_cmd`` (``docs/interface.md``).

    The balance controller reads ``u_delta = right - left`` back, exactly ``u``.
    """
    return -u_delta / 2, u_delta / 2


class SteeringController:
    """Yaw-rate LQR with integral action and a shaped reference.

    Parameters
    ----------
    model : PlantModel
    params : mapping
        A steering_controller parameter snapshot (every key of its table).
    robots : int, optional
        A batch of this many robots (one design, each robot's own state).
    """

    def __init__(self, model: PlantModel, params: Mapping[str, Any],
                 robots: int | None = None):
        self.model = model
        self.robots = robots
        self.xp = namespace(robots)
        self.config = steering_config(model, params)
        self.law = SteeringLaw(self.config.design, params['integral_limit'], robots)
        self.rate = CommandFilter(params['max_yaw_rate'], params['max_yaw_accel'],
                                  params['cmd_vel_timeout'], robots)
        self.apply(self.config)
        self.time: float | None = None
        self.last = (0.0, 0.0, 0.0)        # yaw rate, reference, command
        self._watch = ReinitWatch(robots=robots)

    @property
    def dt(self) -> float:
        """Control period (s)."""
        return self.config.dt

    def apply(self, config: SteeringConfig) -> None:
        """Take new settings; the integrator and the ramp are kept."""
        p = config.params
        self.config = config
        self.law.design = config.design
        self.law.integral_limit = p['integral_limit']
        self.rate.max_value = p['max_yaw_rate']
        self.rate.max_rate = p['max_yaw_accel']
        self.rate.timeout = p['cmd_vel_timeout']

    def now(self, fallback: float) -> float:
        """The time base: the last odom stamp, ``fallback`` before any."""
        return fallback if self.time is None else self.time

    def set_rate_target(self, value: float, now: float) -> bool:
        """A ``cmd_vel.angular.z``; False (ignored) when not finite."""
        return self.rate.set_target(value, now)

    def restart(self) -> None:
        """The time base started over (a restarted plant): integrator and ramp forgotten."""
        self.law.reset()
        self.rate.reset()
        self.time = None
        self._watch = ReinitWatch(robots=self.robots)

    def step(self, stamp: float, dt: float, yaw_rate,
             pitch_var=None) -> tuple[float, bool]:
        """``(u_delta, valid)`` for the odom sample stamped ``stamp``; zero if not finite.

        ``pitch_var`` (odom pose covariance): when it jumps back to the estimator's prior
        (the estimator started over), the integrator and the ramp restart from the present.
        """
        xp = self.xp
        self.time = stamp
        valid = xp.isfinite(yaw_rate)
        restart = self._watch.update(pitch_var) & valid
        if xp.any(restart):
            self.law.reset(restart)
            self.rate.value = xp.where(restart, yaw_rate, self.rate.value)
        if not xp.any(valid):
            self.last = (yaw_rate, 0.0, 0.0)
            return 0.0, False
        before = self.rate.value
        r_ref = self.rate.step(stamp, dt)
        u = self.law.command(yaw_rate, r_ref, dt, (r_ref - before) / dt if dt > 0 else 0.0)
        u = u if xp.all(valid) else xp.where(valid, u, 0.0)
        self.last = (yaw_rate, r_ref, u)
        return u, valid
