"""The MPC's cost at the control rate, one robot and a batch (no ROS).

:func:`mpc_solve_times`: the wall time of every OSQP solve (what a period costs on top
of the LQR when a constraint binds) in the ROS-free closed loop
(:class:`mip_sim.closed_loop.ClosedLoop`) with ``balance.law: mpc``, on a run that makes
the constraints bind: the robot starts at 0.2 rad (beyond the MIP's soft lean bound),
is pushed forward and back (hard enough to saturate the input), then drives the 0.5 m/s
step. :func:`mpc_batch_cost`: robot-steps per second of a batch (a
:class:`mip_sim.closed_loop.ClosedLoop` of N robots) under the same pushes, MPC against
LQR.
"""
from __future__ import annotations

import time

import numpy as np

__all__ = ['PUSH', 'mpc_scenario', 'mpc_solve_times', 'mpc_batch_cost']

#: Push force (N, for ``disturbance_duration``) per model: saturates the input, and the
#: LQR then leans beyond the soft bound (0.22 against 0.15 rad, 0.086 against 0.06 rad).
PUSH = {'mip': 120.0, 'twsbt': 600.0}


def mpc_scenario(force: float) -> list[dict]:
    """Arm, 2 s, a push forward, 2 s, a push back, 2 s, then 3 s at 0.5 m/s."""
    return [{'arm': True}, {'duration': 2.0}, {'push': [force, 0.0, 0.0]}, {'duration': 2.0},
            {'push': [-force, 0.0, 0.0]}, {'duration': 2.0}, {'duration': 3.0, 'linear': 0.5}]


def _overrides(law: str) -> dict:
    return {'balance_controller': {'balance.law': law}, 'plant_sim': {'initial_state.phi': 0.2}}


def mpc_solve_times(config, seconds: float = 9.0) -> dict:
    """Solve times of the MPC in the closed loop of the module docstring.

    Returns ``mpc_solve_p50_us``, ``mpc_solve_p99_us``, ``mpc_solve_max_us`` (over the
    periods that solved), ``mpc_solves``, ``mpc_fallbacks`` and ``mpc_periods``.
    """
    from mip_control.scenario import Scenario
    from mip_sim.closed_loop import ClosedLoop

    loop = ClosedLoop.from_config(config, overrides=_overrides('mpc'), record=False)
    law = loop.balance.law
    law.timing = []
    force = PUSH.get(config.model_name('plant_sim'), PUSH['mip'])
    loop.run(seconds, Scenario(mpc_scenario(force)))
    us = np.asarray(law.timing, float) * 1e-3
    nan = float('nan')
    return {'mpc_solve_p50_us': float(np.percentile(us, 50)) if us.size else nan,
            'mpc_solve_p99_us': float(np.percentile(us, 99)) if us.size else nan,
            'mpc_solve_max_us': float(us.max()) if us.size else nan,
            'mpc_solves': int(law.solves), 'mpc_fallbacks': int(law.fallbacks),
            'mpc_periods': int(round(seconds / loop.balance.dt))}


def mpc_batch_cost(config, robots: int = 64, seconds: float = 6.0) -> dict:
    """Robot-steps per second of a batch, ``lqr`` and ``mpc``: robot ``k`` pushed with
    ``k / robots`` of :data:`PUSH` (so a share of the batch has binding constraints at a
    time), with the fraction of robot-periods that solved a QP."""
    from mip_control.scenario import Scenario
    from mip_sim.closed_loop import ClosedLoop

    force = PUSH.get(config.model_name('plant_sim'), PUSH['mip'])
    pushes = [(force * k / robots, 0.0, 0.0) for k in range(robots)]
    out = {'robots': robots}
    for law in ('lqr', 'mpc'):
        batch = ClosedLoop.from_config(config, robots, overrides=_overrides(law),
                                       record=False)
        start = time.perf_counter()
        batch.run(seconds, Scenario(mpc_scenario(1.0)[:4]), pushes=pushes)
        wall = time.perf_counter() - start
        periods = round(seconds / batch.balance.dt)
        out[f'{law}_msteps'] = robots * periods / wall * 1e-6
        if law == 'mpc':
            out['solved_share'] = float(np.sum(batch.balance.law.solves)) / (robots * periods)
            out['fallbacks'] = int(np.sum(batch.balance.law.fallbacks))
    return out
