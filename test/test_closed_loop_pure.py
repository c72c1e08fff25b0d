"""The ROS-free closed loop is the ROS graph: same blocks, same numbers.

The four nodes run in one process in lockstep with the scripted teleop of ``mip run``;
the times at which the asynchronous inputs (cmd_vel, the arm request, a push) reached
each block are recorded, then :class:`mip_sim.closed_loop.ClosedLoop` is built from the
same params file and fed the same inputs at the same samples. The ground truth of the
two runs must agree to 1e-9: anything the nodes do that the pure blocks do not (a lost
sample, a message field rounded, a parameter read differently) shows up here.
"""
from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
import pytest

from mip_control.config import load_config
from mip_control.control.balance import BalanceController
from mip_control.control.steering import SteeringController
from mip_control.ros.director import Director
from mip_control.ros.graph import build_nodes, run_loop
from mip_control.ros.lifecycle import RosSession
from mip_control.scenario import Scenario
from mip_sim.closed_loop import ClosedLoop
from mip_sim.integrator import Plant

pytestmark = pytest.mark.slow

SCENARIO = [{'arm': True}, {'duration': 1.0}, {'duration': 1.5, 'linear': 0.5},
            {'push': [40.0, 0.0, 0.0]}, {'duration': 1.0, 'angular': 1.0},
            {'duration': 0.5}]
DURATION = 4.0


def _ns(t):
    return None if t is None else int(round(t * 1e9))


def _record_inputs(monkeypatch):
    """Wrap the blocks' input methods: who got what, and after which processed stamp."""
    log = []

    def wrap(cls, name, kind, key):
        original = getattr(cls, name)

        def recorder(self, *args):
            log.append((kind, key(self), args))
            return original(self, *args)
        monkeypatch.setattr(cls, name, recorder)

    wrap(BalanceController, 'set_speed_target', 'speed', lambda s: _ns(s.time))
    wrap(BalanceController, 'request_arm', 'arm', lambda s: _ns(s.time))
    wrap(SteeringController, 'set_rate_target', 'rate', lambda s: _ns(s.time))
    wrap(Plant, 'apply_disturbance', 'push', lambda s: ('plant', s.t_ns))
    return log


def _ros_run(ros_context, config):
    with RosSession(context=ros_context, signals=False) as ros:
        director = Director(Scenario(SCENARIO), context=ros_context, start_plant=True)
        nodes = build_nodes(config, context=ros_context, lockstep=True, rtf=0.0, seed=0)
        ros.add(*nodes, director)
        run_loop(ros, director, DURATION, wall_timeout=120)
        return director.arrays()[0], nodes[3].ctrl.safety.state


def _replay(config, log) -> ClosedLoop:
    loop = ClosedLoop.from_config(config)
    controller = defaultdict(list)          # processed stamp -> inputs that came after it
    plant = defaultdict(list)               # plant time -> pushes
    for kind, key, args in log:
        if kind == 'push':
            plant[key[1]].append(args)
        else:
            controller[key].append((kind, args))
    end_ns = int(round(DURATION * 1e9))
    while loop.plant.t_ns < end_ns:
        for kind, args in controller.pop(loop._previous, []):
            {'speed': loop.balance.set_speed_target, 'arm': loop.balance.request_arm,
             'rate': loop.steering.set_rate_target}[kind](*args)
        for force, torque in plant.pop(loop.plant.t_ns, []):
            loop.push(force, torque)
        loop.step()
    assert not controller and not plant, 'inputs the replay never reached'
    return loop


#: the configs, one with the trim learnt at rest (its arm requests refused at first) and
#: one whose IMU filters its readings (the filters' state carried from sample to sample)
CASES = {'mip.yaml': ('mip.yaml', []), 'twsbt.yaml': ('twsbt.yaml', []),
         'twsbt.yaml, trim at rest': ('twsbt.yaml', [
             'compensation.trim=true', 'compensation.input_offset=true',
             'compensation.trim_at_rest=true']),
         'mip.yaml, IMU low-pass': ('mip.yaml', ['sensors.gyro_lowpass_hz=30',
                                                 'sensors.accel_lowpass_hz=20'])}


@pytest.mark.parametrize('config', list(CASES))
def test_pure_loop_reproduces_the_ros_lockstep_run(ros_context, monkeypatch, config):
    cfg = load_config(*CASES[config])
    log = _record_inputs(monkeypatch)
    truth, state = _ros_run(ros_context, cfg)
    monkeypatch.undo()
    kinds = {k for k, _, _ in log}
    assert kinds == {'speed', 'rate', 'arm', 'push'}, kinds    # every kind of input happened
    loop = _replay(cfg, log)
    pure, *_ = loop.trace.arrays()
    common, i_ros, i_pure = np.intersect1d(np.round(truth['t'] * 1e9).astype(np.int64),
                                           np.round(pure['t'] * 1e9).astype(np.int64),
                                           return_indices=True)
    assert common.size >= int(DURATION * 200) - 1
    for key in ('v', 'phi', 'delta', 'yaw_rate', 'X', 'Y'):
        diff = np.max(np.abs(truth[key][i_ros] - pure[key][i_pure]))
        assert diff < 1e-9, (key, diff)
    # and the run did something: it drove, turned and was pushed while armed
    assert pure['X'][-1] > 0.4 and pure['delta'][-1] > 0.5
    assert loop.balance.safety.state is state
    if loop.balance.compensation.config.trim_at_rest:      # armed after the trim's hold
        armed = [t for t, st, _ in loop.balance.safety.events if st.value == 'armed']
        assert 1.0 <= armed[0] < 1.1, armed
    if CASES[config][1] and CASES[config][1][0].startswith('sensors.'):  # filtering, on
        assert all(g is not None for g in loop.sensors.lowpass.values())
    assert math.isfinite(pure['phi'].max())
