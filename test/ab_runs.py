"""Two checkouts A/B for the benchmarks in test/ (not a test): each measurement a child
process with ``PYTHONPATH`` on its checkout, the rounds alternating which checkout goes
first, the figures their medians."""
from __future__ import annotations

import json
import os
import subprocess
import sys


def child_json(tree: str, code: str, *args) -> dict:
    """The JSON object that ``python -c code args...`` prints last, run on ``tree``."""
    env = dict(os.environ, PYTHONPATH=os.path.abspath(tree))
    out = subprocess.run([sys.executable, '-c', code, *map(str, args)], env=env,
                         capture_output=True, text=True, check=True, cwd='/')
    return json.loads(out.stdout.strip().splitlines()[-1])


def alternating(a: str, b: str, rounds: int, measure) -> dict[str, list]:
    """``{a: [...], b: [...]}``: ``measure(tree)`` ``rounds`` times each, A first in the
    even rounds and B first in the odd ones."""
    runs = {a: [], b: []}
    for r in range(rounds):
        for tree in (a, b) if r % 2 == 0 else (b, a):
            runs[tree].append(measure(tree))
    return runs


def median(values):
    return sorted(values)[len(values) // 2]


def pair_main(doc: str, child: str, keys: tuple[str, str], names: tuple[str, str],
              configs: str) -> None:
    """The command of a benchmark that times two figures per config in a child process
    (``child``: code printing ``{keys[0]: us, keys[1]: us}`` for the config given as its
    argument): ``A B [--rounds N] [--configs a.yaml,b.yaml]``; prints each checkout's
    medians and the second figure's ratio to the first, then B against A."""
    import argparse
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument('a')
    parser.add_argument('b')
    parser.add_argument('--rounds', type=int, default=5)
    parser.add_argument('--configs', default=configs)
    args = parser.parse_args()
    first, second = keys
    for config in args.configs.split(','):
        runs = alternating(args.a, args.b, args.rounds,
                           lambda tree: child_json(tree, child, config))
        med = {t: {key: median([x[key] for x in runs[t]]) for key in keys} for t in runs}
        for label, t in (('A', args.a), ('B', args.b)):
            m = med[t]
            print(f'{config:16s} {label}: {names[0]} {m[first]:6.1f} us  {names[1]} '
                  f'{m[second]:6.1f} us  ratio {m[second] / m[first]:.2f}', flush=True)
        a, b = med[args.a], med[args.b]
        print(f'{config:16s} {names[1]} B/A {b[second] / a[second]:.2f}  '
              f'{names[0]} B/A {b[first] / a[first]:.2f}', flush=True)
