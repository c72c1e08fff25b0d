"""Benchmarks of the ROS graph, each in a fresh process (``python -m ...graph TASK ARGS``).

A fresh interpreter per measurement: no DDS participant, cache or import of one
measurement is left over for the next. Each task prints one JSON line (its result) last.

Tasks
-----
``run CONFIG SECONDS [--processes] [--realtime]``
    ``mip run --no-record`` itself (:func:`mip_control.ros.graph.run_graph`):
    the real-time factor and the plant's loop latency (a sample out to its ``wheel_cmd``
    back, wall time). ``--realtime``: free-running at real-time pacing (``--no-lockstep
    --rtf 1``), for the latency.
``bare SECONDS [--raw]``
    The bare four-hop loop (:mod:`mip_control.bench.bare_loop`).
``bare-realtime SECONDS [--raw]``
    The bare four-hop loop across processes at real-time pacing: its loop latency
    (:func:`mip_control.bench.bare_loop.run_bare_realtime`; the four node
    processes are this task's children).
``startup CONFIG``
    Wall seconds from starting ``mip run`` (a new process) to the first simulated sample
    (ground truth stamped after 0) seen by a subscriber started before it.
``robots CONFIG COUNT SECONDS``
    ``COUNT`` robots, each the four nodes and a scripted teleop in its own namespace, in
    one process on one executor, lockstep: each one's real-time factor.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

__all__ = ['run_task']


def _mip_run(config: str, seconds: float, processes: bool, realtime: bool) -> dict:
    from mip_control.config import load_config
    from mip_control.ros.graph import RunOptions, ros_environment, run_graph
    from mip_control.scenario import load_scenario

    chosen = ros_environment()
    options = RunOptions(seconds, lockstep=not realtime, rtf=1.0 if realtime else 0.0,
                         processes=processes, record_dir=None)
    result = run_graph(load_config(config), load_scenario(None), options,
                       chosen_domain=chosen)
    return {'rtf': result.metrics['real_time_factor'], 'latency_ms': result.loop_latency_ms}


def _startup(config: str) -> dict:
    """``mip run`` at real-time pacing; a subscriber here (started first) takes the first
    sample it gets, stamped ``t``: the first sample went out ``t`` before (real time), so
    a late DDS match between the two processes does not count as start-up."""
    import signal

    from nav_msgs.msg import Odometry
    from rclpy.node import Node

    from mip_control.ros.cdr import stamp_of
    from mip_control.ros.lifecycle import RosSession
    from mip_control.ros.qos import SENSOR_QOS

    seen: list[tuple[float, float]] = []

    def on_truth(raw):
        t = stamp_of(raw) * 1e-9
        if not seen and t > 0:
            seen.append((time.monotonic(), t))

    with RosSession(signals=False) as ros:
        node = Node('mip_bench_startup', context=ros.context)
        node.create_subscription(Odometry, 'ground_truth/odom', on_truth, SENSOR_QOS, raw=True)
        ros.add(node)
        start = time.monotonic()
        proc = subprocess.Popen([sys.executable, '-m', 'mip_control.cli.main', 'run',
                                 '--no-record', '--config', config, '--duration', '60',
                                 '--rtf', '1'],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

        def alive():
            if proc.poll() is not None:
                raise RuntimeError(f'mip run exited with {proc.returncode} before a sample: '
                                   f'{proc.stderr.read()[-600:]}')
        try:
            ros.spin_until(lambda: bool(seen), wall_timeout=60, check=alive, poll=0.005)
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
            proc.communicate(timeout=60)
    wall, t = seen[0]
    return {'startup_s': wall - start - t, 'first_seen_stamp_s': t}


def _robots(config: str, count: int, seconds: float) -> dict:
    from mip_control.config import load_config
    from mip_control.ros.director import Director
    from mip_control.ros.graph import build_nodes, namespace_args
    from mip_control.ros.lifecycle import RosSession
    from mip_control.scenario import load_scenario

    cfg = load_config(config)
    with RosSession() as ros:
        directors = []
        for i in range(count):
            ns = f'robot{i}'
            nodes = build_nodes(cfg, context=ros.context, namespace=ns)
            ros.add(*nodes)
            d = Director(load_scenario(None), context=ros.context, start_plant=True,
                         subscribe=False, cli_args=['--ros-args', *namespace_args(ns)])
            d.attach(nodes)
            ros.add(d)
            directors.append(d)
        ros.spin_until(lambda: all(d.samples for d in directors), wall_timeout=60)
        start = time.monotonic()
        t0 = [d.sim_time for d in directors]
        ros.spin_until(lambda: all(d.sim_time - s >= seconds for d, s in zip(directors, t0)),
                       wall_timeout=600)
        wall = time.monotonic() - start
        rtf = [(d.sim_time - s) / wall for d, s in zip(directors, t0)]
    return {'robots': count, 'rtf_each': rtf, 'rtf_min': min(rtf),
            'robot_seconds_per_s': sum(rtf)}


def run_task(task: str, *args: str, timeout: float = 900.0) -> dict:
    """Run one task in a new interpreter; its JSON result (raises on failure)."""
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    proc = subprocess.run([sys.executable, '-m', __name__, task, *map(str, args)], env=env,
                          capture_output=True, text=True, timeout=timeout)
    lines = proc.stdout.strip().splitlines()
    if proc.returncode or not lines:
        raise RuntimeError(f'bench task {task} {" ".join(map(str, args))} failed '
                           f'({proc.returncode}): {proc.stderr.strip()[-800:]}')
    return json.loads(lines[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='python -m mip_control.bench.graph')
    parser.add_argument('task', choices=('run', 'bare', 'bare-realtime', 'startup', 'robots'))
    parser.add_argument('args', nargs='*')
    parser.add_argument('--processes', action='store_true')
    parser.add_argument('--realtime', action='store_true')
    parser.add_argument('--raw', action='store_true')
    a = parser.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if a.task == 'run':
        out = _mip_run(a.args[0], float(a.args[1]), a.processes, a.realtime)
    elif a.task == 'bare':
        from mip_control.bench.bare_loop import run_bare_loop
        out = run_bare_loop(float(a.args[0]), raw=a.raw)
    elif a.task == 'bare-realtime':
        from mip_control.bench.bare_loop import run_bare_realtime
        out = run_bare_realtime(float(a.args[0]), raw=a.raw)
    elif a.task == 'startup':
        out = _startup(a.args[0])
    else:
        out = _robots(a.args[0], int(a.args[1]), float(a.args[2]))
    print(json.dumps(out))
    return 0


if __name__ == '__main__':
    sys.exit(main())
