"""The real console scripts as separate OS processes, started like ``ros2 run`` would.

Each node is its own process with ``--ros-args --params-file``; the test process only
scripts the teleop and measures (same ``Director`` as ``mip run``), on a private domain.
"""
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mip_control.config import load_config
from mip_control.parameters.tables import NODE_NAMES
from mip_control.ros.director import Director
from mip_control.ros.graph import node_command, run_loop
from mip_control.ros.lifecycle import RosSession
from mip_control.scenario import Scenario

pytestmark = pytest.mark.slow


def _exe(name):
    return shutil.which(name) or str(Path(sys.executable).parent / name)


@pytest.fixture
def processes():
    """Start the four nodes as ``mip run --processes`` does (:func:`node_command`)."""
    procs = []

    def start(config, domain, sets=()):
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        cfg = load_config(config, sets)
        started = [subprocess.Popen(node_command(cfg, node, True, 0.0, 0), env=env,
                                    stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                    start_new_session=True) for node in NODE_NAMES]
        procs.extend(started)
        return started
    yield start
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    for p in procs:          # a node that died or did not stop cleanly fails the test
        if p.returncode != 0:
            print(p.stdout.read().decode()[-4000:])
        assert p.returncode == 0, (p.args[0], p.returncode)


# hold 1 s, 0.5 m/s for 3 s, 1 rad/s for 1.5 s
SCENARIO = [{'arm': True}, {'duration': 1.0}, {'duration': 3.0, 'linear': 0.5},
            {'duration': 1.5, 'angular': 1.0}]
DURATION = 5.5


@pytest.mark.parametrize('config', ['mip.yaml', 'twsbt.yaml'])
def test_separate_processes_balance_and_track(processes, ros_context, domain_id, config):
    # a node-qualified --set reaches the plant process only, as a -p node:key:=value
    procs = processes(config, domain_id, ['plant_sim.initial_state.X=1.5'])
    with RosSession(context=ros_context, signals=False) as ros:
        director = Director(Scenario(SCENARIO), context=ros_context, start_plant=True)
        ros.add(director)
        wall = run_loop(ros, director, DURATION, procs=procs, wall_timeout=120)
        truth, est, _, _ = director.arrays()
    assert truth['X'][0] == 1.5
    assert np.abs(truth['phi'][truth['t'] < 1.0]).max() < 0.01   # balancing from the start
    # the MIP's lean bound (0.145 rad) makes the step take 2.02 s (test_tracking.py); the
    # director is outside the lockstep chain, so its cmd_vel may reach the controllers a
    # few periods late on a busy machine: the window starts 0.3 s after the settling time
    sel = (truth['t'] >= 3.3) & (truth['t'] < 4.0)
    assert np.abs(truth['v'][sel] - 0.5).max() < 0.05 * 0.5
    sel = (truth['t'] >= 5.0) & (truth['t'] < DURATION)
    assert np.abs(truth['yaw_rate'][sel] - 1.0).max() < 0.05
    assert est['delta'][-1] > 0.9                            # counter-clockwise (REP-103)
    print(f'\n{config}: {DURATION} s of sim time in {wall:.2f} s wall, real-time factor '
          f'{DURATION / wall:.2f}')


def _run_all(cases, env):
    """Start every ``(argv, expect)`` at once (they are independent); return the results."""
    procs = [(subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True), expect) for argv, expect in cases]
    return [(p.args, *p.communicate(timeout=60), p.returncode, expect) for p, expect in procs]


def _assert_one_line(results):
    for argv, out, err, code, expect in results:
        assert code == 2, (argv, out, err)
        errors = [ln for ln in err.splitlines() if ln.startswith('error:')]
        assert len(errors) == 1 and expect in errors[0], (argv, err)
        assert 'Traceback' not in err


def test_bad_parameter_stops_node_with_one_message(tmp_path, repo_root, domain_id):
    bad = tmp_path / 'bad.yaml'
    bad.write_text((repo_root / 'config' / 'mip.yaml').read_text().replace(
        'M_P: 9.6 ', 'M_P: -9.6'))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    _assert_one_line(_run_all(
        [([_exe(exe), '--ros-args', '--params-file', str(bad)],
          f"error: {exe}: parameter 'pendulum.M_P' must be > 0, got -9.6") for exe in NODE_NAMES],
        env))


def test_bad_gain_stops_controller_with_one_message(tmp_path, repo_root, domain_id):
    source = (repo_root / 'config' / 'mip.yaml').read_text()
    cases = []
    bryson = "gain_mode: bryson          # LQR weights by Bryson's rule from the deviations below"
    for i, (exe, (old, new), expect) in enumerate([
            ('balance_controller', (f'{bryson}\n      max_deviation: [0.5, 0.5, 0.15, 5.0]',
                                    'gain_mode: lqr\n      Q: [0.0, 20.0, 10.0, 1.0]'),
             'balance design'),
            ('balance_controller', ('max_deviation: [0.5, 0.5, 0.15, 5.0]',
                                    'max_deviation: [0.5, 0.5, -0.15, 5.0]'),
             "parameter 'balance.max_deviation' entry 2 must be > 0, got -0.15"),
            ('steering_controller', (f'{bryson}\n      max_deviation: [24.0, 4.8]',
                                     'gain_mode: lqr\n      Q: [1.0, 0.0]'),
             'steering design')]):
        assert old in source
        bad = tmp_path / f'bad{i}.yaml'
        bad.write_text(source.replace(old, new))
        cases.append(([_exe(exe), '--ros-args', '--params-file', str(bad)], expect))
    _assert_one_line(_run_all(cases, dict(os.environ, ROS_DOMAIN_ID=str(domain_id))))


@pytest.mark.faults
def test_mip_run_interrupted_keeps_its_bag(tmp_path, domain_id):
    """Ctrl-C during ``mip run``: exit 130, one line, and a readable bag."""
    from mip_control.bags.reader import read_topics
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    proc = subprocess.Popen([_exe('mip'), 'run', '--rtf', '1.0', '--out', str(tmp_path)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stdout:       # the first progress line past 0.5 s of sim time
            if line.strip().startswith('t =') and float(line.split()[2]) >= 0.5:
                break
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert 'Traceback' not in err and 'interrupted' in err
    (bag,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    msgs = read_topics(bag, ['ground_truth/odom', 'wheel_cmd'])
    assert len(msgs['ground_truth/odom']) > 50 and len(msgs['wheel_cmd']) > 50
