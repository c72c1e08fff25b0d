"""``mip sweep {montecarlo,roa,push,grid,compare}``: the command line (no rclpy).

Builds the plan (:mod:`.plan`), runs it on Dask (:mod:`.runner`: in this process by
default, ``--workers N`` a local cluster on 127.0.0.1, ``--scheduler tcp://HOST:PORT``
an existing one), prints the summary (``--json``: as JSON) and with ``--out DIR`` writes
the table, the summary and the figure (:mod:`.report`). Ctrl-C (SIGINT) at any moment
stops the sweep with one line and exit status 130, and keeps the runs that finished: it
interrupts the runs themselves only (:class:`~mip_control.cli.sweep_common.CtrlC`);
starting or closing a cluster and writing the files are not cut short, and a sweep
interrupted before it ran stops there.
Without the ``sweep`` extra (Dask, tqdm) it says which to install, in one line, and
returns 2. ``mip sweep compare`` (:mod:`mip_control.cli.compare`): the same sweep for
several balance laws.
"""
from __future__ import annotations

import argparse
import sys

from mip_control.cli.compare import add_compare_arguments, compare_main
from mip_control.cli.sweep_common import (
    SWEEP_EXTRA,
    CtrlC,
    add_grid_parser,
    add_kind_parsers,
    check_runner_arguments,
    interrupted,
    interruptible_plan,
    print_report,
    refuse_without_extra,
)

__all__ = ['SWEEP_EXTRA', 'add_sweep_arguments', 'sweep_main']


def add_sweep_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``sweep`` subcommands (``--config`` and ``--set`` come from ``mip``)."""
    sub = parser.add_subparsers(dest='kind', metavar='KIND')
    sub.required = True
    add_kind_parsers(sub)
    add_grid_parser(sub)
    add_compare_arguments(sub)


def sweep_main(args, config) -> int:
    """Run the sweep; 0, or 130 after Ctrl-C (what finished is kept and written), 2 when
    the scheduler does not answer or without the ``sweep`` extra (one line naming it)."""
    if args.kind == 'compare':
        return compare_main(args, config)
    if refuse_without_extra(not args.no_progress):
        return 2
    from mip_control.sweep.report import format_summary, summarise, write_outputs
    from mip_control.sweep.runner import SchedulerUnreachable, open_client, run_plan
    check_runner_arguments(args)
    ctrl_c = CtrlC()
    with ctrl_c.installed():
        plan = interruptible_plan(args, config, ctrl_c)
        if plan is None:
            return interrupted(args.kind)
        run = None
        try:
            with open_client(args.workers, args.scheduler, args.scheduler_timeout) as client:
                with ctrl_c.interruptible():
                    run = run_plan(plan, client, batch=args.batch,
                                   chunk_seconds=args.chunk_seconds,
                                   progress=not args.no_progress)
        except SchedulerUnreachable as exc:
            print(f'mip sweep {args.kind}: error: {exc}', file=sys.stderr)
            return 2
        except KeyboardInterrupt:              # before the runner was running
            pass
        if run is None or not run.done.any():
            return interrupted(args.kind)
        run.interrupted = run.interrupted or ctrl_c.hit
        summary = summarise(plan, run)
        if args.out:
            summary['files'] = [str(p) for p in write_outputs(plan, run, summary, args.out)]
        print_report(summary, args.json, format_summary)
        if run.interrupted:
            print(f'mip sweep {args.kind}: interrupted; {int(run.done.sum())} of {plan.runs} '
                  'runs finished and kept', file=sys.stderr)
        return 130 if run.interrupted else 0
