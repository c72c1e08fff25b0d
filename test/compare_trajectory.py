"""The ROS-free closed loop of this checkout against another checkout's, same seed.

    .venv/bin/python test/compare_trajectory.py --against /path/to/other/checkout

Runs the default drive plus a 60 N push (11 s) on both configs, in this interpreter for
this checkout and in a child interpreter with the other checkout first on ``sys.path``,
and prints the largest difference of each logged column of the truth and the estimate.
A speed-up that keeps the behaviour gives differences at rounding level; with the
transporter's quantised encoders one last-bit change can move a tick (see
``docs/speed.md``), and ``--perturb 1e-13`` shows that resolution: the other checkout with the
initial pitch moved by that much.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

COLUMNS = ('t', 'v', 'phi', 'delta', 'yaw_rate', 'X', 'Y')
CONFIGS = ('mip.yaml', 'twsbt.yaml')


def trajectories(perturb: float = 0.0) -> dict:
    """``{config: {'truth': rows, 'estimate': rows}}`` of this interpreter's mip_control."""
    import mip_control
    from mip_control.config import load_config
    from mip_control.scenario import DEFAULT_SCENARIO, Scenario
    from mip_sim.closed_loop import ClosedLoop

    steps = DEFAULT_SCENARIO + [{'push': [60.0, 0.0, 0.0]}, {'duration': 2.0}]
    out = {'source': str(Path(mip_control.__file__).parents[1])}
    for name in CONFIGS:
        loop = ClosedLoop.from_config(load_config(name))
        if perturb:
            loop.plant.state[2] += perturb
        truth, est, _, _ = loop.run(11.0, Scenario(steps)).arrays()
        out[name] = {key: np.column_stack([log[c] for c in COLUMNS]).tolist()
                     for key, log in (('truth', truth), ('estimate', est))}
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--against', required=True, type=Path,
                        help='the other checkout (its top directory)')
    parser.add_argument('--perturb', type=float, default=0.0,
                        help="move the other checkout's initial pitch by this (rad)")
    parser.add_argument('--child', action='store_true', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(trajectories(args.perturb)))
        return 0
    code = (f'import sys; sys.path.insert(0, {str(args.against.resolve())!r}); '
            f'sys.argv = ["", "--child", "--against", ".", "--perturb", "{args.perturb!r}"]; '
            f'import runpy; runpy.run_path({str(Path(__file__).resolve())!r}, '
            f'run_name="__main__")')
    other = json.loads(subprocess.run([sys.executable, '-c', code], check=True,
                                      capture_output=True, text=True).stdout)
    ours = trajectories()
    print(f"this: {ours['source']}, against: {other['source']}")
    for name in CONFIGS:
        for key in ('truth', 'estimate'):
            a, b = np.asarray(ours[name][key]), np.asarray(other[name][key])
            n = min(len(a), len(b))
            diff = np.abs(a[:n] - b[:n]).max(axis=0)
            cols = ', '.join(f'{c} {d:.1e}' for c, d in zip(COLUMNS, diff))
            print(f'{name:<11} {key:<9} max |difference| {diff.max():.2e} ({cols}; '
                  f'{len(a)} and {len(b)} rows)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
