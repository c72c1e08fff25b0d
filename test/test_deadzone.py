"""The motor driver's deadzone (``driver.deadzone``, mip_sim/drive.py ``Drive.deliver``).

Oracle: the held wheel of document 000 eq. (4.14), ``w' = a w + b V``, whose steady speed
is ``-b V / a``: a request below the deadzone leaves the wheel exactly at rest, one at or
above it turns the wheel at the ideal plant's speed for that same request (not shifted).
"""
from __future__ import annotations

import numpy as np
import pytest

from mip_control.config import load_config
from mip_control.models.registry import make_model
from mip_control.parameters.files import read_params_file
from mip_control.parameters.spec import ParameterError, by_name, coerce, defaults
from mip_control.parameters.tables import DRIVE
from mip_sim.closed_loop import ClosedLoop
from mip_sim.drive import drive_config
from mip_sim.integrator import Plant

RATE, PHYSICS = 200.0, 1000.0


def _model(repo_root, name='mip.yaml'):
    return make_model(read_params_file(repo_root / 'config' / name))


def _held(model, deadzone):
    cfg = drive_config({**defaults(DRIVE), 'driver.deadzone': deadzone}, model)
    return Plant(model, PHYSICS, RATE, command_timeout=0.0, held=True, drive=cfg)


def _left_speed(model, state):
    return (state[1] - 0.5 * model.track * state[5]) / model.wheel_radius


def _hold(plant, u, seconds):
    for _ in range(int(seconds * RATE)):
        plant.set_command((u, u))
        plant.step_control_period()
    return _left_speed(plant.model, plant.state)


@pytest.mark.slow
def test_below_the_deadzone_nothing_above_it_as_asked(repo_root):
    model = _model(repo_root)
    dz = 0.1 * model.input_limit
    a, b = model.held_wheel_dynamics()
    below = _held(model, dz)
    assert _hold(below, 0.99 * dz, 2.0) == 0.0                  # exactly at rest
    assert below.drive.applied == (0.0, 0.0)
    u = 1.5 * dz
    above = _held(model, dz)
    w = _hold(above, u, 5.0)
    assert w == pytest.approx(-b * u / a, rel=1e-4)             # the full u, not u - dz
    assert w != pytest.approx(-b * (u - dz) / a, rel=0.1)
    ideal = Plant(model, PHYSICS, RATE, command_timeout=0.0, held=True)
    assert w == _hold(ideal, u, 5.0)                            # the ideal plant, bit for bit
    reverse = _held(model, dz)
    assert _hold(reverse, -u, 5.0) == pytest.approx(b * u / a, rel=1e-4)


def test_batch_of_deadzones_is_each_robots_own(repo_root):
    model = _model(repo_root)
    lim = model.input_limit
    dzs = [0.0, 0.05 * lim, 0.2 * lim]
    u = 0.1 * lim
    batch = Plant([model] * 3, PHYSICS, RATE, command_timeout=0.0,
                  initial_state=np.zeros((3, 8)),
                  drive=drive_config([{**defaults(DRIVE), 'driver.deadzone': d} for d in dzs],
                                     model))
    batch.set_command((np.full(3, u), np.full(3, u)))
    batch.step_control_period()
    left = batch.drive.applied[0]
    assert list(left) == [u, u, 0.0]


@pytest.mark.parametrize('values, config, message', [
    ({'driver.deadzone': 0.5}, 'twsbt.yaml', 'voltage-driven'),
    ({'driver.deadzone': 1e3}, 'mip.yaml', 'below the actuator limit'),
])
def test_bad_deadzone_refused_in_one_line(repo_root, values, config, message):
    model = _model(repo_root, config)
    with pytest.raises(ParameterError, match=message) as info:
        drive_config({**defaults(DRIVE), **values}, model)
    assert '\n' not in str(info.value) and 'driver.deadzone' in str(info.value)
    cfg = load_config(repo_root / 'config' / config)
    with pytest.raises(ParameterError, match=message):
        ClosedLoop.from_config(cfg, overrides={'plant_sim': values})
    with pytest.raises(ParameterError, match=r'driver\.deadzone'):
        coerce(by_name(DRIVE)['driver.deadzone'], -0.1, 'plant_sim')
