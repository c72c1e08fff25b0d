"""``mip run``: the whole closed loop in one command, with a scripted teleop and a summary.

The four nodes run in this process on one executor (or ``--processes``: one OS process
each), all reading the same :class:`~mip_control.tools.config.Config` (the params file
and the ``--set`` overrides resolved per node), with the scripted teleop
(:class:`~mip_control.ros.director.Director`), a bag recorder and a plot.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Mapping

from mip_control.parameters.tables import NODE_NAMES
from mip_control.ros.dds import apply_dds_defaults
from mip_control.tools.arguments import duration_seconds
from mip_control.tools.config import Config, format_value, load_config
from mip_control.tools.live import add_foxglove_arguments
from mip_control.tools.run_lock import claim_run

__all__ = ['NODE_NAMES', 'add_run_arguments', 'ros_environment', 'ros_overrides', 'run_settings', 'namespace_args',
           'build_nodes', 'node_command', 'stop_processes', 'run_loop', 'run_main']


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``mip run`` (besides ``--config`` and ``--set``)."""
    parser.add_argument('--duration', type=duration_seconds, default=None, metavar='SECONDS',
                        help='simulated time to run, finite and > 0 (default: the '
                             'scenario length)')
    parser.add_argument('--scenario', default=None, metavar='FILE',
                        help='teleop scenario file (default: hold, drive forward, turn, '
                             'stop)')
    parser.add_argument('--lockstep', action=argparse.BooleanOptionalAction, default=True,
                        help='advance the plant only after the wheel command of the '
                             'current stamp arrived (default: lockstep)')
    parser.add_argument('--rtf', type=float, default=None, metavar='FACTOR',
                        help='real-time factor for pacing (default: as fast as possible)')
    parser.add_argument('--processes', action='store_true',
                        help='one process per node instead of all nodes in one process')
    parser.add_argument('--executor', choices=('events', 'single'), default='events',
                        help='rclpy executor for the in-process run (default: events)')
    parser.add_argument('--out', default=None, metavar='DIR',
                        help='output directory for the bag and its plot (default runs/)')
    parser.add_argument('--no-record', action='store_true',
                        help='do not record a bag')
    parser.add_argument('--seed', type=int, default=0,
                        help='random seed of the sensor noise (default: 0)')
    parser.add_argument('--namespace', default='', metavar='NS',
                        help='run the robot in this ROS namespace (its own /NS/clock), e.g. '
                             'a second robot beside a first on the same ROS_DOMAIN_ID')
    parser.add_argument('--animate', action='store_true',
                        help='also write an animation of the run (GIF) next to the plot '
                             '(with --no-record: a new name in --out)')
    add_foxglove_arguments(parser, switch=True)


