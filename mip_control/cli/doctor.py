"""The ``mip doctor`` subcommand: check a live robot driver against the package's conventions.

Joins the caller's graph (``ROS_DOMAIN_ID`` as set, the namespace of ``--namespace``),
listens to ``imu`` and ``joint_states`` for ``--duration`` s with the robot held upright
and still, then asks for a tilt by hand, or with ``--active`` (after a confirmation
unless ``--yes``) pulses each wheel in turn, wheels off the ground. Prints one line per
check, ``ok`` or ``FAIL`` with what is wrong and the fix (:mod:`mip_control.ros.doctor_probe`,
:mod:`mip_control.analysis.doctor_checks`); ``--json`` prints every check with its number
and verdict. Exit status 0 only when no check failed; 1 when one did; 2 for bad input.
"""
from __future__ import annotations

import argparse
import json
import sys

from mip_control.cli.arguments import duration_seconds

__all__ = ['add_doctor_arguments', 'doctor_main', 'run_checks']


def add_doctor_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mip doctor`` (``--config``/``--set`` come from the common options)."""
    parser.add_argument('--namespace', default='', metavar='NS',
                        help="the robot's namespace (its topics NS/imu, NS/joint_states, "
                             'NS/wheel_cmd)')
    parser.add_argument('--duration', type=duration_seconds, default=2.0, metavar='SECONDS',
                        help='seconds at rest, held upright, to listen (default 2)')
    parser.add_argument('--active', action='store_true',
                        help='also pulse each wheel in turn (wheels off the ground): the '
                             'named wheel moves, forward counts positive, dead time, speed '
                             'per volt')
    parser.add_argument('--yes', action='store_true',
                        help='--active without asking for confirmation')
    parser.add_argument('--json', action='store_true',
                        help='machine-readable output: every check, its number, its verdict')


def run_checks(settings, *, context=None, prompt=None) -> dict:
    """Run the probe in a session of its own (or on ``context``); the report dict."""
    from mip_control.ros.doctor_probe import DoctorNode, run_doctor
    from mip_control.ros.lifecycle import RosSession
    with RosSession(context=context, signals=context is None) as ros:
        node = DoctorNode(settings.namespace, context=ros.context)
        ros.add(node)
        report = run_doctor(ros, node, settings, prompt)
    report['settings'] = {'sensor_rate': settings.sensor_rate, 'volts': settings.volts,
                          'unit': settings.unit, 'delay_margin_ms': settings.delay_margin_ms,
                          'namespace': settings.namespace, 'active': settings.active}
    return report


def _confirm(text: str) -> bool:
    print(text, flush=True)
    try:
        answer = input('continue? [y/N] ')
    except EOFError:
        return False
    return answer.strip().lower() in ('y', 'yes')


def doctor_main(args: argparse.Namespace) -> int:
    """Handler of ``mip doctor``; returns the exit status."""
    from mip_control.config import load_config
    from mip_control.ros.doctor_probe import ACTIVE_PROMPT, PULSE_TIME, doctor_settings
    from mip_control.ros.graph import ros_environment
    config = load_config(args.config, args.set)
    ros_environment(private_domain=False)           # the robot's graph, not a new one
    s = doctor_settings(config, args.duration, args.active, args.namespace)
    if args.active and not args.yes:
        if not _confirm(ACTIVE_PROMPT.format(volts=s.volts, unit=s.unit, time=PULSE_TIME)):
            print('mip doctor: not confirmed; nothing sent', file=sys.stderr)
            return 2
    quiet = args.json

    def prompt(phase: str, text: str) -> None:
        if not quiet:
            print(f'mip doctor: {text}', flush=True)
    if not quiet:
        print(f'mip doctor: listening {args.duration:g} s, robot held upright and still'
              + (f' (namespace {args.namespace})' if args.namespace else ''), flush=True)
    try:
        report = run_checks(s, prompt=prompt)
    except KeyboardInterrupt:
        print('mip doctor: interrupted', file=sys.stderr)
        return 130
    checks = report['checks']
    failed = [c for c in checks if c.ok is False]
    if args.json:
        print(json.dumps({'ok': not failed, 'use_sim_time': report['use_sim_time'],
                          'settings': report['settings'],
                          'checks': [c.as_dict() for c in checks]}, indent=2))
    else:
        for c in checks:
            print(c.line())
        passed = sum(c.ok is True for c in checks)
        print(f"mip doctor: {passed} of {len(checks)} checks passed"
              f"{'' if not failed else f', {len(failed)} FAILED'} (time base: "
              f"{'sim time' if report['use_sim_time'] else 'wall clock'})")
    return 1 if failed else 0
