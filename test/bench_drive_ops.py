"""Benchmark (not a test): the non-ideal plant's cost per control period against the
ideal one's counted in Python bytecodes, a deterministic measure beside the clock.

The replays of ``mip bench``'s non-ideal rows (:func:`mip_control.bench.plant.drive_figures`:
the ``*_real.yaml`` profile's plant and the same robot's ideal plant, from the same states
and held inputs of the profile's demo run, in order) under ``sys.settrace`` with opcode
events: the bytecodes executed per period by each, and per function for the non-ideal
plant (beside the ideal's)::

    .venv/bin/python test/bench_drive_ops.py [--config mip_real.yaml] [--top 20]

A bytecode is not a fixed time (a call costs more than an add), so the ratio is a guide
to the clock's, not the clock's itself; what it has over the clock is that other work on
the machine does not move it.
"""
from __future__ import annotations

import argparse
import collections
import sys


def _count(period, k: int):
    """``(bytecodes per period, per function, calls per period per function)`` of replaying
    the demo's ``k`` periods (``period``: a replayer of
    :func:`mip_control.bench.plant.drive_replay`)."""
    total, per, calls = [0], collections.Counter(), collections.Counter()

    def replay():
        for _ in range(k):
            period()

    def local(frame, event, arg):
        if event == 'opcode':
            total[0] += 1
            per[frame.f_code.co_name] += 1
        return local

    def tracer(frame, event, arg):
        calls[frame.f_code.co_name] += 1
        frame.f_trace_opcodes = True
        return local
    replay()                        # (the wheels' stick as the replay leaves it)
    sys.settrace(tracer)
    try:
        replay()
    finally:
        sys.settrace(None)
    return (total[0] / k, {name: n / k for name, n in per.items()},
            {name: n / k for name, n in calls.items()})


def main() -> None:
    from mip_control.bench.plant import drive_replay
    from mip_control.config import load_config

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--config', default='mip_real.yaml')
    parser.add_argument('--top', type=int, default=20)
    args = parser.parse_args()
    real = load_config(args.config)
    plain, nonideal, replayer, k = drive_replay(real, 1.0)
    a, per_a, calls_a = _count(replayer(plain), k)
    b, per_b, calls_b = _count(replayer(nonideal), k)
    print(f'{args.config}: bytecodes per period, ideal {a:.0f}, non-ideal {b:.0f}, '
          f'ratio {b / a:.2f}')
    ea, eb = calls_a['accelerations'], calls_b['accelerations']
    print(f'  the model\'s accelerations evaluated per period: ideal {ea:.2f}, '
          f'non-ideal {eb:.2f}, ratio {eb / ea:.2f}')
    print(f'  {"function":28s} {"non-ideal":>9s} {"ideal":>9s}')
    for name, n in sorted(per_b.items(), key=lambda kv: -kv[1])[:args.top]:
        print(f'  {name:28s} {n:9.0f} {per_a.get(name, 0.0):9.0f}')


if __name__ == '__main__':
    main()
