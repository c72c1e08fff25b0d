"""``mip run``: the whole closed loop in one command, with a scripted teleop and a summary.

The graph itself is :func:`mip_control.ros.graph.run_graph`; this command parses the
options, prints the progress, the summary and where the bag, plot and animation went.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mip_control.cli.arguments import duration_seconds
from mip_control.cli.extras import missing_extra
from mip_control.cli.live import add_foxglove_arguments
from mip_control.config import Config, format_value

__all__ = ['add_run_arguments', 'run_main']


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``mip run`` (besides ``--config`` and ``--set``)."""
    parser.add_argument('--duration', type=duration_seconds, default=None, metavar='SECONDS',
                        help='simulated time to run, finite and > 0 (default: the '
                             'scenario length)')
    parser.add_argument('--scenario', default=None, metavar='FILE',
                        help='teleop scenario file (default: hold, drive forward, turn, '
                             'stop)')
    parser.add_argument('--lockstep', action=argparse.BooleanOptionalAction, default=True,
                        help='advance the plant only after the wheel command of the '
                             'current stamp arrived (default: lockstep)')
    parser.add_argument('--rtf', type=float, default=None, metavar='FACTOR',
                        help='real-time factor for pacing, 0 = as fast as possible '
                             '(default: 0 with --lockstep, 1 with --no-lockstep: free-running '
                             'as fast as possible would leave the controllers behind the '
                             'plant)')
    parser.add_argument('--processes', action='store_true',
                        help='one process per node instead of all nodes in one process')
    parser.add_argument('--executor', choices=('events', 'single'), default='events',
                        help='rclpy executor for the in-process run (default: events)')
    parser.add_argument('--out', default=None, metavar='DIR',
                        help='output directory for the bag and its plot (default runs/)')
    parser.add_argument('--no-record', action='store_true',
                        help='do not record a bag')
    parser.add_argument('--seed', type=int, default=0,
                        help='random seed of the sensor noise (default: 0)')
    parser.add_argument('--namespace', default='', metavar='NS',
                        help='run the robot in this ROS namespace (its own /NS/clock), e.g. '
                             'a second robot beside a first on the same ROS_DOMAIN_ID')
    parser.add_argument('--animate', action='store_true',
                        help='also write an animation of the run (GIF) next to the plot '
                             '(with --no-record: a new name in --out)')
    add_foxglove_arguments(parser, switch=True)


def _animate(args, config: Config, bag_path, truth, command, model) -> Path:
    """The run's animation: ``<bag>.gif`` next to the plot, or a new name in ``--out``."""
    from mip_control.analysis.animate import animate_run
    from mip_control.bags.writer import new_bag_path
    from mip_control.view.geometry import RobotGeometry
    if bag_path is None:
        bag_path = new_bag_path(args.out or 'runs', f'mip_run_{model.name}')
    path = bag_path.with_name(bag_path.name + '.gif')
    animate_run(path, RobotGeometry.from_model(model), truth, command,
                title=f'mip run: {model.name}, {config.path.name}')
    return path


class _ViewFailed(Exception):
    """The live view could not start (its line is already printed)."""


