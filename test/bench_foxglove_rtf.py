"""Benchmark (not a test): the lockstep real-time factor of ``mip run`` with the live view
off and on, side by side on one machine.

Runs ``mip run --no-record`` (A: view off) and ``mip run --no-record --foxglove`` with a
WebSocket client subscribed to every channel (B: view on, someone watching), alternately,
``--runs`` times each, and prints the real-time factor each run reports (its own summary:
sim time over wall time from the first sample), the medians, their ratio and the median
of the ratios of the pairs (a pair runs back to back, so it shares the machine's load)::

    .venv/bin/python test/bench_foxglove_rtf.py --runs 5 [--config twsbt.yaml]
"""
from __future__ import annotations

import argparse
import os
import re
import socket
import statistics
import subprocess
import sys
import threading
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from foxglove_client import FoxgloveClient  # noqa: E402

from mip_control.view.foxglove_view import CHANNELS  # noqa: E402

MIP = str(Path(sys.executable).parent / 'mip')


def _rtf(output: str) -> float:
    return float(re.search(r'real-time factor\s+([0-9.]+)', output).group(1))


def _port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def run(extra: list[str], watch: bool, config: str) -> tuple[float, int]:
    """One ``mip run``; with ``watch`` a client subscribes to everything. (rtf, messages)"""
    port = _port()
    cmd = [MIP, 'run', '--no-record', '--config', config, *extra]
    if watch:
        cmd += ['--foxglove', '--foxglove-port', str(port)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    got = [0]
    if watch:
        def watcher():
            client = FoxgloveClient(f'ws://127.0.0.1:{port}', timeout=30)
            client.wait(lambda: set(CHANNELS) <= set(client.channels), what='channels')
            client.subscribe(*client.channels)
            client.wait(lambda: client.closed is not None, timeout=600, what='end of run')
            got[0] = sum(len(v) for v in client.messages.values())
        thread = threading.Thread(target=watcher, daemon=True)
        thread.start()
    out, _ = proc.communicate(timeout=600)
    if watch:
        thread.join(30)
    if proc.returncode:
        raise RuntimeError(out)
    return _rtf(out), got[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=5)
    parser.add_argument('--config', default='mip.yaml')
    args = parser.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    off, on = [], []
    for k in range(args.runs):
        off.append(run([], False, args.config)[0])
        rtf, n = run([], True, args.config)
        on.append(rtf)
        print(f'run {k + 1}: view off {off[-1]:.2f}x, view on (watched, {n} messages) '
              f'{on[-1]:.2f}x', flush=True)
    a, b = statistics.median(off), statistics.median(on)
    pairs = statistics.median(y / x for x, y in zip(off, on))
    print(f'median real-time factor: off {a:.2f}x (range {min(off):.2f}-{max(off):.2f}), '
          f'on {b:.2f}x (range {min(on):.2f}-{max(on):.2f}); on/off {b / a:.3f}, '
          f'median of the pairs {pairs:.3f}')


if __name__ == '__main__':
    main()
