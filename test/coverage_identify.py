"""Coverage of the whole-robot identification's 95 % intervals over hidden-truth robots.

    .venv/bin/python test/coverage_identify.py [--seeds 20] [--out coverage.json]

For each seed a robot is drawn (test/identify_truth.py: every physical parameter of
mip.yaml +-30 %) and identified twice through the experiments only:

``nominal``
    mip.yaml's sensors (encoder 4096 counts per wheel revolution, the gyro and
    accelerometer noise and gyro bias of mip.yaml) and each experiment's own duration;
``stressed``
    a 4x coarser encoder (1024 counts/rev: 4x the quantisation noise of the encoder
    angle, the noise every fit sees) and every experiment 20 % shorter (the motor 16 s
    instead of 20, the swing 4 s instead of 5, the spin 2.4 s instead of 3, each hold level
    settled over 0.8 s instead of 1 s and held at least 1.6 s instead of 2).

It prints, per identified quantity and condition, the coverage of the truth by the 95 %
interval, the median interval half-width and the worst error (%), and writes them as JSON.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from identify_truth import identify_truth, sets  # noqa: E402

from mip_control.config import load_config  # noqa: E402
from mip_control.models.registry import make_model  # noqa: E402

CONDITIONS = {
    'nominal': {},
    'stressed': {'plant_extra': {'sensors.encoder_ticks_per_rev': 1024.0},
                 'durations': {'motor': 16.0, 'swing': 4.0, 'spin': 2.4},
                 'options': {'hold': {'window': 0.8, 'min_level': 1.6}}},
}
QUANTITIES = ('motor.a', 'motor.b', 'pendulum.J_P', 'pendulum.L', 'pendulum.J_P_delta',
              'motor.J_m', 'motor.K_e')


def one(seed: int, condition: str) -> dict:
    truth, est, res = identify_truth(seed, noise_seed=seed, **CONDITIONS[condition])
    model = make_model(load_config(None, sets(truth)).node_params('plant_sim'))
    a, b = model.held_wheel_dynamics()
    pairs = {'motor.a': (res['motor']['a'], a), 'motor.b': (res['motor']['b'], b)}
    for q in QUANTITIES[2:]:
        pairs[q] = (est[q], truth[q])
    return {q: {'error_pct': 100 * (e.value / t - 1), 'covers': bool(e.covers(t)),
                'halfwidth_pct': 100 * e.relative_halfwidth} for q, (e, t) in pairs.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seeds', type=int, default=20)
    ap.add_argument('--out', default=None)
    args = ap.parse_args()
    rows = {c: [one(s, c) for s in range(args.seeds)] for c in CONDITIONS}
    summary = {}
    for c, runs in rows.items():
        for q in QUANTITIES:
            cov = float(np.mean([r[q]['covers'] for r in runs]))
            hw = float(np.median([r[q]['halfwidth_pct'] for r in runs]))
            worst = float(np.max([abs(r[q]['error_pct']) for r in runs]))
            summary.setdefault(q, {})[c] = {'coverage': cov, 'median_halfwidth_pct': hw,
                                            'worst_error_pct': worst}
    print(f"{'quantity':<20}" + ''.join(f'{c + " cover":>16}{"half-width %":>14}'
                                       f'{"worst err %":>13}' for c in CONDITIONS))
    for q, by in summary.items():
        print(f'{q:<20}' + ''.join(f"{by[c]['coverage']:>16.2f}"
                                   f"{by[c]['median_halfwidth_pct']:>14.4f}"
                                   f"{by[c]['worst_error_pct']:>13.4f}" for c in CONDITIONS))
    if args.out:
        Path(args.out).write_text(json.dumps({'seeds': args.seeds, 'summary': summary,
                                              'runs': rows}, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
