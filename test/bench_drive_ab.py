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
from mip_control.bench.plant import closed_loop_samples
from mip_control.config import load_config
from mip_sim.integrator import Plant
from mip_sim.simulator import Simulator
real = load_config(sys.argv[1])
loop, states, inputs = closed_loop_samples(real, 2.0)
k = len(states)
ideal = loop.plant
nonideal = Simulator({**real.node_params('plant_sim'), 'command_timeout': 0.0}).plant
plain = Plant(ideal.model, 1.0 / ideal.dt, 1e9 / ideal.period_ns, 0.0,
              ideal.ground_pitch_limit, 0.1, states[0])


def replay(plant):
    ground = plant.ground if plant.ground is not None and plant.ground.traction else None
    start = time.process_time()
    for i in range(k):
        plant.state = states[i]
        if ground is not None:
            ground.wheel = [float(states[i][0]), float(states[i][1])]
        plant.set_command(inputs[i])
        plant.step_control_period()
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
