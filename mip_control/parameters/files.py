"""ROS 2 params files: where the packaged ones are, and what one node reads from a file.

No rclpy: the ``mip`` tool, the ROS-free closed loop and the tests read the same YAML
the nodes get through ``--params-file``, with the same section rules as rcl (``/**``
first, then the node's own section, written ``node``, ``/node`` or ``/**/node``).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping

import yaml

from mip_control.parameters.spec import ParameterError

__all__ = ['PACKAGE_NAME', 'config_path', 'read_params_file', 'params_file_sections',
           'flatten']

PACKAGE_NAME = 'mip_balance'


def config_path(name: str = 'mip.yaml') -> Path:
    """Return the path of a parameter file shipped with mip_balance.

    Parameters
    ----------
    name : str, optional
        A file name under the package's ``config/`` directory (default ``'mip.yaml'``),
        or a path to an existing file, which is returned as it is.

    Returns
    -------
    pathlib.Path
        The first existing candidate, in this order: ``name`` itself;
        ``<prefix>/share/mip_balance/config/<name>`` for each prefix of
        ``AMENT_PREFIX_PATH`` (a colcon build or a ROS 2 install); ``<source
        tree>/config/<name>`` (a pip editable install or a plain checkout).

    Raises
    ------
    FileNotFoundError
        If no candidate exists; the message lists every place looked at.

    Notes
    -----
    This does not use ``ament_index_python`` so that it works without ROS 2.
    """
    given = Path(name).expanduser()
    if given.is_file():
        return given
    candidates = [given]
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / 'share' / PACKAGE_NAME / 'config' / name)
    candidates.append(Path(__file__).resolve().parents[2] / 'config' / name)
    for candidate in candidates[1:]:
        if candidate.is_file():
            return candidate
    looked = ', '.join(str(c) for c in candidates)
    raise FileNotFoundError(f'config file {name!r} not found; looked at: {looked}')


def flatten(tree: Mapping, prefix: str = '') -> dict[str, Any]:
    """Nested mapping to dotted names, as ROS 2 flattens ``ros__parameters``."""
    flat = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def _load(path: Path) -> Mapping:
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        message = ' '.join(str(exc).split())
        raise ParameterError(f'{path}: cannot read params file: {message}') from None
    if not isinstance(doc, Mapping):
        raise ParameterError(f'{path}: not a ROS 2 params file (top level is not a mapping)')
    return doc


def params_file_sections(path: str | Path) -> dict[str, dict[str, Any]]:
    """Every section of a params file, flattened: ``{'/**': {...}, 'plant_sim': {...}}``.

    Node sections are keyed by the bare node name however they are written (``node``,
    ``/node``, ``/**/node``; later spellings merge over earlier ones); a section whose
    node name is a wildcard (``/**/*``, ``/*``) is one of every node's, merged into
    ``/**``.
    """
    path = Path(path)
    doc = _load(path)
    out: dict[str, dict[str, Any]] = {}
    for section, body in doc.items():
        if not isinstance(body, Mapping) or 'ros__parameters' not in body:
            raise ParameterError(f"{path}: section '{section}' has no 'ros__parameters'")
        key = str(section).rsplit('/', 1)[-1]
        key = '/**' if key in ('*', '**') else key
        out.setdefault(key, {}).update(flatten(body['ros__parameters'] or {}))
    return out


def read_params_file(path: str | Path, node: str | None = None) -> dict[str, Any]:
    """The parameters one node would get from a params file.

    Parameters
    ----------
    path : str or Path
        ROS 2 params file (``/**:`` and ``<node>:`` sections with ``ros__parameters``).
    node : str, optional
        Node name whose section is merged over ``/**``; ``None`` gives ``/**`` only.

    Returns
    -------
    dict
        Flat mapping from dotted parameter name to value.

    Raises
    ------
    ParameterError
        An unreadable file, a YAML error or a section without ``ros__parameters``.
    """
    sections = params_file_sections(path)
    flat = dict(sections.get('/**', {}))
    if node is not None:
        flat.update(sections.get(node, {}))
    return flat
