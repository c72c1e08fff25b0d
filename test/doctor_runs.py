"""``mip doctor`` on the correct simulated driver, run after run: FAIL lines and wall times.

Usage::

    ROS_DOMAIN_ID=61 .venv/bin/python test/doctor_runs.py --runs 20 [--active] [--rtf 1]
        [--lockstep] [--config mip.yaml]

Each run starts plant_sim (seed = the run's number; ``held`` with ``--active``) and the
probe in one process, as test/test_doctor.py does, and times :func:`run_doctor` (wall
seconds from the probe's start to its report). Passive runs push the robot over when the
probe asks for the tilt; with ``--lockstep`` a node answers every ``clock`` with 0 V (the
active probe answers every sample itself). Prints one line per run and a summary; exit
status 1 when any run had a FAIL line.
"""
from __future__ import annotations

import argparse
import sys
import time

from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from mip_control.config import load_config
from mip_control.ros.doctor_probe import DoctorNode, doctor_settings, run_doctor
from mip_control.ros.graph import ros_environment
from mip_control.ros.lifecycle import RosSession
from mip_control.ros.messages import wheel_message
from mip_control.ros.qos import CLOCK_QOS, COMMAND_QOS
from mip_sim.plant_sim import PlantSimNode


def one_run(cfg, seed: int, active: bool, rtf: float, lockstep: bool, duration: float):
    with RosSession(signals=False) as ros:
        ros.add(PlantSimNode(context=ros.context, cli_args=[
            '--ros-args', '--params-file', str(cfg.path)], parameter_overrides=[
            Parameter('held', value=active), Parameter('seed', value=seed),
            Parameter('real_time_factor', value=rtf), Parameter('lockstep', value=lockstep)]))
        if lockstep and not active:
            zero = Node('zero_input', context=ros.context)
            answer = zero.create_publisher(JointState, 'wheel_cmd', COMMAND_QOS)
            zero.create_subscription(Clock, 'clock', lambda m: answer.publish(
                wheel_message(m.clock, 0.0, 0.0)), CLOCK_QOS)
            ros.add(zero)
        node = DoctorNode(context=ros.context)
        ros.add(node)
        push = node.create_publisher(WrenchStamped, 'disturbance', 10)

        def prompt(phase, text):
            msg = WrenchStamped()
            msg.wrench.torque.y = 3.0
            push.publish(msg)
        start = time.monotonic()
        report = run_doctor(ros, node, doctor_settings(cfg, duration, active), prompt)
        return report, time.monotonic() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--runs', type=int, default=20)
    parser.add_argument('--active', action='store_true')
    parser.add_argument('--rtf', type=float, default=1.0)
    parser.add_argument('--lockstep', action='store_true')
    parser.add_argument('--duration', type=float, default=2.0)
    parser.add_argument('--config', default='mip.yaml')
    args = parser.parse_args()
    ros_environment(private_domain=False)
    cfg = load_config(args.config)
    walls, failing = [], 0
    for seed in range(args.runs):
        report, wall = one_run(cfg, seed, args.active, args.rtf, args.lockstep, args.duration)
        fails = [c.line() for c in report['checks'] if c.ok is False]
        failing += bool(fails)
        walls.append(wall)
        numbers = {c.name: c.value for c in report['checks']
                   if c.name in ('dead_time', 'speed_per_volt', 'gyro_units', 'gravity')}
        print(f'run {seed:2d}: {len(report["checks"])} checks, {len(fails)} FAIL, '
              f'{wall:.2f} s  ' + '  '.join(f'{k} {v:.4g}' for k, v in numbers.items()),
              flush=True)
        for line in fails:
            print('   ', line, flush=True)
    walls.sort()
    print(f"{'active' if args.active else 'passive'} {args.config} rtf {args.rtf:g}"
          f"{' lockstep' if args.lockstep else ''}: {failing} of {args.runs} runs with a FAIL; "
          f'probe wall s min {walls[0]:.2f} median {walls[len(walls) // 2]:.2f} '
          f'max {walls[-1]:.2f}')
    return 1 if failing else 0


if __name__ == '__main__':
    sys.exit(main())
