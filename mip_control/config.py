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
1]`` for a double array); a misspelled key is refused with the nearest names.

The params file itself is checked as the nodes would read it (:func:`check_sections`,
also run by every node at start-up, :func:`mip_control.ros.lifecycle.run_node`): rclpy
ignores a key no node declares, so a misspelled one would leave its node on the default.

- A key under a node's section must be one that node declares (its table, the physical
  parameters of the model it reads, rclpy's own :data:`BUILTIN_PARAMETERS`).
- A key under ``/**`` (or another wildcard section, ``/**/*``) must be declared by at
  least one node of the package, each with the model it reads.
- A section must name a node of the package (:data:`~mip_control.parameters.tables.
  PACKAGE_NODES`), or be so far from every one of their names that it is another
  package's node in a shared file (``/**/teleop_twist_keyboard``): a name that close
  (:data:`SECTION_CUTOFF`) to one of ours is a misspelling and refused; any other is left
  to its node with a warning (:class:`ParamsFileWarning`).

Every refusal is one :class:`ParameterError` naming the file, the section and the key,
with the nearest names. No rclpy.
"""
from __future__ import annotations

import difflib
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import yaml

from mip_control.models.base import PlantModel
from mip_control.models.registry import make_model, model_names, model_parameters
from mip_control.parameters.files import PACKAGE_NAME, config_path, params_file_sections
from mip_control.parameters.spec import ParameterError, ParamSpec, coerce, defaults
from mip_control.parameters.tables import (
    MODEL,
    NODE_NAMES,
    NODE_TABLES,
    PACKAGE_NODES,
    uses_model,
)

__all__ = ['DEFAULT_CONFIG', 'BUILTIN_PARAMETERS', 'SECTION_CUTOFF', 'ParamsFileWarning',
           'Override', 'Config', 'resolve_config', 'load_config', 'parse_set', 'node_specs',
           'check_sections', 'format_value']

DEFAULT_CONFIG = 'mip.yaml'
#: Parameters every rclpy node declares itself (rclpy's Node and its TimeSource).
BUILTIN_PARAMETERS = ('use_sim_time', 'start_type_description_service')
#: A section name at least this similar (difflib ratio) to one of the package's nodes is
#: a misspelling of it (``balance_controler``: 0.97); below, another package's node
#: (``controller_manager`` against ``balance_controller``: 0.61).
SECTION_CUTOFF = 0.8


class ParamsFileWarning(UserWarning):
    """A params file section for a node of another package (left to that node)."""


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
        return repr(value) if math.isfinite(value) else ('.inf' if value > 0 else '-.inf')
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


def _declared(node: str, sections: dict[str, dict[str, Any]]) -> tuple[set[str], str | None]:
    """What ``node`` declares reading ``sections``, and the model it reads (``None``: not
    one of the registry; then every model's parameters count, the node refuses the
    model itself)."""
    table = PACKAGE_NODES[node]
    names = set(BUILTIN_PARAMETERS) | {s.name for s in table}
    if not uses_model(table):
        return names, None
    model = {**sections.get('/**', {}), **sections.get(node, {})}.get('model')
    known = model if isinstance(model, str) and model in model_names() else None
    for m in [known] if known else model_names():
        names.update(s.name for s in model_parameters(m))
    return names, known


def _nearest(word: str, pool) -> str:
    near = difflib.get_close_matches(word, sorted(pool), n=3, cutoff=0.6)
    return f"; did you mean {', '.join(near)}?" if near else ''


def _other_model(key: str, models) -> str:
    """``'; <key> is a parameter of model X'`` for a model not among ``models``."""
    owners = [m for m in model_names() if m not in models
              and any(s.name == key for s in model_parameters(m))]
    return (f"; '{key}' is a parameter of model {' or '.join(repr(m) for m in owners)}"
            if owners else '')


def check_sections(sections: dict[str, dict[str, Any]], source: str) -> list[str]:
    """Refuse what no node of mip_balance would read from a params file (module doc).

    Parameters
    ----------
    sections : dict
        :func:`~mip_control.parameters.files.params_file_sections` of the file (of every
        file a node is given, merged).
    source : str
        The file, for the messages.

    Returns
    -------
    list of str
        One line per section left to another package's node.

    Raises
    ------
    ParameterError
        A misspelled section, a key its node does not declare, a ``/**`` key no node
        declares: one line with the nearest names.
    """
    declared = {n: _declared(n, sections) for n in PACKAGE_NODES}
    notes = []
    for section, body in sections.items():
        if section == '/**':
            pool = set().union(*(names for names, _ in declared.values()))
            models = {m for _, m in declared.values()}
            for key in body:
                if key not in pool:
                    hint = _other_model(key, models) or _nearest(key, pool)
                    raise ParameterError(
                        f"{source}: unknown parameter '{key}' under '/**' (no node of "
                        f'{PACKAGE_NAME} declares it){hint}')
            continue
        if section not in PACKAGE_NODES:
            near = difflib.get_close_matches(section, PACKAGE_NODES, n=1, cutoff=SECTION_CUTOFF)
            if near:
                raise ParameterError(f"{source}: section '{section}' names no node of "
                                     f'{PACKAGE_NAME}; did you mean {near[0]}?')
            notes.append(f"{source}: section '{section}' names no node of {PACKAGE_NAME}: "
                         "left to that node (another package's)")
            continue
        names, model = declared[section]
        for key in body:
            if key not in names:
                with_model = f" with model '{model}'" if model else ''
                hint = _other_model(key, {model}) or _nearest(key, names)
                raise ParameterError(
                    f"{source}: unknown parameter '{key}' in section '{section}' (not a "
                    f'parameter of {section}{with_model}){hint}')
    return notes


def load_config(config: str | Path | None = None, sets: Sequence[str] = ()) -> Config:
    """Read the params file ``config`` (default the packaged mip.yaml) and apply ``sets``.

    Raises
    ------
    ParameterError
        An unreadable file, a key or section no node reads (:func:`check_sections`; a
        section of another package's node is a :class:`ParamsFileWarning`), or a bad
        ``--set`` item (see :func:`parse_set`).
    """
    path = resolve_config(config)
    cfg = Config(path, params_file_sections(path))
    for note in check_sections(cfg.sections, str(path)):
        warnings.warn(note, ParamsFileWarning, stacklevel=2)
    if sets:
        overrides = parse_set(list(sets), cfg)
        # a --set model=... changes what the other keys resolve against: resolve again
        cfg.overrides = [o for o in overrides if o.name == 'model']
        cfg.overrides = parse_set(list(sets), cfg)
    return cfg
