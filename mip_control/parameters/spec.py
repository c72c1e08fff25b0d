"""Physical parameter schema, ROS 2 params-file loading and validation (no rclpy).

One schema serves the nodes (which declare every entry with a ``ParameterDescriptor``)
and the command-line tools (which read the same YAML file directly), so a bad value is
refused with the same message everywhere.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

__all__ = [
    'ParameterError', 'ParamSpec', 'MODEL_NAMES', 'SCHEMAS', 'COMMON_SCHEMA',
    'read_params_file', 'validate', 'model_schema', 'apply_overrides', 'SensorConfig',
]

MODEL_NAMES = ('mip', 'twsbt')


class ParameterError(ValueError):
    """A parameter is missing, of the wrong type or out of its physical range."""


@dataclass(frozen=True)
class ParamSpec:
    """One physical parameter: name (dotted, as in the params file), meaning and range.

    Parameters
    ----------
    name : str
        Dotted parameter name, e.g. ``'pendulum.M_P'``.
    description : str
        Meaning, symbol and source (table or equation), with the SI unit.
    low, high : float
        Closed range of admissible values (``high`` may be ``inf``).
    positive : bool
        If true the value must be strictly greater than ``low`` (masses, lengths...).
    kind : type
        ``float`` or ``str``.
    """

    name: str
    description: str
    low: float = -math.inf
    high: float = math.inf
    positive: bool = False
    kind: type = float
    default: Any = None
    choices: tuple[str, ...] = ()


def _pos(name, description, high=math.inf, default=None):
    return ParamSpec(name, description, 0.0, high, True, float, default)


def _frac(name, description):
    return ParamSpec(name, description + ' (fraction, 0 < eta <= 1)', 0.0, 1.0, True)


COMMON_SCHEMA = (
    ParamSpec('model', "dynamic model: 'mip' (document 000) or 'twsbt' (document 003)",
              kind=str),
    _pos('actuator.limit', 'actuator saturation per wheel: supply voltage (V) for the mip '
         'model, motor torque (N m) for the twsbt model'),
)

MIP_SCHEMA = COMMON_SCHEMA + (
    _pos('pendulum.g', 'g, gravity constant (m/s^2), Table 4.1'),
    _pos('pendulum.r', 'r, wheel radius (m), Table 4.1'),
    _pos('pendulum.M_W', 'M_W, mass of one wheel (kg), Table 4.1'),
    _pos('pendulum.M_P', 'M_P, mass of the pendulum (body) (kg), Table 4.1'),
    _pos('pendulum.J_W', 'J_W, wheel moment of inertia (kg m^2), Table 4.1'),
    _pos('pendulum.J_P', 'J_P, body moment of inertia about the pitch axis (kg m^2), '
         'Table 4.1'),
    _pos('pendulum.J_P_delta', 'J_Pdelta, body moment of inertia about the yaw axis '
         '(kg m^2), Table 4.1'),
    _pos('pendulum.L', 'L, wheel axis to centre of gravity (m), Table 4.1'),
    _pos('pendulum.D', 'D, lateral distance between the wheel contact patches (m), '
         'Table 4.1'),
    _pos('motor.K_m', 'K_m, motor torque constant (N m/A), Table 4.2'),
    _pos('motor.K_e', 'K_e, back-emf constant (V s/rad), Table 4.2'),
    _pos('motor.R_a', 'R_a, armature resistance (ohm), Table 4.2'),
    _frac('motor.eta_m', 'eta_m, motor efficiency, Table 4.2'),
    _pos('motor.J_m', 'J_m, motor rotor moment of inertia (kg m^2), Table 4.2'),
    ParamSpec('motor.B_eq', 'B_eq, viscous damping at the output (N m s/rad), eq. (4.13); '
              'not in the tables (assumption)', 0.0, math.inf, default=0.0),
    _frac('gear.eta_g', 'eta_g, gearbox efficiency, Table 4.3'),
    _pos('gear.K_g', 'K_g, gear ratio n2/n1, Table 4.3'),
    ParamSpec('reaction_torque', "sign of the motor reaction on the body: 'document' applies "
              "-(C_WL + C_WR) in the document's angle as printed in (4.27); 'physical' the "
              'opposite, as a stator fixed to the body requires (document 003, eq. 16)',
              kind=str, default='document', choices=('document', 'physical')),
)

TWSBT_SCHEMA = COMMON_SCHEMA + (
    _pos('g', 'g, gravity constant (m/s^2)'),
    _pos('rider.m_P', 'm_P, mass of the rider (kg), document 003 section "stability"'),
    _pos('rider.height', 'rider height 2L (m): a cylinder of height 2L, eq. (9)'),
    _pos('rider.J_theta_P', 'J_thetaP, rider inertia about the pitch axis (kg m^2), eq. (9)'),
    _pos('rider.J_delta_P', 'J_deltaP, rider inertia about the yaw axis (kg m^2), eq. (10)'),
    _pos('wheel.r', 'r, wheel radius (m)'),
    _pos('wheel.m_w', 'm_w, mass of one wheel (kg)'),
    _pos('wheel.J_w', 'J_w, wheel inertia about its axle (kg m^2)'),
    _pos('wheel.D', 'D, distance between the wheels (m)'),
    _pos('drive.rho', 'rho, reduction ratio wheel/motor rotation (rho < 1 for a reduction)'),
    _pos('drive.J_m', 'J_m, motor rotor inertia (kg m^2), eq. (12)'),
    ParamSpec('drive.psi', 'psi, viscous friction coefficient at the motor (N m s/rad), '
              'eq. (6)', 0.0, math.inf),
)

SCHEMAS = {'mip': MIP_SCHEMA, 'twsbt': TWSBT_SCHEMA}


def model_schema(model: str, source: str = 'parameters') -> tuple[ParamSpec, ...]:
    """Return the schema of ``model``; raise :class:`ParameterError` for an unknown name."""
    if not isinstance(model, str) or model not in SCHEMAS:
        raise ParameterError(
            f"{source}: parameter 'model' = {model!r} is not a known model "
            f"(choose one of {', '.join(MODEL_NAMES)})")
    return SCHEMAS[model]


def _flatten(tree: Mapping, prefix: str = '') -> dict[str, Any]:
    flat = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(_flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def read_params_file(path: str | Path, node: str | None = None) -> dict[str, Any]:
    """Read a ROS 2 params file and return the parameters one node would get.

    Parameters
    ----------
    path : str or Path
        ROS 2 params file (``/**:`` and ``<node>:`` sections with ``ros__parameters``).
    node : str, optional
        Node name whose section (``node``, ``/node`` or ``/**/node``) is merged over
        ``/**``. ``None`` merges only ``/**``.

    Returns
    -------
    dict
        Flat mapping from dotted parameter name to value.
    """
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ParameterError(f'{path}: cannot read params file: {exc}') from None
    if not isinstance(doc, Mapping):
        raise ParameterError(f'{path}: not a ROS 2 params file (top level is not a mapping)')
    flat: dict[str, Any] = {}
    # '/**' first, then the node's own section however it is written ('/**/node' also
    # matches the node under any namespace, as rcl does)
    sections = ['/**'] + ([] if node is None else [node, f'/{node}', f'/**/{node}'])
    for section in sections:
        if section not in doc:
            continue
        body = doc[section]
        if not isinstance(body, Mapping) or 'ros__parameters' not in body:
            raise ParameterError(f"{path}: section '{section}' has no 'ros__parameters'")
        flat.update(_flatten(body['ros__parameters'] or {}))
    return flat


