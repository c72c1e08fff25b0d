"""The ``mip`` command line: one entry point, one subcommand per task.

``mip model`` prints the model report (:mod:`mip_control.analysis.model_report`); ``mip run`` runs
the closed loop (:mod:`mip_control.cli.run`, imported only when asked for). Every
subcommand takes ``--config PATH`` (default the packaged ``config/mip.yaml``) and
repeatable ``--set KEY=VALUE`` overrides (:mod:`mip_control.config`). A bad
parameter prints one line ``mip: error: ...`` and the exit status is 2.
"""
from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path
from typing import Callable, Sequence

try:                                    # a Ctrl-C while mip starts: one line, no traceback
    from mip_control.cli.analyze import add_analyze_arguments
    from mip_control.cli.arguments import add_config_arguments
    from mip_control.cli.bench import add_bench_arguments
    from mip_control.cli.extras import extra_hint
    from mip_control.cli.identify import add_identify_arguments
    from mip_control.cli.params import add_params_arguments
    from mip_control.cli.record import add_record_arguments
    from mip_control.cli.run import add_run_arguments
    from mip_control.cli.view import add_view_arguments
    from mip_control.config import ParamsFileWarning, load_config
    from mip_control.parameters.spec import ParameterError
except KeyboardInterrupt:
    sys.stderr.write('mip: interrupted\n')
    raise SystemExit(130) from None

__all__ = ['main', 'build_parser', 'SUBCOMMANDS']

PROG = 'mip'
PACKAGE = 'mip_balance'


# --------------------------------------------------------------------------- subcommands

def _model_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--json', action='store_true',
                        help='machine-readable output: the report as JSON (model, upright, '
                             'hanging, balance, steering, controllable, gains, document, '
                             'margins, steps)')
    parser.add_argument('--urdf', action='store_true',
                        help='print a URDF of the robot instead (for robot_state_publisher)')
    parser.add_argument('--plot', default=None, metavar='DIR',
                        help="write the documents' analysis figures (PNG) into DIR")
    parser.add_argument('--linear-only', action='store_true',
                        help='step metrics on the linear model only (skips the nonlinear '
                             'closed-loop runs, a second each)')


def _model(args: argparse.Namespace) -> int:
    if args.urdf:
        from mip_control.view.geometry import RobotGeometry
        from mip_control.view.urdf import urdf
        model = load_config(args.config, args.set).model()
        sys.stdout.write(urdf(RobotGeometry.from_model(model), f'mip_balance_{model.name}'))
        return 0
    from mip_control.analysis.model_report import format_report, model_report
    cfg = load_config(args.config, args.set)
    report = model_report(cfg, nonlinear=not args.linear_only)
    if args.plot:
        from mip_control.analysis.figures import write_figures
        report['plots'] = [str(p) for p in write_figures(cfg, cfg.model('balance_controller'),
                                                         report, args.plot)]
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        sys.stdout.write(format_report(report))
        for path in report.get('plots', ()):
            print(f'figure: {path}')
    return 0


def _run(args: argparse.Namespace) -> int:
    from mip_control.cli.run import run_main
    return run_main(args, load_config(args.config, args.set))


def _teleop_arguments(parser: argparse.ArgumentParser) -> None:
    from mip_control.cli.teleop import add_teleop_arguments
    add_teleop_arguments(parser)


def _teleop(args: argparse.Namespace) -> int:
    from mip_control.cli.teleop import teleop_main
    return teleop_main(args)


def _record(args: argparse.Namespace) -> int:
    from mip_control.cli.record import record_main
    return record_main(args)


def _analyze(args: argparse.Namespace) -> int:
    from mip_control.cli.analyze import analyze_main
    return analyze_main(args)


def _view(args: argparse.Namespace) -> int:
    from mip_control.cli.view import view_main
    return view_main(args)


def _params(args: argparse.Namespace) -> int:
    from mip_control.cli.params import params_main
    return params_main(args)


def _sweep_arguments(parser: argparse.ArgumentParser) -> None:
    from mip_control.cli.sweep import add_sweep_arguments
    add_sweep_arguments(parser)


def _sweep(args: argparse.Namespace) -> int:
    from mip_control.cli.sweep import sweep_main
    return sweep_main(args, load_config(args.config, args.set))


def _trials_arguments(parser: argparse.ArgumentParser) -> None:
    from mip_control.cli.trials import add_trials_arguments
    add_trials_arguments(parser)


def _trials(args: argparse.Namespace) -> int:
    from mip_control.cli.trials import trials_main
    return trials_main(args)


def _identify(args: argparse.Namespace) -> int:
    from mip_control.cli.identify import identify_main
    return identify_main(args)


def _doctor_arguments(parser: argparse.ArgumentParser) -> None:
    from mip_control.cli.doctor import add_doctor_arguments
    add_doctor_arguments(parser)


def _doctor(args: argparse.Namespace) -> int:
    from mip_control.cli.doctor import doctor_main
    return doctor_main(args)


def _bench(args: argparse.Namespace) -> int:
    if args.config or args.set:
        print(f'{PROG} bench: error: it measures the packaged mip.yaml and twsbt.yaml as '
              'they are; --config and --set do not apply', file=sys.stderr)
        return 2
    from mip_control.cli.bench import bench_main
    return bench_main(args)


