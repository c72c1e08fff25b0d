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

from mip_control.parameters.tables import NODE_NAMES
from mip_control.ros.director import Director
from mip_control.ros.lifecycle import RosSession
from mip_control.tools.run import run_loop
from mip_control.tools.scenario import DEFAULT_SCENARIO, Scenario

pytestmark = pytest.mark.slow


def _exe(name):
    return shutil.which(name) or str(Path(sys.executable).parent / name)


@pytest.fixture
def processes(domain_id, repo_root):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    procs = []

    def start(config, plant_args=()):
        for exe in NODE_NAMES:
            cmd = [_exe(exe), '--ros-args', '--params-file', str(repo_root / 'config' / config)]
            if exe == 'plant_sim':
                # node-qualified, or the file's plant_sim: section would win
                cmd += ['-p', 'plant_sim:lockstep:=true', '-p', 'plant_sim:real_time_factor:=0.0',
                        *plant_args]
            procs.append(subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE,
                                          stderr=subprocess.STDOUT, start_new_session=True))
        return procs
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


@pytest.mark.parametrize('config', ['mip.yaml', 'twsbt.yaml'])
def test_separate_processes_balance_and_track(processes, ros_context, config):
    procs = processes(config, ['-p', 'plant_sim:initial_state.phi:=0.2'])
    with RosSession(context=ros_context, signals=False) as ros:
        director = Director(Scenario(DEFAULT_SCENARIO), context=ros_context)
        ros.add(director)
        wall = run_loop(ros, director, 7.0, procs=procs, wall_timeout=120)
        truth, est, _, _ = director.arrays()
    assert truth['phi'][0] == pytest.approx(0.2, abs=1e-3)
    sel = (truth['t'] > 1.5) & (truth['t'] < 2.0)
    assert np.abs(truth['phi'][sel]).max() < 0.03          # caught and levelled
    sel = (truth['t'] >= 4.0) & (truth['t'] < 5.0)
    assert np.abs(truth['v'][sel] - 0.5).max() < 0.025
    sel = (truth['t'] >= 6.0) & (truth['t'] < 7.0)
    assert np.abs(truth['yaw_rate'][sel] - 1.0).max() < 0.05
    assert est['delta'][-1] > 1.5                            # counter-clockwise (REP-103)
    print(f'\n{config}: 7 s of sim time in {wall:.2f} s wall, real-time factor {7.0 / wall:.2f}')


def test_bad_parameter_stops_node_with_one_message(tmp_path, repo_root, domain_id):
    bad = tmp_path / 'bad.yaml'
    bad.write_text((repo_root / 'config' / 'mip.yaml').read_text().replace(
        'M_P: 9.6 ', 'M_P: -9.6'))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    for exe in NODE_NAMES:
        res = subprocess.run([_exe(exe), '--ros-args', '--params-file', str(bad)], env=env,
                             capture_output=True, text=True, timeout=60)
        assert res.returncode == 2, (exe, res.stdout, res.stderr)
        errors = [ln for ln in res.stderr.splitlines() if ln.startswith('error:')]
        assert len(errors) == 1 and f"error: {exe}: parameter 'pendulum.M_P' must be > 0, " \
            'got -9.6' in errors[0], (exe, res.stderr)
        assert 'Traceback' not in res.stderr


@pytest.mark.parametrize('exe,text,expect', [
    ('balance_controller', ("Q: [10.0, 20.0, 10.0, 1.0]", "Q: [0.0, 20.0, 10.0, 1.0]"),
     'balance design'),
    ('balance_controller', ("Q: [10.0, 20.0, 10.0, 1.0]", "Q: [10.0, 20.0, -10.0, 1.0]"),
     "parameter 'balance.Q' entry 2 must be >= 0, got -10"),
    ('steering_controller', ("Q: [1.0, 1.0] ", "Q: [1.0, 0.0] "), 'steering design')])
def test_bad_gain_stops_controller_with_one_message(tmp_path, repo_root, domain_id, exe, text,
                                                    expect):
    bad = tmp_path / 'bad.yaml'
    source = (repo_root / 'config' / 'mip.yaml').read_text()
    assert text[0] in source
    bad.write_text(source.replace(text[0], text[1]))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    res = subprocess.run([_exe(exe), '--ros-args', '--params-file', str(bad)], env=env,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr
    errors = [ln for ln in res.stderr.splitlines() if ln.startswith('error:')]
    assert len(errors) == 1 and expect in errors[0] and 'Traceback' not in res.stderr


def test_mip_run_interrupted_keeps_its_bag(tmp_path, domain_id):
    """Ctrl-C during ``mip run``: exit 130, one line, and a readable bag."""
    from mip_control.tools.bag import read_topics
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
