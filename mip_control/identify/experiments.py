"""The experiments of ``mip identify`` for the whole robot: rig, input program and fit.

No rclpy. Each experiment is one entry of :data:`EXPERIMENTS` (:class:`Experiment`): the
rig it needs (:data:`~mip_control.analysis.rig.RIG_MODES`), its input program (what a user
does by hand or a driver script on a real robot), its nominal duration and the fit of a
record (:class:`~mip_control.analysis.rig.RigRecord`, from the simulator or from a bag).
The fits are in :mod:`mip_control.identify.fit` (motor), :mod:`~mip_control.identify.body`
(swing, hold, spin) and :mod:`~mip_control.identify.friction` (friction).

Before fitting, :func:`check_rig` checks from the data that the robot was on the rig the
experiment needs (the robot "held"): on the ``axle`` stand the wheels do not turn in the
world (encoder angle plus the integrated pitch rate stays put), ``held`` and ``upright``
keep the body at rest and upright (gyro pitch rate, accelerometer pitch).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from mip_control.analysis.rig import RigRecord, run_rig
from mip_control.identify import body
from mip_control.identify.fit import fit_motor
from mip_control.identify.prbs import prbs

__all__ = ['Experiment', 'EXPERIMENTS', 'check_rig', 'run_simulated', 'fit_record',
           'long_run_factor']


@dataclass(frozen=True)
class Experiment:
    """One experiment: its ``rig``, ``duration`` (s), input ``program(params, duration)``
    (a callable for :func:`~mip_control.analysis.rig.run_rig`), ``fit(record, known)``,
    initial state and what it identifies."""

    name: str
    rig: str
    duration: float
    program: Optional[Callable]
    fit: Callable
    identifies: str
    initial: tuple = ()


# --------------------------------------------------------------------------- programs

def _limit(params) -> float:
    return float(params.get('actuator.limit', 12.0))


def _motor_program(params, duration, *, amplitude=None, bit=0.04, seed=0):
    """PRBS on both wheels, bit ``bit`` s, levels ``+-amplitude`` (default half the
    actuator limit: 6 V of the MIP's 12 V)."""
    amplitude = 0.5 * _limit(params) if amplitude is None else amplitude
    n = int(round(duration * params['sensor_rate'])) + 2
    hold = max(1, int(round(bit * params['sensor_rate'])))
    u = prbs(n, seed=seed, amplitude=amplitude, hold=hold)
    return lambda k, t, pos, gyro: (u[k], u[k])


def _zero_program(params, duration):
    return lambda k, t, pos, gyro: (0.0, 0.0)


def _hold_program(params, duration, *, probe=None, target=0.5, min_level=2.0,
                  window=1.0, steps=1):
    """Levels of both motors' inputs, each held until the angle settles (the last
    ``window`` s within ``steps`` encoder steps, at least ``min_level`` s): rest, a probe
    of ``probe`` (default 1/24 of the actuator limit: 0.5 V of 12 V), then levels scaled
    from the probe's tilt to ``sin(tilt)`` of ``+-target`` and ``+-target/2`` (at most the
    limit), and rest again."""
    probe = _limit(params) / 24.0 if probe is None else probe
    rate = params['sensor_rate']
    ticks = params.get('sensors.encoder_ticks_per_rev', 0.0)
    tol = steps * (2 * math.pi / ticks if ticks > 0 else 1e-4)
    state = {'levels': [0.0, probe], 'i': 0, 'start': 0}
    w = int(round(window * rate))
    limit = _limit(params)

    def program(k, t, pos, gyro):
        levels, i = state['levels'], state['i']
        y = pos[:, 0]
        age = k - state['start']
        if age >= min_level * rate and age >= w and np.ptp(y[-w:]) <= tol:
            if i == 1 and len(levels) == 2:          # probe settled: size the levels
                rest = float(np.mean(y[state['start'] - w:state['start']]))
                s = math.sin(abs(float(np.mean(y[-w:])) - rest))
                v = min(probe * target / max(s, 1e-3), limit)
                levels += [v / 2, v, -v / 2, -v, 0.0]
            state['i'], state['start'] = i + 1, k
        if state['i'] >= len(levels):
            return None                              # the last level settled: done
        return levels[state['i']], levels[state['i']]
    return program


def _spin_program(params, duration, *, peak_rate=3.0):
    """A differential pulse pair: ``+u`` for a third of the record, ``-u``, then 0; ``u``
    sized from the configured (data-sheet) yaw gain for a ``peak_rate`` rad/s peak."""
    from mip_control.models.registry import make_model
    m = make_model(params)
    _, B = m.linearize('upright')
    b = abs(float(B[5, 1]))                      # yaw acceleration per volt on the right
    T = duration / 3.0
    u = min(peak_rate / (b * T), m.input_limit)

    def program(k, t, pos, gyro):
        d = u if t < T else (-u if t < 2 * T else 0.0)
        return -d / 2, d / 2
    return program


# --------------------------------------------------------------------------- fits

def _mean_wheels(rec: RigRecord) -> np.ndarray:
    return rec.wheel_pos.mean(axis=1)


def long_run_factor(residuals, block: int = 50) -> float:
    """Variance inflation of a least-squares estimate whose residuals are not white.

    The fit's covariance ``s^2 (J^T J)^-1`` assumes independent residuals; an encoder's
    quantisation error on a smooth trajectory is not (a slow saw-tooth), and two wheels
    driven alike err alike. The factor is the long-run variance over the sample variance
    by batch means, ``Var(block sums) / (block Var(r))`` in each record (column), times
    ``1 + rho`` with ``rho`` the mean correlation between the records; at least 1.
    """
    r = np.asarray(residuals, float)
    r = r[:, None] if r.ndim == 1 else r
    r = r[np.all(np.isfinite(r), axis=1)]
    r = r - r.mean(axis=0)
    n = r.shape[0] // block * block
    if n < 4 * block:
        return 1.0
    sums = r[:n].reshape(-1, block, r.shape[1]).sum(axis=1)
    var = r.var(axis=0)
    within = float(np.mean(sums.var(axis=0) / (block * np.where(var > 0, var, 1.0))))
    rho = 0.0
    if r.shape[1] > 1:
        c = np.corrcoef(r.T)
        rho = float(np.mean(c[np.triu_indices(r.shape[1], 1)]))
    return max(1.0, within * (1.0 + max(rho, 0.0)))


def _inflated(value, se, ci, factor, unit):
    """An Estimate of ``value`` with ``se`` and the ``t`` quantile of ``ci`` widened by
    ``sqrt(factor)``."""
    from mip_control.identify.estimate import estimate
    q = (ci[1] - value) / se if se > 0 else 0.0
    return estimate(value, se * math.sqrt(factor), q, unit)


def _fit_motor(rec: RigRecord, known) -> dict:
    fit = fit_motor(rec.t, rec.u, rec.wheel_pos)
    f = long_run_factor(fit.theta - fit.theta_hat)
    return {'fit': fit, 'a': _inflated(fit.a, fit.se_a, fit.ci_a, f, '1/s'),
            'b': _inflated(fit.b, fit.se_b, fit.ci_b, f, 'rad/s^2/V')}


def _fit_swing(rec: RigRecord, known) -> dict:
    fit = body.fit_swing(rec.t, _mean_wheels(rec), resolution=rec.encoder_step)
    return {'fit': fit, 'omega_n2': fit.omega_n2, 'damping': fit.damping}


def _fit_hold(rec: RigRecord, known) -> dict:
    volts, angles = body.hold_levels(rec.t, rec.u.sum(axis=1), _mean_wheels(rec),
                                     resolution=rec.encoder_step)
    fit = body.fit_hold(volts, angles, resolution=rec.encoder_step)
    return {'fit': fit, 'k': fit.k}


def _fit_spin(rec: RigRecord, known) -> dict:
    r, D = (known['pendulum.r'], known['pendulum.D']) if 'pendulum.r' in known else (
        known['wheel.r'], known['wheel.D'])
    yaw = r * (rec.wheel_pos[:, 1] - rec.wheel_pos[:, 0]) / D
    fit = body.fit_spin(rec.t, rec.u[:, 1] - rec.u[:, 0], yaw)
    f = long_run_factor(fit.theta - fit.theta_hat)
    return {'fit': fit, 'b': _inflated(fit.b, fit.se_b, fit.ci_b, f, 'rad/s^2/V')}


def _fit_friction(rec: RigRecord, known) -> dict:
    from mip_control.identify.friction import fit_friction_ramp
    from mip_control.identify.robot import torque_per_volt
    kt = known.get('torque_per_volt')
    if kt is None:                     # the voltage-driven MIP: its data sheet's (4.12)
        kt = torque_per_volt(known) if 'motor.K_m' in known else 1.0 / known['drive.rho']
    fit = fit_friction_ramp(rec.t, rec.u, rec.wheel_pos, kt)
    return {'fit': fit, 'viscous': fit.viscous, 'coulomb': fit.coulomb,
            'breakaway': fit.breakaway}


def _ramp_program(params, duration, *, peak=None):
    """A slow triangle of both motors' inputs: 0 -> +peak -> -peak -> 0 (default a
    quarter of the actuator limit)."""
    peak = _limit(params) / 4.0 if peak is None else peak
    T = duration

    def program(k, t, pos, gyro):
        s = t / T
        v = 4 * s if s < 0.25 else (2 - 4 * s if s < 0.75 else 4 * s - 4)
        return peak * v, peak * v
    return program


EXPERIMENTS = {e.name: e for e in (
    Experiment('motor', 'held', 20.0, _motor_program, _fit_motor,
               'a, b of (4.14): the motor with the wheel as load (section 4.2)'),
    Experiment('swing', 'axle', 5.0, _zero_program, _fit_swing,
               'omega_n^2 = M_P g L / (J_P + M_P L^2) and the back-emf damping',
               initial=(('phi', math.pi + 0.1),)),
    Experiment('hold', 'axle', 120.0, _hold_program, _fit_hold,
               'k = kt / (M_P g L): the stall torque that holds the body tilted',
               initial=(('phi', math.pi),)),
    Experiment('spin', 'upright', 3.0, _spin_program, _fit_spin,
               'b = kt D / (2 J_Pdelta r^2): the yaw acceleration per differential volt'),
    Experiment('friction', 'held', 40.0, _ramp_program, _fit_friction,
               'viscous, Coulomb and break-away torque of the drive (a slow ramp)'),
)}


# --------------------------------------------------------------------------- checks, runs

def check_rig(name: str, rec: RigRecord) -> None:
    """Refuse (ValueError, one line) a record not taken on the rig ``name`` needs."""
    exp = EXPERIMENTS[name]
    Ts = float(np.median(np.diff(rec.t))) if rec.t.size > 1 else 0.0
    if exp.rig == 'axle':
        world = _mean_wheels(rec) + np.concatenate([[0.0], np.cumsum(rec.gyro[:-1, 1]) * Ts])
        # a constant gyro bias integrates to a ramp: what is left after it is the wheels'
        world = world - np.polyval(np.polyfit(rec.t, world, 1), rec.t)
        moved = float(np.ptp(world))
        swing = float(np.ptp(_mean_wheels(rec)))
        if moved > 0.05 + 0.1 * swing:
            raise ValueError(f'{name}: the robot is not on the stand: its wheels turned '
                             f'{moved:.3g} rad in the world (axle fixed, wheels locked to the '
                             'stand needed; plant_sim stand: axle)')
    elif exp.rig in ('held', 'upright'):
        g = float(np.median(np.linalg.norm(rec.accel, axis=1)))
        pitch = np.arctan2(-rec.accel[:, 0], rec.accel[:, 2])
        worst = float(np.max(np.abs(pitch)))
        rate = float(np.sqrt(np.mean(rec.gyro[:, 1] ** 2)))
        if worst > 0.2 or rate > 0.1 or g < 5.0:
            rig = ('held upright in the air, wheels free (plant_sim held: true)'
                   if exp.rig == 'held' else 'held upright by hand, wheels on the ground '
                   '(plant_sim stand: upright)')
            raise ValueError(f'{name}: the robot is not held: the body pitched to '
                             f'{worst:.2f} rad (pitch rate rms {rate:.2f} rad/s); it must be '
                             f'{rig}')


def run_simulated(name: str, params, *, duration: float | None = None, seed: int = 0,
                  sizing=None, **options) -> RigRecord:
    """Run experiment ``name`` on the simulated robot ``params`` (a plant_sim snapshot).

    ``sizing``: the parameters the user knows (the data sheet's robot) that size the input
    (the spin pulse, the supply limit); default ``params``.
    """
    exp = EXPERIMENTS[name]
    T = exp.duration if duration is None else float(duration)
    p = dict(params)
    p['seed'] = int(seed)
    program = exp.program(dict(p if sizing is None else sizing), T, **options)
    return run_rig(p, exp.rig, program, T, **dict(exp.initial))


def fit_record(name: str, rec: RigRecord, known) -> dict:
    """Check the rig, then fit: ``{'fit': ..., <quantity>: Estimate, ...}``."""
    check_rig(name, rec)
    return EXPERIMENTS[name].fit(rec, known)