def ros_environment(private_domain: bool = True) -> bool:
    """DDS discovery on loopback unless the caller chose otherwise; with ``private_domain``
    (a graph of its own: ``mip run``, ``mip identify --experiment``) a random domain
    20..90 unless ``ROS_DOMAIN_ID`` is set. ``mip record`` and ``mip teleop`` join the
    caller's graph, so they keep its domain. Fast DDS announces every 0.25 s unless DDS is
    configured (:mod:`mip_control.ros.dds`). Returns whether the domain was chosen here."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    apply_dds_defaults()                         # quick rediscovery (mip_control.ros.dds)
    if private_domain and 'ROS_DOMAIN_ID' not in os.environ:
        os.environ['ROS_DOMAIN_ID'] = str(random.randint(20, 90))
        return True
    return False


def ros_overrides(values: Mapping[str, Any]):
    """rclpy ``Parameter`` objects of converted values (types as declared)."""
    from rclpy.parameter import Parameter
    return [Parameter(k, value=v) for k, v in values.items()]


def run_settings(node: str, lockstep: bool, rtf: float, seed: int) -> dict[str, Any]:
    """What ``mip run`` sets on top of the params file: plant pacing, sim time.

    The plant starts paused; the director unpauses it once its clients are up
    (:class:`~mip_control.ros.director.Director` with ``start_plant=True``).
    """
    if node == 'plant_sim':
        return {'lockstep': bool(lockstep), 'real_time_factor': float(rtf), 'seed': int(seed),
                'use_sim_time': False, 'paused': True}
    return {'use_sim_time': True}


def namespace_args(namespace: str = '') -> list[str]:
    """ROS arguments that put a node in ``namespace`` with its own sim time.

    rclpy's time source listens on the absolute ``/clock``; ``/clock`` is remapped to the
    namespace's ``clock`` (what plant_sim publishes there), so two robots in two
    namespaces of one domain each follow their own simulation.
    """
    ns = namespace.strip('/')
    return ['-r', f'__ns:=/{ns}', '-r', f'/clock:=/{ns}/clock'] if ns else []


def build_nodes(config: Config | str | Path, *, context=None, lockstep: bool = True,
                rtf: float = 0.0, seed: int = 0, node_extra: Mapping[str, Mapping] | None = None,
                namespace: str = ''):
    """Construct the four nodes in this process, reading ``config`` like ``--params-file``.

    Each node gets the params file, its ``--set`` overrides, the run settings and
    ``node_extra[name]`` (``{parameter: value}``), in that order of precedence (last wins).
    Returns them in :data:`NODE_NAMES` order.
    """
    from mip_control.ros.balance_controller_node import BalanceControllerNode
    from mip_control.ros.state_estimator_node import StateEstimatorNode
    from mip_control.ros.steering_controller_node import SteeringControllerNode
    from mip_sim.plant_sim import PlantSimNode

    if not isinstance(config, Config):
        config = load_config(config)
    classes = {'plant_sim': PlantSimNode, 'state_estimator': StateEstimatorNode,
               'steering_controller': SteeringControllerNode,
               'balance_controller': BalanceControllerNode}
    cli = ['--ros-args', '--params-file', str(config.path), *namespace_args(namespace)]
    kw = {} if context is None else {'context': context}
    nodes = []
    for name in NODE_NAMES:
        values = {**config.node_overrides(name), **run_settings(name, lockstep, rtf, seed),
                  **dict((node_extra or {}).get(name, {}))}
        nodes.append(classes[name](cli_args=cli, parameter_overrides=ros_overrides(values),
                                   **kw))
    return nodes


def node_command(config: Config, node: str, lockstep: bool, rtf: float, seed: int,
                 namespace: str = '') -> list[str]:
    """The command line of one node process, with the same values as in-process.

    Every value is node-qualified (``-p plant_sim:lockstep:=true``): a plain ``-p`` loses
    against the file's node section (ROS precedence).
    """
    path = shutil.which(node) or str(Path(sys.executable).parent / node)
    cmd = [path, '--ros-args', '--params-file', str(config.path), *namespace_args(namespace)]
    values = {**config.node_overrides(node), **run_settings(node, lockstep, rtf, seed)}
    for key, value in values.items():
        cmd += ['-p', f'{node}:{key}:={format_value(value)}']
    return cmd


def _spawn_processes(config: Config, lockstep, rtf, seed, namespace):
    return [subprocess.Popen(node_command(config, n, lockstep, rtf, seed, namespace),
                             start_new_session=True) for n in NODE_NAMES]


def stop_processes(procs, grace: float = 5.0) -> None:
    """End processes started with ``start_new_session=True``: SIGINT to each one's process
    group, then SIGKILL to the groups still there after ``grace`` s; waits for them all."""
    for p in procs:
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGINT)
    end = time.monotonic() + grace
    for p in procs:
        try:
            p.wait(max(end - time.monotonic(), 0.0))
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def run_loop(ros, director, duration: float, *, procs=(), wall_timeout: float | None = None,
             progress=None) -> float:
    """Spin ``ros`` until ``director`` has seen ``duration`` s of sim time.

    Returns the wall seconds since the first ground-truth sample. ``progress`` (e.g.
    ``print``) gets one line per wall second. Raises ``TimeoutError`` after
    ``wall_timeout`` and ``RuntimeError`` if a node process died.
    """
    first: list[tuple[float, float]] = []

    def check():
        if director.conflict:
            raise RuntimeError(director.conflict)
        if not first and director.samples:
            first.append((time.monotonic(), director.sim_time))
        for p in procs:
            if p.poll() is not None:
                raise RuntimeError(f'{p.args[0]} exited with code {p.returncode}')

    def report(_elapsed):
        if director.samples:
            t, v, phi, _, yaw_rate, _, _ = director.log['truth'][-1]
            t0, s0 = first[0] if first else (time.monotonic(), director.sim_time)
            rtf = (director.sim_time - s0) / max(time.monotonic() - t0, 1e-9)
            progress(f'  t = {t:6.2f} s  rtf {rtf:5.2f}  pitch {phi:+.3f} rad  '
                     f'speed {v:+.3f} m/s  yaw rate {yaw_rate:+.3f} rad/s', flush=True)
        else:
            progress('  waiting for plant_sim ...', flush=True)

    start = time.monotonic()
    ros.spin_until(lambda: director.started and director.sim_time >= duration,
                   wall_timeout=wall_timeout,
                   check=check, progress=report if progress is not None else None)
    return time.monotonic() - (first[0][0] if first else start)


def _animate(args, config: Config, bag_path, truth, command, model) -> Path:
    """The run's animation: ``<bag>.gif`` next to the plot, or a new name in ``--out``."""
    from mip_control.tools.animate import animate_run
    from mip_control.tools.bag import new_bag_path
    from mip_control.view.geometry import RobotGeometry
    if bag_path is None:
        bag_path = new_bag_path(args.out or 'runs', f'mip_run_{model.name}')
    path = bag_path.with_name(bag_path.name + '.gif')
    animate_run(path, RobotGeometry.from_model(model), truth, command,
                title=f'mip run: {model.name}, {config.path.name}')
    return path


