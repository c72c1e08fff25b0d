"""The real-robot trials: each a short ROS-free run measured the same way on any robot (no rclpy).

``mip trials`` runs them on the ideal robot of a config, on a real-robot profile (e.g.
``config/mip_real.yaml``) with its compensations off, and with them on, and prints one
table side by side. Each trial is a condition (``--set`` items applied to all three
robots: a slope, a low grip, a crooked IMU, a half-empty battery) and a drive, measured on
the plant's truth of :class:`mip_sim.closed_loop.ClosedLoop` (the profile's
``plant_sim.seed``, 0 in the packaged files, so a trial repeats exactly; ``--set
plant_sim.seed=K`` draws the real robot's sensor noise ``K``):

- ``standstill``: armed at rest, then 30 s untouched after 2 s of settling: RMS and
  peak-to-peak pitch over the 30 s, and the largest distance from where it armed;
- ``demo``: the default scenario of ``mip run``: the speed-tracking RMS against the
  effective command and the largest ``|pitch|``, as ``mip run`` summarises a run;
- ``slope_hold``: on a 5 deg slope (uphill ahead), armed at rest: the distance from the
  arm point 5 s after arming;
- ``slope_drive``: on the same slope, 0.3 m/s uphill for 5 s: speed-tracking RMS;
- ``battery``: the 0.5 m/s step's time to within 5 % (:func:`~mip_control.analysis.steps.
  closed_loop_steps`) with the battery at 20 % against full (a robot without a battery
  has none to drain: not applicable);
- ``low_grip``: the demo at a grip of 0.1: fell or not, the largest ``|pitch|``, the energy
  the tyres' sliding took, the slips the balance controller detected and the share of the
  armed periods its traction control held the command to the grip (the real robot with
  its compensations is told the grip: ``compensation.traction_grip`` 0.1, the rider's
  low-grip mode);
- ``crooked_imu``: the IMU pitched 3 deg on its mount (plant side only: the estimator is
  not told): the largest distance from the arm point over 30 s.

A trial whose condition names a parameter the robot's plant does not have is reported as
not applicable with the reason, never as a number.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from mip_control.analysis.metrics import summary
from mip_control.config import Config, ParameterError, load_config
from mip_control.control.design import DesignError
from mip_control.scenario import DEFAULT_SCENARIO, Scenario

__all__ = ['Trial', 'TRIALS', 'COMPENSATIONS_OFF', 'run_trial', 'trials_table']

#: ``--set`` items that turn every compensation of the balance controller off.
COMPENSATIONS_OFF: tuple[str, ...] = (
    'compensation.trim=false', 'compensation.input_offset=false',
    'compensation.trim_at_rest=false', 'compensation.integral=false',
    'compensation.deadzone=0', 'compensation.battery_nominal=0', 'compensation.slip_threshold=0',
    'compensation.traction_grip=0')

SLOPE = math.radians(5.0)
CROOKED = math.radians(3.0)


@dataclass(frozen=True)
class Trial:
    """A trial: its name, what it measures, the condition and the measurement; ``told``:
    what the real robot's controller is told of the condition with its compensations on
    (``--set`` items after the condition's: the rider's low-grip mode)."""

    name: str
    what: str
    sets: tuple[str, ...]
    measure: Callable[[Config], dict]
    needs: tuple[str, ...] = field(default=())
    told: tuple[str, ...] = field(default=())


def _seed(cfg: Config) -> int:
    """The profile's own ``plant_sim.seed`` (0 in the packaged files)."""
    return int(cfg.node_params('plant_sim')['seed'])


def _loop(cfg: Config):
    """The ROS-free loop of ``cfg`` with its own ``plant_sim.seed``."""
    from mip_sim.closed_loop import ClosedLoop
    return ClosedLoop.from_config(cfg, seed=_seed(cfg))


def _armed_loop(cfg: Config):
    """A loop armed at rest (the arm requested every 0.05 s until taken); it and the arm
    time."""
    loop = _loop(cfg)
    return loop, loop.arm_at_rest()


def _distance_from(truth, t0: float) -> float:
    """The largest distance from where the robot was at ``t0``, from then on."""
    t = truth['t']
    i0 = int(np.searchsorted(t, t0))
    after = t >= t0
    x0, y0 = truth['X'][i0], truth['Y'][i0]
    return float(np.max(np.hypot(truth['X'][after] - x0, truth['Y'][after] - y0)))


def _scripted(cfg: Config, steps) -> tuple:
    """The loop driven by ``steps`` (a scenario) to its end, and ``mip run``'s summary of
    it: its speed RMS against the effective command, largest pitch, whether it fell."""
    scenario = Scenario(steps)
    loop = _loop(cfg)
    truth, estimate, command, wheel = loop.run(scenario.duration, scenario).arrays()
    out = summary(truth, estimate, command, wheel, loop.plant_model.input_limit)
    return loop, {'speed_rms_mps': out.get('speed_rms_mps', math.nan),
                  'max_pitch_rad': out['max_abs_pitch_rad'],
                  'fell': bool(out['max_abs_pitch_rad'] > 0.8
                               or not loop.balance.safety.armed)}


def standstill(cfg: Config, settle: float = 2.0, seconds: float = 30.0) -> dict:
    """Armed at rest, ``seconds`` untouched after ``settle``: pitch RMS and peak-to-peak
    over the window, the largest distance from the arm point (whole run)."""
    loop, t_arm = _armed_loop(cfg)
    loop.advance(t_arm + settle + seconds)
    truth = loop.trace.arrays()[0]
    window = truth['t'] >= t_arm + settle
    phi = truth['phi'][window]
    return {'pitch_rms_rad': float(np.sqrt(np.mean(phi * phi))),
            'pitch_p2p_rad': float(np.ptp(phi)),
            'drift_m': _distance_from(truth, t_arm),
            'armed_at_end': bool(loop.balance.safety.armed)}


