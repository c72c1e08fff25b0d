"""``mip run``: the whole closed loop in one command, with a scripted teleop and a summary."""
from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from geometry_msgs.msg import Twist, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from mip_control.ros.common import (COMMAND_QOS, SENSOR_QOS, ArmRequest, odom_state, push_message,
                         stamp_to_ns)

__all__ = ['run_main', 'build_nodes', 'spin_run', 'Director', 'NODE_NAMES']

NODE_NAMES = ('plant_sim', 'state_estimator', 'steering_controller', 'balance_controller')


def _ros_env():
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.randint(20, 90)))


class Director(Node):
    """Scripted teleop (cmd_vel, arm, pushes) and in-memory logger of the run."""

    def __init__(self, scenario, cmd_rate: float = 20.0, cmd_until: float = float('inf'),
                 **kwargs):
        kwargs.setdefault('parameter_overrides', [Parameter('use_sim_time', value=True)])
        super().__init__('mip_run', **kwargs)
        self.scenario = scenario
        self.cmd_until = cmd_until          # stop publishing cmd_vel after this sim time
        self.cmd_pub = self.create_publisher(Twist, 'cmd_vel', COMMAND_QOS)
        self.push_pub = self.create_publisher(WrenchStamped, 'disturbance', 10)
        self.arm = ArmRequest(self)
        self.events = list(scenario.events())
        self.log = {k: [] for k in ('truth', 'estimate', 'command', 'wheel')}
        self.create_subscription(Odometry, 'ground_truth/odom', self._on_truth, SENSOR_QOS)
        self.create_subscription(Odometry, 'odom', self._on_estimate, COMMAND_QOS)
        self.create_subscription(JointState, 'wheel_cmd', self._on_wheel, COMMAND_QOS)
        self.create_timer(1.0 / cmd_rate, self._tick)
        self.sim_time = 0.0

    def _odom_row(self, msg):
        v, phi, _, delta, yaw_rate = odom_state(msg)
        return (stamp_to_ns(msg.header.stamp) * 1e-9, v, phi, delta, yaw_rate,
                msg.pose.pose.position.x, msg.pose.pose.position.y)

    def _on_truth(self, msg):
        row = self._odom_row(msg)
        self.sim_time = row[0]
        self.log['truth'].append(row)

    def _on_estimate(self, msg):
        self.log['estimate'].append(self._odom_row(msg))

    def _on_wheel(self, msg):
        eff = dict(zip(msg.name, msg.effort))
        self.log['wheel'].append((stamp_to_ns(msg.header.stamp) * 1e-9,
                                  eff.get('left_wheel_joint', np.nan),
                                  eff.get('right_wheel_joint', np.nan)))

    def _tick(self):
        t = self.get_clock().now().nanoseconds * 1e-9
        while self.events and self.events[0].start <= t:
            ev = self.events[0]
            if ev.arm is not None:
                if not self.arm.poll(ev.arm):
                    break
            if ev.push is not None:
                self.push_pub.publish(push_message(self, ev.push))
            self.events.pop(0)
        if t >= self.cmd_until:
            return
        v, w = self.scenario.command(t)
        msg = Twist()
        msg.linear.x, msg.angular.z = v, w
        self.cmd_pub.publish(msg)
        self.log['command'].append((t, v, w))

    def arrays(self):
        """The logs as dicts of numpy arrays (keys as :func:`metrics.summary`)."""
        def cols(rows, names):
            a = np.asarray(rows, float).reshape(-1, len(names))
            return {n: a[:, i] for i, n in enumerate(names)}
        odom = ('t', 'v', 'phi', 'delta', 'yaw_rate', 'X', 'Y')
        return (cols(self.log['truth'], odom), cols(self.log['estimate'], odom),
                cols(self.log['command'], ('t', 'v', 'w')),
                cols(self.log['wheel'], ('t', 'left', 'right')))



def plant_overrides(lockstep: bool, rtf: float, seed: int, extra=()):
    """Parameter overrides for plant_sim in a run."""
    return [Parameter('lockstep', value=lockstep), Parameter('real_time_factor', value=rtf),
            Parameter('seed', value=seed), Parameter('use_sim_time', value=False), *extra]


