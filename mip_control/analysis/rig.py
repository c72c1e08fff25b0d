"""An identification experiment on the simulated robot without ROS: rig, input, record.

The pure plant and sensors of plant_sim (:class:`~mip_sim.simulator.Simulator`) in one of
its rig modes -- ``held`` (body held in the air, wheels free), ``stand: axle`` or ``stand:
upright`` (:mod:`mip_sim.stand`) -- or free, driven in lockstep by an input program:
at each sample ``t_k`` the program sees the measurement and returns the volts (or
torques) held over ``[t_k, t_{k+1})``, as a driver answering each ``joint_states``
would. The record is what a bag of ``wheel_cmd``, ``joint_states`` and ``imu`` holds
(:class:`RigRecord`). No rclpy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from mip_sim.simulator import Simulator

__all__ = ['RigRecord', 'RIG_MODES', 'rig_params', 'run_rig']

#: rig name -> plant_sim overrides (pitch at start for the stand's hanging body)
RIG_MODES = {
    'held': {'held': True, 'stand': ''},
    'axle': {'held': False, 'stand': 'axle'},
    'upright': {'held': False, 'stand': 'upright'},
    'free': {'held': False, 'stand': ''},
}


@dataclass
class RigRecord:
    """Samples of an experiment: ``t`` (n,), ``u`` (n, 2) the input held from each sample
    to the next, ``wheel_pos`` (n, 2) chassis-relative encoder angles (rad), ``gyro`` and
    ``accel`` (n, 3) in ``base_link``, and the rig it ran on."""

    t: np.ndarray
    u: np.ndarray
    wheel_pos: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    rig: str
    encoder_step: float


def rig_params(params: Mapping[str, Any], rig: str, **initial) -> dict:
    """A plant_sim snapshot for ``rig`` (:data:`RIG_MODES`): no command timeout, no ground
    for a hanging body, ``initial`` as ``initial_state.*`` values."""
    if rig not in RIG_MODES:
        raise ValueError(f"rig must be one of {', '.join(RIG_MODES)}, got {rig!r}")
    p = dict(params)
    p.update(RIG_MODES[rig])
    p['command_timeout'] = 0.0
    if rig == 'axle':
        p['ground_pitch_limit'] = 10.0
    for k, v in initial.items():
        p[f'initial_state.{k}'] = float(v)
    return p


def run_rig(params: Mapping[str, Any], rig: str, program: Callable, duration: float,
            **initial) -> RigRecord:
    """Run ``program`` on the simulated robot on ``rig`` for ``duration`` s of sim time.

    Parameters
    ----------
    params : mapping
        plant_sim snapshot (the robot: physical parameters, sensors, seed).
    rig : str
        :data:`RIG_MODES` key.
    program : callable
        ``program(k, t, wheel_pos, gyro) -> (left, right)`` at each sample; ``None`` ends
        the record there (the experiment is done before ``duration``).
    initial : float
        ``initial_state.*`` values (e.g. ``phi=math.pi + 0.1`` for a release).
    """
    sim = Simulator(rig_params(params, rig, **initial))
    n = int(round(duration / (sim.plant.period_ns * 1e-9))) + 1
    t = np.empty(n)
    u = np.empty((n, 2))
    pos = np.empty((n, 2))
    gyro = np.empty((n, 3))
    acc = np.empty((n, 3))
    for k in range(n):
        m = sim.sample()
        t[k] = m.t_ns * 1e-9
        pos[k], gyro[k], acc[k] = m.wheel_pos, m.gyro, m.accel
        cmd = program(k, t[k], pos[:k + 1], gyro[:k + 1])
        if cmd is None:
            n = k
            break
        u[k] = cmd
        sim.plant.set_command((float(u[k, 0]), float(u[k, 1])))
        sim.plant.step_control_period()
    ticks = float(params.get('sensors.encoder_ticks_per_rev', 0.0))
    t, u, pos, gyro, acc = t[:n], u[:n], pos[:n], gyro[:n], acc[:n]
    return RigRecord(t, u, pos, gyro, acc, rig, 2 * math.pi / ticks if ticks > 0 else 0.0)
