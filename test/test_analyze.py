"""mip analyze on a synthetic bag with known signals (no ROS graph)."""
from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState

from mip_control.analysis.runs import analyze_run, load_run
from mip_control.bags import writer
from mip_control.cli.analyze import add_analyze_arguments, analyze_main
from mip_control.conventions import WHEEL_JOINTS

RATE = 200
N = 10 * RATE                                   # 10 s of sim time
T = np.arange(N) / RATE
REF_V = np.where(T >= 2.0, 0.5, 0.0)            # cmd_vel steps at t = 2 s and t = 5 s
REF_W = np.where(T >= 5.0, 1.0, 0.0)
NOISE = np.where(np.arange(N) % 2 == 0, 0.03, -0.03)   # speed error: RMS exactly 0.03
PHI = 0.2 * np.exp(-T)                          # settles below 0.01 at ln(20) s


def _stamp(msg, t_ns):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)


def _odom(t_ns, phi, delta, v, w):
    m = Odometry()
    _stamp(m, t_ns)
    q = m.pose.pose.orientation
    cz, sz, cy, sy = math.cos(delta / 2), math.sin(delta / 2), math.cos(phi / 2), math.sin(phi / 2)
    q.x, q.y, q.z, q.w = -sz * sy, cz * sy, sz * cy, cz * cy
    m.twist.twist.linear.x, m.twist.twist.angular.z = float(v), float(w)
    return m


def write_bag(path, offset_ns=0, storage='mcap', custom=None, lag_ns=0, statuses=()):
    """The synthetic run; bag times = stamps + ``offset_ns`` (a different bag clock),
    ``wheel_cmd`` ``lag_ns`` later again; ``statuses``: ``(t_s, hardware_id, values)`` of
    plant_sim diagnostics to write."""
    v = REF_V + NOISE
    v[int(2.5 * RATE)] = 0.6                    # overshoot 0.2 of the step, in the grace s
    with writer.BagWriter(path, storage) as bag:
        for topic, typ in (('/ground_truth/odom', 'nav_msgs/msg/Odometry'),
                           ('/odom', 'nav_msgs/msg/Odometry'),
                           ('/wheel_cmd', 'sensor_msgs/msg/JointState'),
                           ('/cmd_vel', 'geometry_msgs/msg/Twist')):
            bag.add_topic(topic, typ)
        if statuses:
            bag.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
        for t_s, hardware_id, values in statuses:
            status = DiagnosticStatus(name='mip_balance/plant_sim', hardware_id=hardware_id,
                                      values=[KeyValue(key=k, value=v) for k, v in values.items()])
            bag.write('/diagnostics', int(t_s * 1e9) + offset_ns,
                      writer.serialize(DiagnosticArray(status=[status])))
        for k in range(N):
            t = k * 1_000_000_000 // RATE
            if k % 10 == 0:                      # cmd_vel at 20 Hz, no stamp
                c = Twist()
                c.linear.x, c.angular.z = float(REF_V[k]), float(REF_W[k])
                bag.write('/cmd_vel', t + offset_ns, writer.serialize(c))
            bag.write('/ground_truth/odom', t + offset_ns,
                      writer.serialize(_odom(t, PHI[k], math.pi - 0.001, v[k], REF_W[k] + 0.02)))
            bag.write('/odom', t + offset_ns, writer.serialize(
                _odom(t, PHI[k] + 0.001, -math.pi + 0.002, v[k] + 0.002, REF_W[k] + 0.02)))
            w = JointState()
            _stamp(w, t)
            w.name = list(WHEEL_JOINTS)
            w.effort = [12.0 if k % 10 == 0 else 1.0, -1.0]
            bag.write('/wheel_cmd', t + offset_ns + lag_ns + 1_000_000 * (k % 4),
                      writer.serialize(w))
        for key, value in (custom or {}).items():
            bag.set_custom_data(key, value)
    return path


@pytest.fixture(scope='module')
def synthetic(tmp_path_factory):
    return write_bag(tmp_path_factory.mktemp('an') / 'run')


