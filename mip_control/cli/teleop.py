"""``mip teleop``: keyboard teleop in the terminal, or a scripted drive (``--script``).

The node is :class:`mip_control.ros.teleop_node.Teleop`; the key logic
:class:`mip_control.ros.teleop_keys.KeyTeleop`. In a terminal the input is put in raw
mode (restored on exit, also after an error).
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import termios

from mip_control.ros.teleop_keys import (
    DEFAULT_RATE,
    DEFAULT_RELEASE_TIMEOUT,
    DEFAULT_SPEED,
    DEFAULT_TURN,
    KeyTeleop,
    help_text,
    raw_attributes,
)

__all__ = ['add_teleop_arguments', 'teleop_main']


def add_teleop_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mip teleop`` (the CLI adds ``--config``/``--set``, unused here)."""
    parser.add_argument('--rate', type=float, default=DEFAULT_RATE, metavar='HZ',
                        help=f'cmd_vel publication rate (default: {DEFAULT_RATE:g} Hz)')
    parser.add_argument('--release-timeout', type=float, default=DEFAULT_RELEASE_TIMEOUT,
                        metavar='SECONDS',
                        help='a key counts as released after this long without key '
                             'repeats; keep it above the keyboard\'s initial repeat delay '
                             f'(~0.5 s) (default: {DEFAULT_RELEASE_TIMEOUT:g} s)')
    parser.add_argument('--speed', type=float, default=DEFAULT_SPEED, metavar='M_PER_S',
                        help=f'initial linear speed (default: {DEFAULT_SPEED:g} m/s)')
    parser.add_argument('--turn', type=float, default=DEFAULT_TURN, metavar='RAD_PER_S',
                        help=f'initial angular speed (default: {DEFAULT_TURN:g} rad/s)')
    parser.add_argument('--stamped', action='store_true',
                        help='publish geometry_msgs/TwistStamped (frame base_link) instead '
                             'of Twist (controllers: cmd_vel_stamped: true)')
    parser.add_argument('--script', metavar='FILE', default=None,
                        help='scripted drive from a scenario YAML instead of the keyboard; '
                             'exits when it ends')
    parser.add_argument('--use-sim-time', action='store_true',
                        help='node clock from /clock (stamps; --script timing)')
    parser.add_argument('--ros-args', dest='ros_args', nargs=argparse.REMAINDER, default=[],
                        help='the rest of the command line goes to ROS, e.g. '
                             '--ros-args -r __ns:=/robot2')


def _check(args) -> str | None:
    for name in ('rate', 'release_timeout', 'speed', 'turn'):
        value = getattr(args, name)
        if not (value > 0 and value < float('inf')):
            return f"--{name.replace('_', '-')} must be a positive number, got {value}"
    return None


def teleop_main(args: argparse.Namespace) -> int:
    """Handler of ``mip teleop`` (options: :func:`add_teleop_arguments`); exit status."""
    error = _check(args)
    scenario = None
    if error is None and args.script:
        from mip_control.scenario import load_scenario
        try:
            scenario = load_scenario(args.script)
        except ValueError as exc:
            error = str(exc)
    fd = sys.stdin.fileno() if scenario is None else None
    if error is None and fd is not None and not os.isatty(fd):
        error = 'the keyboard teleop needs a terminal on stdin (or use --script FILE)'
    if error is not None:
        print(f'mip teleop: error: {error}', file=sys.stderr)
        return 2

    from mip_control.ros.graph import ros_environment
    ros_environment(private_domain=False)
    from rclpy.executors import ExternalShutdownException
    from rclpy.parameter import Parameter

    from mip_control.parameters.spec import ParameterError
    from mip_control.ros.lifecycle import RosSession
    from mip_control.ros.teleop_node import NODE_NAME, Teleop

    overrides = [Parameter('rate', value=float(args.rate)),
                 Parameter('stamped', value=bool(args.stamped))]
    if args.use_sim_time:
        overrides.append(Parameter('use_sim_time', value=True))
    keys = None if scenario else KeyTeleop(args.speed, args.turn, args.release_timeout)
    saved = None
    code = 0
    try:
        with RosSession([NODE_NAME, '--ros-args', *(args.ros_args or [])],
                        executor='single') as ros:
            node = Teleop(keys=keys, key_fd=fd, scenario=scenario, out=sys.stdout,
                          context=ros.context, parameter_overrides=overrides)
            ros.add(node)
            if fd is not None:
                saved = termios.tcgetattr(fd)
                termios.tcsetattr(fd, termios.TCSADRAIN, raw_attributes(saved))
                node._write(help_text(keys.speed, keys.turn, node.rate, keys.release_timeout,
                                      node.pub.topic_name, node.stamped))
            else:
                node._write(f'mip teleop: scenario {args.script}: {len(scenario.steps)} '
                            f'steps, {scenario.duration:g} s, cmd_vel at {node.rate:g} Hz\n')
            # a closed terminal (SIGHUP) ends the loop like SIGTERM, tty restored below
            hangup = signal.signal(signal.SIGHUP, lambda signum, frame: setattr(node, 'done',
                                                                                 True))
            try:
                ros.spin_until(lambda: node.done, poll=0.1)
            except (KeyboardInterrupt, ExternalShutdownException):
                pass
            finally:
                signal.signal(signal.SIGHUP, hangup)
            code = node.exit_code
            if ros.context.ok():
                node.stop()
            if fd is not None:
                node._write('\r\n')
    except ParameterError as exc:
        print(f'mip teleop: error: {exc}', file=sys.stderr)
        code = 2
    finally:
        if saved is not None:
            termios.tcsetattr(fd, termios.TCSADRAIN, saved)
    return code
