"""The ``mip trials`` subcommand: the real-robot trials side by side (no rclpy).

``--config`` is the real-robot profile (default the packaged ``mip_real.yaml``; ``--set``
applies to it); ``--ideal`` the ideal robot it is compared with (default the packaged
file of the same model, ``mip.yaml`` or ``twsbt.yaml``). The trials and what each
measures: :mod:`mip_control.analysis.trials`.
"""
from __future__ import annotations

import argparse
import json
import math

from mip_control.analysis.trials import TRIALS, trials_table
from mip_control.config import load_config

__all__ = ['add_trials_arguments', 'trials_main']

COLUMNS = (('ideal', 'ideal'), ('real_off', 'real, comp. off'), ('real_on', 'real, comp. on'))


def add_trials_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mip trials`` (``--config``/``--set`` from the common options)."""
    parser.add_argument('--ideal', default=None, metavar='PATH',
                        help="the ideal robot to compare with (default: the packaged file of "
                             "the real profile's model, mip.yaml or twsbt.yaml)")
    parser.add_argument('--trial', action='append', default=None, metavar='NAME',
                        choices=[t.name for t in TRIALS],
                        help='run only this trial (repeatable; default all: '
                             + ', '.join(t.name for t in TRIALS) + ')')
    parser.add_argument('--json', action='store_true', help='machine-readable output')


def _cell(values: dict) -> str:
    if 'n/a' in values:
        return 'n/a'
    parts = []
    for key, value in values.items():
        if isinstance(value, bool):
            parts.append(f'{key} {"yes" if value else "no"}')
        elif isinstance(value, float):
            parts.append(f'{key} {value:.4g}' if math.isfinite(value) else f'{key} -')
        else:
            parts.append(f'{key} {value}')
    return ', '.join(parts)


def format_trials(table: dict, ideal: str, real: str) -> str:
    """The table: one block per trial, one line per robot."""
    lines = [f'ideal: {ideal}; real: {real}']
    for name, row in table.items():
        cond = f" (--set {' '.join(row['sets'])})" if row['sets'] else ''
        if row.get('told'):
            cond += f"; comp. on told --set {' '.join(row['told'])}"
        lines.append(f"{name}: {row['what']}{cond}")
        for key, label in COLUMNS:
            lines.append(f'  {label:<16} {_cell(row[key])}')
        reasons = {row[k]['n/a'] for k, _ in COLUMNS if 'n/a' in row[k]}
        lines.extend(f'  (n/a: {r})' for r in sorted(reasons))
    return '\n'.join(lines)


def trials_main(args: argparse.Namespace) -> int:
    """Run the trials; 0 (the numbers are the answer, there is no pass or fail)."""
    real = load_config(args.config or 'mip_real.yaml', args.set)
    model = real.model_name('plant_sim')
    ideal = load_config(args.ideal or f'{model}.yaml')
    table = trials_table(ideal, real, args.trial)
    if args.json:
        print(json.dumps({'ideal': str(ideal.path), 'real': real.source, 'trials': table},
                         indent=2, default=float))
    else:
        print(format_trials(table, str(ideal.path), real.source))
    return 0