def _check(m):
    assert m['max_abs_pitch_rad'] == pytest.approx(0.2)
    assert m['settling_time_s'] == pytest.approx(math.log(20), abs=1.0 / RATE)
    assert m['speed_rms_mps'] == pytest.approx(0.03, rel=1e-9)
    assert m['yaw_rate_rms_radps'] == pytest.approx(0.02, rel=1e-9)
    assert m['speed_overshoot'] == pytest.approx(0.2, rel=1e-9)
    assert m['est_pitch_rms_rad'] == pytest.approx(0.001, rel=1e-6)
    assert m['est_yaw_rms_rad'] == pytest.approx(0.003, rel=1e-6)     # across +-pi
    assert m['est_speed_rms_mps'] == pytest.approx(0.002, rel=1e-6)
    assert m['saturation_share'] == pytest.approx(0.1)


def test_metrics_are_the_known_values(synthetic):
    res = analyze_run(load_run(synthetic), limit=12.0)
    assert res['metrics_from'] == 'ground_truth/odom'
    assert res['topics'] == {'ground_truth/odom': N, 'odom': N, 'cmd_vel': N // 10,
                             'wheel_cmd': N}
    _check(res['metrics'])
    lat = res['command_delay_ms']['bag_clock']         # 0, 1, 2, 3 ms in equal shares
    assert lat['count'] == N and lat['p50'] == pytest.approx(1.5)
    assert lat['max'] == pytest.approx(3.0)
    assert res['command_delay_ms']['sensor_to_command_wall'] is None
    assert res['loop_latency_ms'] is None              # no plant_sim diagnostics in it


def test_wall_clock_bag_and_recorded_wall_latency(tmp_path):
    wall = {'count': 7, 'mean': 0.5, 'p50': 0.4, 'p90': 0.9, 'p99': 1.0, 'max': 1.2}
    path = write_bag(tmp_path / 'wall', offset_ns=1_700_000_000 * 10**9, storage='sqlite3',
                     custom={'mip_record.clock': 'wall',
                             'mip_record.loop_latency_wall': json.dumps(wall)})
    res = analyze_run(load_run(path), limit=12.0)
    _check(res['metrics'])          # cmd_vel times mapped onto the stamps through odom
    assert res['clock'] == 'wall'
    assert res['command_delay_ms']['bag_clock'] is None  # stamps, bag times not comparable
    # (a bag of before the rename: the key said loop latency, it was sensor to command)
    assert res['command_delay_ms']['sensor_to_command_wall'] == wall
    # no plant_sim diagnostics: no loop latency (the recorder's figure leaves the plant's
    # legs out, so it is not taken for the loop's)
    assert res['loop_latency_ms'] is None


def _args(*argv):
    p = argparse.ArgumentParser()
    p.add_argument('--config', default=None)
    p.add_argument('--set', action='append', default=[])
    add_analyze_arguments(p)
    return p.parse_args(argv)


@pytest.mark.slow
def test_json_output_and_limit(synthetic, capsys):
    assert analyze_main(_args(str(synthetic), '--json')) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['limit'] == 12.0                 # actuator.limit of the packaged mip.yaml
    _check(out['metrics'])
    assert set(out['delay_margin_ms']) == {'balance', 'steering', 'loop'}
    assert analyze_main(_args(str(synthetic), '--json', '--limit', '1.0')) == 0
    assert json.loads(capsys.readouterr().out)['metrics']['saturation_share'] == 1.0
    assert analyze_main(_args(str(synthetic), '--json', '--set', 'actuator.limit=13.0')) == 0
    assert json.loads(capsys.readouterr().out)['metrics']['saturation_share'] == 0.0


@pytest.mark.slow
def test_text_and_plot(synthetic, tmp_path, capsys):
    png = tmp_path / 'run.png'
    assert analyze_main(_args(str(synthetic), '--plot', str(png))) == 0
    text = capsys.readouterr().out
    assert 'speed tracking RMS' in text and '0.0300' in text
    assert 'p50 1.500' in text
    # the delay margin of the design beside the measured latency (mip model's number)
    from mip_control.analysis.runs import design_delay_margins
    dm = design_delay_margins()
    assert dm['loop'] == min(dm['balance'], dm['steering']) > 3.0
    assert f"balance {dm['balance']:.2f} ms" in text
    # 0..3 ms of arrival lag in equal shares: shown as what it is, not compared with the margin
    assert 'recorder arrival lag, wheel_cmd bag time - stamp (bag clock): p50 1.500' in text
    margin = next(line for line in text.splitlines() if 'delay margin' in line)
    assert '3.000' not in margin and 'holds no loop latency to compare' in margin
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and png.stat().st_size > 20_000


