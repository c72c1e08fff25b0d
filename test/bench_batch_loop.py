"""Benchmark (not a test): the single-robot blocks and the vectorised closed loop.

Prints, for each config, the time per :meth:`StateEstimator.update_at` call (replaying the
samples of a 10 s run, timeit best of ``--repeat``), the time per control period of
:class:`mip_sim.closed_loop.ClosedLoop` (10 s of the default drive without the trace,
best of ``--repeat``) and, unless ``--single``, the robot-steps per second of
:class:`mip_sim.closed_loop.ClosedLoop` of ``--robots`` robots (one control period of one
robot is one robot-step; 1 kHz physics, 200 Hz control). ``--against FILE`` times another
checkout's ``estimator.py`` against this one in the same process, alternately (the
machine's load is shared alike)::

    .venv/bin/python test/bench_batch_loop.py [--config twsbt.yaml] [--single]
    .venv/bin/python test/bench_batch_loop.py --single \
        --against /tmp/base/mip_control/control/estimator.py
"""
from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time
import timeit

from mip_control.config import load_config
from mip_control.scenario import DEFAULT_SCENARIO, Scenario
from mip_sim.closed_loop import ClosedLoop


def _samples(config):
    loop = ClosedLoop.from_config(config, record=False)
    samples = []
    original = loop.estimator.update_at

    def keep(stamp, gyro, accel, wheels):
        samples.append((stamp, gyro, accel, wheels))
        return original(stamp, gyro, accel, wheels)
    loop.estimator.update_at = keep
    loop.run(10.0, Scenario(DEFAULT_SCENARIO))
    return samples, loop.estimator.config, loop.estimator.max_gap


def estimator_us(config, repeat: int) -> float:
    """Best time (us) of one ``update_at`` over the samples of a 10 s drive."""
    samples, _, _ = _samples(config)

    def replay():
        est = ClosedLoop.from_config(config, record=False).estimator
        for s in samples:
            est.update_at(*s)
    # the construction is timed too; it is under 1 % of 2000 updates
    best = min(timeit.repeat(replay, number=1, repeat=repeat))
    return best / len(samples) * 1e6


def estimator_ab(config, path: str, rounds: int) -> dict:
    """``{'other': (min, median), 'this': (min, median)}`` us per update, alternately."""
    spec = importlib.util.spec_from_file_location('other_estimator', path)
    other = importlib.util.module_from_spec(spec)
    sys.modules['other_estimator'] = other
    spec.loader.exec_module(other)
    from mip_control.control import estimator as this
    samples, cfg, gap = _samples(config)
    times = {'other': [], 'this': []}
    for _ in range(rounds):
        for name, module in (('other', other), ('this', this)):
            est = module.StateEstimator(cfg, gap)
            t0 = time.perf_counter()
            for s in samples:
                est.update_at(*s)
            times[name].append((time.perf_counter() - t0) / len(samples) * 1e6)
    return {k: (min(v), statistics.median(v)) for k, v in times.items()}


def closed_loop_us(config, repeat: int) -> float:
    """Best time (us) per control period of a 10 s ClosedLoop drive (no trace)."""
    best = float('inf')
    for _ in range(repeat):
        loop = ClosedLoop.from_config(config, record=False)
        t0 = time.perf_counter()
        loop.run(10.0, Scenario(DEFAULT_SCENARIO))
        best = min(best, time.perf_counter() - t0)
    return best / 2000 * 1e6


def batch_rate(config, robots: int, duration: float) -> float:
    """Robot-steps per second of the vectorised loop for ``robots`` robots."""
    loop = ClosedLoop.from_config(config, robots, record=False, metrics=True)
    t0 = time.perf_counter()
    loop.run(duration, Scenario(DEFAULT_SCENARIO))
    wall = time.perf_counter() - t0
    return robots * duration * 200 / wall


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--config', default='mip.yaml')
    parser.add_argument('--repeat', type=int, default=5)
    parser.add_argument('--robots', type=int, default=1000)
    parser.add_argument('--duration', type=float, default=10.0)
    parser.add_argument('--single', action='store_true', help='the single-robot blocks only')
    parser.add_argument('--against', metavar='FILE', help="another checkout's estimator.py")
    args = parser.parse_args()
    config = load_config(args.config)
    if args.against:
        ab = estimator_ab(config, args.against, 8 * args.repeat)
        print(f'{args.config}: StateEstimator.update_at (min, median) us: ' + ', '.join(
            f'{k} {a:.1f}, {b:.1f}' for k, (a, b) in ab.items()))
    print(f'{args.config}: StateEstimator.update_at {estimator_us(config, args.repeat):.1f} us '
          'per call')
    print(f'{args.config}: ClosedLoop {closed_loop_us(config, args.repeat):.1f} us per period')
    if not args.single:
        rate = batch_rate(config, args.robots, args.duration)
        print(f'{args.config}: ClosedLoop of {args.robots} robots x {args.duration:g} s: '
              f'{rate:,.0f} robot-steps/s ({args.robots * args.duration * 200 / rate:.1f} s)')


if __name__ == '__main__':
    main()
