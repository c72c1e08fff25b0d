"""Benchmark (not a test): the ROS-free loop's cost per control period, two checkouts A/B.

Each figure is one child process (``PYTHONPATH`` the checkout) running 3.5 s of
:class:`mip_sim.closed_loop.ClosedLoop` (the scenario of ``test/test_batch_loop.py``,
robots of varied mass, initial pitch, push and push duration, metrics kept) and timing
the run's process CPU time; rounds alternate the order of A and B, each figure is the
median of the rounds. ``same`` says every run of A and of B gave the same digest of the
trace, the metrics and the final state (bit for bit). ``0`` robots is one robot on
floats::

    .venv/bin/python test/bench_batch_ab.py /tmp/main_tree . [--rounds 5] [--robots 0,1,10,64]
        [--configs mip_real.yaml,twsbt_real.yaml]

(``git archive main | tar -x -C /tmp/main_tree`` gives the other checkout.)
"""
from __future__ import annotations

import argparse

from ab_runs import alternating, child_json, median

CHILD = r'''
import hashlib, json, sys, time
import numpy as np
from mip_control.config import load_config
from mip_control.scenario import Scenario
from mip_sim.closed_loop import ClosedLoop
name, n, secs = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
STEPS = [{'arm': True}, {'duration': 1.0}, {'duration': 0.8, 'linear': 0.5},
         {'push': [0.0, 0.0, 0.0]}, {'duration': 0.7, 'angular': 1.0}]
cfg = load_config(name)
p = cfg.node_params('plant_sim')
model = cfg.model_name('plant_sim')
mass, force = {'mip': ('pendulum.M_P', 60.0), 'twsbt': ('rider.m_P', 600.0)}[model]
if n == 0:
    loop, pushes = ClosedLoop.from_config(cfg, seed=3, metrics=True), None
else:
    plant = [{mass: p[mass] * (0.9 + 0.2 * k / n), 'initial_state.phi': 0.02 * (k % 5) - 0.04,
              'disturbance_duration': 0.05 + 0.05 * (k % 3)} for k in range(n)]
    loop = ClosedLoop.from_config(cfg, plant=plant, seed=3, metrics=True)
    pushes = [(force * (k % 4) / 3, 0.0, 0.0) for k in range(n)]
start = time.process_time()
trace = loop.run(secs, Scenario(STEPS), pushes=pushes)
cpu = time.process_time() - start
digest = hashlib.sha256()
for part in trace.arrays():
    for key in sorted(part):
        digest.update(np.ascontiguousarray(part[key]).tobytes())
for key, value in sorted(loop.metrics.results().items()):
    digest.update(np.ascontiguousarray(value).tobytes())
digest.update(np.ascontiguousarray(loop.plant.state).tobytes())
periods = round(secs / (loop.plant.period_ns * 1e-9))
print(json.dumps({'ms': cpu / periods * 1e3, 'digest': digest.hexdigest()}))
'''


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('a')
    parser.add_argument('b')
    parser.add_argument('--rounds', type=int, default=5)
    parser.add_argument('--seconds', type=float, default=3.5)
    parser.add_argument('--robots', default='0,1,10,64')
    parser.add_argument('--configs', default='twsbt.yaml,mip.yaml',
                        help='packaged configs, comma-separated (e.g. mip_real.yaml)')
    args = parser.parse_args()
    for config in args.configs.split(','):
        for robots in (int(r) for r in args.robots.split(',')):
            runs = alternating(args.a, args.b, args.rounds, lambda tree: child_json(
                tree, CHILD, config, robots, args.seconds))
            digests = {t: {x['digest'] for x in runs[t]} for t in runs}
            ma, mb = (median([x['ms'] for x in runs[t]]) for t in (args.a, args.b))
            same = digests[args.a] == digests[args.b] and len(digests[args.a]) == 1
            print(f'{config:11s} robots {robots or "float":>5}: A {ma:.3f} ms  B {mb:.3f} ms '
                  f' A/B {ma / mb:.2f}  same {same}', flush=True)


if __name__ == '__main__':
    main()
