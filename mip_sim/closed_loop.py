"""The closed loop without ROS: plant, sensors, estimator and both controllers as one diagram.

:class:`ClosedLoop` wires the same blocks the four nodes run -- the plant and sensors of
:class:`~mip_sim.simulator.Simulator` (plant_sim),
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
scripted teleop of ``mip run`` does.

``N`` robots (a sequence of plant_sim snapshots) run as one array computation: every block
with ``robots=N`` (:mod:`mip_control.control.ops`), the controllers designed once, each
robot its own plant, sensors, seed, initial state and push. Robot ``k`` runs what the
one-robot loop runs for its parameters, seed and scenario (the same lines on floats and
arrays; ``test/test_batch_loop.py``). Scenario events are taken per robot (a refused arm
request blocks that robot's later events until it is granted); :class:`RunMetrics` keeps
what a sweep wants of each run as it goes. The loop pickles between :meth:`advance` calls:
a sweep runs it in time slices (:mod:`mip_control.sweep`). No rclpy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from mip_control.control.balance import BalanceController
from mip_control.control.estimator import StateEstimator
from mip_control.control.estimator_config import estimator_config
from mip_control.control.steering import SteeringController, wheel_split
from mip_control.conventions import odom_readback
from mip_control.models.registry import make_model
from mip_control.parameters.spec import ParameterError
from mip_control.parameters.tables import NODE_NAMES, STATE8_NAMES
from mip_sim.simulator import Simulator, initial_state

__all__ = ['ClosedLoop', 'Trace', 'RunMetrics']

_ODOM = ('t', 'v', 'phi', 'delta', 'yaw_rate', 'X', 'Y')


@dataclass
class Trace:
    """What a run logged, in the layout of the ROS director's log.

    ``truth``, ``estimate``: rows ``(t, v, phi, delta, yaw_rate, X, Y)``; ``command``:
    ``(t, v, w)`` of each cmd_vel; ``wheel``: ``(t, left, right)`` of each wheel_cmd;
    ``robots``: ``N`` when the values are ``(N,)`` arrays (or floats for all).
    """

    truth: list = field(default_factory=list)
    estimate: list = field(default_factory=list)
    command: list = field(default_factory=list)
    wheel: list = field(default_factory=list)
    robots: int | None = None

    def arrays(self):
        """``(truth, estimate, command, wheel)`` as dicts of arrays (metrics.summary keys),
        each of shape ``(samples,)``, or ``(samples, N)`` for ``N`` robots."""
        def cols(rows, names):
            if self.robots is not None:
                rows = [[np.broadcast_to(v, self.robots) for v in row] for row in rows]
            a = np.asarray(rows, float) if rows else np.zeros((0, len(names)))
            return {n: a[:, i] for i, n in enumerate(names)}
        return (cols(self.truth, _ODOM), cols(self.estimate, _ODOM),
                cols(self.command, ('t', 'v', 'w')), cols(self.wheel, ('t', 'left', 'right')))


class RunMetrics:
    """What a sweep keeps of each robot's run, updated every period.

    ``max_pitch`` (rad, truth), ``max_effort`` (largest wheel command over the actuator
    limit), ``armed`` (ever armed), ``lost`` (armed once, then disarmed: tipped,
    saturated), the speed-tracking error against the commanded speed (outside ``grace``
    s after each change of the command), and over the last ``tail`` s of the run the
    largest ``|pitch|`` and ``|speed|`` and the pitch's peak-to-peak.
    """

    def __init__(self, robots: int | None, grace: float = 2.5, tail: float = 0.5):
        self.grace, self.tail = grace, tail
        shape = () if robots is None else (robots,)
        self.max_pitch, self.max_effort = np.zeros(shape), np.zeros(shape)
        self.armed, self.lost = np.zeros(shape, bool), np.zeros(shape, bool)
        self.speed_sq = np.zeros(shape)
        self.speed_count = 0
        self.tail_pitch, self.tail_speed = np.zeros(shape), np.zeros(shape)
        self.tail_low, self.tail_high = np.full(shape, math.inf), np.full(shape, -math.inf)
        self.command, self.changed_at = 0.0, 0.0
        self.end = math.inf

    def command_at(self, t: float, linear: float) -> None:
        """The commanded speed from ``t``."""
        if linear != self.command:
            self.command, self.changed_at = linear, t

    def update(self, t: float, state, effort, armed) -> None:
        """One sample: the truth after the period, the commands, the arming."""
        pitch = np.abs(state[..., 2])
        np.maximum(self.max_pitch, pitch, out=self.max_pitch)
        np.maximum(self.max_effort, effort, out=self.max_effort)
        self.lost |= self.armed & ~np.asarray(armed)
        self.armed |= armed
        if t >= self.changed_at + self.grace:
            self.speed_sq += (state[..., 1] - self.command) ** 2
            self.speed_count += 1
        if t >= self.end - self.tail:
            np.maximum(self.tail_pitch, pitch, out=self.tail_pitch)
            np.maximum(self.tail_speed, np.abs(state[..., 1]), out=self.tail_speed)
            np.minimum(self.tail_low, state[..., 2], out=self.tail_low)
            np.maximum(self.tail_high, state[..., 2], out=self.tail_high)

    def results(self) -> dict:
        """Per-robot arrays: ``max_pitch``, ``max_effort``, ``armed``, ``lost``,
        ``speed_rms`` (NaN without a tracked sample), ``tail_pitch``, ``tail_speed``,
        ``tail_pitch_p2p`` (NaN without a sample in the tail)."""
        rms = np.sqrt(self.speed_sq / self.speed_count) if self.speed_count else \
            np.full(self.max_pitch.shape, math.nan)
        return {'max_pitch': self.max_pitch.copy(), 'max_effort': self.max_effort.copy(),
                'armed': self.armed.copy(), 'lost': self.lost.copy(), 'speed_rms': rms,
                'tail_pitch': self.tail_pitch.copy(), 'tail_speed': self.tail_speed.copy(),
                'tail_pitch_p2p': np.where(self.tail_high >= self.tail_low,
                                           self.tail_high - self.tail_low, math.nan)}


class ClosedLoop:
    """The four nodes' blocks in lockstep, for one robot or ``N`` (module docstring).

    Parameters
    ----------
    node_params : mapping
        ``{node name: parameter snapshot}`` for the four nodes of
        :data:`~mip_control.parameters.tables.NODE_NAMES` (every key of each table; the
        plant may have other physical values than the controllers' design model);
        ``plant_sim`` a sequence of ``N`` snapshots for ``N`` robots
        (:class:`~mip_sim.simulator.Simulator`).
    record : bool
        Keep a :class:`Trace` of the run (``trace``).
    metrics : bool
        Keep :class:`RunMetrics` (``metrics``) with ``grace`` and ``tail``.
    """

    def __init__(self, node_params: Mapping[str, Any], *, record: bool = True,
                 metrics: bool = False, grace: float = 2.5, tail: float = 0.5):
        missing = [n for n in NODE_NAMES if n not in node_params]
        if missing:
            raise KeyError(f"node parameters missing for {', '.join(missing)}")
        self.params = {n: dict(node_params[n]) for n in NODE_NAMES if n != 'plant_sim'}
        plant = node_params['plant_sim']
        self.params['plant_sim'] = (dict(plant) if isinstance(plant, Mapping)
                                    else [dict(p) for p in plant])
        snaps = [plant] if isinstance(plant, Mapping) else list(plant)
        if any(p.get('driver_faults') for p in snaps):
            raise ParameterError("plant_sim: driver_faults are mistakes of plant_sim's "
                                 'messages; the ROS-free loop has no messages (run the graph: '
                                 'mip run, mip doctor)')
        self.sim = Simulator(self.params['plant_sim'])
        self.plant, self.sensors = self.sim.plant, self.sim.sensors
        self.plant_model = self.plant.model
        n = self.robots = self.plant.robots
        if n is not None and self.sensors.drop_rate is not None:
            raise ParameterError('plant_sim: sensors.drop_rate needs one robot per loop (a '
                                 'lost sample makes the balance controller coast, which a '
                                 'batch does not)')
        self.xp = self.plant.xp
        e = self.params['state_estimator']
        self.estimator = StateEstimator(estimator_config(make_model(e, 'state_estimator'), e),
                                        e['max_gap'], robots=n)
        s = self.params['steering_controller']
        self.steering = SteeringController(make_model(s, 'steering_controller'), s, robots=n)
        b = self.params['balance_controller']
        self.design_model = make_model(b, 'balance_controller')
        self.balance = BalanceController(self.design_model, b, robots=n)
        self.trace = Trace(robots=n) if record else None
        self.metrics = RunMetrics(n, grace, tail) if metrics else None
        self._previous: int | None = None           # stamp of the last control step
        self._stalled = 0                           # periods the estimator still misses
        self._drive = None                          # the scripted run (drive)
        self._battery_ns = self.plant.period_ns * max(1, round(0.05e9 / self.plant.period_ns))
        self.measurement = self._sample()           # the first sample, t = 0

    @classmethod
    def from_config(cls, config, robots: int | None = None, *, seed=0, plant=None,
                    overrides: Mapping[str, Mapping] = (), **kw) -> 'ClosedLoop':
        """The loop of ``mip run`` for a :class:`~mip_control.config.Config`.

        ``overrides[node]`` (``{parameter: value}``) goes over the node's snapshot, as
        ``node_extra`` does for the ROS nodes; the plant's ``seed`` is ``seed``.
        ``robots`` or ``plant`` (one dict of plant_sim values per robot) make ``N``
        robots: robot ``k`` is ``from_config(config, seed=seed[k], overrides={**overrides,
        'plant_sim': {**overrides['plant_sim'], **plant[k]}})``, with ``seed[k] = seed +
        k`` for an integer ``seed``. ``kw``: of the constructor.
        """
        params = {n: config.node_params(n) for n in NODE_NAMES}
        if robots is None and plant is None:
            params['plant_sim']['seed'] = int(seed)
        for node, values in dict(overrides).items():
            params[node].update(values)
        if robots is not None or plant is not None:
            plant = [{}] * int(robots) if plant is None else list(plant)
            seeds = [int(seed) + k for k in range(len(plant))] if np.ndim(seed) == 0 else seed
            if len(seeds) != len(plant):
                raise ValueError(f'{len(plant)} robots but {len(seeds)} seeds')
            params['plant_sim'] = [{**params['plant_sim'], **extra, 'seed': int(k)}
                                   for extra, k in zip(plant, seeds)]
        return cls(params, **kw)

    # -- state -------------------------------------------------------------------------
    def initial_state(self) -> np.ndarray:
        """The plant's ``initial_state.*`` parameters as an 8-wide state (``(N, 8)``)."""
        return initial_state(self.params['plant_sim'])

    @property
    def t(self) -> float:
        """Sim time (s) of the current sample."""
        return self.plant.t

    # -- inputs between periods (what arrives on topics and services) -------------------
    def set_cmd_vel(self, linear: float, angular: float) -> None:
        """A ``cmd_vel`` (to every robot): linear.x to the balance controller, angular.z to
        steering."""
        t = self.plant.t
        self.balance.set_speed_target(linear, self.balance.now(t))
        self.steering.set_rate_target(angular, self.steering.now(t))
        if self.trace is not None:
            self.trace.command.append((t, float(linear), float(angular)))
        if self.metrics is not None:
            self.metrics.command_at(t, float(linear))

    def set_battery(self, voltage) -> bool:
        """A ``battery_state`` voltage (V) to the balance controller, as plant_sim
        publishes it with ``battery.capacity > 0`` (``N`` robots: one for all or an
        ``(N,)`` array)."""
        return self.balance.set_battery(voltage)

    def request_arm(self, arm: bool = True, robots=None) -> tuple[bool, str]:
        """The ``balance_controller/arm`` service; ``robots``: which of ``N`` ask (a mask;
        default all), success then a mask."""
        t = self.plant.t
        ok, message = self.balance.request_arm(arm, self.balance.now(t), t, robots)
        return (ok if robots is None else ok & robots), message

    def arm_at_rest(self, every: float = 0.05, within: float = 10.0) -> float:
        """Arm every robot as a user at rest would: the arm requested every ``every`` s of
        sim time until taken (the estimate converging and, with
        ``compensation.trim_at_rest``, the trim learning first); the time it was taken.

        Raises
        ------
        RuntimeError
            Not every robot armed by ``within`` s of sim time.
        """
        while not np.all(self.request_arm(True)[0]):
            self.advance(self.t + every)
            if self.t > within:
                raise RuntimeError(f'the robots did not arm within {within:g} s')
        return self.t

    def push(self, force=(0.0, 0.0, 0.0), torque=(0.0, 0.0, 0.0), robots=None) -> None:
        """A ``disturbance`` wrench (body frame) from now for ``disturbance_duration``
        (``robots``: which of ``N``, a mask; ``force``, ``torque`` ``(3,)`` or ``(N, 3)``)."""
        self.plant.apply_disturbance(force, torque, robots)

    def reset(self, notify: bool = True, **initial) -> None:
        """``plant_sim/reset``: the robot back to its ``initial_state.*`` (or ``initial``:
        ``phi=0.02`` etc.), sim time running on. With ``notify`` the estimator hears of
        it (as the node does from plant_sim's diagnostics); without, only its innovation
        gate can notice."""
        state = self.initial_state()
        for name, value in initial.items():
            state[..., STATE8_NAMES.index(name)] = value
        # as plant_sim does: the sample already out stays the one the controllers answer;
        # the next period integrates from the reset state
        self.sim.reset(state)
        if notify:
            self.estimator.request_reinit('plant_sim reset',
                                          self.plant.t_ns + self.plant.period_ns)

    def stall(self, duration: float) -> None:
        """The estimator misses the next ``duration`` s of samples (a stalled process)."""
        if self.robots is not None:
            raise ValueError('a batch does not stall (the balance controller of N robots '
                             'does not coast)')
        self._stalled = int(round(duration / (self.plant.period_ns * 1e-9)))

    # -- one period ----------------------------------------------------------------------
    def _sample(self):
        m = self.sim.sample()
        if self.trace is not None:
            x, x_dot, phi, phi_dot, delta, delta_dot, X, Y = self.xp.unstack(self.plant.state)
            self.trace.truth.append((self.plant.t, x_dot, phi, delta, delta_dot, X, Y))
        return m

    def step(self) -> None:
        """One control period: estimate, steer, balance, command, integrate, sample."""
        m = self.measurement
        stamp = m.t_ns
        t = stamp * 1e-9
        drive = self.plant.drive                # battery_state, 20 a sim second, as plant_sim
        if drive is not None and drive.battery and stamp % self._battery_ns == 0:
            self.balance.set_battery(drive.voltage)
        if self._stalled > 0 or (self.robots is None and m.imu_lost):
            # the estimator is stalled (a frozen process, a busy CPU), or the IMU sample is
            # lost (sensors.drop_rate: no imu + joint_states pair): no odom this period;
            # the balance controller's timer bridges the gap, the plant holds a command it
            # is not sent again (until its command_timeout)
            self._stalled = max(0, self._stalled - 1)
            out = self.balance.coast(t)
            if out is not None:
                self.plant.set_command((out.left, out.right))
                if self.trace is not None:
                    self.trace.wheel.append((t, out.left, out.right))
            self.plant.step_control_period()
            self.measurement = self._sample()
            return
        est = self.estimator.update_at(stamp, m.gyro, m.accel, m.wheel_pos)
        v, phi, phi_dot, delta, delta_dot = odom_readback(
            est.x_dot, est.phi, est.phi_dot, est.delta, est.delta_dot, self.xp,
            yaw=self.trace is not None)             # (the yaw: only logged)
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
        if self.metrics is not None:
            limit = self.plant_model.input_limit
            effort = np.maximum(np.abs(out.left), np.abs(out.right)) / limit
            self.metrics.update(self.plant.t, self.plant.state, effort, self.balance.safety.armed)
        self.measurement = self._sample()

    # -- a scripted run ------------------------------------------------------------------
    def run(self, duration: float, scenario=None, *, cmd_rate: float = 20.0,
            cmd_until: float = math.inf, pushes=None) -> Trace:
        """Run until ``duration`` s of sim time, driven like ``mip run``'s scripted teleop
        (:meth:`drive`, then :meth:`advance`); the :class:`Trace` (``None`` unrecorded)."""
        self.drive(scenario, cmd_rate=cmd_rate, cmd_until=cmd_until, pushes=pushes,
                   end=duration)
        self.advance(duration)
        return self.trace

    def drive(self, scenario, *, cmd_rate: float = 20.0, cmd_until: float = math.inf,
              pushes=None, end: float = math.inf) -> None:
        """Drive the loop by ``scenario`` from now, for :meth:`advance`.

        Every ``1 / cmd_rate`` s of sim time (first at ``1 / cmd_rate`` from now) the
        scenario's due events (arm, push) are taken and its ``cmd_vel`` is sent (until
        ``cmd_until``), before the control step of that sample. ``pushes`` ((N, 3)): each
        robot's ``(force x, torque y, torque z)`` for the scenario's push events instead of
        the event's own; ``end``: when the run will end (for :class:`RunMetrics`' tail).
        """
        period_ns = int(round(1e9 / cmd_rate))
        self._drive = None if scenario is None else dict(
            scenario=scenario, events=list(scenario.events()), period_ns=period_ns,
            index=0 if self.robots is None else np.zeros(self.robots, int),
            next_tick=self.plant.t_ns + period_ns, cmd_until=cmd_until,
            pushes=None if pushes is None else np.asarray(pushes, float))
        if self.metrics is not None:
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

    def _events(self, t: float) -> None:
        """The scenario's due events, in order, robot by robot (``index``: each robot's
        next event; a refused arm request holds it there)."""
        d, xp = self._drive, self.xp
        for i, ev in enumerate(d['events']):
            due = (d['index'] == i) & (ev.start <= t)
            if not xp.any(due):
                continue
            mask = due if xp.batch else None
            if ev.arm is not None:
                due = due & self.request_arm(ev.arm, mask)[0]
                mask = due if xp.batch else None
            if ev.push is not None and xp.any(due):
                fx, ty, tz = d['pushes'].T if d['pushes'] is not None else ev.push
                zero = 0.0 if mask is None else np.zeros(self.robots)
                self.push(xp.stack([fx + zero, zero, zero]), xp.stack([zero, ty + zero,
                                                                       tz + zero]), mask)
            d['index'] = d['index'] + due