def build_nodes(config: str, *, context=None, lockstep=True, rtf=0.0, seed=0,
                overrides=(), plant_extra=(), node_extra=None):
    """Construct the four nodes in this process, reading ``config`` like ``--params-file``.

    ``overrides`` go to every node (e.g. physical ``--set`` values), ``plant_extra`` to
    plant_sim only, ``node_extra[name]`` to that node only.
    """
    from mip_sim.plant_sim import PlantSim

    from mip_control.ros.balance_controller_node import BalanceController
    from mip_control.ros.state_estimator_node import StateEstimator
    from mip_control.ros.steering_controller_node import SteeringController

    node_extra = node_extra or {}
    cli = ['--ros-args', '--params-file', str(config)]
    common = list(overrides)
    sim_time = [Parameter('use_sim_time', value=True)]
    kw = {} if context is None else {'context': context}
    plant = PlantSim(cli_args=cli, parameter_overrides=common + plant_overrides(
        lockstep, rtf, seed, plant_extra) + list(node_extra.get('plant_sim', ())), **kw)
    nodes = [plant]
    for cls, name in ((StateEstimator, 'state_estimator'),
                      (SteeringController, 'steering_controller'),
                      (BalanceController, 'balance_controller')):
        nodes.append(cls(cli_args=cli, parameter_overrides=common + sim_time + list(
            node_extra.get(name, ())), **kw))
    return nodes


def _parse_overrides(items):
    from mip_control.parameters.spec import apply_overrides
    return [Parameter(k, value=float(v) if isinstance(v, int) and not isinstance(v, bool)
                      else v) for k, v in apply_overrides({}, items or []).items()]


def _spawn_processes(config, lockstep, rtf, seed, sets):
    procs = []
    for exe in NODE_NAMES:
        path = shutil.which(exe) or str(Path(sys.executable).parent / exe)
        cmd = [path, '--ros-args', '--params-file', str(config)]
        if exe == 'plant_sim':
            # node-qualified: a plain -p loses against the file's plant_sim: section
            cmd += ['-p', f'plant_sim:lockstep:={str(lockstep).lower()}',
                    '-p', f'plant_sim:real_time_factor:={rtf}', '-p', f'plant_sim:seed:={seed}',
                    '-p', 'plant_sim:use_sim_time:=false']
        for p in _parse_overrides(sets):          # node-qualified, floats as in-process
            value = repr(p.value) if isinstance(p.value, (float, str)) else str(p.value)
            cmd += ['-p', f'{exe}:{p.name}:={value}']
        procs.append(subprocess.Popen(cmd, start_new_session=True))
    return procs


def _stop_processes(procs):
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
    for p in procs:
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)


def spin_run(executor, director: Director, duration: float, *, procs=(),
             wall_timeout: float | None = None, progress=None) -> float:
    """Spin until ``director`` has seen ``duration`` s of sim time; return the wall time.

    ``progress`` (e.g. ``print``) gets one line per wall second. Raises ``TimeoutError``
    after ``wall_timeout`` wall seconds and ``RuntimeError`` if a node process died.
    """
    wall0 = time.monotonic()
    next_print = wall0 + 1.0
    first = None
    while director.sim_time < duration:
        try:
            executor.spin_once(timeout_sec=0.05)
        except ExternalShutdownException:
            raise
        except Exception:
            # a callback caught by a signal's shutdown fails inside rclpy (seen: publish on
            # an invalid context); that is the interruption, not an error
            if director.context.ok():
                raise
            raise ExternalShutdownException() from None
        now = time.monotonic()
        if first is None and director.log['truth']:
            first = (now, director.sim_time)
        if wall_timeout is not None and now - wall0 > wall_timeout:
            raise TimeoutError(f'sim time {director.sim_time:.3f} s of {duration} s after '
                               f'{wall_timeout} s wall time')
        for p in procs:
            if p.poll() is not None:
                raise RuntimeError(f'{p.args[0]} exited with code {p.returncode}')
        if progress is not None and now >= next_print:
            next_print = now + 1.0
            if director.log['truth']:
                t, v, phi, _, yaw_rate, _, _ = director.log['truth'][-1]
                rtf = (director.sim_time - first[1]) / max(now - first[0], 1e-9)
                progress(f'  t = {t:6.2f} s  rtf {rtf:5.2f}  pitch {phi:+.3f} rad  '
                         f'speed {v:+.3f} m/s  yaw rate {yaw_rate:+.3f} rad/s', flush=True)
            else:
                progress('  waiting for plant_sim ...', flush=True)
    return time.monotonic() - (first[0] if first else wall0)


