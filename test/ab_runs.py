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
