"""The closed loop as a ROS graph: the four nodes, a scripted teleop, a recorder (rclpy).

:func:`run_graph` is what ``mip run`` runs and returns a :class:`RunResult` (the summary
metrics and the logged series); the command (:mod:`mip_control.cli.run`) parses the
arguments and prints. The pieces serve the tests and the bench too: :func:`build_nodes`
makes the four nodes in this process from one :class:`~mip_control.config.Config` (the
params file and the ``--set`` overrides resolved per node), :func:`node_command` the
command line of one node process, :func:`run_loop` spins until the scripted teleop
(:class:`~mip_control.ros.director.Director`) has seen the sim time asked for.
"""
from __future__ import annotations

import contextlib
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

from mip_control.config import Config, format_value, load_config
from mip_control.conventions.interface import plant_loop_latency
from mip_control.parameters.tables import NODE_NAMES
from mip_control.ros.dds import apply_dds_defaults
from mip_control.ros.run_lock import claim_run

__all__ = ['NODE_NAMES', 'ros_environment', 'ros_overrides', 'run_settings', 'namespace_args',
           'build_nodes', 'node_command', 'stop_processes', 'run_loop', 'loop_latency',
           'RunOptions', 'RunResult', 'RunInterrupted', 'run_graph']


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


def loop_latency(plant_status: Mapping[str, str]) -> dict[str, float] | None:
    """``{'p50', 'p99', 'max'}`` (ms) of plant_sim's diagnostics values, if it sent them
    (:func:`~mip_control.conventions.interface.plant_loop_latency`)."""
    return plant_loop_latency(plant_status)


@dataclass(frozen=True)
class RunOptions:
    """How :func:`run_graph` runs the loop (``mip run``'s options)."""

    duration: float
    lockstep: bool = True
    rtf: float = 0.0
    seed: int = 0
    processes: bool = False
    executor: str = 'events'
    namespace: str = ''
    record_dir: str | Path | None = 'runs'   # None: no bag


@dataclass
class RunResult:
    """What a run of :func:`run_graph` gives: the summary and the logged series.

    ``truth``, ``estimate``, ``command``, ``wheel`` are the director's arrays
    (:meth:`~mip_control.ros.director.Director.arrays`); ``loop_latency_ms`` the plant's
    ``{'p50', 'p99', 'max'}`` (a sample out to its ``wheel_cmd`` back, wall time), if it
    sent them; ``bag`` the bag directory (closed) and ``messages`` its message count;
    ``recording_failure`` the line of a disk failure under the bag (``None`` if none):
    the run went on without recording from then on.
    """

    metrics: dict
    truth: Any
    estimate: Any
    command: Any
    wheel: Any
    loop_latency_ms: dict | None
    wall_time: float
    bag: Path | None = None
    messages: int = 0
    extra: dict = field(default_factory=dict)
    recording_failure: str | None = None


class RunInterrupted(Exception):
    """Ctrl-C or an external shutdown ended the run; ``bag`` is closed with what arrived."""

    def __init__(self, bag: Path | None):
        super().__init__('interrupted')
        self.bag = bag


def node_environment(environ: Mapping[str, str] = os.environ) -> dict[str, str]:
    """The environment of a node process: ``environ`` with OpenBLAS on one thread unless
    it says otherwise. The nodes' matrices are 2x2 to 8x8, too small for BLAS threads to
    pay, and waking a BLAS thread per call costs milliseconds on a loaded core."""
    return {'OPENBLAS_NUM_THREADS': '1', **environ}


def _spawn_processes(config: Config, options: RunOptions):
    env = node_environment()
    return [subprocess.Popen(node_command(config, n, options.lockstep, options.rtf,
                                          options.seed, options.namespace),
                             env=env, start_new_session=True) for n in NODE_NAMES]


