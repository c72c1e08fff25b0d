"""One config path for the ``mip`` tool: read a params file, apply ``--set``, per node.

:func:`load_config` reads a ROS 2 params file as the four nodes would get it and applies
the ``--set KEY=VALUE`` items of the command line; every subcommand, the ROS-free closed
loop and ``mip run --processes`` take their parameters from the resulting
:class:`Config`, so what a node is given is computed in one place.

``--set`` keys (:func:`parse_set`):

- ``KEY``: every node that declares ``KEY`` when it is shared (the robot description --
  ``model``, the physical parameters, ``sensors.*``, ``sensor_rate`` -- and the
  ``cmd_vel`` settings of both controllers); a key that means different things in
  different nodes (``stale_timeout``) must name its node;
- ``NODE.KEY`` or ``NODE:KEY`` (the ROS spelling): that node only, e.g.
  ``plant_sim.pendulum.M_P=12`` changes the simulated robot and not the model the
  controllers were designed on.

Values are YAML and converted to the declared type (``1`` for a double, ``[10, 20, 10,
1]`` for a double array); a misspelled key is refused with the nearest names. No rclpy.
"""
from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import yaml

from mip_control.models.base import PlantModel
from mip_control.models.registry import make_model, model_names, model_parameters
from mip_control.parameters.files import config_path, params_file_sections
from mip_control.parameters.spec import ParameterError, ParamSpec, coerce, defaults
from mip_control.parameters.tables import MODEL, NODE_NAMES, NODE_TABLES

__all__ = ['DEFAULT_CONFIG', 'BUILTIN_PARAMETERS', 'Override', 'Config', 'resolve_config',
           'load_config', 'parse_set', 'node_specs', 'format_value']

DEFAULT_CONFIG = 'mip.yaml'
#: Parameters every rclpy node declares itself.
BUILTIN_PARAMETERS = ('use_sim_time',)


def resolve_config(config: str | Path | None) -> Path:
    """The params file for ``--config``: a path, or a name under the packaged config/."""
    try:
        return config_path(str(config) if config is not None else DEFAULT_CONFIG)
    except FileNotFoundError as exc:
        if config is None:
            raise ParameterError(str(exc)) from None
        return Path(config)              # reading it names it in the error


def node_specs(node: str, model: str) -> dict[str, ParamSpec]:
    """Every parameter ``node`` declares for robot ``model`` (the model group expanded)."""
    out: dict[str, ParamSpec] = {}
    for spec in NODE_TABLES[node]:
        group = model_parameters(model) if spec is MODEL else (spec,)
        for s in group:
            out[s.name] = s
    return out


@dataclass(frozen=True)
class Override:
    """One ``--set`` item resolved: the node it applies to and the converted value."""

    node: str
    name: str
    value: Any
    text: str


