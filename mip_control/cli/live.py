"""The live view's options and node, for ``mip run --foxglove`` and ``mip view``.

:func:`add_foxglove_arguments` (the command-line options), :func:`view_options` (the
:class:`~mip_control.view.foxglove_view.FoxgloveView` of a params file) and
:func:`view_node` (the :class:`~mip_control.ros.view_node.ViewNode`, or one line on stderr
when it cannot start). Nothing of the view is imported until it is asked for.
"""
from __future__ import annotations

import argparse
import sys

from mip_control.cli.extras import missing_extra
from mip_control.config import Config

__all__ = ['DEFAULT_HOST', 'DEFAULT_PORT', 'add_foxglove_arguments', 'view_options',
           'view_node']

DEFAULT_HOST = '127.0.0.1'
DEFAULT_PORT = 8765


def add_foxglove_arguments(parser: argparse.ArgumentParser, *, switch: bool) -> None:
    """``--foxglove-port``, ``--foxglove-host`` (and ``--foxglove`` with ``switch``)."""
    if switch:
        parser.add_argument('--foxglove', action='store_true',
                            help='serve a Foxglove live view of the run (and drive from it)')
    parser.add_argument('--foxglove-port', type=int, default=DEFAULT_PORT, metavar='PORT',
                        help=f'port of the Foxglove WebSocket server (default {DEFAULT_PORT}; '
                             '0: any free port)')
    parser.add_argument('--foxglove-host', default=DEFAULT_HOST, metavar='HOST',
                        help=f'address the server listens on (default {DEFAULT_HOST}: this '
                             'machine only)')


def view_options(args, config: Config) -> dict:
    """Keyword arguments of :class:`~mip_control.view.foxglove_view.FoxgloveView` for the
    robot of ``config``; warns on stderr when the server listens beyond this machine."""
    from mip_control.view.foxglove_view import is_loopback
    from mip_control.view.geometry import RobotGeometry
    model = config.model('balance_controller')
    if not is_loopback(args.foxglove_host):
        print(f'mip: warning: the Foxglove server listens on {args.foxglove_host}: anyone '
              'who reaches this machine on that address can watch and drive the robot',
              file=sys.stderr)
    return {'geometry': RobotGeometry.from_model(model), 'limit': model.input_limit,
            'unit': model.input_unit, 'host': args.foxglove_host, 'port': args.foxglove_port}


def view_node(args, config: Config, **kwargs):
    """The :class:`~mip_control.ros.view_node.ViewNode` of these options, or ``None`` with
    one line on stderr when foxglove-sdk is missing or the server cannot listen there."""
    missing = missing_extra('foxglove', 'the live view')
    if missing:
        print(f'mip: error: {missing}', file=sys.stderr)
        return None
    from mip_control.ros.view_node import ViewNode
    stamped = bool(config.node_params('balance_controller')['cmd_vel_stamped'])
    timeouts = tuple(config.node_params(n)['cmd_vel_timeout']
                     for n in ('balance_controller', 'steering_controller'))
    try:
        node = ViewNode(view_options(args, config), stamped=stamped, cmd_vel_timeout=timeouts,
                        **kwargs)
    except RuntimeError as exc:
        print(f'mip: error: Foxglove server on {args.foxglove_host}:{args.foxglove_port}: '
              f'{exc}', file=sys.stderr)
        return None
    from mip_control.parameters.files import config_path
    try:
        layout = config_path('foxglove_layout.json')
    except FileNotFoundError:
        layout = 'mip view --layout OUT.json'
    print(f'foxglove: {node.view.url} (Foxglove: Open connection > Foxglove WebSocket; '
          f'layout: {layout})', flush=True)
    return node