def demo(cfg: Config) -> dict:
    """The default scenario of ``mip run``: its summary's speed RMS and largest pitch."""
    return _scripted(cfg, DEFAULT_SCENARIO)[1]


def low_grip(cfg: Config) -> dict:
    """:func:`demo` on a low grip, with what slipped: the energy the tyres' sliding took
    (the plant's truth, J) and the slips the balance controller detected
    (``compensation.slip_threshold``; 0 when its detection is off)."""
    loop, out = _scripted(cfg, DEFAULT_SCENARIO)
    ground = loop.plant.ground
    comp = loop.balance.compensation
    return {**out, 'slip_work_J': abs(float(ground.slip_work)) if ground is not None else 0.0,
            'slips_detected': int(np.sum(comp.slips)),
            'traction_held': float(np.mean(comp.capped / max(comp.armed_periods, 1)))}


def slope_hold(cfg: Config, seconds: float = 5.0) -> dict:
    """Armed at rest on the slope: the distance from the arm point ``seconds`` later."""
    loop, t_arm = _armed_loop(cfg)
    loop.advance(t_arm + seconds)
    truth = loop.trace.arrays()[0]
    t = truth['t']
    i0, i1 = int(np.searchsorted(t, t_arm)), len(t) - 1
    return {'drift_m': float(math.hypot(truth['X'][i1] - truth['X'][i0],
                                        truth['Y'][i1] - truth['Y'][i0])),
            'armed_at_end': bool(loop.balance.safety.armed)}


def slope_drive(cfg: Config, speed: float = 0.3, seconds: float = 5.0) -> dict:
    """``speed`` uphill for ``seconds`` after 2 s of hold: speed-tracking RMS, largest
    pitch."""
    out = _scripted(cfg, [{'arm': True}, {'duration': 2.0},
                          {'duration': seconds, 'linear': speed}, {'duration': 1.0}])[1]
    return {k: out[k] for k in ('speed_rms_mps', 'max_pitch_rad')}


def battery(cfg: Config) -> dict:
    """The 0.5 m/s step's time to within 5 % at 20 % charge and at full."""
    # here, not at the top: python-control takes a second to import (mip --help)
    from mip_control.analysis.steps import closed_loop_steps

    seed = {'plant_sim': {'seed': _seed(cfg)}}
    full = closed_loop_steps(_with(cfg, ['plant_sim.battery.initial_charge=1.0']), seed)
    low = closed_loop_steps(_with(cfg, ['plant_sim.battery.initial_charge=0.2']), seed)
    a, b = full['speed']['settle_s'], low['speed']['settle_s']
    return {'settle_full_s': a, 'settle_20pct_s': b,
            'ratio': b / a if a and math.isfinite(a) else math.nan}


def crooked_imu(cfg: Config) -> dict:
    """The IMU pitched on its mount: the largest distance from the arm point in 30 s."""
    out = standstill(cfg, settle=0.0, seconds=30.0)
    return {'drift_m': out['drift_m'], 'armed_at_end': out['armed_at_end']}


TRIALS: tuple[Trial, ...] = (
    Trial('standstill', '30 s standstill after arming', (), standstill),
    Trial('demo', 'the demo scenario', (), demo),
    Trial('slope_hold', '5 deg slope, held 5 s', (f'plant_sim.ground.slope={SLOPE:.6f}',),
          slope_hold),
    Trial('slope_drive', '5 deg slope, 0.3 m/s uphill', (f'plant_sim.ground.slope={SLOPE:.6f}',),
          slope_drive),
    Trial('battery', '0.5 m/s step, battery 20 % vs full', (), battery,
          needs=('plant_sim.battery.capacity',)),
    Trial('low_grip', 'the demo at grip 0.1', ('plant_sim.ground.grip=0.1',), low_grip,
          told=('compensation.traction_grip=0.1',)),
    Trial('crooked_imu', 'IMU pitched 3 deg, 30 s', (
        f'plant_sim.sensors.imu_misalignment=[0.0, {CROOKED:.6f}]',), crooked_imu),
)


def _with(cfg: Config, sets: Sequence[str]) -> Config:
    """``cfg`` with more ``--set`` items after its own."""
    return load_config(cfg.path, [*(o.text for o in cfg.overrides), *sets])


def run_trial(trial: Trial, cfg: Config, told: bool = False) -> dict:
    """``trial`` on ``cfg`` (its condition applied, and where ``told`` what the controller
    is told of it): its numbers, or ``{'n/a': reason}``."""
    for key in trial.needs:
        node, _, name = key.partition('.')
        if not cfg.node_params(node).get(name):
            return {'n/a': f'{key} is 0 or absent (no battery)'}
    try:
        return trial.measure(_with(cfg, [*trial.sets, *(trial.told if told else ())]))
    except (ParameterError, DesignError) as exc:    # a condition this robot cannot take
        return {'n/a': ' '.join(str(exc).split())}


def trials_table(ideal: Config, real: Config, names: Sequence[str] | None = None,
                 compensations_off: Sequence[str] = COMPENSATIONS_OFF) -> dict:
    """Every trial (or ``names``) on the ideal robot, the real one with its compensations
    off and with them on: ``{trial: {'ideal': ..., 'real_off': ..., 'real_on': ...}}``."""
    robots = {'ideal': ideal, 'real_off': _with(real, compensations_off), 'real_on': real}
    chosen = [t for t in TRIALS if names is None or t.name in names]
    return {t.name: {'what': t.what, 'sets': list(t.sets), 'told': list(t.told),
                     **{k: run_trial(t, cfg, k == 'real_on') for k, cfg in robots.items()}}
            for t in chosen}