def apply_overrides(params: Mapping[str, Any], overrides: list[str],
                    source: str = '--set') -> dict[str, Any]:
    """Apply ``KEY=VALUE`` overrides (values parsed as YAML scalars)."""
    out = dict(params)
    for item in overrides:
        key, sep, text = item.partition('=')
        if not sep or not key:
            raise ParameterError(f'{source}: {item!r} is not KEY=VALUE')
        out[key.strip()] = yaml.safe_load(text)
    return out


def _check(spec: ParamSpec, value: Any, source: str) -> Any:
    where = f"{source}: parameter '{spec.name}'"
    if spec.kind is str:
        if not isinstance(value, str):
            raise ParameterError(f'{where} must be a string, got {value!r}')
        if spec.choices and value not in spec.choices:
            raise ParameterError(f"{where} = {value!r} is not one of {', '.join(spec.choices)}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f'{where} must be a number, got {value!r} '
                             f'({type(value).__name__})')
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(f'{where} must be finite, got {value}')
    if spec.positive and not value > spec.low:
        raise ParameterError(f'{where} must be > {spec.low:g}, got {value:g} '
                             f'({spec.description})')
    if value < spec.low or value > spec.high:
        raise ParameterError(f'{where} = {value:g} is outside [{spec.low:g}, '
                             f'{spec.high:g}] ({spec.description})')
    return value


def validate(params: Mapping[str, Any], source: str = 'parameters') -> dict[str, Any]:
    """Check the physical parameters of the selected model.

    Parameters
    ----------
    params : mapping
        Flat dotted-name parameters (as from :func:`read_params_file`).
    source : str
        Where the values came from (file name), used in the error message.

    Returns
    -------
    dict
        The model's parameters only, numbers as ``float``.

    Raises
    ------
    ParameterError
        One message naming the first bad parameter and ``source``.
    """
    if 'model' not in params:
        raise ParameterError(f"{source}: missing parameter 'model' "
                             f"(one of {', '.join(MODEL_NAMES)})")
    schema = model_schema(params['model'], source)
    out = {}
    for spec in schema:
        if spec.name not in params:
            if spec.default is not None:
                out[spec.name] = spec.default
                continue
            raise ParameterError(f"{source}: missing parameter '{spec.name}' "
                                 f"({spec.description})")
        out[spec.name] = _check(spec, params[spec.name], source)
    return out


@dataclass
class SensorConfig:
    """Sensor settings (the ``sensors.*`` parameter group).

    Attributes
    ----------
    imu_height : float
        IMU height above the wheel axis along body z (m).
    gyro_noise_std, accel_noise_std : float
        White noise standard deviation per sample (rad/s, m/s^2), every axis.
    gyro_bias, accel_bias : sequence of 3 floats
        Constant bias per body axis (rad/s, m/s^2).
    gyro_bias_random_walk : float
        Bias random walk (rad/s per sqrt(s)); 0 keeps the bias constant.
    encoder_ticks_per_rev : float
        Encoder resolution at the wheel (counts per wheel revolution); 0 = no quantisation.
    latency : float
        Measurement delay (s), rounded to whole sample periods.
    """

    imu_height: float = 0.1
    gyro_noise_std: float = 0.002
    accel_noise_std: float = 0.03
    gyro_bias: Sequence[float] = (0.0, 0.0, 0.0)
    accel_bias: Sequence[float] = (0.0, 0.0, 0.0)
    gyro_bias_random_walk: float = 0.0
    encoder_ticks_per_rev: float = 4096.0
    latency: float = 0.0
