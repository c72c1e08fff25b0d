"""``mip sweep compare --laws lqr,pid,mpc {roa,push,montecarlo,tracking}``: the command line.

The same sweep (:mod:`mip_control.sweep.plan`: the same runs, seeds, initial states and
pushes) once per balance law, on one Dask client (as ``mip sweep``: in this process,
``--workers N`` or ``--scheduler``), then one table (:mod:`mip_control.sweep.compare`:
each law's numbers and its ratio to the first law) and with ``--out DIR`` each law's
files, the table and one figure overlaying the laws' boundaries. ``tracking``: the step,
drift and recovery table of each law on the one-robot loop
(:mod:`mip_control.sweep.tracking`), one Dask task per law, beside the least step time
the lean bound allows. Ctrl-C: the laws finished (and what finished of the one running)
are kept, status 130. No rclpy.
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

from mip_control.cli.sweep_common import (
    CtrlC,
    add_kind_parsers,
    check_runner_arguments,
    common_arguments,
    interrupted,
    interruptible_plan,
    print_report,
    refuse_without_extra,
)

__all__ = ['add_compare_arguments', 'compare_main']

LAWS_HELP = ('balance laws to compare, comma separated, the first the baseline of the '
             'ratios (default lqr,pid,mpc)')


def _laws_again(p: argparse.ArgumentParser) -> None:
    # also after the kind: mip sweep compare roa --laws lqr,mpc
    p.add_argument('--laws', default=argparse.SUPPRESS, metavar='LAW,LAW', help=LAWS_HELP)


def add_compare_arguments(sub) -> None:
    """``compare`` on the ``sweep`` subparsers ``sub``."""
    p = sub.add_parser('compare', help='the same sweep for several balance laws: one table, '
                       'one figure overlaying their boundaries; tracking: the step table')
    p.add_argument('--laws', default='lqr,pid,mpc', metavar='LAW,LAW', help=LAWS_HELP)
    kinds = p.add_subparsers(dest='compare_kind', metavar='KIND')
    kinds.required = True
    add_kind_parsers(kinds, _laws_again)
    tr = kinds.add_parser('tracking', help="each law's 0.5 m/s and yaw-rate steps, drift, "
                          'recovery from 0.2 rad and the demo scenario on the one-robot loop '
                          '(--seed: of the sensor noise), beside the least step time the lean '
                          'bound allows')
    common_arguments(tr)
    _laws_again(tr)


def compare_main(args, config) -> int:
    """Run the comparison; 0, 130 after Ctrl-C (what finished kept), 2 for bad input."""
    from mip_control.sweep.compare import check_designs, parse_laws
    laws = parse_laws(args.laws)
    kind = args.compare_kind
    if refuse_without_extra(not args.no_progress):
        return 2
    check_runner_arguments(args)
    if kind == 'tracking':
        check_designs(config, laws)
        return _tracking(args, config, laws)
    args.kind = kind
    ctrl_c = CtrlC()
    with ctrl_c.installed():
        plan = interruptible_plan(args, config, ctrl_c)
        if plan is None:
            return interrupted(f'compare {kind}')
        check_designs(config, laws, plan.overrides)
        return _maps(args, plan, laws, ctrl_c)


def _maps(args, plan, laws, ctrl_c) -> int:
    from mip_control.sweep.compare import compare_summary, format_compare, law_plan, write_compare
    from mip_control.sweep.report import summarise
    from mip_control.sweep.runner import SchedulerUnreachable, open_client, run_plan
    kind = plan.kind
    plans, runs = {}, {}
    try:
        with open_client(args.workers, args.scheduler, args.scheduler_timeout) as client:
            for law in laws:
                one = law_plan(plan, law)
                try:
                    with ctrl_c.interruptible():
                        run = run_plan(one, client, batch=args.batch,
                                       chunk_seconds=args.chunk_seconds,
                                       progress=not args.no_progress)
                except KeyboardInterrupt:          # before this law's runner was running
                    break
                if run.done.any():
                    plans[law], runs[law] = one, run
                if run.interrupted or ctrl_c.hit:
                    run.interrupted = True
                    break
    except SchedulerUnreachable as exc:
        print(f'mip sweep compare {kind}: error: {exc}', file=sys.stderr)
        return 2
    if not runs:
        return interrupted(f'compare {kind}')
    stopped = ctrl_c.hit or any(r.interrupted for r in runs.values()) or len(runs) < len(laws)
    summaries = {law: summarise(plans[law], runs[law]) for law in runs}
    c = compare_summary(kind, plan, summaries, stopped, plans, runs)
    if args.out:
        c['files'] = [str(p) for p in write_compare(kind, plans, runs, c, args.out)]
    print_report(c, args.json, format_compare)
    if stopped:
        print(f"mip sweep compare {kind}: interrupted; kept {', '.join(runs)}", file=sys.stderr)
        return 130
    return 0


def _tracking(args, config, laws) -> int:
    from mip_control.sweep.report import atomic_write, to_json
    from mip_control.sweep.runner import SchedulerUnreachable, open_client
    from mip_control.sweep.tracking import (
        TRACKING_ROWS,
        format_tracking,
        tracking_row,
        tracking_table,
    )
    ctrl_c = CtrlC()
    with ctrl_c.installed():
        try:
            with open_client(args.workers, args.scheduler, args.scheduler_timeout) as client:
                futures = [client.submit(tracking_row, config, law, args.seed, pure=False)
                           for law in laws]
                try:
                    with ctrl_c.interruptible():
                        rows = dict(zip(laws, client.gather(futures)))
                except KeyboardInterrupt:
                    client.cancel(futures)
                    return interrupted('compare tracking')
        except SchedulerUnreachable as exc:
            print(f'mip sweep compare tracking: error: {exc}', file=sys.stderr)
            return 2
    t = tracking_table(config, rows)
    t['seed'] = args.seed
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)

        def table(f):
            w = csv.writer(f)
            w.writerow(['key', 'unit', *laws])
            for key, _, unit in TRACKING_ROWS:
                w.writerow([key, unit, *(_cell(rows[law][key]) for law in laws)])
        t['files'] = [str(atomic_write(out / 'compare_tracking.csv', table)),
                      str(atomic_write(out / 'compare_tracking_summary.json',
                                       lambda f: f.write(to_json(t))))]
    print_report(t, args.json, format_tracking)
    return 0


def _cell(v):
    if isinstance(v, bool):
        return int(v)
    return repr(float(v)) if math.isfinite(v) else 'nan'
