"""What ``mip sweep`` and ``mip sweep compare`` share on the command line (no rclpy).

The options of every sweep (:func:`common_arguments`), the parsers of the three kinds
(:func:`add_kind_parsers`), the plan they ask for (:func:`build_plan`), the check of the
runner's options, the ``sweep`` extra's check and the Ctrl-C handling (:class:`CtrlC`) of
:mod:`mip_control.cli.sweep` and :mod:`mip_control.cli.compare`.
"""
from __future__ import annotations

import argparse
import contextlib
import gc
import logging
import signal
import sys
import threading

from mip_control.parameters.spec import ParameterError

__all__ = ['SWEEP_EXTRA', 'common_arguments', 'add_kind_parsers', 'add_grid_parser',
           'build_plan', 'interruptible_plan', 'check_runner_arguments', 'missing_extra',
           'refuse_without_extra', 'CtrlC', 'interrupted', 'print_report']

#: What ``pip`` installs for ``mip sweep`` (setup.py's ``sweep`` extra: Dask, tqdm).
SWEEP_EXTRA = "pip install 'mip_balance[sweep]'"


def common_arguments(p: argparse.ArgumentParser) -> None:
    """The options of every sweep kind on its parser ``p``."""
    # also after the kind: mip sweep roa --config twsbt.yaml (given here, these win)
    p.add_argument('--config', metavar='PATH', default=argparse.SUPPRESS,
                   help='ROS 2 params file or a packaged config name (default mip.yaml)')
    p.add_argument('--set', metavar='KEY=VALUE', action='append', default=argparse.SUPPRESS,
                   help='override one parameter (repeatable), e.g. --set '
                        'plant_sim.pendulum.M_P=12 (the plant only: the design stays)')
    p.add_argument('--seed', type=int, default=0,
                   help='seed of every draw and of each run\'s sensor noise (default 0): the '
                        'same seed, the same numbers')
    p.add_argument('--out', default=None, metavar='DIR',
                   help='write <kind>.csv (one row per run), <kind>_summary.json and '
                        '<kind>.png into DIR')
    p.add_argument('--json', action='store_true', help='print the summary as JSON')
    p.add_argument('--workers', type=int, default=0, metavar='N',
                   help='a local Dask cluster of N worker processes on 127.0.0.1 (default 0: '
                        'in this process)')
    p.add_argument('--scheduler', default=None, metavar='tcp://HOST:PORT',
                   help='run on an existing Dask cluster (dask-scheduler / dask-worker, or '
                        'any Dask deployment whose workers have mip_balance installed)')
    p.add_argument('--scheduler-timeout', type=float, default=5.0, metavar='SECONDS',
                   help='give up on --scheduler after this long without an answer '
                        '(default 5 s)')
    p.add_argument('--batch', type=int, default=1000, metavar='ROBOTS',
                   help='most robots in one vectorised block (default 1000)')
    p.add_argument('--chunk-seconds', type=float, default=1.0, metavar='S',
                   help='about this much work per Dask task (default 1 s)')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')


