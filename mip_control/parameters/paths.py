"""Locate the packaged parameter files, whether installed by colcon or pip (no rclpy)."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ['PACKAGE_NAME', 'config_path']

PACKAGE_NAME = 'mip_balance'


def config_path(name: str = 'mip.yaml') -> Path:
    """
    Return the path of a parameter file shipped with mip_balance.

    Parameters
    ----------
    name : str, optional
        A file name under the package's ``config/`` directory (default
        ``'mip.yaml'``), or a path to an existing file, which is returned as
        it is.

    Returns
    -------
    pathlib.Path
        The first existing candidate, in this order:

        1. ``name`` itself, if it names an existing file;
        2. ``<prefix>/share/mip_balance/config/<name>`` for each prefix in
           the ``AMENT_PREFIX_PATH`` environment variable, in order (a colcon
           build or a ROS 2 install);
        3. ``<source tree>/config/<name>``, next to this package (a pip
           editable install or a plain checkout).

    Raises
    ------
    FileNotFoundError
        If no candidate exists; the message lists every place looked at.

    Notes
    -----
    This does not use ``ament_index_python`` so that it works without any
    ROS 2 installation.
    """
    given = Path(name).expanduser()
    if given.is_file():
        return given
    candidates = [given]
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            candidates.append(
                Path(prefix) / 'share' / PACKAGE_NAME / 'config' / name)
    candidates.append(Path(__file__).resolve().parents[2] / 'config' / name)
    for candidate in candidates[1:]:
        if candidate.is_file():
            return candidate
    looked = ', '.join(str(c) for c in candidates)
    raise FileNotFoundError(
        f'config file {name!r} not found; looked at: {looked}')