def run_main(args, config: Config) -> int:
    """Handler of ``mip run`` (see ``mip run --help``); ``config`` is already loaded."""
    missing = missing_extra('foxglove', 'mip run --foxglove') if args.foxglove else None
    if missing:                                  # before anything starts
        print(f'mip run: error: {missing}', file=sys.stderr)
        return 2
    from mip_control.ros.graph import RunInterrupted, RunOptions, ros_environment, run_graph
    from mip_control.scenario import load_scenario
    from mip_sim.simulator import check_plant
    chosen_domain = ros_environment()
    try:
        model = config.model('balance_controller')
        plant = config.node_params('plant_sim')      # refuse a bad plant value here
        check_plant(plant, config.model('plant_sim'), config.source)
        scenario = load_scenario(args.scenario)
    except ValueError as exc:
        print(f'mip run: error: {exc}', file=sys.stderr)
        return 2
    differences = config.plant_design_differences()
    if differences:
        print('mip run: the simulated robot differs from the design model in: ' + '; '.join(
            f'{name} plant {format_value(p)}, design {format_value(d)}'
            for name, p, d in differences))
    duration = scenario.duration if args.duration is None else args.duration
    if duration <= 0:
        print(f'mip run: error: {scenario.source}: the scenario takes no time (only instant '
              'steps); give --duration SECONDS', file=sys.stderr)
        return 2
    # lockstep: as fast as the loop allows; free-running: real time (as fast as possible
    # without lockstep would leave the controllers behind the plant)
    rtf = (0.0 if args.lockstep else 1.0) if args.rtf is None else args.rtf
    options = RunOptions(duration, lockstep=args.lockstep, rtf=rtf, seed=args.seed,
                         processes=args.processes, executor=args.executor,
                         namespace=args.namespace,
                         record_dir=None if args.no_record else (args.out or 'runs'))
    add_view = None
    if args.foxglove:
        from mip_control.cli.live import view_node

        def add_view(context, director):
            view = view_node(args, config, context=context, drive=director.take_command,
                             subscribe=False)
            if view is None:
                raise _ViewFailed
            return view

    def warn(line: str) -> None:
        print(f'mip run: error: {line}; the run goes on without recording', file=sys.stderr,
              flush=True)
    try:
        result = run_graph(config, scenario, options, chosen_domain=chosen_domain,
                           add_view=add_view, progress=print, warn=warn)
    except _ViewFailed:
        return 2
    except RunInterrupted as exc:
        where = f'; the bag {exc.bag} is closed with what arrived' if exc.bag else ''
        print(f'mip run: interrupted{where}', file=sys.stderr)
        return 130
    except RuntimeError as exc:          # another robot in the way, or a node process died
        print(f'mip run: error: {exc}', file=sys.stderr)
        return 2
    written = print_result(args, config, model, result, differences)
    return 0 if written and result.recording_failure is None else 1


def print_result(args, config: Config, model, result, differences=()) -> bool:
    """The summary of a run, then its bag, plot and animation (written here); False if
    the disk would not take the plot or the animation (said in one line each)."""
    from mip_control.analysis.metrics import format_summary
    print('summary:')
    print(format_summary(result.metrics))
    for name, p, d in differences:
        print(f'  {"plant " + name:<26} {format_value(p):>10} (design {format_value(d)})')
    latency = result.loop_latency_ms
    if latency:
        print(f"  {'loop latency p50/p99/max':<30} {latency['p50']:.3f} / "
              f"{latency['p99']:.3f} / {latency['max']:.3f} ms (a sample out to its "
              'wheel_cmd back, wall time, the last 60 s)')
    ok = True
    if result.bag is not None:
        from mip_control.analysis.plotting import plot_run
        kept = (' kept before the disk failed' if result.recording_failure is not None
                else '')
        print(f'bag:  {result.bag} ({result.messages} messages{kept}, MCAP)')
        try:
            png = plot_run(result.bag.with_name(result.bag.name + '.png'), result.truth,
                           result.estimate, result.command, result.wheel,
                           limit=model.input_limit, unit=model.input_unit,
                           title=f'mip run: {model.name}, {config.path.name}')
            print(f'plot: {png}\nagain from the bag: mip analyze {result.bag} --plot {png}')
        except OSError as exc:
            print(f'mip run: error: the plot was not written: {exc}', file=sys.stderr)
            ok = False
    if args.animate:
        try:
            path = _animate(args, config, result.bag, result.truth, result.command, model)
            print(f'animation: {path}')
        except OSError as exc:
            print(f'mip run: error: the animation was not written: {exc}', file=sys.stderr)
            ok = False
    return ok
