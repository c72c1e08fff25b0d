"""The four nodes in one executor, lockstep on sim time: the closed loop the ROS-side tests
step (``test_ros_graph.py``, ``test_node_inputs.py``; the ``loop`` fixture of conftest)."""
import math

from mip_control.ros.director import Director
from mip_control.ros.graph import build_nodes, run_loop
from mip_control.ros.lifecycle import RosSession
from mip_control.scenario import Scenario


class Loop:
    """The closed loop of one test, stepped by :meth:`run`."""

    def __init__(self, ctx, config, steps, plant=(), node_extra=None, cmd_until=math.inf):
        extra = {k: dict(v) for k, v in (node_extra or {}).items()}
        extra.setdefault('plant_sim', {}).update(
            {f'initial_state.{k}': float(v) for k, v in plant})
        self.ros = RosSession(context=ctx, signals=False).__enter__()
        # the director first, as run_graph makes it: its discovery grace runs while the
        # nodes are built
        self.director = Director(Scenario(steps), context=ctx, cmd_until=cmd_until,
                                 start_plant=True)
        self.nodes = build_nodes(config, context=ctx, lockstep=True, rtf=0.0, seed=0,
                                 node_extra=extra)
        self.ros.add(*self.nodes, self.director)
        self.executor = self.ros.executor
        self.plant, self.estimator, self.steering, self.balance = self.nodes

    def run(self, duration):
        run_loop(self.ros, self.director, duration, wall_timeout=120)
        return self.director.arrays()

    def close(self):
        self.ros.__exit__(None, None, None)