def add_kind_parsers(sub, extra=None) -> dict:
    """The parsers of ``montecarlo``, ``roa`` and ``push`` on the subparsers ``sub``, each
    with the common options and ``extra(parser)``; ``{kind: parser}``."""
    mc = sub.add_parser('montecarlo', help='plant parameters drawn around the config, '
                        'controllers designed on the config')
    mc.add_argument('--runs', type=int, default=1000)
    mc.add_argument('--spread', type=float, default=0.2,
                    help='uniform +-spread around each parameter (default 0.2); with '
                         '--dist normal the standard deviation')
    mc.add_argument('--dist', choices=('uniform', 'normal'), default='uniform')
    mc.add_argument('--noise-scale', type=float, default=1.0, metavar='S',
                    help='each run\'s sensor noise times a factor drawn in [1, S]')
    mc.add_argument('--latency-max', type=float, default=0.0, metavar='SECONDS',
                    help='each run\'s sensor latency drawn in [0, SECONDS]')
    mc.add_argument('--scenario', default=None, metavar='FILE',
                    help='drive (default: arm, hold 1 s, 0.5 m/s for 4 s, stop; 10 s)')
    mc.add_argument('--duration', type=float, default=None, metavar='SECONDS',
                    help='run length (default: the scenario\'s)')
    roa = sub.add_parser('roa', help='region of attraction over initial pitch x pitch rate')
    roa.add_argument('--pitch-max', type=float, default=1.0, metavar='RAD')
    roa.add_argument('--rate-max', type=float, default=4.0, metavar='RAD_PER_S')
    roa.add_argument('--grid', type=int, default=101, metavar='N', help='N x N runs')
    roa.add_argument('--duration', type=float, default=3.0, metavar='SECONDS')
    push = sub.add_parser('push', help='recovered or not over push force x duration at the '
                          'centre of mass')
    push.add_argument('--force-max', type=float, default=None, metavar='N',
                      help='default: four times the body\'s weight')
    push.add_argument('--forces', type=int, default=41)
    push.add_argument('--duration-min', type=float, default=0.02, metavar='SECONDS')
    push.add_argument('--duration-max', type=float, default=0.5, metavar='SECONDS')
    push.add_argument('--durations', type=int, default=25)
    parsers = {'montecarlo': mc, 'roa': roa, 'push': push}
    for p in parsers.values():
        common_arguments(p)
        if extra is not None:
            extra(p)
    return parsers


def add_grid_parser(sub) -> argparse.ArgumentParser:
    """The parser of ``grid`` (two plant parameters, a standstill per point) on ``sub``."""
    grid = sub.add_parser('grid', help='two plant parameters on a grid, a standstill per '
                          'point: the pitch peak-to-peak after transients, balanced or not')
    grid.add_argument('--x', required=True, metavar='NAME=LOW:HIGH:COUNT',
                      help='plant_sim parameter of the x axis, e.g. drive.backlash=0:0.04:9 '
                           '(NAME[i] for entry i of a vector: sensors.imu_misalignment[1])')
    grid.add_argument('--y', required=True, metavar='NAME=LOW:HIGH:COUNT',
                      help='the y axis, e.g. driver.deadzone=0:1.0:9')
    grid.add_argument('--duration', type=float, default=10.0, metavar='SECONDS',
                      help='standstill after arming at the first tick (default 10 s)')
    grid.add_argument('--tail', type=float, default=None, metavar='SECONDS',
                      help='the peak-to-peak over the last SECONDS (default half the run)')
    grid.add_argument('--limit', type=float, default=0.01, metavar='RAD',
                      help='steady: peak-to-peak within RAD (default 0.01)')
    grid.add_argument('--initial-pitch', type=float, default=0.01, metavar='RAD',
                      help='set down leaning RAD (default 0.01: never exactly upright)')
    common_arguments(grid)
    return grid


def build_plan(args, config):
    """The :class:`~mip_control.sweep.plan.Plan` the arguments ask for."""
    from mip_control.sweep import plan
    if args.kind == 'montecarlo':
        steps = None
        if args.scenario is not None:
            from mip_control.scenario import load_scenario
            try:
                steps = [_raw(s) for s in load_scenario(args.scenario).steps]
            except ValueError as exc:
                raise ParameterError(str(exc)) from None
        return plan.montecarlo_plan(config, args.runs, args.spread, args.dist,
                                    args.noise_scale, args.latency_max, steps, args.duration,
                                    args.seed)
    if args.kind == 'grid':
        from mip_control.sweep.grid import grid_plan, parse_axis
        return grid_plan(config, parse_axis(args.x, '--x'), parse_axis(args.y, '--y'),
                         args.duration, args.tail, args.limit, args.seed,
                         args.initial_pitch)
    if args.kind == 'roa':
        return plan.roa_plan(config, args.pitch_max, args.rate_max, args.grid, args.duration,
                             args.seed)
    return plan.push_plan(config, args.force_max, args.forces, args.duration_min,
                          args.duration_max, args.durations, seed=args.seed)


