"""``mip record``: record the project's topics to a rosbag2 bag until Ctrl-C or --duration.

The recording node is :class:`mip_control.ros.recorder.BagRecorder` (imported when the
command runs, so the ``mip`` parser is built without rclpy).
"""
from __future__ import annotations

import argparse
import sys

from mip_control.bags.writer import STORAGES, TOPIC_TYPES, BagWriteError, new_bag_path
from mip_control.cli.arguments import duration_seconds

__all__ = ['add_record_arguments', 'record_main']


def add_record_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mip record`` (``--config`` comes from the CLI's common options)."""
    parser.add_argument('--out', default=None, metavar='DIR',
                        help='directory for the bag (default: runs/); the bag is a new '
                             'subdirectory mip_record_<date>_<time>_<pid>[_N], never overwritten. '
                             'With --repair: write the repaired bag as DIR/<name> and leave '
                             'the original as it is (e.g. on another disk)')
    parser.add_argument('--storage', choices=STORAGES, default='mcap',
                        help='rosbag2 storage plugin (default: mcap)')
    parser.add_argument('--topics', default=None, metavar='T1,T2',
                        help='comma-separated relative topic names (default: the recorded '
                             'topics of docs/interface.md: '
                             f"{', '.join(TOPIC_TYPES)}); name:pkg/msg/Type for others")
    parser.add_argument('--duration', type=duration_seconds, default=None, metavar='SECONDS',
                        help='stop after this long on the node clock: SIM seconds with '
                             'use_sim_time (counted from the first /clock), else wall '
                             'seconds (default: until Ctrl-C or SIGTERM)')
    parser.add_argument('--use-sim-time', action=argparse.BooleanOptionalAction, default=None,
                        help='stamp messages with /clock time (default: use_sim_time of the '
                             'params file, true in the packaged configs)')
    parser.add_argument('--cmd-vel-stamped', action=argparse.BooleanOptionalAction,
                        default=None, help='record cmd_vel as TwistStamped (default: '
                                           'parameter cmd_vel_stamped, false)')
    parser.add_argument('--repair', default=None, metavar='BAG',
                        help='do not record: rewrite BAG, left unclosed by a killed recorder '
                             'or damaged, as a complete bag (summary, footer, metadata.yaml) '
                             'from the messages that read; the original is kept as BAG.orig '
                             '(or left as it is with --out DIR). Exit 1 when the disk has no '
                             'room for the repaired bag, 2 when BAG is complete or unreadable')


def _repair(bag: str, out: str | None) -> int:
    from mip_control.bags.reader import BagError
    from mip_control.bags.repair import NoRoomError, repair_bag
    try:
        report, keep, dest = repair_bag(bag, out)
    except NoRoomError as exc:
        print(f'mip record: error: {exc}', file=sys.stderr)
        return 1
    except BagError as exc:
        print(f'mip record: error: {exc}', file=sys.stderr)
        return 2
    where = (f'the original is {keep}' if keep is not None else
             f'written to {dest}, the original left as it is')
    print(f'mip record: repaired {bag}: {report.line()}; {where}')
    return 0


def record_main(args: argparse.Namespace) -> int:
    """Handler of ``mip record``: record until ``--duration``, Ctrl-C or SIGTERM.

    On a signal it stops spinning, takes the messages already queued, and closes the bag,
    so every message received before the signal is in it; a SIGKILL loses at most the
    last flush period (:data:`mip_control.ros.recorder.FLUSH_PERIOD`). ``--repair BAG``
    rewrites such a bag. When the disk fails (full) it stops and says in one line what the
    bag kept (:class:`mip_control.bags.writer.BagWriteError`). Returns 0; 1: the disk failed
    (full) under the bag or under its repair; 2: bad topics, a bag that cannot be repaired.
    """
    if args.repair is not None:
        return _repair(args.repair, args.out)
    from mip_control.ros.graph import ros_environment
    ros_environment(private_domain=False)
    from rclpy.parameter import Parameter

    from mip_control.config import load_config
    from mip_control.ros.lifecycle import RosSession
    from mip_control.ros.recorder import BagRecorder, parse_topics

    # checked like every params file (a misspelled key refused: mip_control.config)
    cli = ['--ros-args', '--params-file', str(load_config(getattr(args, 'config', None)).path)]
    overrides = []
    if args.use_sim_time is not None:
        overrides.append(Parameter('use_sim_time', value=bool(args.use_sim_time)))
    topics = None if not args.topics else [t for t in args.topics.split(',') if t.strip()]
    try:
        parse_topics(topics)
    except ValueError as exc:
        print(f'mip record: error: {exc}', file=sys.stderr)
        return 2
    path = new_bag_path(args.out or 'runs', 'mip_record')
    with RosSession() as ros:
        try:
            node = BagRecorder(path, storage=args.storage, topics=topics,
                               cmd_vel_stamped=args.cmd_vel_stamped, context=ros.context,
                               cli_args=cli, parameter_overrides=overrides,
                               on_failure=lambda line: None)
        except BagWriteError as exc:
            print(f'mip record: error: {exc}', file=sys.stderr)
            return 1
        ros.add(node)
        sim = bool(node.get_parameter('use_sim_time').value)
        print(f'mip record: {len(node.topics)} topics -> {path} ({args.storage}), '
              f"{'sim' if sim else 'wall'} time; Ctrl-C to stop", flush=True)
        clock = {'t0': None, 'elapsed': 0.0}

        def done() -> bool:
            now = node.get_clock().now().nanoseconds
            if clock['t0'] is None and now > 0:
                clock['t0'] = now
            clock['elapsed'] = 0.0 if clock['t0'] is None else (now - clock['t0']) * 1e-9
            return node.failure is not None or (
                args.duration is not None and clock['elapsed'] >= args.duration)

        def progress(wall: float) -> None:
            print(f"  recorded {node.message_count} messages, {clock['elapsed']:.1f} s",
                  flush=True)
            if sim and clock['t0'] is None and wall > 3.0:
                print('  (use_sim_time is on and no /clock has arrived yet)', flush=True)
        how = 'duration reached'
        try:
            ros.spin_until(done, progress=progress, poll=0.1)
        except KeyboardInterrupt as exc:
            how = f'stopped by {exc}'
        taken = node.drain(ros.executor) if node.failure is None else 0
        node.close()
        if node.failure is not None:
            print(f'mip record: error: {node.failure}', file=sys.stderr)
            return 1
        print(f'mip record: {node.message_count} messages in {path} ({how}; '
              f'{taken} taken from the queues after it)', flush=True)
        for topic, n in node.counts().items():
            print(f'  {topic:<24} {n}')
        if node.dropped_before_clock:
            print(f'  {node.dropped_before_clock} messages dropped before the first /clock '
                  '(more than the recorder holds)')
    return 0
