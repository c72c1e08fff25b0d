"""What a sweep runs: one plan of runs per kind, each run a robot of a batch (no rclpy).

A :class:`Plan` lists the runs of a sweep as the per-robot plant_sim overrides, noise seeds
and pushes of the robots of one :class:`~mip_sim.closed_loop.ClosedLoop` driven by one
scenario, and the inputs that vary (``inputs``: one column per varied quantity, reported
beside the results). The controllers are designed once, on the config (the nominal robot):

- :func:`montecarlo_plan`: the plant's physical parameters (masses, inertias, lengths,
  motor or drive constants, friction: every required double of the model except the
  actuator limit and gravity) drawn around the config, uniform within ``+-spread``
  (``dist='normal'``: ``spread`` is the standard deviation), each run's sensor noise
  scaled by a factor drawn in ``[1, noise_scale]`` and its latency drawn in ``[0,
  latency_max]``;
- :func:`roa_plan`: a grid of initial pitch x pitch rate (the arm request comes at the
  first 5 ms tick, ``arm_max_angle`` raised to let it);
- :func:`push_plan`: a grid of push force at the centre of mass x push duration.

Every number drawn comes from ``numpy.random.default_rng(seed)``, and each run's noise
seed from the sweep's seed and the run's index: the same seed gives the same runs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mip_control.models.registry import model_class
from mip_control.parameters.spec import REQUIRED, ParameterError
from mip_control.parameters.tables import BALANCE_CONTROLLER

__all__ = ['Plan', 'varied_parameters', 'montecarlo_plan', 'roa_plan', 'push_plan',
           'MONTECARLO_STEPS']

#: The Monte Carlo drive: arm, hold, 0.5 m/s for 4 s, stop (10 s).
MONTECARLO_STEPS = [{'arm': True}, {'duration': 1.0}, {'duration': 4.0, 'linear': 0.5},
                    {'duration': 5.0}]
_ARM_MAX = next(s.high for s in BALANCE_CONTROLLER if s.name == 'arm_max_angle')


@dataclass
class Plan:
    """The runs of one sweep (module docstring).

    Attributes
    ----------
    kind : str
        ``'montecarlo'``, ``'roa'`` or ``'push'``.
    config : Config
    overrides : dict
        ``{node: {parameter: value}}`` for every run (the batch's controllers).
    plant : list of dict
        Each run's plant_sim overrides.
    seeds : list of int
        Each run's sensor-noise seed.
    steps : list of dict
        The scenario (:class:`~mip_control.scenario.Scenario` steps).
    duration, cmd_rate : float
        Run length (s) and the scripted teleop's rate (Hz).
    inputs : dict
        ``{name: (runs,) array}`` of what varies from run to run.
    pushes : (runs, 3) array or None
        Each run's ``(force x, torque y, torque z)`` for the scenario's push.
    settings : dict
        The sweep's own settings (for the summary).
    """

    kind: str
    config: Any
    overrides: dict
    plant: list
    seeds: list
    steps: list
    duration: float
    cmd_rate: float = 20.0
    inputs: dict = field(default_factory=dict)
    pushes: np.ndarray | None = None
    settings: dict = field(default_factory=dict)
    grace: float = 2.5
    tail: float = 0.5

    @property
    def runs(self) -> int:
        """Number of runs."""
        return len(self.plant)


def _seeds(seed: int, runs: int) -> list[int]:
    """Each run's noise seed, from the sweep's seed and the run's index."""
    seq = np.random.SeedSequence(seed)
    return [int(s) for s in seq.generate_state(runs) % (2 ** 31 - 1)]


def varied_parameters(config) -> dict[str, float]:
    """``{name: nominal}`` of the plant parameters a Monte Carlo varies (module doc)."""
    name = config.model_name('plant_sim')
    values = config.node_params('plant_sim')
    return {s.name: float(values[s.name]) for s in model_class(name).PARAMETERS
            if s.default is REQUIRED and s.kind == 'double' and s.name != 'actuator.limit'
            and s.unit != 'm/s^2' and float(values[s.name]) > 0}


def _check(name: str, value: float, low: float, high: float = math.inf) -> float:
    if not (math.isfinite(value) and low <= value <= high):
        raise ParameterError(f'--{name} must be within [{low:g}, {high:g}], got {value!r}')
    return value


def montecarlo_plan(config, runs: int, spread: float = 0.2, dist: str = 'uniform',
                    noise_scale: float = 1.0, latency_max: float = 0.0, steps=None,
                    duration: float | None = None, seed: int = 0) -> Plan:
    """Runs with the plant drawn around the config (module docstring)."""
    _check('runs', runs, 1, 10 ** 7)
    _check('spread', spread, 0.0, 0.9)
    _check('noise-scale', noise_scale, 1.0, 1000.0)
    _check('latency-max', latency_max, 0.0, 1.0)
    if dist not in ('uniform', 'normal'):
        raise ParameterError(f"--dist must be 'uniform' or 'normal', got {dist!r}")
    nominal = varied_parameters(config)
    specs = {s.name: s for s in model_class(config.model_name('plant_sim')).PARAMETERS}
    rng = np.random.default_rng(seed)
    inputs = {}
    for name, value in nominal.items():
        if dist == 'uniform':
            factor = rng.uniform(1 - spread, 1 + spread, runs)
        else:
            factor = np.clip(1 + spread * rng.standard_normal(runs), 0.05, None)
        high = specs[name].high
        if high is not None:                      # efficiencies stay fractions
            factor = np.minimum(factor, high / value)
        inputs[name] = factor
    sensors = config.node_params('plant_sim')
    inputs['noise_scale'] = rng.uniform(1.0, noise_scale, runs)
    inputs['sensors.latency'] = rng.uniform(0.0, latency_max, runs)
    plant = []
    for k in range(runs):
        p = {name: nominal[name] * float(inputs[name][k]) for name in nominal}
        p['sensors.gyro_noise_std'] = sensors['sensors.gyro_noise_std'] * inputs['noise_scale'][k]
        p['sensors.accel_noise_std'] = (sensors['sensors.accel_noise_std']
                                        * inputs['noise_scale'][k])
        p['sensors.latency'] = float(inputs['sensors.latency'][k])
        plant.append(p)
    steps = MONTECARLO_STEPS if steps is None else steps
    return Plan('montecarlo', config, {}, plant, _seeds(seed, runs), list(steps),
                _duration(steps, duration), inputs=inputs,
                settings=dict(runs=runs, spread=spread, dist=dist, noise_scale=noise_scale,
                              latency_max=latency_max, seed=seed))


def _duration(steps, duration):
    from mip_control.scenario import Scenario
    length = Scenario(list(steps)).duration if duration is None else duration
    return _check('duration', float(length), 0.1, 3600.0)


def _axis(name: str, low: float, high: float, count: int) -> np.ndarray:
    _check(name, count, 1, 10000)
    return np.linspace(low, high, int(count))


def roa_plan(config, pitch_max: float = 1.0, rate_max: float = 4.0, grid: int = 101,
             duration: float = 3.0, seed: int = 0) -> Plan:
    """Initial pitch x pitch rate on a ``grid`` x ``grid`` lattice (module docstring);
    ``rate_max = 0``: the pitch axis alone."""
    _check('pitch-max', pitch_max, 0.0, 1.5)
    _check('rate-max', rate_max, 0.0, 100.0)
    pitch = _axis('grid', -pitch_max, pitch_max, grid)
    rate = _axis('grid', -rate_max, rate_max, grid) if rate_max > 0 else np.zeros(1)
    P, R = np.meshgrid(pitch, rate, indexing='ij')
    plant = [{'initial_state.phi': float(p), 'initial_state.phi_dot': float(r)}
             for p, r in zip(P.ravel(), R.ravel())]
    arm = config.node_params('balance_controller')['arm_max_angle']
    overrides = {'balance_controller': {'arm_max_angle': min(_ARM_MAX, max(arm, pitch_max
                                                                            + 0.05))}}
    return Plan('roa', config, overrides, plant, _seeds(seed, len(plant)),
                [{'arm': True}, {'duration': duration}], _duration([], duration),
                cmd_rate=200.0, inputs={'pitch': P.ravel(), 'rate': R.ravel()},
                settings=dict(pitch_max=pitch_max, rate_max=rate_max, grid=grid,
                              duration=duration, seed=seed))


def push_plan(config, force_max: float | None = None, forces: int = 41,
              duration_min: float = 0.02, duration_max: float = 0.5, durations: int = 25,
              settle: float = 1.5, after: float = 3.0, seed: int = 0) -> Plan:
    """Push force x duration at the centre of mass (module docstring).

    The robot is armed at the first tick, pushed at ``settle`` s and watched for ``after``
    s beyond the longest push. ``force_max`` defaults to four times the body's weight
    (``M_12(0) / L``: the body's mass as the model's coupling term has it).
    """
    model = config.model('plant_sim')
    if force_max is None:
        body = float(model.generalized_mass(0.0)[0, 1]) / model.center_of_mass_height
        force_max = 4.0 * abs(body) * model.gravity
    _check('force-max', force_max, 0.0, 1e6)
    _check('duration-min', duration_min, 0.001, 10.0)
    _check('duration-max', duration_max, duration_min, 10.0)
    F, T = np.meshgrid(_axis('forces', 0.0, force_max, forces),
                       _axis('durations', duration_min, duration_max, durations),
                       indexing='ij')
    plant = [{'disturbance_duration': float(t)} for t in T.ravel()]
    pushes = np.zeros((len(plant), 3))
    pushes[:, 0] = F.ravel()
    steps = [{'arm': True}, {'duration': settle}, {'push': [0.0, 0.0, 0.0]},
             {'duration': duration_max + after}]
    return Plan('push', config, {}, plant, _seeds(seed, len(plant)), steps,
                _duration(steps, None), inputs={'force': F.ravel(), 'push_duration': T.ravel()},
                pushes=pushes, settings=dict(force_max=force_max, forces=forces,
                                             duration_min=duration_min,
                                             duration_max=duration_max, durations=durations,
                                             settle=settle, after=after, seed=seed))