def _raw(step) -> dict:
    """A parsed :class:`~mip_control.scenario.Step` back as its file form."""
    out = {}
    if step.duration:
        out['duration'] = step.duration
    for key in ('linear', 'angular'):
        if getattr(step, key):
            out[key] = getattr(step, key)
    if step.arm is not None:
        out['arm'] = step.arm
    if step.push is not None:
        out['push'] = list(step.push)
    return out or {'duration': 0.0}


def refuse_without_extra(progress: bool) -> bool:
    """Without the ``sweep`` extra: one line naming it on stderr, and True (exit 2)."""
    missing = missing_extra(progress)
    if missing is not None:
        print(f"mip sweep: error: the sweep runs on Dask, and the 'sweep' extra (Dask, tqdm) "
              f'is not installed here ({missing}): {SWEEP_EXTRA}', file=sys.stderr)
    return missing is not None


def missing_extra(progress: bool) -> str | None:
    """The import error of a module of the ``sweep`` extra this run needs, or ``None``."""
    for module in ('distributed',) + (('tqdm',) if progress else ()):
        try:
            __import__(module)
        except ImportError as exc:
            if isinstance(exc.__cause__ or exc.__context__, KeyboardInterrupt):
                raise KeyboardInterrupt from None      # a Ctrl-C while it initialised
            return str(exc)
    return None


class CtrlC:
    """SIGINT during a sweep: a ``KeyboardInterrupt`` (once) while ``armed`` -- the runs,
    whose runner keeps what finished -- otherwise only noted (``hit``), so that starting
    or stopping a cluster and writing the files are never cut in half."""

    _QUIET = ('distributed', 'asyncio', 'tornado')

    def __init__(self):
        self.hit = False
        self.armed = False
        self._levels = {name: logging.getLogger(name).level for name in self._QUIET}

    def __call__(self, signum, frame) -> None:
        if not self.hit:           # what Dask logs of the connections closed under it: noise
            for name in self._QUIET:
                logging.getLogger(name).setLevel(logging.CRITICAL)
        self.hit = True
        if self.armed:
            self.armed = False                 # a second Ctrl-C does not cut the keeping
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def installed(self):
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = signal.signal(signal.SIGINT, self)
        try:
            yield self
        finally:
            signal.signal(signal.SIGINT, previous)
            if self.hit:       # what a cut cluster start left unawaited goes while still quiet
                gc.collect()
            for name, level in self._levels.items():
                logging.getLogger(name).setLevel(level)

    @contextlib.contextmanager
    def interruptible(self):
        if self.hit:
            raise KeyboardInterrupt
        self.armed = True
        try:
            yield
        finally:
            self.armed = False


def interruptible_plan(args, config, ctrl_c: CtrlC):
    """:func:`build_plan` where a Ctrl-C may cut it: the plan, or ``None`` after Ctrl-C."""
    try:
        with ctrl_c.interruptible():
            return build_plan(args, config)
    except KeyboardInterrupt:
        return None


def print_report(report: dict, as_json: bool, format_text) -> None:
    """A sweep's report on stdout: JSON, or ``format_text(report)`` and the files written."""
    if as_json:
        from mip_control.sweep.report import to_json
        print(to_json(report))
        return
    sys.stdout.write(format_text(report))
    for path in report.get('files', ()):
        print(f'wrote {path}')


def interrupted(kind: str) -> int:
    print(f'mip sweep {kind}: interrupted before any run finished', file=sys.stderr)
    return 130


def check_runner_arguments(args) -> None:
    """``--workers``, ``--batch``, ``--chunk-seconds``, ``--scheduler-timeout`` in range.

    Raises
    ------
    ParameterError
        One of them is not.
    """
    if args.workers < 0:
        raise ParameterError(f'--workers must be >= 0, got {args.workers}')
    if args.batch < 1 or not args.chunk_seconds > 0:
        raise ParameterError('--batch must be >= 1 and --chunk-seconds > 0')
    if not args.scheduler_timeout > 0:
        raise ParameterError(f'--scheduler-timeout must be > 0, got {args.scheduler_timeout}')


