"""``mip identify --experiment``: a PRBS run on the simulator with the robot held.

plant_sim in ``held`` mode (body clamped upright, wheels free), the PRBS source
(:class:`mip_control.ros.prbs_node.PrbsNode`) and the bag recorder in one process.
"""
from __future__ import annotations

from pathlib import Path

from mip_control.identify.data import EXPERIMENT_TOPICS

__all__ = ['record_until', 'run_experiment']


def run_experiment(config: str | Path, *, duration: float = 60.0, out: str | Path = 'runs',
                   sample_time: float = 0.04, amplitude: float = 6.0, seed: int = 0,
                   lockstep: bool = True, rtf: float = 0.0, overrides=(), context=None,
                   progress=None, wall_timeout: float | None = None) -> Path:
    """Record a PRBS experiment with plant_sim in ``held`` mode; return the bag path.

    plant_sim (``held: true``: body clamped upright, wheels free), the PRBS node
    (:class:`mip_control.ros.prbs_node.PrbsNode`) and the bag recorder run in this process on
    one private EventsExecutor until ``duration`` s of sim time.

    ``lockstep`` (default): the PRBS node answers each ``joint_states`` sample with a
    ``wheel_cmd`` of that stamp and plant_sim advances only then, so the recorded command
    is exactly the input of each period and the run goes as fast as the CPU allows.
    Without it plant_sim runs free at ``rtf`` (0 = as fast as possible) and the PRBS node
    publishes on a sim-time timer: commands then reach the plant late by a variable
    amount, so fit that bag with ``input='applied'``.

    Parameters
    ----------
    context : rclpy Context, optional
        Initialised context to use; default a new one (initialised and shut down here).
    overrides : sequence of rclpy Parameter
        Extra parameters for plant_sim (e.g. physical ``--set`` values).

    Raises
    ------
    TimeoutError
        ``wall_timeout`` passed before ``duration`` of sim time.
    """
    from rclpy.parameter import Parameter

    from mip_control.ros.lifecycle import RosSession
    from mip_control.ros.prbs_node import PrbsNode
    from mip_sim.plant_sim import PlantSimNode

    with RosSession(context=context, signals=context is None) as ros:
        cli = ['--ros-args', '--params-file', str(config)]
        plant = PlantSimNode(context=ros.context, cli_args=cli, parameter_overrides=[
            *overrides, Parameter('held', value=True), Parameter('lockstep', value=lockstep),
            Parameter('real_time_factor', value=float(rtf)),
            Parameter('use_sim_time', value=False)])
        ros.add(plant)
        prbs_node = PrbsNode(context=ros.context, parameter_overrides=[
            Parameter('use_sim_time', value=True),
            Parameter('sample_time', value=float(sample_time)),
            Parameter('amplitude', value=float(amplitude)), Parameter('seed', value=int(seed)),
            Parameter('lockstep', value=bool(lockstep))])
        ros.add(prbs_node)
        return record_until(ros, plant, out, 'mip_identify', EXPERIMENT_TOPICS, duration,
                            wall_timeout=wall_timeout, progress=progress)


def record_until(ros, plant, out: str | Path, prefix: str, topics, seconds: float, *,
                 done=lambda: False, wall_timeout: float | None = None,
                 progress=None) -> Path:
    """Record ``topics`` into a new MCAP bag in ``out`` (``prefix_<time>``) while the nodes
    of ``ros`` run, until ``seconds`` of ``plant``'s time (a :class:`~mip_sim.plant_sim.
    PlantSimNode` of ``ros``) or ``done()``; then stop the plant and take what is still
    queued for the recorder. Returns the bag's path; ``TimeoutError`` after
    ``wall_timeout``."""
    from rclpy.parameter import Parameter

    from mip_control.bags.writer import new_bag_path
    from mip_control.ros.recorder import BagRecorder
    bag_path = new_bag_path(out, prefix)
    recorder = BagRecorder(bag_path, storage='mcap', topics=list(topics), context=ros.context,
                           parameter_overrides=[Parameter('use_sim_time', value=True)])
    ros.add(recorder)
    end_ns = int(round(seconds * 1e9))

    def report(elapsed):
        progress(f'  t = {plant.plant.t:6.2f} s of {seconds:g} s, '
                 f'{recorder.message_count} messages recorded', flush=True)
    ros.spin_until(lambda: plant.plant.t_ns >= end_ns or done(), wall_timeout=wall_timeout,
                   progress=report if progress is not None else None)
    ros.executor.remove_node(plant)          # the plant stops, the queue is taken
    recorder.drain(ros.executor, bound=2.0)
    recorder.close()
    return Path(bag_path)
