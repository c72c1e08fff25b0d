"""ROS 2 params files: where the packaged ones are, and what one node reads from a file.

No rclpy: the ``mip`` tool, the ROS-free closed loop and the tests read the same YAML
the nodes get through ``--params-file``, with the same section rules as rcl (``/**``
first, then the node's own section, written ``node``, ``/node`` or ``/**/node``).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any, Mapping

import yaml

from mip_control.parameters.spec import ParameterError

__all__ = ['PACKAGE_NAME', 'config_dirs', 'config_path', 'read_params_file', 'params_file_sections',
           'flatten']

PACKAGE_NAME = 'mip_balance'


def config_dirs() -> list[Path]:
    """Where the packaged config files may be, in the order :func:`config_path` looks.

    1. ``<source tree>/config``: a checkout, a pip editable install or a colcon
       ``--symlink-install`` (the tree that holds this module and the package's
       ``package.xml``);
    2. ``<prefix>/share/mip_balance/config`` of the installation this module was imported
       from (``<prefix>/lib/pythonX.Y/site-packages/mip_control``): a plain ``pip
       install``, ``--user`` or ``--prefix``, a colcon install, a Debian package;
    3. ``sys.prefix/share/mip_balance/config`` (the running environment's);
    4. ``<prefix>/share/mip_balance/config`` of every prefix of the ament index
       (``AMENT_PREFIX_PATH``: a sourced ROS 2 install or colcon workspace), the prefixes
       ``ament_index_python`` searches.
    """
    here = Path(__file__).resolve()
    source = here.parents[2]
    dirs = []
    if (source / 'package.xml').is_file() and (source / 'config').is_dir():
        dirs.append(source / 'config')
    share = Path('share') / PACKAGE_NAME / 'config'
    site = here.parents[2]
    if site.parent.name.startswith('python') and site.parent.parent.name in ('lib', 'lib64'):
        dirs.append(site.parents[2] / share)
    dirs.append(Path(sys.prefix) / share)
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / share)
    unique = []
    for d in dirs:
        if d not in unique:
            unique.append(d)
    return unique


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
        ``name`` itself if it is a file, else ``<dir>/<name>`` for the first of
        :func:`config_dirs` that has it.

    Raises
    ------
    FileNotFoundError
        If no candidate exists; the message lists every place looked at.

    Notes
    -----
    This does not use ``ament_index_python`` so that it works without ROS 2; it reads
    the same ``AMENT_PREFIX_PATH``.
    """
    given = Path(name).expanduser()
    if given.is_file():
        return given
    candidates = [d / name for d in config_dirs()]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    looked = ', '.join(str(c) for c in [given, *candidates])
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


#: libyaml's parser where PyYAML has it (its wheels do): the same safe documents, parsed
#: about ten times faster than by the pure-Python parser (every ``mip`` command and test
#: reads the packaged files)
_SAFE_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def _load(path: Path) -> Mapping:
    try:
        doc = yaml.load(path.read_text(), Loader=_SAFE_LOADER)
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