# name -> (help, add_arguments, handler). record/analyze/teleop/identify go here.
SUBCOMMANDS: dict[str, tuple[str, Callable[[argparse.ArgumentParser], None],
                             Callable[[argparse.Namespace], int]]] = {
    'model': ('model report: linearisations, eigenvalues, controllability, gains, stability '
              "margins, step metrics, and the documents' printed numbers side by side; "
              "--plot DIR: the documents' analysis figures", _model_arguments, _model),
    'run': ('run the closed loop (plant, estimator, controllers, scripted teleop) and '
            'summarise it', add_run_arguments, _run),
    'record': ("record the project's topics to a rosbag2 bag (MCAP or sqlite3) until "
               'Ctrl-C, SIGTERM or --duration', add_record_arguments, _record),
    'analyze': ('metrics and plots of a recorded bag; --validate reproduces document 000 '
                'section 4.5', add_analyze_arguments, _analyze),
    'identify': ("identify the motor model theta'' = a theta' + b V (document 000 section "
                 '4.2) from a PRBS bag, or record one with --experiment; the whole robot '
                 '(--kind/--experiment swing, hold, spin, friction; --write PARAMS.yaml)',
                 add_identify_arguments, _identify),
    'doctor': ("check a live robot driver against the package's conventions (topics, "
               'rates, stamps, IMU axes and units; --active: the wheels), one line per '
               'check with the fix', _doctor_arguments, _doctor),
    'teleop': ('keyboard teleop of cmd_vel in the terminal, or a scripted drive (--script)',
               _teleop_arguments, _teleop),
    'view': ('Foxglove live view of a running graph (3D scene, plots, teleop) on its domain '
             'and namespace; --layout writes the Foxglove layout', add_view_arguments, _view),
    'sweep': ('robustness at scale on the vectorised closed loop, run on Dask: Monte Carlo '
              'over the plant parameters, region of attraction, push map',
              _sweep_arguments, _sweep),
    'trials': ('the real-robot trials (standstill, demo, slope, battery, grip, crooked IMU) '
               'on the ideal robot and a real-robot profile with its compensations off and '
               'on, side by side', _trials_arguments, _trials),
    'params': ("every node's parameters: the values for --config/--set, or the reference "
               '(--markdown)', add_params_arguments, _params),
    'bench': ('speed figures side by side: the plant against solve_ivp and python-control, '
              'the blocks, mip run against the bare ROS loop, processes, latency, start-up, '
              'several robots', add_bench_arguments, _bench),
}


def version_text() -> str:
    """``mip_balance <version>``, and ``git describe`` when run from a git checkout."""
    import subprocess
    from importlib.metadata import PackageNotFoundError, version
    try:
        text = f'{PACKAGE} {version(PACKAGE)}'
    except PackageNotFoundError:
        text = f'{PACKAGE} (not installed)'
    source = Path(__file__).resolve().parents[2]
    if (source / '.git').exists():
        try:
            described = subprocess.run(
                ['git', 'describe', '--always', '--dirty', '--tags'], cwd=source,
                capture_output=True, text=True, timeout=5).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            described = ''
        if described:
            text += f' (git {described})'
    return text


def build_parser() -> argparse.ArgumentParser:
    """The ``mip`` argument parser, one subparser per entry of :data:`SUBCOMMANDS`."""
    parser = argparse.ArgumentParser(
        prog=PROG, description='Simulation and control of two-wheeled self-balancing '
                               'robots (mip_balance).')
    parser.add_argument('--version', action='version', version=version_text())
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    sub.required = True
    for name, (help_text, add_arguments, handler) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        add_config_arguments(p)
        add_arguments(p)
        p.set_defaults(handler=handler)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``mip`` console script; returns the exit status.

    0 on success, 2 for a bad parameter (one line ``mip: error: <message>`` on stderr)
    or a bad command line (argparse exits itself), 130 after Ctrl-C (one line; a command
    that keeps what it did so far says so itself).
    """
    try:
        args = build_parser().parse_args(argv)
    except KeyboardInterrupt:
        print(f'{PROG}: interrupted', file=sys.stderr)
        return 130
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('default', ParamsFileWarning)     # each text once
            warnings.showwarning = _show_warning
            return int(args.handler(args) or 0)
    except (ParameterError, FileNotFoundError) as exc:
        message = ' '.join(str(exc).split())          # one line, whatever the message
        print(f'{PROG}: error: {message}', file=sys.stderr)
        return 2
    except ImportError as exc:
        # a Ctrl-C in the middle of a C extension's import comes out as its ImportError
        if isinstance(exc.__cause__ or exc.__context__, KeyboardInterrupt):
            print(f'{PROG} {args.command}: interrupted', file=sys.stderr)
            return 130
        hint = (extra_hint(exc, f'{PROG} {args.command}')       # an optional part missing
                if isinstance(exc, ModuleNotFoundError) else None)
        if hint is None:
            raise
        print(f'{PROG} {args.command}: error: {hint}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'{PROG} {args.command}: interrupted', file=sys.stderr)
        return 130


_SHOW_WARNING = warnings.showwarning


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """A params file warning as one line ``mip: warning: ...``; others as Python shows
    them."""
    if issubclass(category, ParamsFileWarning):
        print(f"{PROG}: warning: {' '.join(str(message).split())}", file=sys.stderr)
    else:
        _SHOW_WARNING(message, category, filename, lineno, file, line)


if __name__ == '__main__':
    sys.exit(main())
