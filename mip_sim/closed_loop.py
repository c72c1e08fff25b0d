"""The closed loop without ROS: plant, sensors, estimator and both controllers as one diagram.

:class:`ClosedLoop` wires the same blocks the four nodes run --
:class:`~mip_sim.integrator.Plant` and :class:`~mip_sim.sensors.Sensors` (plant_sim),
:class:`~mip_control.control.estimator.StateEstimator` (state_estimator),
:class:`~mip_control.control.steering.SteeringController` and
:class:`~mip_control.control.balance.BalanceController` -- in the order a lockstep ROS
graph runs them, with the same parameter snapshots (:meth:`ClosedLoop.from_config` takes
them from a :class:`~mip_control.config.Config` as the nodes would get them)::

    plant --imu, joint_states--> estimator --odom--> steering --steering_cmd--> balance
      ^                                         \\_____________________odom______/  |
      +----------------------------------- wheel_cmd --------------------------------+

Every value passes the way the messages carry it (the pitch and yaw through the odom
quaternion, :func:`~mip_control.conventions.odom_readback`; the steering effort split per
wheel and read back), so for the same parameters, seed and inputs it reproduces the ROS
lockstep run exactly (``test/test_closed_loop_pure.py``). Inputs between periods --
``cmd_vel``, arm requests, pushes, resets -- are method calls (:meth:`set_cmd_vel`,
:meth:`request_arm`, :meth:`push`); :meth:`run` drives them from a scenario as the
scripted teleop of ``mip run`` does. No rclpy.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from mip_control.control.balance import BalanceController
from mip_control.control.estimator import StateEstimator
from mip_control.control.estimator_config import estimator_config
from mip_control.control.steering import SteeringController, wheel_split
from mip_control.conventions import odom_readback
from mip_control.models.registry import make_model
from mip_control.models.sensors import SensorConfig
from mip_control.parameters.tables import NODE_NAMES, STATE8_NAMES
from mip_sim.integrator import Plant
from mip_sim.sensors import Sensors

__all__ = ['ClosedLoop', 'Trace']

_ODOM = ('t', 'v', 'phi', 'delta', 'yaw_rate', 'X', 'Y')


@dataclass
class Trace:
    """What a run logged, in the layout of the ROS director's log.

    ``truth``, ``estimate``: rows ``(t, v, phi, delta, yaw_rate, X, Y)``; ``command``:
    ``(t, v, w)`` of each cmd_vel; ``wheel``: ``(t, left, right)`` of each wheel_cmd.
    """

    truth: list = field(default_factory=list)
    estimate: list = field(default_factory=list)
    command: list = field(default_factory=list)
    wheel: list = field(default_factory=list)

    def arrays(self):
        """``(truth, estimate, command, wheel)`` as dicts of arrays (metrics.summary keys)."""
        def cols(rows, names):
            a = np.asarray(rows, float).reshape(-1, len(names))
            return {n: a[:, i] for i, n in enumerate(names)}
        return (cols(self.truth, _ODOM), cols(self.estimate, _ODOM),
                cols(self.command, ('t', 'v', 'w')), cols(self.wheel, ('t', 'left', 'right')))


class ClosedLoop:
    """The four nodes' blocks in lockstep (module docstring).

    Parameters
    ----------
    node_params : mapping
        ``{node name: parameter snapshot}`` for the four nodes of
        :data:`~mip_control.parameters.tables.NODE_NAMES` (every key of each table; the
        plant may have other physical values than the controllers' design model).
    record : bool
        Keep a :class:`Trace` of the run (``trace``).
    """

    def __init__(self, node_params: Mapping[str, Mapping[str, Any]], *, record: bool = True):
        missing = [n for n in NODE_NAMES if n not in node_params]
        if missing:
            raise KeyError(f"node parameters missing for {', '.join(missing)}")
        self.params = {n: dict(node_params[n]) for n in NODE_NAMES}
        p = self.params['plant_sim']
        self.plant_model = make_model(p, 'plant_sim')
        self.plant = Plant(self.plant_model, p['physics_rate'], p['sensor_rate'],
                           p['command_timeout'], p['ground_pitch_limit'],
                           p['disturbance_duration'], self.initial_state(), held=p['held'])
        self.sensors = Sensors(SensorConfig.from_params(p), self.plant_model.wheel_radius,
                               self.plant_model.track, self.plant_model.gravity,
                               self.plant.period_ns * 1e-9, p['seed'])
        e = self.params['state_estimator']
        self.estimator = StateEstimator(estimator_config(make_model(e, 'state_estimator'), e),
                                        e['max_gap'])
        s = self.params['steering_controller']
        self.steering = SteeringController(make_model(s, 'steering_controller'), s)
        b = self.params['balance_controller']
        self.design_model = make_model(b, 'balance_controller')
        self.balance = BalanceController(self.design_model, b)
        self.trace = Trace() if record else None
        self._previous: int | None = None           # stamp of the last control step
        self._stalled = 0                           # periods the estimator still misses
        self.measurement = self._sample()           # the first sample, t = 0

    @classmethod
    def from_config(cls, config, *, seed: int = 0, overrides: Mapping[str, Mapping] = (),
                    record: bool = True) -> 'ClosedLoop':
        """The loop of ``mip run`` for a :class:`~mip_control.config.Config`.

        ``overrides[node]`` (``{parameter: value}``) goes over the node's snapshot, as
        ``node_extra`` does for the ROS nodes; the plant's ``seed`` is ``seed``.
        """
        params = {n: config.node_params(n) for n in NODE_NAMES}
        params['plant_sim']['seed'] = int(seed)
        for node, values in dict(overrides).items():
            params[node].update(values)
        return cls(params, record=record)

    # -- state -------------------------------------------------------------------------
    def initial_state(self) -> np.ndarray:
        """The plant's ``initial_state.*`` parameters as an 8-wide state."""
        p = self.params['plant_sim']
        return np.array([p[f'initial_state.{n}'] for n in STATE8_NAMES], float)

    @property
    def t(self) -> float:
        """Sim time (s) of the current sample."""
        return self.plant.t

    # -- inputs between periods (what arrives on topics and services) -------------------
    def set_cmd_vel(self, linear: float, angular: float) -> None:
        """A ``cmd_vel``: linear.x to the balance controller, angular.z to steering."""
        t = self.plant.t
        self.balance.set_speed_target(linear, self.balance.now(t))
        self.steering.set_rate_target(angular, self.steering.now(t))
        if self.trace is not None:
            self.trace.command.append((t, float(linear), float(angular)))

    def request_arm(self, arm: bool = True) -> tuple[bool, str]:
        """The ``balance_controller/arm`` service."""
        t = self.plant.t
        return self.balance.request_arm(arm, self.balance.now(t), t)

    def push(self, force=(0.0, 0.0, 0.0), torque=(0.0, 0.0, 0.0)) -> None:
        """A ``disturbance`` wrench (body frame) from now for ``disturbance_duration``."""
        self.plant.apply_disturbance(force, torque)

    def reset(self, notify: bool = True, **initial) -> None:
        """``plant_sim/reset``: the robot back to its ``initial_state.*`` (or ``initial``:
        ``phi=0.02`` etc.), sim time running on. With ``notify`` the estimator hears of
        it (as the node does from plant_sim's diagnostics); without, only its innovation
        gate can notice."""
        state = self.initial_state()
        for name, value in initial.items():
            state[STATE8_NAMES.index(name)] = value
        # as plant_sim does: the sample already out stays the one the controllers answer;
        # the next period integrates from the reset state
        self.plant.reset(state)
        self.sensors.reset_history()
        if notify:
            self.estimator.request_reinit('plant_sim reset',
                                          self.plant.t_ns + self.plant.period_ns)

    def stall(self, duration: float) -> None:
        """The estimator misses the next ``duration`` s of samples (a stalled process)."""
        self._stalled = int(round(duration / (self.plant.period_ns * 1e-9)))

    # -- one period ----------------------------------------------------------------------
    def _sample(self):
        p = self.plant
        body = None
        if p.held:
            body = p.state.copy()
            body[..., [1, 3, 5]] = 0.0
        m = self.sensors.sample(p.t_ns, p.state, p.accel, imu_state=body)
        if self.trace is not None:
            x, x_dot, phi, phi_dot, delta, delta_dot, X, Y = (float(v) for v in p.state)
            self.trace.truth.append((p.t, x_dot, phi, delta, delta_dot, X, Y))
        return m

    def step(self) -> None:
        """One control period: estimate, steer, balance, command, integrate, sample."""
        m = self.measurement
        stamp = m.t_ns
        t = stamp * 1e-9
        if self._stalled > 0:
            # the estimator is stalled (a frozen process, a busy CPU): no odom this period;
            # the balance controller's timer bridges the gap, the plant holds a command it
            # is not sent again (until its command_timeout)
            self._stalled -= 1
            out = self.balance.coast(t)
            if out is not None:
                self.plant.set_command((out.left, out.right))
                if self.trace is not None:
                    self.trace.wheel.append((t, out.left, out.right))
            self.plant.step_control_period()
            self.measurement = self._sample()
            return
        est = self.estimator.update_at(stamp, m.gyro, m.accel, m.wheel_pos)
        v, phi, phi_dot, delta, delta_dot = odom_readback(est.x_dot, est.phi, est.phi_dot,
                                                          est.delta, est.delta_dot)
        pitch_var = est.pitch_variance
        prev = self._previous
        dt_s = self.steering.dt if prev is None else (stamp - prev) * 1e-9
        dt_b = self.balance.dt if prev is None else (stamp - prev) * 1e-9
        u, _ = self.steering.step(t, dt_s, delta_dot, pitch_var)
        left, right = wheel_split(u)
        out = self.balance.step(t, dt_b, v, phi, phi_dot, right - left, pitch_var)
        self._previous = stamp
        if self.trace is not None:
            self.trace.estimate.append((t, v, phi, delta, delta_dot, est.X, est.Y))
            self.trace.wheel.append((t, out.left, out.right))
        self.plant.set_command((out.left, out.right))
        self.plant.step_control_period()
        self.measurement = self._sample()

    def run(self, duration: float, scenario=None, *, cmd_rate: float = 20.0,
            cmd_until: float = float('inf')) -> Trace:
        """Run until ``duration`` s of sim time, driven like ``mip run``'s scripted teleop.

        Every ``1 / cmd_rate`` s of sim time (first at ``1 / cmd_rate``) the scenario's
        due events (arm, push) are taken and its ``cmd_vel`` is sent (until
        ``cmd_until``), before the control step of that sample.
        """
        end_ns = int(round(duration * 1e9))
        period_ns = int(round(1e9 / cmd_rate))
        next_tick = period_ns
        events = list(scenario.events()) if scenario is not None else []
        while self.plant.t_ns < end_ns:
            if scenario is not None and self.plant.t_ns >= next_tick:
                next_tick += period_ns
                t = self.plant.t
                while events and events[0].start <= t:
                    ev = events[0]
                    if ev.arm is not None and not self.request_arm(ev.arm)[0]:
                        break                       # refused: asked again next tick
                    events.pop(0)
                    if ev.push is not None:
                        fx, ty, tz = ev.push
                        self.push((fx, 0.0, 0.0), (0.0, ty, tz))
                if t < cmd_until:
                    self.set_cmd_vel(*scenario.command(t))
            self.step()
        return self.trace
