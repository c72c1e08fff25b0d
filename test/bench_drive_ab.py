"""Benchmark (not a test): the non-ideal plant's cost per control period against the
ideal one's, two checkouts A/B.

The figures of ``mip bench``'s non-ideal rows (:func:`mip_control.bench.plant.drive_figures`:
one period of the ``*_real.yaml`` profile's plant and of the same robot's ideal plant,
from the same states and held inputs of the profile's demo run, replayed in order), each
a child process (``PYTHONPATH`` the checkout) timing the replays in process CPU time
(the best of 5 replays within the child); rounds alternate the order of A and B, each
figure is the median of the rounds::

    .venv/bin/python test/bench_drive_ab.py /tmp/main_tree . [--rounds 5]

(``git archive main | tar -x -C /tmp/main_tree`` gives the other checkout.)
"""
from __future__ import annotations

from ab_runs import pair_main

CHILD = r'''
import json, sys, time
from mip_control.bench.plant import drive_replay
from mip_control.config import load_config
plain, nonideal, replayer, k = drive_replay(load_config(sys.argv[1]), 2.0)


def replay(plant):
    period = replayer(plant)
    start = time.process_time()
    for _ in range(k):
        period()
    return (time.process_time() - start) / k * 1e6


a, b = [], []
for _ in range(5):
    a.append(replay(plain))
    b.append(replay(nonideal))
print(json.dumps({'ideal_us': min(a), 'nonideal_us': min(b)}))
'''


def main() -> None:
    pair_main(__doc__, CHILD, ('ideal_us', 'nonideal_us'), ('ideal', 'non-ideal'),
              'mip_real.yaml,twsbt_real.yaml')


if __name__ == '__main__':
    main()
