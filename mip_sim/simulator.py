"""The simulated robot of plant_sim, or ``N`` of them: plant and sensors built in one place.

:class:`Simulator` turns a plant_sim parameter snapshot (one robot) or a sequence of them
(``N`` robots in one array computation, each its own physical parameters, sensors, noise
seed, initial state and push duration) into a :class:`~mip_sim.integrator.Plant` and its
:class:`~mip_sim.sensors.Sensors`; the plant_sim node (:mod:`mip_sim.plant_sim`), the
ROS-free closed loop (:mod:`mip_sim.closed_loop`) and the sweeps build it here. No rclpy.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from mip_control.models.registry import make_model
from mip_control.models.sensors import SensorConfig
from mip_control.parameters.spec import ParameterError
from mip_control.parameters.tables import STATE8_NAMES
from mip_sim.drive import drive_config
from mip_sim.ground import attach_ground, check_ground
from mip_sim.integrator import Plant
from mip_sim.sensors import Measurement, Sensors, check_lowpass
from mip_sim.stand import StandPlant

__all__ = ['Simulator', 'initial_state', 'check_plant', 'COMMON_PLANT_KEYS']

#: plant_sim parameters every robot of a batch shares (the time base and contact model).
COMMON_PLANT_KEYS = ('model', 'physics_rate', 'sensor_rate', 'command_timeout',
                     'ground_pitch_limit', 'held', 'stand')


def check_plant(params, model, source: str = 'plant_sim') -> None:
    """Refuse, in one line (:class:`ParameterError`), the plant_sim values that no
    parameter's own range catches: the ground the robot cannot stand on
    (:func:`~mip_sim.ground.check_ground`) and the IMU's low-pass corners
    (:func:`~mip_sim.sensors.check_lowpass`); ``model`` the snapshot's plant model."""
    check_ground(params, model, source)
    check_lowpass(params, source)


def initial_state(params) -> np.ndarray:
    """The 8-wide plant state of the ``initial_state.*`` parameters of a snapshot, or
    ``(N, 8)`` of a sequence of them."""
    if not isinstance(params, Mapping):
        return np.array([initial_state(p) for p in params])
    return np.array([params[f'initial_state.{n}'] for n in STATE8_NAMES], float)


class Simulator:
    """Plant and sensors of one plant_sim snapshot, or of one snapshot per robot.

    Parameters
    ----------
    params : mapping, or a sequence of ``N`` mappings
        plant_sim snapshots (every key of its table); for ``N`` robots the keys of
        :data:`COMMON_PLANT_KEYS` must agree.
    """

    def __init__(self, params: Mapping[str, Any] | Sequence[Mapping[str, Any]]):
        one = isinstance(params, Mapping)
        snaps = [params] if one else list(params)
        if not snaps:
            raise ValueError('a batch needs at least one robot')
        for key in COMMON_PLANT_KEYS:
            if len({repr(p[key]) for p in snaps}) > 1:
                raise ValueError(f"plant_sim '{key}' must be the same for every robot of a "
                                 'batch')
        p = snaps[0]
        if p['held'] and p.get('stand'):
            raise ParameterError(f"plant_sim: held and stand {p['stand']!r} exclude each other")
        if p['held'] and not one:
            raise ValueError('a batch has no held body (plant_sim held: false)')
        models = [make_model(q, 'plant_sim' if one else f'plant_sim (robot {k})')
                  for k, q in enumerate(snaps)]
        for k, (q, m) in enumerate(zip(snaps, models)):
            check_plant(q, m, 'plant_sim' if one else f'plant_sim (robot {k})')

        def each(key, default=None):
            return p.get(key, default) if one else [q.get(key, default) for q in snaps]
        drive = drive_config(p if one else snaps, models[0])
        stand = p.get('stand', '')
        if stand and drive is not None:
            raise ParameterError(
                f"plant_sim: the stand '{stand}' with the non-ideal drive (friction, backlash, "
                'battery, PWM) is not modelled; set stand: \'\' or the drive.*, battery.* and '
                'driver.* parameters to their defaults')
        args = (models[0] if one else models, p['physics_rate'], p['sensor_rate'],
                p['command_timeout'], p['ground_pitch_limit'], each('disturbance_duration'),
                initial_state(params))
        # a rig (mip_sim.stand) holds the robot off the slope and its traction limit
        self.plant = StandPlant(*args, stand=stand) if stand else attach_ground(
            Plant(*args, held=p['held'], drive=drive), each('ground.slope', 0.0),
            each('ground.grip', math.inf))
        model = self.model = self.plant.model
        configs = [SensorConfig.from_params(q) for q in snaps]
        self.sensors = Sensors(configs[0] if one else configs, model.wheel_radius, model.track,
                               model.gravity, self.plant.period_ns * 1e-9, each('seed'),
                               slope=0.0 if p['held'] or p.get('stand') else
                               each('ground.slope', 0.0))

    def sample(self) -> Measurement:
        """The sensors' sample of the plant now (a held body: the IMU sees it at rest while
        ``x`` and ``delta`` carry the spinning wheels' angles)."""
        p = self.plant
        body, wheels = None, p.state
        if p.held:
            body = p.state.copy()
            body[..., [1, 3, 5]] = 0.0
        elif p.ground is not None and p.ground.wheel is not None:
            # the encoders read the wheels, which may slip: s, s' for x, x'
            body, wheels = p.state, p.state.copy()
            wheels[..., 0], wheels[..., 1] = p.ground.wheel
        return self.sensors.sample(p.t_ns, wheels, p.accel, imu_state=body)

    def reset(self, state) -> None:
        """The plant to ``state`` (sim time running on), the sensors' history forgotten."""
        self.plant.reset(state)
        self.sensors.reset_history()