def run_main(args) -> int:
    """Handler of ``mip run`` (see ``mip run --help``)."""
    _ros_env()
    from mip_control.tools.metrics import format_summary, summary
    from mip_control.models.base import make_model
    from mip_control.parameters.spec import ParameterError, apply_overrides, read_params_file
    from mip_control.ros.common import make_executor
    from mip_control.tools.scenario import load_scenario

    config = str(args.config)
    try:
        params = apply_overrides(read_params_file(config), args.set or [])
        model = make_model(params, config)
        scenario = load_scenario(args.scenario)
    except (ParameterError, ValueError) as exc:
        print(f'mip run: error: {exc}', file=sys.stderr)
        return 2
    duration = args.duration if args.duration else scenario.duration
    # lockstep: as fast as the loop allows; free-running: real time (as fast as possible
    # without lockstep would leave the controllers behind the plant)
    rtf = (0.0 if args.lockstep else 1.0) if args.rtf is None else args.rtf
    rclpy.init()
    procs = []
    nodes = []
    recorder = None
    try:
        executor = make_executor(args.executor)
        if args.processes:
            procs = _spawn_processes(config, args.lockstep, rtf, args.seed, args.set)
        else:
            nodes = build_nodes(config, lockstep=args.lockstep, rtf=rtf, seed=args.seed,
                                overrides=_parse_overrides(args.set))
        director = Director(scenario)
        if not args.no_record:
            from mip_control.tools.bag import unique_bag_path
            from mip_control.tools.record import BagRecorder
            bag_path = unique_bag_path(args.out or 'runs', f'mip_run_{model.name}_'
                                       + time.strftime('%Y%m%d_%H%M%S'))
            recorder = BagRecorder(bag_path, storage='mcap', parameter_overrides=[
                Parameter('use_sim_time', value=True)])
            nodes.append(recorder)
        for n in nodes + [director]:
            executor.add_node(n)
        print(f'mip run: model {model.name} ({config}), {duration:.1f} s sim time, '
              f"{'lockstep' if args.lockstep else 'free-running'}, rtf "
              f"{'max' if rtf == 0 else rtf}, "
              f"{'one process per node' if args.processes else 'one process'}, "
              f'{args.executor} executor')
        wall = spin_run(executor, director, duration, procs=procs, progress=print)
        truth, est, cmd, wheel = director.arrays()
        m = summary(truth, est, cmd, wheel, model.input_limit, wall_time=wall)
        print('summary:')
        print(format_summary(m))
        if recorder is not None:
            from mip_control.tools.plotting import plot_run
            recorder.close()
            png = plot_run(bag_path.with_name(bag_path.name + '.png'), truth, est, cmd, wheel,
                           limit=model.input_limit, unit=model.input_unit,
                           title=f'mip run: {model.name}, {Path(config).name}')
            print(f'bag:  {bag_path} ({recorder.message_count} messages, MCAP)\n'
                  f'plot: {png}\n'
                  f'again from the bag: mip analyze {bag_path} --plot {png}')
        args.result = {'metrics': m, 'truth': truth, 'estimate': est, 'command': cmd,
                       'wheel': wheel}
    except (KeyboardInterrupt, ExternalShutdownException):
        where = f'; the bag {bag_path} is closed with what arrived' if recorder else ''
        print(f'mip run: interrupted{where}', file=sys.stderr)
        return 130
    finally:
        _stop_processes(procs)
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()
    return 0
