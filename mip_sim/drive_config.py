"""The parameters of the non-ideal drive and their checks (no rclpy).

What the parameters mean and how the plant uses them: :mod:`mip_sim.drive`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from mip_control.parameters.spec import ParameterError

__all__ = ['DRIVE_KEYS', 'DriveConfig', 'drive_config']

#: The plant_sim parameters of the non-ideal drive (all off by default).
DRIVE_KEYS = ('drive.coulomb_torque', 'drive.breakaway_torque', 'drive.backlash',
              'battery.capacity',
              'battery.full_voltage', 'battery.empty_voltage', 'battery.internal_resistance',
              'battery.initial_charge', 'driver.pwm_bits', 'driver.deadzone')


@dataclass
class DriveConfig:
    """The drive's parameters, floats (one robot) or ``(N,)`` arrays (one value a robot)."""

    coulomb: Any
    breakaway: Any
    capacity: Any
    full_voltage: Any
    empty_voltage: Any
    internal_resistance: Any
    initial_charge: Any
    pwm_bits: Any
    backlash: Any = 0.0
    deadzone: Any = 0.0

    @property
    def dead(self) -> bool:
        """Some robot's driver has a deadzone."""
        return bool(np.any(np.asarray(self.deadzone) > 0))

    @property
    def gear(self) -> bool:
        """Some robot has gear backlash."""
        return bool(np.any(np.asarray(self.backlash) > 0))

    @property
    def friction(self) -> bool:
        """Some robot has friction."""
        return bool(np.any(np.asarray(self.breakaway) > 0))

    @property
    def battery(self) -> bool:
        """Some robot has a battery."""
        return bool(np.any(np.asarray(self.capacity) > 0))

    @property
    def pwm(self) -> bool:
        """Some robot has a quantised PWM."""
        return bool(np.any(np.asarray(self.pwm_bits) > 0))


def _check_one(p: Mapping[str, Any], model, source: str) -> None:
    """Refuse the drive parameters of one snapshot that cannot hold together (one line)."""
    tc, ts = p['drive.coulomb_torque'], p['drive.breakaway_torque']
    if 0 < ts < tc:
        raise ParameterError(f"{source}: parameter 'drive.breakaway_torque' ({ts:g} N m) must "
                             f"be >= 'drive.coulomb_torque' ({tc:g} N m), or 0 (= Coulomb)")
    if p['battery.capacity'] > 0:
        if model.input_unit != 'V':
            raise ParameterError(f"{source}: parameter 'battery.capacity' applies to a "
                                 f"voltage-driven model; model {model.name!r} is driven by "
                                 f"{model.input_unit} (set battery.capacity: 0)")
        full, empty = p['battery.full_voltage'], p['battery.empty_voltage']
        if empty >= full:
            raise ParameterError(f"{source}: parameter 'battery.empty_voltage' ({empty:g} V) "
                                 f"must be below 'battery.full_voltage' ({full:g} V)")
    if p['driver.pwm_bits'] > 0 and model.input_unit != 'V':
        raise ParameterError(f"{source}: parameter 'driver.pwm_bits' applies to a "
                             f"voltage-driven model; model {model.name!r} is driven by "
                             f"{model.input_unit} (set driver.pwm_bits: 0)")
    dz = p.get('driver.deadzone', 0.0)
    if not (dz >= 0.0 and np.isfinite(dz)):
        raise ParameterError(f"{source}: parameter 'driver.deadzone' must be >= 0 V, got {dz!r}")
    if dz > 0 and model.input_unit != 'V':
        raise ParameterError(f"{source}: parameter 'driver.deadzone' applies to a "
                             f"voltage-driven model; model {model.name!r} is driven by "
                             f"{model.input_unit} (set driver.deadzone: 0)")
    if dz >= model.input_limit:
        raise ParameterError(f"{source}: parameter 'driver.deadzone' ({dz:g} V) must be "
                             f"below the actuator limit ({model.input_limit:g} V)")


def drive_config(params, model, source: str = 'plant_sim') -> DriveConfig | None:
    """The drive of one plant_sim snapshot or of ``N`` (``None`` when all is off).

    Raises :class:`~mip_control.parameters.spec.ParameterError` (one line) for a
    break-away torque below the Coulomb torque, an empty voltage not below the full one,
    or a battery or PWM on a model that is not voltage-driven.
    """
    one = isinstance(params, Mapping)
    snaps: Sequence[Mapping[str, Any]] = [params] if one else list(params)
    for k, p in enumerate(snaps):
        _check_one(p, model, source if one else f'{source} (robot {k})')

    def value(key, f=float):
        vals = [f(p[key]) for p in snaps]
        return vals[0] if one else np.array(vals, float)

    coulomb = value('drive.coulomb_torque')
    breakaway = [max(float(p['drive.breakaway_torque']), float(p['drive.coulomb_torque']))
                 for p in snaps]
    cfg = DriveConfig(coulomb, breakaway[0] if one else np.array(breakaway),
                      value('battery.capacity'), value('battery.full_voltage'),
                      value('battery.empty_voltage'), value('battery.internal_resistance'),
                      value('battery.initial_charge'), value('driver.pwm_bits'),
                      value('drive.backlash'),
                      value('driver.deadzone') if all('driver.deadzone' in p for p in snaps)
                      else 0.0)
    if not (cfg.friction or cfg.battery or cfg.pwm or cfg.gear or cfg.dead):
        return None
    return cfg