def loop_latency(plant_status: Mapping[str, str]) -> dict[str, float] | None:
    """``{'p50', 'p99', 'max'}`` (ms) of plant_sim's diagnostics values, if it sent them."""
    try:
        return {k: float(plant_status[f'loop_latency_{k}_ms']) for k in ('p50', 'p99', 'max')}
    except (KeyError, ValueError):
        return None


def run_main(args, config: Config) -> int:
    """Handler of ``mip run`` (see ``mip run --help``); ``config`` is already loaded."""
    chosen_domain = ros_environment()
    from rclpy.executors import ExternalShutdownException
    from rclpy.parameter import Parameter

    from mip_control.ros.director import Director
    from mip_control.ros.lifecycle import RosSession
    from mip_control.tools.metrics import format_summary, summary
    from mip_control.tools.scenario import load_scenario

    try:
        model = config.model('balance_controller')
        config.node_params('plant_sim')              # refuse a bad plant value here
        scenario = load_scenario(args.scenario)
    except ValueError as exc:
        print(f'mip run: error: {exc}', file=sys.stderr)
        return 2
    differences = config.plant_design_differences()
    if differences:
        print('mip run: the simulated robot differs from the design model in: ' + '; '.join(
            f'{name} plant {format_value(p)}, design {format_value(d)}'
            for name, p, d in differences))
    duration = scenario.duration if args.duration is None else args.duration
    if duration <= 0:
        print(f'mip run: error: {scenario.source}: the scenario takes no time (only instant '
              'steps); give --duration SECONDS', file=sys.stderr)
        return 2
    # lockstep: as fast as the loop allows; free-running: real time (as fast as possible
    # without lockstep would leave the controllers behind the plant)
    rtf = (0.0 if args.lockstep else 1.0) if args.rtf is None else args.rtf
    procs = []
    recorder = None
    bag_path = None
    lock = None
    try:
        # one runner per domain and namespace on this host, refused at once (a graph check
        # alone can take seconds: mip_control.tools.run_lock)
        lock = claim_run(args.namespace, pick_domain=chosen_domain)
        ns_args = ['--ros-args', *namespace_args(args.namespace)]
        with RosSession(executor=args.executor) as ros:
            if args.processes:
                procs = _spawn_processes(config, args.lockstep, rtf, args.seed, args.namespace)
                nodes = []
            else:
                nodes = build_nodes(config, context=ros.context, lockstep=args.lockstep,
                                    rtf=rtf, seed=args.seed, namespace=args.namespace)
                ros.add(*nodes)
            # in one process the log taps the nodes' publishers (no DDS round trip)
            director = Director(scenario, context=ros.context, start_plant=True,
                                cli_args=ns_args, subscribe=not nodes)
            if nodes:
                director.attach(nodes)
            ros.add(director)
            if args.foxglove:
                from mip_control.tools.live import view_node
                view = view_node(args, config, context=ros.context,
                                 drive=director.take_command, subscribe=False)
                if view is None:
                    return 2
                director.listen(view.callbacks)
                ros.add(view)
            if not args.no_record:
                from mip_control.ros.recorder import BagRecorder
                from mip_control.tools.bag import new_bag_path
                bag_path = new_bag_path(args.out or 'runs', f'mip_run_{model.name}')
                recorder = BagRecorder(bag_path, storage='mcap', context=ros.context,
                                       cli_args=ns_args, parameter_overrides=[
                                           Parameter('use_sim_time', value=True)])
                ros.add(recorder)
            print(f'mip run: model {model.name} ({config.source}), {duration:.1f} s sim time, '
                  f"{'lockstep' if args.lockstep else 'free-running'}, rtf "
                  f"{'max' if rtf == 0 else rtf}, "
                  f"{'one process per node' if args.processes else 'one process'}, "
                  f'{args.executor} executor')
            wall = run_loop(ros, director, duration, procs=procs, progress=print)
            truth, est, cmd, wheel = director.arrays()
            m = summary(truth, est, cmd, wheel, model.input_limit, wall_time=wall)
            print('summary:')
            print(format_summary(m))
            for name, p, d in differences:
                print(f'  {"plant " + name:<26} {format_value(p):>10} (design {format_value(d)})')
            latency = loop_latency(director.plant_status)
            if latency:
                print(f"  {'loop latency p50/p99/max':<30} {latency['p50']:.3f} / "
                      f"{latency['p99']:.3f} / {latency['max']:.3f} ms (a sample out to its "
                      'wheel_cmd back, wall time, the last 60 s)')
            if recorder is not None:
                from mip_control.tools.plotting import plot_run
                recorder.close()
                png = plot_run(bag_path.with_name(bag_path.name + '.png'), truth, est, cmd,
                               wheel, limit=model.input_limit, unit=model.input_unit,
                               title=f'mip run: {model.name}, {config.path.name}')
                print(f'bag:  {bag_path} ({recorder.message_count} messages, MCAP)\n'
                      f'plot: {png}\n'
                      f'again from the bag: mip analyze {bag_path} --plot {png}')
            if args.animate:
                print(f"animation: {_animate(args, config, bag_path, truth, cmd, model)}")
            args.result = {'metrics': m, 'truth': truth, 'estimate': est, 'command': cmd,
                           'wheel': wheel, 'loop_latency_ms': latency}
    except (KeyboardInterrupt, ExternalShutdownException):
        where = f'; the bag {bag_path} is closed with what arrived' if recorder else ''
        print(f'mip run: interrupted{where}', file=sys.stderr)
        return 130
    except RuntimeError as exc:          # another robot in the way, or a node process died
        print(f'mip run: error: {exc}', file=sys.stderr)
        return 2
    finally:
        stop_processes(procs)
        if lock is not None:
            lock.release()
    return 0
