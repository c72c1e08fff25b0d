"""``mip bench``: every speed figure of the project, measured side by side in one run.

The plant against ``solve_ivp`` and python-control, one robot and a batch; the blocks'
cost per period; ``mip run`` (lockstep, one process) against the bare four-hop loop
(message objects, and bytes) in interleaved rounds; one process per node; real-time
pacing latency across processes, ours beside the bare loop's (objects, and bytes);
start-up; several robots in one process. Each ROS
figure comes from a fresh interpreter (:mod:`mip_control.bench.graph`). The table
says which target each figure meets; ``--json`` gives all of it to a script.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import random
import statistics
import sys
import time

__all__ = ['add_bench_arguments', 'bench_main', 'TARGETS']

CONFIGS = ('mip.yaml', 'twsbt.yaml')

#: name -> (description, comparison, bound): the issue's targets, checked in the table.
TARGETS = {
    'rk4_step_us': ('one robot: one RK4 step (us)', '<=', 10.0),
    'vs_solve_ivp': ('solve_ivp per period / ours', '>=', 3.0),
    'vs_control': ('python-control input_output_response / ours', '>', 1.0),
    'max_error': ('one period against DOP853 at 1e-12 (max abs)', '<=', 1e-9),
    'batch_msteps': ('batch of 1 024: M robot-steps/s', '>=', 3.0),
    'ratio_bare': ('lockstep in one process / bare loop (objects)', '>=', 0.6),
    'processes_rtf': ('lockstep, one process per node (x real time)', '>=', 3.0),
    'latency_p50_ms': ('real-time pacing across processes: loop latency p50 (ms)', '<=', 1.0),
    'latency_p99_ms': ('... p99 (ms)', '<=', 3.0),
    'startup_s': ('mip run: command to the first simulated sample (s)', '<=', 3.0),
    'mpc_solve_p99_us': ('balance.law mpc: one OSQP solve at the control rate, p99 (us)',
                         '<=', 1000.0),
    'nonideal_vs_ideal': ('non-ideal plant (*_real.yaml) / ideal, one period', '<=', 1.5),
}


def add_bench_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``mip bench``."""
    parser.add_argument('--quick', action='store_true',
                        help='shorter runs, one round (about 1.5 minutes instead of 5.5 here)')
    parser.add_argument('--json', action='store_true', help='print the figures as JSON')
    parser.add_argument('--rounds', type=int, default=None, metavar='N',
                        help='interleaved rounds of ours against the bare loop '
                             '(default 3, --quick 1)')


def machine() -> dict:
    """What the figures were measured on."""
    model = platform.processor()
    try:
        with open('/proc/cpuinfo') as f:
            model = next((ln.split(':', 1)[1].strip() for ln in f
                          if ln.startswith('model name')), model)
    except OSError:
        pass
    try:
        from importlib.metadata import version
        rclpy = version('ros-jazzy-rclpy')
    except Exception:                          # noqa: BLE001 (any packaging, or none)
        rclpy = 'unknown'
    return {'cpu': model or 'unknown', 'cores': os.cpu_count(),
            'python': platform.python_version(), 'rclpy': rclpy,
            'load_average': list(os.getloadavg()), 'platform': platform.platform()}


def _median(values):
    return statistics.median(values) if values else float('nan')


