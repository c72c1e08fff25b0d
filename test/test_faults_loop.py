"""Fault injection on the ROS-free loop: resets, jumps, stalls, arming (marker ``faults``).

The same blocks as the nodes (:mod:`mip_sim.closed_loop`), so each fault is exact and
repeatable; the graph-level faults (kills, restarts, bad stamps on topics, busy CPUs)
are in ``test_faults_graph.py``.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from mip_control.config import load_config
from mip_control.control.estimator import StateEstimator
from mip_control.control.estimator_config import EstimatorConfig
from mip_control.control.pairing import RESTART_RUN as RUN
from mip_control.control.pairing import StampPairer
from mip_control.control.safety import SafetyMonitor, SafetyState
from mip_control.scenario import Scenario
from mip_sim.closed_loop import ClosedLoop

pytestmark = pytest.mark.faults
CONFIGS = ['mip.yaml', 'twsbt.yaml']
G = 9.81


def drive(loop, until, linear=0.0, angular=0.0):
    """Run to ``until`` s with a cmd_vel every 50 ms (as the scripted teleop)."""
    end = int(round(until * 1e9))
    while loop.plant.t_ns < end:
        if loop.plant.t_ns % 50_000_000 == 0:
            loop.set_cmd_vel(linear, angular)
        loop.step()


def armed_loop(config, t=2.0, **drive_kw):
    loop = ClosedLoop.from_config(load_config(config))
    loop.run(t, Scenario([{'arm': True}, {'duration': t, **drive_kw}]))
    assert loop.balance.safety.state is SafetyState.ARMED
    return loop


# --------------------------------------------------------------------------- resets

@pytest.mark.parametrize('notify', [True, False], ids=['notified', 'gate only'])
@pytest.mark.parametrize('config', CONFIGS)
def test_reset_while_driving_is_caught(config, notify):
    """plant_sim/reset during a 0.5 m/s drive to 0.02 rad: stays armed, catches the robot,
    tracks again; the estimator starts over (notified, or on its innovation gate alone)."""
    loop = armed_loop(config, 3.0, linear=0.5)
    assert loop.plant.state[1] > 0.45
    t_reset = loop.t
    loop.reset(notify=notify, phi=0.02)
    drive(loop, t_reset + 5.0, linear=0.5)
    truth, est, _, _ = loop.trace.arrays()
    after = truth['t'] > t_reset
    assert loop.balance.safety.state is SafetyState.ARMED
    assert loop.balance.safety.events[-1][1] is SafetyState.ARMED      # never disarmed
    assert np.abs(truth['phi'][after]).max() < 0.3                        # caught
    assert loop.estimator.reinitialisations == 1
    assert ('plant_sim reset' if notify else 'innovation gate') in loop.estimator.reinit_reason
    assert loop.balance.restarts == 1                   # integrator and ramp started over
    # the estimate is right again within 0.65 s (its pitch starts from the accelerometer as
    # if at rest, while the robot already leans into the shaped speed reference again:
    # twsbt 0.017 rad at 0.5 s, 0.010 at 0.6 s, 0.0084 at 0.605 s; the last bit of a sum
    # moves the twsbt's encoder ticks, so 0.6 s was on the edge), and the robot tracks again
    settled = est['t'] > t_reset + 0.65
    n = min(len(est['t']), len(truth['t']))
    err = np.abs(est['phi'][:n] - truth['phi'][:n])[settled[:n]]
    assert err.max() < 0.01
    late = truth['t'] > t_reset + 4.0
    assert np.abs(truth['v'][late] - 0.5).max() < 0.05


def test_encoder_jump_at_rest_reinitialises_instead_of_wandering():
    """The issue's case: robot at rest, encoders stepped by 21 rad. Before: the pitch
    estimate wandered between -2.1 and +2.9 rad for 10 s; now the gate restarts the filter
    on the second inconsistent sample and the pitch stays right."""
    est = StateEstimator(EstimatorConfig(wheel_radius=0.093, track=0.35, imu_height=0.1))
    rng = np.random.default_rng(1)
    phis = []
    for k in range(2000):                      # 10 s at 200 Hz
        wheels = (21.0, 21.0) if k >= 400 else (0.0, 0.0)
        gyro = 0.002 * rng.standard_normal(3)
        accel = np.array([0.0, 0.0, G]) + 0.04 * rng.standard_normal(3)
        phis.append(est.update_at(k * 5_000_000, gyro, accel, wheels).phi)
    assert est.reinitialisations == 1 and 'travel' in est.reinit_reason
    assert np.abs(phis).max() < 0.02
    assert est.gated == 2                      # the two samples that triggered it


def test_one_outlier_is_left_out_not_a_restart():
    est = StateEstimator(EstimatorConfig(wheel_radius=0.093, track=0.35, imu_height=0.1))
    for k in range(400):
        wheels = (21.0, 21.0) if k == 200 else (0.0, 0.0)   # one corrupted reading
        e = est.update_at(k * 5_000_000, (0.0, 0.0, 0.0), (0.0, 0.0, G), wheels)
    assert est.reinitialisations == 0 and est.gated == 1
    assert abs(e.phi) < 1e-3 and abs(e.x) < 1e-3


def test_a_refused_sample_before_a_requested_restart_keeps_it_pending():
    """A reset announced from a later stamp, and a non-finite sample of the old state
    before it: the sample is refused, the restart still happens at its stamp."""
    est = StateEstimator(EstimatorConfig(wheel_radius=0.093, track=0.35, imu_height=0.1))
    for k in range(100):
        est.update_at(k * 5_000_000, (0.0, 0.0, 0.0), (0.0, 0.0, G), (0.0, 0.0))
    est.request_reinit('plant_sim reset', 102 * 5_000_000)
    with pytest.raises(ValueError):
        est.update_at(100 * 5_000_000, (math.nan, 0.0, 0.0), (0.0, 0.0, G), (0.0, 0.0))
    est.update_at(101 * 5_000_000, (0.0, 0.0, 0.0), (0.0, 0.0, G), (0.0, 0.0))
    assert est.reinitialisations == 0                 # still the old state
    est.update_at(102 * 5_000_000, (0.0, 0.0, 0.0), (0.0, 0.0, G), (5.0, 5.0))
    assert est.reinitialisations == 1 and 'plant_sim reset' in est.reinit_reason


def test_reinitialisation_keeps_the_learnt_gyro_bias():
    """A reset moves the robot, not the gyro's bias: the filter keeps its estimate."""
    loop = ClosedLoop.from_config(load_config('mip.yaml'))
    loop.run(20.0, Scenario([{'arm': True}, {'duration': 20.0}]))
    b_before = loop.estimator.last.gyro_bias
    loop.reset(phi=0.0)
    loop.step()
    loop.step()
    assert loop.estimator.reinitialisations == 1
    assert loop.estimator.last.gyro_bias[0] == pytest.approx(b_before[0], abs=1e-4)
    assert abs(b_before[0] - 0.005) < 0.002           # the config's gyro y bias, learnt


