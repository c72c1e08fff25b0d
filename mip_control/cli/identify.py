"""The ``mip identify`` subcommand: options and handler (rclpy only with ``--experiment``)."""
from __future__ import annotations

import argparse
import json
import sys

from mip_control.cli.arguments import duration_seconds
from mip_control.identify.report import (
    format_identification,
    identify_bag,
    jsonable,
    plot_identification,
)

__all__ = ['add_identify_arguments', 'identify_main']


def add_identify_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mip identify`` (``--config``/``--set`` come from the CLI's common options)."""
    parser.add_argument('bag', nargs='?', default=None, metavar='BAG',
                        help='rosbag2 directory with wheel_cmd (volts) and joint_states '
                             '(wheel angles) of a PRBS experiment, wheels free')
    parser.add_argument('--json', action='store_true', help='machine-readable output')
    parser.add_argument('--plot', default=None, metavar='OUT.png',
                        help='figure as Fig. 4.3: measured vs predicted angle and speed')
    parser.add_argument('--wheel', choices=('left', 'right', 'both'), default='both',
                        help="fit one wheel, or 'both': each wheel and both pooled "
                             '(default)')
    parser.add_argument('--method', choices=('pem', 'arx'), default='pem',
                        help='pem: output-error prediction error method (default); arx: '
                             'linear equation-error fit only')
    parser.add_argument('--input', choices=('command', 'applied'), default=None,
                        help='command: wheel_cmd held at each joint_states stamp (default '
                             'for a BAG); applied: the effort plant_sim reports in '
                             'joint_states')
    parser.add_argument('--namespace', default='', metavar='NS',
                        help='robot namespace the topics were recorded under')
    parser.add_argument('--experiment', action='store_true',
                        help='first record an experiment: plant_sim held in the air '
                             '(held: true), a PRBS on both wheels, in this process')
    parser.add_argument('--duration', type=duration_seconds, default=60.0, metavar='SECONDS',
                        help='--experiment: sim time to record (default 60)')
    parser.add_argument('--out', default='runs', metavar='DIR',
                        help='--experiment: directory for the bag (default runs/)')
    parser.add_argument('--sample-time', type=float, default=0.04, metavar='SECONDS',
                        help='--experiment: PRBS bit time (default 0.04 s as in section 4.2)')
    parser.add_argument('--amplitude', type=float, default=6.0, metavar='VOLTS',
                        help='--experiment: PRBS levels +-VOLTS (default 6)')
    parser.add_argument('--seed', type=int, default=0,
                        help='--experiment: PRBS seed (default 0)')
    parser.add_argument('--lockstep', action=argparse.BooleanOptionalAction, default=True,
                        help='--experiment: plant advances on each command (default); '
                             '--no-lockstep: free-running plant, PRBS on a sim-time timer')
    parser.add_argument('--rtf', type=float, default=0.0, metavar='FACTOR',
                        help='--experiment: real-time factor (default 0: as fast as possible)')


def identify_main(args: argparse.Namespace) -> int:
    """Handler of ``mip identify``; returns the exit status (2: bad input)."""
    from mip_control.config import load_config
    config = load_config(getattr(args, 'config', None), getattr(args, 'set', None) or ())
    cfg = config.path
    params = config.node_params('plant_sim')
    experiment = None
    bag = args.bag
    input_kind = args.input
    if args.experiment:
        if params.get('model') != 'mip':
            print(f"mip identify: error: --experiment needs the voltage-driven model 'mip' "
                  f"(config {cfg} has model {params.get('model')!r})", file=sys.stderr)
            return 2
        from mip_control.ros.graph import ros_environment, ros_overrides
        from mip_control.ros.identify_experiment import run_experiment
        from mip_control.ros.run_lock import claim_run
        try:
            lock = claim_run(pick_domain=ros_environment())
        except RuntimeError as exc:
            print(f'mip identify: error: {exc}', file=sys.stderr)
            return 2
        log = None if args.json else print
        if log:
            print(f'mip identify: experiment, plant_sim held (wheels free), PRBS '
                  f'+-{args.amplitude:g} V every {args.sample_time:g} s, {args.duration:g} s '
                  f"sim time, {'lockstep' if args.lockstep else 'free-running'}", flush=True)
        try:
            bag = run_experiment(cfg, duration=args.duration, out=args.out,
                                 sample_time=args.sample_time, amplitude=args.amplitude,
                                 seed=args.seed, lockstep=args.lockstep, rtf=args.rtf,
                                 overrides=ros_overrides(config.node_overrides('plant_sim')),
                                 progress=log)
        except KeyboardInterrupt:
            print('mip identify: interrupted', file=sys.stderr)
            return 130
        finally:
            lock.release()
        experiment = {'bag': str(bag), 'duration': args.duration,
                      'sample_time': args.sample_time, 'amplitude': args.amplitude,
                      'seed': args.seed, 'lockstep': bool(args.lockstep)}
        if input_kind is None:
            input_kind = 'command' if args.lockstep else 'applied'
    if bag is None:
        print('mip identify: error: give a BAG (or --experiment)', file=sys.stderr)
        return 2
    try:
        result = identify_bag(bag, params, wheel=args.wheel, method=args.method,
                              input=input_kind or 'command', namespace=args.namespace)
    except ValueError as exc:           # BagError, or a bag without the experiment's topics
        print(f'mip identify: error: {exc}', file=sys.stderr)
        return 2
    if experiment is not None:
        result['experiment'] = experiment
    if args.plot:
        result['plot'] = str(plot_identification(args.plot, result))
    if args.json:
        print(json.dumps(jsonable(result), indent=2))
    else:
        sys.stdout.write(format_identification(result))
    return 0