def measure(quick: bool, rounds: int, progress=print) -> dict:
    """All figures (see the module docstring); ``progress`` gets a line per step."""
    from mip_control.bench.graph import run_task
    from mip_control.bench.mpc import mpc_solve_times
    from mip_control.bench.plant import block_figures, drive_figures, plant_figures
    from mip_control.config import load_config

    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.randint(20, 90)))
    out: dict = {'machine': machine(), 'quick': quick, 'rounds': rounds, 'configs': {}}
    lock_s, lat_s = (5.0, 10.0) if quick else (20.0, 60.0)
    for name in CONFIGS:
        progress(f'  {name}: plant and blocks ...', flush=True)
        cfg = load_config(name)
        out['configs'][name] = {**plant_figures(cfg, quick), **block_figures(cfg),
                                **mpc_solve_times(cfg),
                                **drive_figures(load_config(name.replace('.yaml', '_real.yaml')),
                                                quick)}
    progress(f'  lockstep in one process against the bare loop, {rounds} round(s) ...',
             flush=True)
    runs = {name: [] for name in CONFIGS}
    bare, bare_raw = [], []
    for _ in range(rounds):
        for name in CONFIGS:
            runs[name].append(run_task('run', name, lock_s))
        bare.append(run_task('bare', lock_s)['rtf'])
        bare_raw.append(run_task('bare', lock_s, '--raw')['rtf'])
    out['bare_rtf'], out['bare_raw_rtf'] = _median(bare), _median(bare_raw)
    out['bare_rtf_all'], out['bare_raw_rtf_all'] = bare, bare_raw
    for name in CONFIGS:
        c = out['configs'][name]
        c['lockstep_rtf_all'] = [r['rtf'] for r in runs[name]]
        c['lockstep_rtf'] = _median(c['lockstep_rtf_all'])
        c['lockstep_latency_ms'] = runs[name][-1]['latency_ms']
        c['ratio_bare'] = c['lockstep_rtf'] / out['bare_rtf']
        c['ratio_bare_raw'] = c['lockstep_rtf'] / out['bare_raw_rtf']
        progress(f'  {name}: one process per node, lockstep ...', flush=True)
        c['processes_rtf'] = run_task('run', name, lock_s, '--processes')['rtf']
        progress(f'  {name}: start-up ...', flush=True)
        c['startup_all'] = [run_task('startup', name)['startup_s']
                            for _ in range(1 if quick else 3)]
        c['startup_s'] = _median(c['startup_all'])
    _latencies(out, lat_s, run_task, progress)
    progress('  robots in namespaces in one process: 1, 2, 4 ...', flush=True)
    out['robots'] = [run_task('robots', 'mip.yaml', n, 2.0 if quick else 10.0)
                     for n in (1, 2, 4)]
    return out


def _latencies(out: dict, seconds: float, run_task, progress) -> None:
    """Real-time pacing across processes, side by side: ours (each config), then the bare
    loop on message objects and on bytes (``bare_latency_ms``, ``bare_raw_latency_ms``:
    :func:`~mip_control.bench.bare_loop.run_bare_realtime`), ``seconds`` each."""
    nan = float('nan')
    for name in CONFIGS:
        c = out['configs'][name]
        progress(f'  {name}: real-time pacing across processes, {seconds:g} s ...', flush=True)
        lat = run_task('run', name, seconds, '--processes', '--realtime')['latency_ms'] or {}
        c['latency_p50_ms'], c['latency_p99_ms'], c['latency_max_ms'] = (
            lat.get('p50', nan), lat.get('p99', nan), lat.get('max', nan))
    for key, flags, what in (('bare_latency_ms', (), 'message objects'),
                             ('bare_raw_latency_ms', ('--raw',), 'bytes')):
        progress(f'  bare loop across processes, real-time pacing, {what}, {seconds:g} s ...',
                 flush=True)
        out[key] = run_task('bare-realtime', seconds, *flags)
    for name in CONFIGS:
        c = out['configs'][name]
        for key, bare in (('latency_vs_bare', 'bare_latency_ms'),
                          ('latency_vs_bare_raw', 'bare_raw_latency_ms')):
            p50 = out[bare].get('p50', nan)
            c[key] = c['latency_p50_ms'] / p50 if p50 > 0 else nan


def _meets(value, comparison, bound) -> bool:
    return {'<=': value <= bound, '>=': value >= bound, '>': value > bound}[comparison]


