"""argparse ``type=`` functions shared by the ``mip`` subcommands (no rclpy).

A refused value makes argparse print its usual single line
(``mip run: error: argument --duration: ...``) and exit with status 2.
"""
from __future__ import annotations

import argparse
import math

__all__ = ['duration_seconds', 'add_config_arguments']


def duration_seconds(text: str) -> float:
    """A duration in seconds: a finite number greater than zero (``nan``, ``inf``, ``0``,
    negative values are refused)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number of seconds') from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(
            f'{text!r}: a duration must be a finite number of seconds greater than 0')
    return value


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    """``--config`` and ``--set``, which every subcommand takes."""
    parser.add_argument('--config', metavar='PATH', default=None,
                        help='ROS 2 params file, or a name under the packaged config/ '
                             '(default: the packaged config/mip.yaml)')
    parser.add_argument('--set', metavar='KEY=VALUE', action='append', default=[],
                        help='override one parameter, e.g. --set pendulum.J_P=0.61 '
                             '(repeatable; VALUE is parsed as YAML)')