# --------------------------------------------------------------------------- arming

def test_arming_waits_for_a_converged_estimate():
    """Right after a re-initialisation (pitch std back at its 0.05 rad prior) the arm
    service refuses, saying why; about 0.1 s later it accepts."""
    loop = ClosedLoop.from_config(load_config('mip.yaml'))
    drive(loop, 1.0)
    loop.reset(phi=0.0)
    loop.step()
    loop.step()
    ok, message = loop.request_arm(True)
    assert not ok and 'not converged' in message
    drive(loop, loop.t + 0.15)
    ok, message = loop.request_arm(True)
    assert ok, message


def test_explicit_disarm_holds_until_explicit_arm():
    loop = armed_loop('mip.yaml', 2.0)
    ok, _ = loop.request_arm(False)
    assert ok and loop.balance.safety.state is SafetyState.DISARMED
    loop.reset(phi=0.0)          # exactly upright and at rest: it stays so without control
    drive(loop, loop.t + 3.0)    # held upright 3 s: auto-arm (after 1 s) would have armed
    assert loop.balance.safety.state is SafetyState.DISARMED
    assert abs(loop.plant.state[2]) < 1e-9
    assert loop.request_arm(True)[0]
    assert loop.balance.safety.state is SafetyState.ARMED
    # and without the explicit disarm, the same hold arms by itself
    other = ClosedLoop.from_config(load_config('mip.yaml'))
    drive(other, 1.5)
    assert other.balance.safety.state is SafetyState.ARMED


def test_every_safety_change_is_an_event():
    s = SafetyMonitor(auto_arm=True, arm_hold_time=0.5)
    for k in range(200):
        s.update(0.0, k * 0.005, stale=False, pitch_std=0.01)
    s.update(0.9, 1.0, stale=False)
    assert [(e[1], e[2].split(':')[0]) for e in s.events] == [
        (SafetyState.ARMED, 'armed'), (SafetyState.TIPPED, 'tipped over (|pitch| 0.90 rad)')]
    assert s.events[0][0] == pytest.approx(0.5)