def run_graph(config: Config, scenario, options: RunOptions, *,
              chosen_domain: bool = False,
              add_view: Callable[[Any, Any], Any] | None = None,
              progress: Callable[..., None] | None = None,
              warn: Callable[[str], None] | None = None) -> RunResult:
    """Run the closed loop for ``options.duration`` s of sim time and summarise it.

    Parameters
    ----------
    config : Config
        The params file with its overrides.
    scenario : Scenario
        The scripted teleop (:mod:`mip_control.scenario`).
    options : RunOptions
    chosen_domain : bool
        ``ROS_DOMAIN_ID`` was picked at random (:func:`ros_environment`): another free one
        may be taken if this one is busy (:func:`~mip_control.ros.run_lock.claim_run`).
    add_view : callable, optional
        ``add_view(context, director)`` returns a node to add beside the graph (the live
        view: its ``callbacks`` listen to the director's log); what it raises ends the run
        before it starts.
    progress : callable, optional
        Called like ``print`` with one line when the run starts and each wall second.
    warn : callable, optional
        ``warn(line)`` when the disk fails under the bag (full): the run goes on without
        recording, since the loop and its summary do not need the disk; the bag keeps what
        was on disk (:class:`~mip_control.bags.writer.BagWriteError`).

    Raises
    ------
    RuntimeError
        Another robot in the way, or a node process died.
    RunInterrupted
        Ctrl-C or an external shutdown.
    """
    from rclpy.executors import ExternalShutdownException
    from rclpy.parameter import Parameter

    from mip_control.analysis.metrics import CommandRules, summary
    from mip_control.ros.director import Director
    from mip_control.ros.lifecycle import RosSession

    model = config.model('balance_controller')
    procs = []
    recorder = None
    bag_path = None
    lock = None
    o = options
    try:
        # one runner per domain and namespace on this host, refused at once (a graph check
        # alone can take seconds: mip_control.ros.run_lock)
        lock = claim_run(o.namespace, pick_domain=chosen_domain)
        ns_args = ['--ros-args', *namespace_args(o.namespace)]
        with RosSession(executor=o.executor) as ros:
            # the director first: the wait for another robot's plant_sim to be discovered
            # (its start_plant grace) runs from here, while the nodes are built or started;
            # in one process the log taps the nodes' publishers (no DDS round trip)
            director = Director(scenario, context=ros.context, start_plant=True,
                                cli_args=ns_args, subscribe=o.processes,
                                stamped=config.node_params('balance_controller')[
                                    'cmd_vel_stamped'])
            if o.processes:
                procs = _spawn_processes(config, o)
                nodes = []
            else:
                nodes = build_nodes(config, context=ros.context, lockstep=o.lockstep,
                                    rtf=o.rtf, seed=o.seed, namespace=o.namespace)
                ros.add(*nodes)
            if nodes:
                director.attach(nodes)
            ros.add(director)
            if add_view is not None:
                view = add_view(ros.context, director)
                director.listen(view.callbacks)
                ros.add(view)
            failure = []

            def recording_failed(line: str) -> None:
                failure.append(line)
                if warn is not None:
                    warn(line)
            if o.record_dir is not None:
                from mip_control.bags.writer import BagWriteError, new_bag_path
                from mip_control.ros.recorder import BagRecorder
                bag_path = new_bag_path(o.record_dir, f'mip_run_{model.name}')
                try:
                    recorder = BagRecorder(bag_path, storage='mcap', context=ros.context,
                                           cli_args=ns_args, on_failure=recording_failed,
                                           parameter_overrides=[
                                               Parameter('use_sim_time', value=True)])
                    ros.add(recorder)
                except BagWriteError as exc:
                    recording_failed(str(exc))
                    bag_path = None
            if progress is not None:
                progress(f'mip run: model {model.name} ({config.source}), {o.duration:.1f} s '
                         f"sim time, {'lockstep' if o.lockstep else 'free-running'}, rtf "
                         f"{'max' if o.rtf == 0 else o.rtf}, "
                         f"{'one process per node' if o.processes else 'one process'}, "
                         f'{o.executor} executor')
            wall = run_loop(ros, director, o.duration, procs=procs, progress=progress)
            truth, est, cmd, wheel = director.arrays()
            rules = CommandRules.of(config.node_params('balance_controller'),
                                    config.node_params('steering_controller'))
            result = RunResult(summary(truth, est, cmd, wheel, model.input_limit,
                                       wall_time=wall, rules=rules),
                               truth, est, cmd, wheel, loop_latency(director.plant_status),
                               wall, bag=bag_path)
            if recorder is not None:
                recorder.close()
                result.messages = recorder.message_count
            result.recording_failure = failure[0] if failure else None
            return result
    except (KeyboardInterrupt, ExternalShutdownException):
        raise RunInterrupted(bag_path if recorder is not None else None) from None
    finally:
        stop_processes(procs)
        if lock is not None:
            lock.release()
