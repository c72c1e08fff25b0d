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

KINDS = ('motor', 'swing', 'hold', 'spin', 'friction')


def add_identify_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mip identify`` (``--config``/``--set`` come from the CLI's common options)."""
    parser.add_argument('bag', nargs='*', default=[], metavar='BAG',
                        help='rosbag2 directory of an experiment: wheel_cmd (volts) and '
                             'joint_states (wheel angles), and imu for every --kind but motor')
    parser.add_argument('--kind', action='append', choices=KINDS, default=None,
                        help='what each BAG holds (one for all, or one per BAG; default '
                             'motor): motor (PRBS, wheels free), swing (free swing on the '
                             'stand), hold (volts holding the body tilted on the stand), spin '
                             '(differential volts, body held upright), friction (slow ramp, '
                             'wheels free)')
    parser.add_argument('--write', default=None, metavar='PARAMS.yaml',
                        help='write a params file of the identified robot (each identified '
                             'value with its interval in a comment) for mip model/run '
                             '--config; the given values (pendulum.M_P from a scale, r, D, '
                             'the motor data sheet) come from --config/--set')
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
    parser.add_argument('--experiment', action='append', nargs='?', const='motor',
                        choices=KINDS, default=None, metavar='NAME',
                        help='first record an experiment on the simulator, in this process '
                             '(repeatable): motor (alone: the default; plant_sim held in the '
                             'air, a PRBS on both wheels), swing, hold (plant_sim stand: axle), '
                             'spin (stand: upright), friction (held in the air, a slow '
                             'voltage ramp: plant_sim.drive.* give the friction to find)')
    parser.add_argument('--duration', type=duration_seconds, default=None, metavar='SECONDS',
                        help='--experiment: sim time to record (default 60 for the motor '
                             "alone, else the experiment's own; with several experiments "
                             'each keeps its own)')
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
    experiments = list(args.experiment or [])
    bags = list(args.bag or [])
    kinds = list(args.kind or [])
    if len(kinds) > 1 and len(kinds) != len(bags):
        return _error(f'give one --kind for all BAGs or one per BAG ({len(kinds)} --kind, '
                      f'{len(bags)} BAG)')
    kinds = kinds * len(bags) if len(kinds) == 1 else (kinds or ['motor'] * len(bags))
    if not experiments and not bags:
        return _error('give a BAG (or --experiment)')
    if not args.write and experiments == ['motor'] and not bags:
        return _motor_main(args, config, None, experiment=True)
    if not args.write and not experiments and kinds == ['motor']:
        return _motor_main(args, config, bags[0], experiment=False)
    from mip_control.cli.identify_robot import robot_main
    return robot_main(args, config, experiments, list(zip(bags, kinds)))


def _error(text: str) -> int:
    print(f'mip identify: error: {text}', file=sys.stderr)
    return 2


def _motor_main(args, config, bag, *, experiment: bool) -> int:
    """The motor alone, as before: ``--experiment`` (PRBS on the held simulator) or a BAG."""
    cfg = config.path
    params = config.node_params('plant_sim')
    input_kind = args.input
    duration = 60.0 if args.duration is None else args.duration
    if experiment:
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
                  f'+-{args.amplitude:g} V every {args.sample_time:g} s, {duration:g} s '
                  f"sim time, {'lockstep' if args.lockstep else 'free-running'}", flush=True)
        try:
            bag = run_experiment(cfg, duration=duration, out=args.out,
                                 sample_time=args.sample_time, amplitude=args.amplitude,
                                 seed=args.seed, lockstep=args.lockstep, rtf=args.rtf,
                                 overrides=ros_overrides(config.node_overrides('plant_sim')),
                                 progress=log)
        except KeyboardInterrupt:
            print('mip identify: interrupted', file=sys.stderr)
            return 130
        finally:
            lock.release()
        experiment_info = {'bag': str(bag), 'duration': duration,
                           'sample_time': args.sample_time, 'amplitude': args.amplitude,
                           'seed': args.seed, 'lockstep': bool(args.lockstep)}
        if input_kind is None:
            input_kind = 'command' if args.lockstep else 'applied'
    try:
        result = identify_bag(bag, params, wheel=args.wheel, method=args.method,
                              input=input_kind or 'command', namespace=args.namespace)
    except ValueError as exc:           # BagError, or a bag without the experiment's topics
        print(f'mip identify: error: {exc}', file=sys.stderr)
        return 2
    if experiment:
        result['experiment'] = experiment_info
    if args.plot:
        result['plot'] = str(plot_identification(args.plot, result))
    if args.json:
        print(json.dumps(jsonable(result), indent=2))
    else:
        sys.stdout.write(format_identification(result))
    return 0