def format_value(value: Any) -> str:
    """A converted value as ROS 2 ``-p name:=value`` and YAML read it back (same type)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(format_value(v) for v in value) + ']'
    if isinstance(value, str):
        return yaml.safe_dump(value, default_style="'").strip().removesuffix('...').strip()
    return str(value)


@dataclass
class Config:
    """A params file as the nodes read it, with the ``--set`` overrides applied.

    Attributes
    ----------
    path : Path
    sections : dict
        Flattened sections of the file (:func:`params_file_sections`).
    overrides : list of Override
    """

    path: Path
    sections: dict[str, dict[str, Any]]
    overrides: list[Override] = field(default_factory=list)

    @property
    def source(self) -> str:
        """The file and the ``--set`` items, for messages."""
        items = ' '.join(o.text for o in self.overrides)
        return f'{self.path} with --set {items}' if items else str(self.path)

    def file_params(self, node: str) -> dict[str, Any]:
        """What the file gives ``node``: ``/**`` then its own section."""
        return {**self.sections.get('/**', {}), **self.sections.get(node, {})}

    def model_name(self, node: str) -> str:
        """The ``model`` of ``node`` (file, then overrides); checked against the registry."""
        name = self.file_params(node).get('model')
        for o in self.overrides:
            if o.node == node and o.name == 'model':
                name = o.value
        if name is None:
            raise ParameterError(f"{self.path}: missing parameter 'model' "
                                 f"(one of {', '.join(model_names())})")
        from mip_control.models.registry import model_class
        return model_class(name, str(self.path)).name

    def node_overrides(self, node: str) -> dict[str, Any]:
        """The ``--set`` values that apply to ``node`` (name -> converted value)."""
        return {o.name: o.value for o in self.overrides if o.node == node}

    def node_params(self, node: str) -> dict[str, Any]:
        """The parameter values ``node`` runs with: table defaults, file, ``--set``.

        Every declared parameter is converted to its type (a bad value raises
        :class:`ParameterError` naming the file); file keys the node does not declare
        are left out, as rclpy ignores them.
        """
        specs = node_specs(node, self.model_name(node))
        out = defaults(specs.values())
        for name, value in self.file_params(node).items():
            if name in specs:
                out[name] = coerce(specs[name], value, str(self.path))
        out.update(self.node_overrides(node))
        missing = [s for s in specs.values() if s.required and s.name not in out]
        if missing:
            s = missing[0]
            raise ParameterError(f"{self.path}: missing parameter '{s.name}' "
                                 f'({s.description})')
        return out

    def plant_design_differences(self) -> list[tuple[str, Any, Any]]:
        """``(name, plant value, design value)`` for every robot parameter in which the
        simulated robot (plant_sim) and the controllers' design model
        (balance_controller) differ -- e.g. after ``--set plant_sim.pendulum.M_P=12``."""
        plant, design = self.node_params('plant_sim'), self.node_params('balance_controller')
        names = model_parameters(self.model_name('plant_sim'))
        return [(s.name, plant.get(s.name), design.get(s.name)) for s in names
                if plant.get(s.name) != design.get(s.name)]

    def model(self, node: str = 'balance_controller') -> PlantModel:
        """The model ``node`` builds (the controllers' design model by default)."""
        return make_model(self.node_params(node), self.source)


def _split_key(key: str) -> tuple[str | None, str]:
    if ':' in key:
        node, _, name = key.partition(':')
        return node.strip().strip('/'), name.strip()
    for node in NODE_NAMES:
        if key.startswith(node + '.'):
            return node, key[len(node) + 1:]
    return None, key


def parse_set(items: Sequence[str], config: Config) -> list[Override]:
    """Resolve ``--set KEY=VALUE`` items against the nodes' tables (module docstring).

    Raises
    ------
    ParameterError
        Not ``KEY=VALUE``, an unknown node or key (with the nearest names), an ambiguous
        plain key, or a value that does not convert to the declared type.
    """
    out: list[Override] = []
    tables = {n: node_specs(n, config.model_name(n)) for n in NODE_NAMES}
    for item in items:
        key, sep, text = item.partition('=')
        key = key.strip()
        if not sep or not key:
            raise ParameterError(f'--set: {item!r} is not KEY=VALUE')
        try:
            raw = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ParameterError(f"--set {key}: value {text!r} is not YAML ({exc})") from None
        node, name = _split_key(key)
        if node is not None and node not in tables:
            raise ParameterError(f"--set: unknown node '{node}' in '{key}' (nodes: "
                                 f"{', '.join(NODE_NAMES)})")
        nodes = [node] if node is not None else [n for n in NODE_NAMES if name in tables[n]]
        nodes = [n for n in nodes if name in tables[n]]
        if not nodes:
            raise ParameterError(_unknown(key, node, name, tables))
        if node is None and len({id(tables[n][name]) for n in nodes}) > 1:
            raise ParameterError(
                f"--set: '{name}' means different things in " + ', '.join(nodes) +
                '; name the node: ' + ' or '.join(f'{n}.{name}' for n in nodes))
        for n in nodes:
            out.append(Override(n, name, coerce(tables[n][name], raw, f'--set {key}'), item))
    return out


def _unknown(key, node, name, tables) -> str:
    where = f'a parameter of {node}' if node else 'a parameter of any node'
    pool = (set(tables[node]) if node else
            {k for t in tables.values() for k in t} | {f'{n}.{k}' for n, t in tables.items()
                                                       for k in t})
    near = difflib.get_close_matches(key if node is None else name, sorted(pool), n=3,
                                     cutoff=0.6)
    hint = f"; did you mean {', '.join(near)}?" if near else ''
    return f"--set: unknown parameter '{key}' (not {where}){hint}"


def load_config(config: str | Path | None = None, sets: Sequence[str] = ()) -> Config:
    """Read the params file ``config`` (default the packaged mip.yaml) and apply ``sets``.

    Raises
    ------
    ParameterError
        An unreadable file, or a bad ``--set`` item (see :func:`parse_set`).
    """
    path = resolve_config(config)
    cfg = Config(path, params_file_sections(path))
    if sets:
        overrides = parse_set(list(sets), cfg)
        # a --set model=... changes what the other keys resolve against: resolve again
        cfg.overrides = [o for o in overrides if o.name == 'model']
        cfg.overrides = parse_set(list(sets), cfg)
    return cfg
