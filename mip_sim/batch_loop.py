"""``N`` closed loops as one array computation: :class:`~mip_sim.closed_loop.ClosedLoop`
vectorised (no rclpy).

Robot ``k`` of a :class:`BatchLoop` runs what ``ClosedLoop`` runs for the same parameters,
seed and scenario -- the same blocks in the same order, each quantity an ``(N,)`` array:

- the plant: the integrator's own :func:`~mip_sim.integrator.rk4_step_components` and
  :func:`~mip_sim.integrator.rates` on a model whose parameters are arrays (each
  robot its own masses, inertias, lengths, motor constants, friction: the models'
  ``accelerations`` are written once for floats and arrays) with the per-robot mass
  matrix of its disturbance and ground contact; each robot its own push (force, torque,
  duration) and initial state;
- the sensors: :class:`~mip_sim.sensors.SensorBatch`, each robot its own generator,
  noise levels and latency;
- the estimator and both controllers: the nodes' classes with ``robots=N``
  (:mod:`mip_control.control.ops`), designed once on the controllers' parameters;
- the odom message's rounding of the pitch (:func:`~mip_control.conventions.odom_readback`;
  ``math.asin`` per robot, since numpy's differs in the last bit and the transporter's
  encoder quantisation would make a last bit grow).

Scenario events are taken per robot as ``mip run``'s teleop takes them (a refused arm
request blocks that robot's later events until it is granted). Per-robot results for
sweeps (:class:`RunMetrics`) are kept as the loop runs; ``record=True`` also keeps the
ground truth of every robot and sample (tests). The loop pickles between
:meth:`BatchLoop.advance` calls: a sweep runs it in time slices (:mod:`mip_control.sweep`).
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from mip_control.control.balance import BalanceController
from mip_control.control.estimator import StateEstimator
from mip_control.control.estimator_config import estimator_config
from mip_control.control.steering import SteeringController, wheel_split
from mip_control.models.registry import make_model
from mip_control.models.sensors import SensorConfig
from mip_control.parameters.tables import NODE_NAMES, STATE8_NAMES
from mip_sim.integrator import MassMatrix, Wrench, rate_inputs, rates, rk4_step_components
from mip_sim.sensors import SensorBatch

__all__ = ['BatchLoop', 'BatchPlant', 'RunMetrics', 'stack_models', 'COMMON_PLANT_KEYS']

#: plant_sim parameters every robot of a batch shares (the time base and contact model).
COMMON_PLANT_KEYS = ('model', 'physics_rate', 'sensor_rate', 'command_timeout',
                     'ground_pitch_limit', 'held')
_TRUTH = ('t', 'v', 'phi', 'delta', 'yaw_rate', 'X', 'Y')
_asin = np.frompyfunc(math.asin, 1, 1)


def stack_models(models):
    """One model of the class of ``models[0]`` whose parameters are ``(N,)`` arrays
    where the robots differ (each model already validated)."""
    cls = type(models[0])
    if any(type(m) is not cls for m in models):
        raise ValueError('every robot of a batch must have the same model')
    params = {}
    for name, first in models[0].params.items():
        values = [m.params[name] for m in models]
        if all(v == first for v in values):
            params[name] = first
        elif isinstance(first, str):
            raise ValueError(f"'{name}' must be the same for every robot of a batch")
        else:
            params[name] = np.array(values, float)
    return cls(params)


class _StackedMass(MassMatrix):
    """:class:`~mip_sim.integrator.MassMatrix` of ``N`` robots (each coefficient an array)."""

    def __init__(self, masses):                     # noqa: D107 (the parent's checks ran)
        for name in ('m11', 'm22', 'a', 'b', 'j0', 'jh'):
            setattr(self, name, np.array([getattr(m, name) for m in masses], float))


class BatchPlant:
    """``N`` robots of :class:`~mip_sim.integrator.Plant`'s one-robot semantics, as arrays.

    The command hold, saturation and timeout of ``Plant`` (one command time for the batch),
    RK4 with ``substeps`` steps per period, and a push per robot: a robot's wrench acts
    from its push for its own ``disturbance_duration``.
    """

    def __init__(self, model, mass, L, physics_rate: float, sensor_rate: float,
                 command_timeout: float, ground_pitch_limit, durations, initial_state):
        self.model, self.mass, self.L = model, mass, L
        self.state = np.array(initial_state, float)
        n = len(self.state)
        self.period_ns = int(round(1e9 / sensor_rate))
        self.substeps = max(1, int(round(physics_rate / sensor_rate)))
        self.dt = self.period_ns * 1e-9 / self.substeps
        self.command_timeout_ns = int(round(command_timeout * 1e9))
        self.ground_pitch_limit = (None if ground_pitch_limit is None
                                   or ground_pitch_limit >= math.pi else float(ground_pitch_limit))
        self.durations_ns = np.round(np.asarray(durations, float) * 1e9).astype(np.int64)
        self.t_ns = 0
        self.u_cmd = None
        self.cmd_time_ns = None
        self.force, self.torque = np.zeros((n, 3)), np.zeros((n, 3))
        self.wrench_end_ns = np.full(n, -1, np.int64)
        limit = np.asarray(model.input_limit, float)
        self.limit = limit[:, None] if limit.ndim else limit
        self.accel = model.derivative(self.state[:, :6], np.zeros((n, 2)))

    @property
    def t(self) -> float:
        """Sim time (s)."""
        return self.t_ns * 1e-9

    def set_command(self, left, right) -> None:
        """Per-wheel commands (floats or (N,) arrays), received now."""
        u = np.empty((len(self.state), 2))
        u[:, 0], u[:, 1] = left, right
        self.u_cmd, self.cmd_time_ns = u, self.t_ns

    def push(self, robots, force, torque) -> None:
        """A body-frame wrench ((N, 3) or (3,)) on ``robots`` (a mask) from now."""
        self.force = np.where(robots[:, None], force, self.force)
        self.torque = np.where(robots[:, None], torque, self.torque)
        self.wrench_end_ns = np.where(robots, self.t_ns + self.durations_ns, self.wrench_end_ns)

    def _wrench(self, t_ns: int):
        on = t_ns < self.wrench_end_ns
        if not on.any():
            return None
        return Wrench(self.force * on[:, None], self.torque * on[:, None])

    def _input(self):
        if self.u_cmd is None or (self.command_timeout_ns > 0 and
                                  self.t_ns - self.cmd_time_ns > self.command_timeout_ns):
            return np.zeros((len(self.state), 2))
        return np.clip(self.u_cmd, -self.limit, self.limit)

    def step_control_period(self) -> None:
        """``substeps`` RK4 steps with the held input; the accelerations at the new sample.

        As :meth:`~mip_sim.integrator.Plant.step_control_period` does for a batch: the
        state as contiguous columns through the substeps, stacked once at the end.
        """
        u = self._input()
        t0, step_ns = self.t_ns, self.period_ns // self.substeps
        gpl = self.ground_pitch_limit
        z = [self.state[:, i].copy() for i in range(8)]
        u_l, u_r = u[:, 0], u[:, 1]
        for i in range(self.substeps):
            args = rate_inputs(self.model, self._wrench(t0 + i * step_ns), self.mass, self.L,
                               gpl)
            z = rk4_step_components(np, self.model, z, u_l, u_r, self.dt, *args, gpl)
        self.t_ns = t0 + self.period_ns
        args = rate_inputs(self.model, self._wrench(self.t_ns), self.mass, self.L, gpl)
        now = rates(np, self.model, z, u_l, u_r, *args, gpl)[:6]
        self.state = np.stack(np.broadcast_arrays(*z), axis=-1)
        self.accel = np.stack(np.broadcast_arrays(*now), axis=-1)


class RunMetrics:
    """What a sweep keeps of each robot's run, updated every period.

    ``max_pitch`` (rad, truth), ``max_effort`` (largest wheel command over the actuator
    limit), ``armed`` (ever armed), ``lost`` (armed once, then disarmed: tipped,
    saturated), the speed-tracking error against the commanded speed (outside ``grace``
    s after each change of the command), and over the last ``tail`` s of the run the
    largest ``|pitch|`` and ``|speed|``.
    """

    def __init__(self, robots: int, grace: float = 2.5, tail: float = 0.5):
        self.grace, self.tail = grace, tail
        self.max_pitch = np.zeros(robots)
        self.max_effort = np.zeros(robots)
        self.armed = np.zeros(robots, bool)
        self.lost = np.zeros(robots, bool)
        self.speed_sq = np.zeros(robots)
        self.speed_count = 0
        self.tail_pitch = np.zeros(robots)
        self.tail_speed = np.zeros(robots)
        self.command, self.changed_at = 0.0, 0.0
        self.end = math.inf

    def command_at(self, t: float, linear: float) -> None:
        """The commanded speed from ``t``."""
        if linear != self.command:
            self.command, self.changed_at = linear, t

    def update(self, t: float, state, effort, armed) -> None:
        """One sample: the truth after the period, the commands, the arming."""
        pitch = np.abs(state[:, 2])
        np.maximum(self.max_pitch, pitch, out=self.max_pitch)
        np.maximum(self.max_effort, effort, out=self.max_effort)
        self.lost |= self.armed & ~armed
        self.armed |= armed
        if t >= self.changed_at + self.grace:
            self.speed_sq += (state[:, 1] - self.command) ** 2
            self.speed_count += 1
        if t >= self.end - self.tail:
            np.maximum(self.tail_pitch, pitch, out=self.tail_pitch)
            np.maximum(self.tail_speed, np.abs(state[:, 1]), out=self.tail_speed)

    def results(self) -> dict:
        """Per-robot arrays: ``max_pitch``, ``max_effort``, ``armed``, ``lost``,
        ``speed_rms`` (NaN without a tracked sample), ``tail_pitch``, ``tail_speed``."""
        rms = np.sqrt(self.speed_sq / self.speed_count) if self.speed_count else \
            np.full(len(self.max_pitch), math.nan)
        return {'max_pitch': self.max_pitch.copy(), 'max_effort': self.max_effort.copy(),
                'armed': self.armed.copy(), 'lost': self.lost.copy(), 'speed_rms': rms,
                'tail_pitch': self.tail_pitch.copy(), 'tail_speed': self.tail_speed.copy()}


class BatchLoop:
    """``N`` robots' closed loops in lockstep (module docstring).

    Parameters
    ----------
    node_params : mapping
        ``{node: parameter snapshot}`` of the estimator and the two controllers (one
        design for the batch; other nodes are ignored).
    plants : sequence of mapping
        One plant_sim snapshot per robot (its physical parameters, ``sensors.*``,
        ``seed``, ``initial_state.*``, ``disturbance_duration``); the keys of
        :data:`COMMON_PLANT_KEYS` must agree.
    record : bool
        Keep the ground truth of every sample (:meth:`truth`).
    grace, tail : float
        Of :class:`RunMetrics`.
    """

    def __init__(self, node_params: Mapping[str, Mapping[str, Any]],
                 plants: Sequence[Mapping[str, Any]], *, record: bool = False,
                 grace: float = 2.5, tail: float = 0.5):
        self.robots = n = len(plants)
        if n == 0:
            raise ValueError('a batch needs at least one robot')
        plants = [dict(p) for p in plants]
        for key in COMMON_PLANT_KEYS:
            if len({repr(p[key]) for p in plants}) > 1:
                raise ValueError(f"plant_sim '{key}' must be the same for every robot of a "
                                 'batch')
        if plants[0]['held']:
            raise ValueError('a batch has no held body (plant_sim held: false)')
        self.params = {k: dict(node_params[k]) for k in NODE_NAMES if k != 'plant_sim'}
        models = [make_model(p, f'plant_sim (robot {k})') for k, p in enumerate(plants)]
        self.plant_model = model = stack_models(models)
        p = plants[0]
        initial = [[q[f'initial_state.{s}'] for s in STATE8_NAMES] for q in plants]
        self.plant = BatchPlant(model, _StackedMass([MassMatrix(m) for m in models]),
                                np.array([m.center_of_mass_height for m in models]),
                                p['physics_rate'], p['sensor_rate'], p['command_timeout'],
                                p['ground_pitch_limit'],
                                [q['disturbance_duration'] for q in plants], initial)
        self.sensors = SensorBatch([SensorConfig.from_params(q) for q in plants],
                                   model.wheel_radius, model.track, model.gravity,
                                   self.plant.period_ns * 1e-9, [q['seed'] for q in plants])
        e = self.params['state_estimator']
        self.estimator = StateEstimator(estimator_config(make_model(e, 'state_estimator'), e),
                                        e['max_gap'], robots=n)
        s = self.params['steering_controller']
        self.steering = SteeringController(make_model(s, 'steering_controller'), s, robots=n)
        b = self.params['balance_controller']
        self.balance = BalanceController(make_model(b, 'balance_controller'), b, robots=n)
        self.metrics = RunMetrics(n, grace, tail)
        self._truth = [] if record else None
        self._previous: int | None = None
        self._drive = None
        self.measurement = self._sample()

    @classmethod
    def from_config(cls, config, robots: int | None = None, *, seeds=None,
                    plant: Sequence[Mapping[str, Any]] | None = None,
                    overrides: Mapping[str, Mapping] = (), **kw) -> 'BatchLoop':
        """The batch whose robot ``k`` is ``ClosedLoop.from_config(config, seed=seeds[k],
        overrides={**overrides, 'plant_sim': {**overrides['plant_sim'], **plant[k]}})``.

        ``robots`` (without ``plant``): that many robots of the config's plant; ``seeds``
        default ``0 .. N-1``.
        """
        params = {n: config.node_params(n) for n in NODE_NAMES}
        for node, values in dict(overrides).items():
            params[node].update(values)
        plant = [{}] * int(robots) if plant is None else list(plant)
        seeds = range(len(plant)) if seeds is None else seeds
        if len(seeds) != len(plant):
            raise ValueError(f'{len(plant)} robots but {len(seeds)} seeds')
        plants = [{**params['plant_sim'], **extra, 'seed': int(seed)}
                  for extra, seed in zip(plant, seeds)]
        return cls(params, plants, **kw)

    # -- inputs between periods ----------------------------------------------------------
    def set_cmd_vel(self, linear: float, angular: float) -> None:
        """A ``cmd_vel`` to every robot."""
        t = self.plant.t
        self.balance.set_speed_target(linear, self.balance.now(t))
        self.steering.set_rate_target(angular, self.steering.now(t))
        self.metrics.command_at(t, float(linear))

    def request_arm(self, arm: bool = True, robots=None):
        """The arm service for ``robots`` (a mask; default all): the mask of successes."""
        t = self.plant.t
        robots = np.ones(self.robots, bool) if robots is None else robots
        return self.balance.request_arm(arm, self.balance.now(t), t, robots)[0] & robots

    # -- one period ------------------------------------------------------------------------
    def _sample(self):
        p = self.plant
        if self._truth is not None:
            s = p.state
            self._truth.append(np.stack([np.full(self.robots, p.t), s[:, 1], s[:, 2], s[:, 4],
                                         s[:, 5], s[:, 6], s[:, 7]]))
        return self.sensors.sample(p.state, p.accel)

    def step(self) -> None:
        """One control period of every robot (:meth:`ClosedLoop.step` without stalls)."""
        stamp = self.plant.t_ns
        t = stamp * 1e-9
        est = self.estimator.update_at(stamp, *self.measurement)
        phi = _pitch_readback(est.delta, est.phi)
        pitch_var = est.pitch_variance
        prev = self._previous
        dt_s = self.steering.dt if prev is None else (stamp - prev) * 1e-9
        dt_b = self.balance.dt if prev is None else (stamp - prev) * 1e-9
        u, _ = self.steering.step(t, dt_s, est.delta_dot, pitch_var)
        left, right = wheel_split(u)
        out = self.balance.step(t, dt_b, est.x_dot, phi, est.phi_dot, right - left, pitch_var)
        self._previous = stamp
        self.plant.set_command(out.left, out.right)
        self.plant.step_control_period()
        effort = np.maximum(np.abs(out.left), np.abs(out.right)) / self.plant_model.input_limit
        self.metrics.update(self.plant.t, self.plant.state, effort, self.balance.safety.armed)
        self.measurement = self._sample()

    # -- a scripted run ------------------------------------------------------------------
    def drive(self, scenario, *, cmd_rate: float = 20.0, cmd_until: float = math.inf,
              pushes=None, end: float = math.inf) -> None:
        """Drive the batch by ``scenario`` as :meth:`ClosedLoop.run` does, from now.

        ``pushes`` ((N, 3)): each robot's ``(force x, torque y, torque z)`` for the
        scenario's push events instead of the event's own; ``end``: when the run will
        end (for :class:`RunMetrics`' tail).
        """
        period_ns = int(round(1e9 / cmd_rate))
        self._drive = dict(scenario=scenario, events=list(scenario.events()),
                           index=np.zeros(self.robots, int), period_ns=period_ns,
                           next_tick=self.plant.t_ns + period_ns, cmd_until=cmd_until,
                           pushes=None if pushes is None else np.asarray(pushes, float))
        self.metrics.end = end

    def advance(self, until: float) -> None:
        """Run the drive (:meth:`drive`) until sim time ``until`` (s)."""
        d = self._drive
        end_ns = int(round(until * 1e9))
        while self.plant.t_ns < end_ns:
            if d is not None and self.plant.t_ns >= d['next_tick']:
                d['next_tick'] += d['period_ns']
                t = self.plant.t
                self._events(t)
                if t < d['cmd_until']:
                    self.set_cmd_vel(*d['scenario'].command(t))
            self.step()

    def run(self, duration: float, scenario, **kw) -> dict:
        """:meth:`drive` then :meth:`advance` to ``duration``; the :class:`RunMetrics`."""
        self.drive(scenario, end=duration, **kw)
        self.advance(duration)
        return self.metrics.results()

    def _events(self, t: float) -> None:
        d = self._drive
        index = d['index']
        for i, ev in enumerate(d['events']):
            due = (index == i) & (ev.start <= t)
            if not due.any():
                continue
            if ev.arm is not None:
                due &= self.request_arm(ev.arm, due)
            if ev.push is not None:
                fx, ty, tz = (d['pushes'].T if d['pushes'] is not None else ev.push)
                zero = np.zeros(self.robots)
                self.plant.push(due, np.stack([fx + zero, zero, zero], axis=-1),
                                np.stack([zero, ty + zero, tz + zero], axis=-1))
            index[due] += 1

    def truth(self) -> dict:
        """Recorded ground truth: ``{t, v, phi, delta, yaw_rate, X, Y}`` of shape
        ``(samples, N)`` (``record=True``)."""
        a = np.stack(self._truth)
        return {name: a[:, i] for i, name in enumerate(_TRUTH)}


def _pitch_readback(delta, phi):
    """The pitch a controller reads from an odom quaternion of ``(delta, phi)``: the
    rounding of :func:`~mip_control.conventions.odom_readback` (its ``yaw_pitch_of`` of
    its ``quaternion_yaw_pitch``), per robot."""
    cz, sz = np.cos(delta / 2), np.sin(delta / 2)
    cy, sy = np.cos(phi / 2), np.sin(phi / 2)
    qx, qy, qz, qw = -sz * sy, cz * sy, sz * cy, cz * cy
    return np.asarray(_asin(np.minimum(1.0, np.maximum(-1.0, 2 * (qw * qy - qz * qx)))), float)
