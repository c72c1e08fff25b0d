"""``mip identify --experiment NAME``: an experiment of the whole robot on plant_sim (ROS).

plant_sim on the experiment's rig (``held`` or ``stand``, :mod:`mip_sim.stand`), in
lockstep, an in-process node running the experiment's input program
(:data:`mip_control.identify.experiments.EXPERIMENTS`: it answers each ``joint_states``
sample with the ``wheel_cmd`` of that stamp, as a driver script on a real robot would) and
the bag recorder (``wheel_cmd``, ``joint_states``, ``imu``, ``clock``) in one process.
The pure path of the same experiment is
:func:`mip_control.identify.experiments.run_simulated`; both give the same samples.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ['RIG_TOPICS', 'run_rig_experiment']

RIG_TOPICS = ('wheel_cmd', 'joint_states', 'imu', 'clock')


def _program_node(program, context):
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from mip_control.ros.messages import wheel_message
    from mip_control.ros.qos import COMMAND_QOS, SENSOR_QOS

    class RigProgramNode(Node):
        """Answers each joint_states sample with the program's wheel_cmd of its stamp."""

        def __init__(self):
            super().__init__('mip_rig_program', context=context, parameter_overrides=[
                Parameter('use_sim_time', value=True)])
            self.positions: list = []
            self.done = False
            self._pub = self.create_publisher(JointState, 'wheel_cmd', COMMAND_QOS)
            self.create_subscription(JointState, 'joint_states', self._on_sample, SENSOR_QOS)

        def _on_sample(self, msg):
            from mip_control.conventions import stamp_ns
            if self.done:
                return
            k = len(self.positions)
            if k and stamp_ns(msg.header.stamp) == self._last:
                return                                    # a re-send of the same sample
            self._last = stamp_ns(msg.header.stamp)
            self.positions.append(list(msg.position[:2]))
            pos = np.asarray(self.positions, float)
            cmd = program(k, self._last * 1e-9, pos, np.zeros((k + 1, 3)))
            if cmd is None:
                self.done = True
                return
            self._pub.publish(wheel_message(msg.header.stamp, cmd[0], cmd[1]))

    return RigProgramNode()


def run_rig_experiment(config: str | Path, name: str, plant_params, *,
                       duration: float | None = None, out: str | Path = 'runs',
                       seed: int = 0, overrides=(), context=None, progress=None,
                       wall_timeout: float | None = None) -> Path:
    """Record experiment ``name`` with plant_sim on its rig; return the bag path.

    Parameters
    ----------
    config : path
        Params file of the simulated robot (``overrides``: its ``--set`` values as rclpy
        Parameters).
    plant_params : mapping
        plant_sim's snapshot of that robot (sizes the program, as the pure path does).
    """
    from rclpy.parameter import Parameter

    from mip_control.analysis.rig import rig_params
    from mip_control.identify.experiments import EXPERIMENTS
    from mip_control.ros.identify_experiment import record_until
    from mip_control.ros.lifecycle import RosSession
    from mip_sim.plant_sim import PlantSimNode

    exp = EXPERIMENTS[name]
    T = exp.duration if duration is None else float(duration)
    rig = rig_params(plant_params, exp.rig, **dict(exp.initial))
    rig_keys = ('held', 'stand', 'command_timeout', 'ground_pitch_limit',
                *(f'initial_state.{k}' for k, _ in exp.initial))
    with RosSession(context=context, signals=context is None) as ros:
        cli = ['--ros-args', '--params-file', str(config)]
        plant = PlantSimNode(context=ros.context, cli_args=cli, parameter_overrides=[
            *overrides, *(Parameter(k, value=rig[k]) for k in rig_keys),
            Parameter('seed', value=int(seed)), Parameter('lockstep', value=True),
            Parameter('real_time_factor', value=0.0), Parameter('use_sim_time', value=False)])
        ros.add(plant)
        node = _program_node(exp.program({**dict(plant_params), 'seed': int(seed)}, T),
                             ros.context)
        ros.add(node)
        return record_until(ros, plant, out, f'mip_identify_{name}', RIG_TOPICS, T,
                            done=lambda: node.done, wall_timeout=wall_timeout,
                            progress=progress)
