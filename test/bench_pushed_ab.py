"""Benchmark (not a test): a pushed one-robot plant's cost per control period against the
same plant's unpushed, two checkouts A/B.

For each profile, the plant of ``plant_sim`` (:class:`mip_sim.simulator.Simulator`: the
non-ideal drive and the tyre for the ``*_real.yaml`` ones) replays the states and held
inputs of the profile's demo run in order (the replayer of
:func:`mip_control.bench.plant.drive_replay`, as ``mip bench``'s non-ideal rows replay them),
one period stepped from each, with no wrench and with a constant one (a force along x
and a pitch and a yaw torque, applied once, held for the whole replay); each a child
process (``PYTHONPATH`` the checkout) timing the replays in process CPU time (the best of
5 within the child); rounds alternate the order of A and B, each figure is the median of
the rounds::

    .venv/bin/python test/bench_pushed_ab.py /tmp/main_tree . [--rounds 5]

(``git archive main | tar -x -C /tmp/main_tree`` gives the other checkout.)
"""
from __future__ import annotations

from ab_runs import pair_main

CHILD = r'''
import json, sys, time
from mip_control.bench.plant import drive_replay
from mip_control.config import load_config
from mip_sim.simulator import Simulator
config = load_config(sys.argv[1])
_, _, replayer, k = drive_replay(config, 2.0)
params = {**config.node_params('plant_sim'), 'command_timeout': 0.0,
          'disturbance_duration': 1e6}


def replay(pushed):
    plant = Simulator(params).plant
    if pushed:
        plant.apply_disturbance([2.0, 0.0, 0.0], [0.0, 0.05, 0.02])
    period = replayer(plant)
    start = time.process_time()
    for _ in range(k):
        period()
    return (time.process_time() - start) / k * 1e6


a, b = [], []
for _ in range(5):
    a.append(replay(False))
    b.append(replay(True))
print(json.dumps({'free_us': min(a), 'pushed_us': min(b)}))
'''


def main() -> None:
    pair_main(__doc__, CHILD, ('free_us', 'pushed_us'), ('free', 'pushed'),
              'mip.yaml,twsbt.yaml,mip_real.yaml,twsbt_real.yaml')


if __name__ == '__main__':
    main()