# --------------------------------------------------------------------------- stalls

@pytest.mark.parametrize('config', CONFIGS)
def test_a_quarter_second_without_estimates_does_not_drop_the_robot(config):
    loop = armed_loop(config, 2.0)
    loop.push((20.0 if config == 'mip.yaml' else 200.0, 0.0, 0.0))   # and it is moving
    drive(loop, loop.t + 0.1)
    t0 = loop.t
    loop.stall(0.25)
    drive(loop, t0 + 3.0)
    truth, *_ = loop.trace.arrays()
    assert loop.balance.safety.state is SafetyState.ARMED
    assert np.abs(truth['phi'][truth['t'] > t0 + 2.0]).max() < 0.02


def test_arming_is_refused_while_odom_is_late():
    """Armed but bridging a gap (a restarting estimator): an arm request says so instead
    of answering 'armed' just before the staleness disarms; once odom flows it is taken."""
    loop = armed_loop('mip.yaml', 2.0)
    loop.stall(0.3)
    drive(loop, loop.t + 0.1)
    ok, message = loop.request_arm(True)
    assert not ok and 'odom is late' in message
    assert loop.balance.safety.state is SafetyState.ARMED         # still balancing
    drive(loop, loop.t + 0.3)
    assert loop.request_arm(True) == (True, 'armed')


def test_a_long_stall_disarms_once_with_the_reason():
    loop = armed_loop('mip.yaml', 2.0)
    t0 = loop.t
    loop.stall(0.8)                              # longer than stale_timeout 0.5 s
    drive(loop, t0 + 0.8)
    events = loop.balance.safety.events
    assert events[-1][1] is SafetyState.DISARMED and 'stale' in events[-1][2]
    assert events[-1][0] == pytest.approx(t0 + 0.5, abs=0.011)
    assert sum(e[1] is SafetyState.DISARMED for e in events) == 1


# --------------------------------------------------------------------------- stamps

def test_bad_stamps_are_dropped_and_never_evict_good_ones():
    p = StampPairer(('imu', 'joint_states'), capacity=3, jump_back_ns=500_000_000,
                    tolerance_ns=1_000_000_000)
    now = 10_000_000_000
    assert p.add('imu', now, 'a', now).kind == 'stored'
    for bad, why in ((0, 'zero'), (now - 5_000_000_000, 'past'),
                     (now + 3_600_000_000_000, 'future')):
        for _ in range(5):                       # more than the buffer holds
            assert p.add('imu', bad, 'x', now).kind == 'bad'
        assert p.dropped[why] == 5
    assert p.waiting('imu') == {now: 'a'}        # the good one is still there
    assert p.add('joint_states', now, 'b', now).kind == 'paired'
    # a stamp going backwards a little: old, dropped; the pairing goes on
    assert p.add('imu', now - 5_000_000, 'c', now).kind == 'old'
    assert p.add('imu', now + 5_000_000, 'd', now).kind == 'stored'
    # the clock itself went back (a restarted plant): a new time line, not a bad stamp
    r = p.add('imu', 1_000_000, 'e', 1_000_000)
    assert r.restarted and r.kind == 'stored' and p.restarts == 1
    # a restarted plant whose samples come before its /clock: far past, but a steady run
    # of them is a new time line (a stuck-at-zero or stray stamp never makes one)
    late_clock = 50_000_000_000
    kinds = [p.add('imu', 10_000_000 + k * 5_000_000, k, late_clock) for k in range(RUN)]
    assert [r.kind for r in kinds[:-1]] == ['bad'] * (RUN - 1) and kinds[-1].restarted
    assert p.restarts == 2
    # ... and goes on while the clock still lags, without restarting again
    more = [p.add('imu', 10_000_000 + k * 5_000_000, k, late_clock) for k in range(RUN, 3 * RUN)]
    assert all(r.kind == 'stored' for r in more) and p.restarts == 2
    for _ in range(3 * RUN):
        assert p.add('imu', 0, 'z', late_clock).kind == 'bad'
    assert p.restarts == 2


def test_time_base_restart_disarms_the_controller():
    loop = armed_loop('mip.yaml', 1.5)
    loop.balance.restart(0.0, 'sim time jumped back (plant restarted)')
    assert loop.balance.safety.state is SafetyState.DISARMED
    assert loop.balance.time is None and loop.balance.coast(0.5) is None
    assert math.isclose(loop.balance.law.position_error, 0.0)
