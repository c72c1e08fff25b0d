"""``mip analyze BAG``: the metrics of a recorded run (:mod:`mip_control.analysis.runs`),
its plot and animation, and document 000 section 4.5 (``--validate``)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mip_control.analysis.runs import (
    analyze_run,
    design_delay_margins,
    format_analysis,
    jsonable,
    load_run,
)
from mip_control.bags import reader

__all__ = ['add_analyze_arguments', 'analyze_main']


def add_analyze_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mip analyze`` (``--config``/``--set`` come from the CLI's common options)."""
    parser.add_argument('bag', nargs='?', default=None, metavar='BAG',
                        help='rosbag2 directory (optional with --validate)')
    parser.add_argument('--json', action='store_true', help='machine-readable output')
    parser.add_argument('--plot', default=None, metavar='OUT.png',
                        help='write a figure of the run (pitch, speed, yaw rate with '
                             'references, wheel commands with the limit, estimate vs truth); '
                             'without BAG, the --validate figure')
    parser.add_argument('--animate', default=None, metavar='OUT.gif',
                        help='write an animation of the run: side view (body, wheels, lean '
                             'angle) and top view (path, heading); .gif, or .mp4 with '
                             'imageio-ffmpeg')
    parser.add_argument('--speed', type=float, default=1.0, metavar='FACTOR',
                        help='playback speed of --animate (default 1: real time)')
    parser.add_argument('--validate', action='store_true',
                        help="document 000 section 4.5: zero-input responses about the "
                             "hanging point, nonlinear vs linear (figure: OUT_validation.png "
                             "next to --plot, or --plot itself without BAG)")
    parser.add_argument('--limit', type=float, default=None, metavar='U',
                        help='actuator limit for the saturation share (default: '
                             'actuator.limit of the params file)')
    parser.add_argument('--namespace', default='', metavar='NS',
                        help='robot namespace the topics were recorded under')
    parser.add_argument('--settle-band', type=float, default=0.01, metavar='RAD',
                        help='|pitch| band for the settling time (default 0.01 rad)')


def _params(config, sets=()):
    from mip_control.config import load_config
    cfg = load_config(config, sets)
    return cfg.node_params('plant_sim'), cfg


def _animate(args, run: dict, params: dict) -> dict:
    from mip_control.analysis.animate import animate_run
    from mip_control.models.registry import make_model
    from mip_control.view.geometry import RobotGeometry
    motion = run['truth'] if run['truth'] is not None else run['estimate']
    return animate_run(args.animate, RobotGeometry.from_model(make_model(params)), motion,
                       run['command'], speed=args.speed, title=str(args.bag))


def analyze_main(args: argparse.Namespace) -> int:
    """Handler of ``mip analyze``; returns the exit status (2: unreadable bag or no BAG)."""
    from mip_control.models.registry import model_class
    from mip_control.parameters.spec import ParameterError
    if args.bag is None and not args.validate:
        print('mip analyze: error: give a BAG (or --validate)', file=sys.stderr)
        return 2
    params, cfg = _params(getattr(args, 'config', None), getattr(args, 'set', None) or ())
    result = {}
    if args.bag is not None:
        limit = args.limit if args.limit is not None else params.get('actuator.limit')
        if limit is None:
            raise ParameterError(f'{cfg.path}: no actuator.limit; give --limit')
        try:
            run = load_run(args.bag, args.namespace)
        except reader.BagError as exc:
            print(f'mip analyze: error: {exc}', file=sys.stderr)
            return 2
        if run['salvaged']:
            print(f"mip analyze: {args.bag}: {run['salvaged']}", file=sys.stderr)
        from mip_control.analysis.metrics import CommandRules
        rules = CommandRules.of(cfg.node_params('balance_controller'),
                                cfg.node_params('steering_controller'))
        result = {'bag': str(args.bag), **analyze_run(run, float(limit), args.settle_band,
                                                      rules)}
        result['delay_margin_ms'] = design_delay_margins(cfg)
        if args.plot:
            from mip_control.analysis.plotting import plot_run
            unit = model_class(params['model']).input_unit
            plot_run(args.plot, run['truth'], run['estimate'], run['command'], run['wheel'],
                     float(limit), unit, title=str(args.bag))
            result['plot'] = str(args.plot)
        if args.animate:
            from mip_control.analysis.animate import AnimationError
            try:
                result['animation'] = _animate(args, run, params)
            except AnimationError as exc:
                print(f'mip analyze: error: {exc}', file=sys.stderr)
                return 2
    if args.validate:
        from mip_control.analysis.validate import format_validation, validation_report
        if params.get('model') != 'mip':
            params, cfg = _params('mip.yaml')
        # beside the ideal releases, the drive friction of the packaged real profile
        report = validation_report(params, drive=_params('mip_real.yaml')[0])
        plot = None
        if args.plot:
            p = Path(args.plot)
            plot = p if args.bag is None else p.with_name(f'{p.stem}_validation{p.suffix}')
            from mip_control.analysis.plotting import plot_validation
            plot_validation(plot, report)
        result['validation'] = jsonable({
            'config': str(cfg.path), 'plot': None if plot is None else str(plot),
            'sets': {k: {kk: vv for kk, vv in s.items() if kk != 'curves'}
                     | {'curves': [{kk: vv for kk, vv in c.items() if kk not in ('t', 'theta')}
                                   for c in s['curves']]} for k, s in report['sets'].items()},
            'friction': {k: v for k, v in report['friction'].items() if k != 'curves'}
            | {'curves': [{k: v for k, v in c.items() if k not in ('t', 'theta')}
                          for c in report['friction']['curves']]}})
        text_validation = format_validation(report)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    if args.bag is not None:
        print(f'mip analyze: {args.bag}')
        print(format_analysis(result))
        if args.plot:
            print(f'  figure: {args.plot}')
        if args.animate:
            a = result['animation']
            print(f"  animation: {a['path']} ({a['frames']} frames at {a['fps']} fps, "
                  f"{a['duration']:.2f} s)")
    if args.validate:
        sys.stdout.write(text_validation)
        if result['validation']['plot']:
            print(f"  figure: {result['validation']['plot']}")
    return 0
