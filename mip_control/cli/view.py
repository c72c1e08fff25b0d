"""``mip view``: the Foxglove live view beside a running graph.

It joins the graph on ``ROS_DOMAIN_ID`` (and ``--namespace``) and serves the channels of
:mod:`mip_control.view.foxglove_view` until Ctrl-C (``mip run --foxglove`` adds the same
node to its own process: :mod:`mip_control.cli.live`). ``mip view --layout OUT``
writes the Foxglove layout (:mod:`mip_control.view.layout`) and exits.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mip_control.cli.extras import missing_extra
from mip_control.cli.live import add_foxglove_arguments, view_node
from mip_control.config import load_config

__all__ = ['add_view_arguments', 'view_main']


def add_view_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mip view``."""
    add_foxglove_arguments(parser, switch=False)
    parser.add_argument('--namespace', default='', metavar='NS',
                        help='namespace of the robot to view (e.g. /robot2)')
    parser.add_argument('--layout', default=None, metavar='OUT.json',
                        help='write the Foxglove layout (3D view, plots, teleop) and exit')


def view_main(args) -> int:
    """Handler of ``mip view``: 0 after Ctrl-C, 2 when the server cannot start."""
    missing = missing_extra('foxglove', 'mip view --layout' if args.layout else 'mip view')
    if missing:
        print(f'mip view: error: {missing}', file=sys.stderr)
        return 2
    if args.layout:
        from mip_control.view.layout import layout_json
        Path(args.layout).write_text(layout_json())
        print(f'layout: {args.layout}')
        return 0
    from rclpy.executors import ExternalShutdownException

    from mip_control.ros.graph import ros_environment
    from mip_control.ros.lifecycle import RosSession
    ros_environment(private_domain=False)
    config = load_config(args.config, args.set)
    with RosSession() as ros:
        kw = {'context': ros.context}
        if args.namespace:
            kw['namespace'] = args.namespace
        node = view_node(args, config, **kw)
        if node is None:
            return 2
        ros.add(node)
        try:
            ros.spin()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
    return 0