def _latency(p50, p99, top):
    return {'loop_latency_p50_ms': f'{p50:.3f}', 'loop_latency_p99_ms': f'{p99:.3f}',
            'loop_latency_max_ms': f'{top:.3f}', 'resets': '0'}


@pytest.mark.slow
def test_the_delay_margin_is_compared_with_the_loops_own_latency(tmp_path, capsys):
    """A bag whose commands reach the recorder 80-83 ms after their stamps (beyond the 47 ms
    margin) from a loop that answers in 1.9 ms (p99, plant_sim's diagnostics)."""
    statuses = [(1.0, '/plant_sim', _latency(0.5, 60.0, 70.0)),      # superseded
                (9.0, '/plant_sim', _latency(0.8, 1.9, 4.2)),        # the last: the run's
                (9.5, '/robot2/plant_sim', _latency(30.0, 40.0, 50.0))]   # another robot
    path = write_bag(tmp_path / 'lag', lag_ns=80_000_000, statuses=statuses)
    run = load_run(path)
    res = analyze_run(run, limit=12.0)
    assert 'diagnostics' not in res['topics']
    assert res['loop_latency_ms'] == {'p50': 0.8, 'p99': 1.9, 'max': 4.2}
    lag = res['command_delay_ms']['bag_clock']
    assert lag['p50'] == pytest.approx(81.5)
    assert lag['max'] == pytest.approx(83.0)
    assert analyze_main(_args(str(path))) == 0
    text = capsys.readouterr().out
    margin = next(line for line in text.splitlines() if 'delay margin' in line)
    assert "the loop's p99 latency is 1.900 ms (plant_sim)" in margin
    assert '83.000' not in margin and '60.000' not in margin and '40.000' not in margin
    assert ('loop latency p50/p99/max:                          0.800 / 1.900 / 4.200 ms '
            '(plant_sim: a sample out to its wheel_cmd back') in text
    assert 'recorder arrival lag, wheel_cmd bag time - stamp (bag clock): p50 81.500' in text
    # the same robot read under its namespace finds its own plant
    ns = tmp_path / 'ns'
    with writer.BagWriter(ns, 'mcap') as bag:
        bag.add_topic('/robot2/wheel_cmd', 'sensor_msgs/msg/JointState')
        bag.add_topic('/robot2/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
        w = JointState(name=list(WHEEL_JOINTS), effort=[0.0, 0.0])
        bag.write('/robot2/wheel_cmd', 0, writer.serialize(w))
        for t_s, hardware_id, values in statuses:
            status = DiagnosticStatus(name='mip_balance/plant_sim', hardware_id=hardware_id,
                                      values=[KeyValue(key=k, value=v) for k, v in values.items()])
            bag.write('/robot2/diagnostics', int(t_s * 1e9),
                      writer.serialize(DiagnosticArray(status=[status])))
    lat = analyze_run(load_run(ns, 'robot2'), limit=12.0)['loop_latency_ms']
    assert lat == {'p50': 30.0, 'p99': 40.0, 'max': 50.0}


def test_bad_bag(tmp_path, capsys):
    assert analyze_main(_args(str(tmp_path / 'missing'))) == 2
    assert 'cannot read' in capsys.readouterr().err
    assert analyze_main(_args()) == 2


# -- tracking against the command as the controllers obey it --------------------------------

def _stopped_client_run():
    """The ROS-free loop of mip.yaml: armed, a client sends 0.4 m/s at 20 Hz for 3 s, then
    stops publishing (its last command is 0.4); 4 s more."""
    from mip_control.config import load_config
    from mip_sim.closed_loop import ClosedLoop
    loop = ClosedLoop.from_config(load_config('mip.yaml'))
    while not loop.request_arm(True)[0]:          # (once the estimate has converged)
        loop.step()
    armed_at = loop.t
    k = 0
    while loop.t < armed_at + 8.0:
        if 1.0 <= loop.t - armed_at < 4.0 and k % 10 == 0:
            loop.set_cmd_vel(0.4, 0.0)
        loop.step()
        k += 1
    return loop.trace.arrays()


def test_tracking_rms_is_against_the_command_the_watchdog_left():
    from mip_control.analysis.metrics import CommandRules, effective_command, summary, tracking_rms
    truth, est, command, wheel = _stopped_client_run()
    stop = command['t'][-1]
    assert command['v'][-1] == 0.4                     # the last command sent: 0.4 m/s
    t_eff, v_eff = effective_command(command['t'], command['v'], 0.5)
    assert t_eff[-1] == pytest.approx(stop + 0.5) and v_eff[-1] == 0.0
    assert np.all(v_eff[:-1] == 0.4)
    # the robot stopped: the controllers' watchdog zeroed their target 0.5 s after it; at
    # rest the obeyed command is tracked to the sensor noise, the held one is 0.4 m/s off
    late = truth['t'] > stop + 2.5
    at_rest = tracking_rms(truth['t'][late], truth['v'][late], t_eff, v_eff)
    held_at_rest = tracking_rms(truth['t'][late], truth['v'][late], command['t'],
                                command['v'])
    assert at_rest < 0.003 and held_at_rest == pytest.approx(0.4, abs=0.003)
    m = summary(truth, est, command, wheel, 12.0)      # rules: the tables' (0.5 s)
    held = summary(truth, est, command, wheel, 12.0, rules=CommandRules(speed_timeout=0.0))
    print(f"\nspeed tracking RMS: {m['speed_rms_mps']:.4f} m/s against the effective command, "
          f"{held['speed_rms_mps']:.4f} m/s against the command held forever; at rest "
          f'{at_rest:.4f} vs {held_at_rest:.4f} m/s')
    # what is left is the shaped ramps (1.5 s for 0.4 m/s) outside the 1 s of grace
    assert held['speed_rms_mps'] > 0.25 and m['speed_rms_mps'] < 0.6 * held['speed_rms_mps']


def test_a_huge_command_is_clipped_as_the_controllers_clip_it():
    import warnings

    from mip_control.analysis.metrics import summary
    t = np.arange(0, 4, 0.005)
    truth = {'t': t, 'v': np.where(t >= 2.0, 1.0, 0.0), 'phi': 0 * t, 'delta': 0 * t,
             'yaw_rate': 0 * t}
    tc = np.arange(0, 4, 0.05)
    command = {'t': tc, 'v': np.where(tc >= 1.0, 1e308, 0.0), 'w': 0 * tc}
    with warnings.catch_warnings():
        warnings.simplefilter('error')                 # no RuntimeWarning: overflow
        m = summary(truth, None, command, None, 12.0)
    # max_speed 1.0 (the table's): the robot at 1.0 m/s from 2 s tracks it exactly; from
    # 1 s (grace) to 2 s it is 1 m/s short
    assert m['speed_rms_mps'] == pytest.approx(0.0, abs=1e-12)


# -- one loop latency: the summary's and the bag's -------------------------------------------

@pytest.mark.slow
def test_the_bag_gives_the_loop_latency_the_run_printed(tmp_path, domain_id, monkeypatch):
    """``mip run``'s summary and ``mip analyze`` of its bag report the same loop latency
    (plant_sim's: a sample out to its wheel_cmd back), from the same diagnostics."""
    from mip_control.config import load_config
    from mip_control.ros.graph import RunOptions, run_graph
    from mip_control.scenario import Scenario
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    config = load_config('mip.yaml')
    result = run_graph(config, Scenario([{'arm': True}, {'duration': 2.5, 'linear': 0.2}]),
                       RunOptions(duration=2.5, record_dir=tmp_path))
    analysed = analyze_run(load_run(result.bag), limit=12.0)
    print(f"\nloop latency: summary {result.loop_latency_ms}, bag {analysed['loop_latency_ms']}, "
          f"sensor -> command at the recorder {analysed['command_delay_ms']}")
    assert result.loop_latency_ms is not None
    assert analysed['loop_latency_ms'] == result.loop_latency_ms
    assert analysed['command_delay_ms']['sensor_to_command_wall']['count'] > 400