def format_table(r: dict) -> str:
    """The human-readable table of :func:`measure`'s figures."""
    m = r['machine']
    c = r['configs']
    mip, tw = c['mip.yaml'], c['twsbt.yaml']
    lines = [f"mip bench ({'quick' if r['quick'] else 'full'}, {r['rounds']} round(s)) on "
             f"{m['cpu']}, {m['cores']} cores, Python {m['python']}, rclpy {m['rclpy']}; "
             f"load average at the start {m['load_average'][0]:.2f}",
             f"{'':58} {'mip':>10} {'twsbt':>10}  target"]

    def row(label, key, fmt='{:.2f}', target=None):
        a, b = mip.get(key), tw.get(key)
        mark = ''
        if target is None and key in TARGETS:
            target = TARGETS[key]
        if target is not None:
            _, cmp, bound = target
            met = all(_meets(v, cmp, bound) for v in (a, b) if v == v)
            mark = f"  {cmp} {bound:g} {'met' if met else 'MISSED'}"
        lines.append(f'  {label:<56} {fmt.format(a):>10} {fmt.format(b):>10}{mark}')

    lines.append('plant')
    row('RK4 step, one robot on floats (us)', 'rk4_step_us')
    row(f"one control period ({mip['substeps']} steps) ours (us)", 'period_us', '{:.1f}')
    row('... solve_ivp RK45 per period (us)', 'solve_ivp_period_us', '{:.1f}')
    row('... python-control input_output_response, per period (us)', 'control_period_us',
        '{:.1f}')
    row('solve_ivp / ours', 'vs_solve_ivp', '{:.1f}x')
    row('python-control / ours', 'vs_control', '{:.1f}x')
    row('error of one period against DOP853 rtol 1e-12 (max abs)', 'max_error', '{:.1e}')
    row(f"batch of {mip['batch_n']}: M robot-steps/s", 'batch_msteps')
    row('*_real.yaml demo states: ideal plant, one period (us)', 'ideal_period_us', '{:.1f}')
    row('... non-ideal plant (friction, battery, PWM), one period (us)', 'nonideal_period_us',
        '{:.1f}')
    row('non-ideal / ideal', 'nonideal_vs_ideal', '{:.2f}x')
    lines.append('blocks in the ROS-free loop (us per period)')
    for key in ('estimator', 'steering', 'balance', 'sensors', 'plant'):
        row(key, f'{key}_us', '{:.1f}')
    row('the whole ROS-free loop (x real time)', 'loop_rtf', '{:.1f}')
    lines.append('balance.law mpc, constraints binding (0.2 rad start, pushes; us per solve)')
    row('OSQP solve p50 (us)', 'mpc_solve_p50_us', '{:.0f}')
    row('... p99 (us)', 'mpc_solve_p99_us', '{:.0f}')
    row(f"periods solved, of {mip['mpc_periods']}", 'mpc_solves', '{:.0f}')
    row('... that took the LQR command (solver stopped short)', 'mpc_fallbacks', '{:.0f}')
    lines.append('ROS graph')
    row('mip run --no-record, lockstep, one process (x real time, median)', 'lockstep_rtf',
        '{:.2f}')
    lines.append(f"  {'bare four-hop loop, message objects / bytes (x real time)':<56} "
                 f"{r['bare_rtf']:>10.2f} {r['bare_raw_rtf']:>10.2f}")
    row('ours / bare loop (message objects)', 'ratio_bare')
    row('ours / bare loop on bytes', 'ratio_bare_raw')
    row('one process per node, lockstep (x real time)', 'processes_rtf')
    row('real-time pacing across processes: loop latency p50 (ms)', 'latency_p50_ms',
        '{:.3f}')
    row('... p99 (ms)', 'latency_p99_ms', '{:.3f}')
    row('... max (ms, start-up included)', 'latency_max_ms', '{:.1f}')
    bare = (r['bare_latency_ms'], r['bare_raw_latency_ms'])
    lines.append('  bare four-hop loop across processes, real time (columns: objects / bytes)')
    for key, label, fmt in (('p50', 'p50 (ms)', '{:.3f}'), ('p99', '... p99 (ms)', '{:.3f}'),
                            ('max', '... max (ms, after the chain answered)', '{:.2f}'),
                            ('count', f"... answered of {bare[0].get('periods', 0)} periods",
                             '{:.0f}')):
        a, b = (fmt.format(x.get(key, float('nan'))) for x in bare)
        lines.append(f"  {'  ' + label:<56} {a:>10} {b:>10}")
    row('ours / bare p50 (message objects)', 'latency_vs_bare')
    row('ours / bare p50 on bytes', 'latency_vs_bare_raw')
    row('start-up: command to the first simulated sample (s)', 'startup_s')
    robots = ', '.join(f"{x['robots']}: {x['rtf_min']:.2f}x each ({x['robot_seconds_per_s']:.1f}"
                       ' robot-s/s)' for x in r['robots'])
    lines.append(f'  robots in namespaces, one process, lockstep (mip): {robots}')
    return '\n'.join(lines)


def bench_main(args) -> int:
    """Handler of ``mip bench``."""
    rounds = args.rounds or (1 if args.quick else 3)
    start = time.monotonic()
    progress = (lambda *a, **k: print(*a, file=sys.stderr, **k)) if args.json else print
    try:
        result = measure(args.quick, rounds, progress)
    except RuntimeError as exc:
        print(f'mip bench: error: {exc}', file=sys.stderr)
        return 1
    result['bench_s'] = time.monotonic() - start
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(format_table(result))
        print(f"({result['bench_s']:.0f} s)")
    return 0
