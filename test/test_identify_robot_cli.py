"""``mip identify`` for the whole robot: bags of each kind, --write, bad input, the ROS path.

Bags are written here from the pure experiments' records in the layout plant_sim and the
recorder give them (``joint_states``, ``wheel_cmd`` stamped with the sample it answers,
``imu``); one slow test records an experiment through plant_sim and checks that it is the
pure one sample for sample.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mip_control.analysis.rig import run_rig
from mip_control.bags import writer
from mip_control.cli.identify import identify_main
from mip_control.cli.main import build_parser
from mip_control.config import load_config
from mip_control.conventions import WHEEL_JOINTS
from mip_control.identify.data import load_rig_record
from mip_control.identify.experiments import fit_record, run_simulated
from mip_control.models.registry import make_model

STEP = 2 * math.pi / 4096


@pytest.fixture(scope='module')
def nominal():
    return load_config(None).node_params('plant_sim')


def _stamp(msg, t_ns):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
    return msg


def write_rig_bag(path, rec, *, imu=True, wheel_cmd=True):
    """A bag of ``rec`` as plant_sim and the lockstep program would have recorded it."""
    from sensor_msgs.msg import Imu, JointState
    qos = writer.make_qos('best_effort', depth=5)
    with writer.BagWriter(path, 'mcap') as bag:
        bag.add_topic('/joint_states', 'sensor_msgs/msg/JointState', [qos])
        bag.add_topic('/wheel_cmd', 'sensor_msgs/msg/JointState', [{'depth': 10}])
        bag.add_topic('/imu', 'sensor_msgs/msg/Imu', [qos])
        for k, t in enumerate(rec.t):
            t_ns = int(round(t * 1e9))
            js = _stamp(JointState(name=list(WHEEL_JOINTS)), t_ns)
            js.position = [float(v) for v in rec.wheel_pos[k]]
            bag.write('/joint_states', t_ns + 100, writer.serialize(js))
            if imu:
                m = _stamp(Imu(), t_ns)
                m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = (
                    float(v) for v in rec.gyro[k])
                (m.linear_acceleration.x, m.linear_acceleration.y,
                 m.linear_acceleration.z) = (float(v) for v in rec.accel[k])
                bag.write('/imu', t_ns + 50, writer.serialize(m))
            if wheel_cmd:
                cmd = _stamp(JointState(name=list(WHEEL_JOINTS)), t_ns)
                cmd.effort = [float(v) for v in rec.u[k]]
                bag.write('/wheel_cmd', t_ns + 200, writer.serialize(cmd))
    return path


def _args(argv):
    """``mip identify ARGV`` as the mip command parses it."""
    return build_parser().parse_args(['identify', *argv])


def _one_line_error(capsys, needle):
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    assert 'Traceback' not in err


def test_experiment_alone_still_means_motor():
    args = _args(['--experiment'])
    assert args.experiment == ['motor']
    args = _args(['--experiment', 'swing', '--experiment', 'spin'])
    assert args.experiment == ['swing', 'spin']


@pytest.fixture(scope='module')
def bags(nominal, tmp_path_factory):
    root = tmp_path_factory.mktemp('rig')
    records = {name: run_simulated(name, nominal, duration=10.0 if name == 'motor' else None)
               for name in ('motor', 'swing', 'hold', 'spin')}
    return records, {n: write_rig_bag(root / n, r) for n, r in records.items()}


@pytest.mark.slow
def test_bags_of_each_kind_identify_the_robot_and_write_its_params(bags, nominal, tmp_path,
                                                                   capsys):
    records, paths = bags
    out = tmp_path / 'identified.yaml'
    argv = [str(paths[n]) for n in ('motor', 'swing', 'hold', 'spin')]
    for n in ('motor', 'swing', 'hold', 'spin'):
        argv += ['--kind', n]
    assert identify_main(_args(argv + ['--write', str(out), '--json'])) == 0
    doc = json.loads(capsys.readouterr().out)
    given = make_model(nominal).params
    # the bag's numbers are the record's (one loader, one fit)
    for name in ('swing', 'hold', 'spin'):
        ref = fit_record(name, records[name], given)
        for key, est in doc['experiments'][name].items():
            assert est['value'] == pytest.approx(ref[key].value, rel=1e-9), (name, key)
    truth = make_model(nominal).params
    for name in ('pendulum.J_P', 'pendulum.L', 'pendulum.J_P_delta', 'motor.J_m',
                 'motor.K_e'):
        e = doc['identified'][name]
        assert e['value'] == pytest.approx(truth[name], rel=0.01), name
        assert e['ci95'][0] < e['value'] < e['ci95'][1]
    assert doc['written'] == str(out)
    text = out.read_text()
    assert text.count('# identified, 95 % interval [') == 5
    ident = load_config(out)
    assert ident.node_params('balance_controller')['pendulum.J_P'] == pytest.approx(
        doc['identified']['pendulum.J_P']['value'])
    from mip_control.cli import main as cli
    assert cli.main(['model', '--config', str(out)]) == 0
    assert 'Upright' in capsys.readouterr().out


@pytest.mark.slow
def test_a_bag_without_the_experiments_topics_is_refused(bags, tmp_path, capsys):
    records, _ = bags
    path = write_rig_bag(tmp_path / 'noimu', records['swing'], imu=False)
    assert identify_main(_args([str(path), '--kind', 'swing'])) == 2
    _one_line_error(capsys, 'no imu messages (the swing experiment needs wheel_cmd, '
                            'joint_states and imu)')
    path = write_rig_bag(tmp_path / 'nocmd', records['hold'], wheel_cmd=False)
    assert identify_main(_args([str(path), '--kind', 'hold'])) == 2
    _one_line_error(capsys, 'no wheel_cmd messages')


def test_an_experiment_on_a_robot_not_held_is_refused(nominal, tmp_path, capsys):
    free = run_rig(nominal, 'free', lambda *a: (0.0, 0.0), 3.0, phi=0.1)
    path = write_rig_bag(tmp_path / 'free', free)
    assert identify_main(_args([str(path), '--kind', 'swing'])) == 2
    _one_line_error(capsys, 'swing: the robot is not on the stand')
    assert identify_main(_args([str(path), '--kind', 'spin'])) == 2
    _one_line_error(capsys, 'spin: the robot is not held')


def test_a_swing_too_short_to_fit_is_refused(nominal, tmp_path, capsys):
    path = write_rig_bag(tmp_path / 'short', run_simulated('swing', nominal, duration=0.3))
    assert identify_main(_args([str(path), '--kind', 'swing'])) == 2
    _one_line_error(capsys, 'swing too short to fit: ')


@pytest.mark.slow
def test_kinds_must_match_the_bags(bags, capsys):
    _, paths = bags
    args = _args([str(paths['swing']), '--kind', 'swing', '--kind', 'hold'])
    assert identify_main(args) == 2
    _one_line_error(capsys, 'one --kind for all BAGs or one per BAG')


@pytest.mark.slow
def test_ros_path_records_the_pure_experiment(ros_context, nominal, tmp_path):
    from mip_control.parameters.files import config_path
    from mip_control.ros.rig_experiment import run_rig_experiment
    bag = run_rig_experiment(config_path('mip.yaml'), 'swing', nominal, out=tmp_path,
                             context=ros_context, wall_timeout=120.0)
    ros = load_rig_record(bag, 'swing', encoder_step=STEP)
    pure = run_simulated('swing', nominal)
    n = min(ros.t.size, pure.t.size)
    assert n >= pure.t.size - 2
    np.testing.assert_array_equal(ros.t[:n], pure.t[:n])
    np.testing.assert_array_equal(ros.u[:n], pure.u[:n])
    np.testing.assert_allclose(ros.wheel_pos[:n], pure.wheel_pos[:n], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ros.gyro[:n], pure.gyro[:n], rtol=0, atol=1e-9)
    given = make_model(nominal).params
    a, b = fit_record('swing', ros, given), fit_record('swing', pure, given)
    assert a['omega_n2'].value == pytest.approx(b['omega_n2'].value, rel=1e-6)


@pytest.mark.slow
def test_friction_bag_of_a_karnopp_drive(nominal, tmp_path, capsys):
    """A ramp record of Karnopp's drive (simulated in the test, both wheels), the body held
    at rest: --kind friction gives the three torques of the drive."""
    import sys
    from pathlib import Path

    from mip_control.analysis.rig import RigRecord
    from mip_control.identify.robot import torque_per_volt
    sys.path.insert(0, str(Path(__file__).parent))
    from test_identify_robot import _karnopp
    kt = torque_per_volt(make_model(nominal).params)
    t, u, y = _karnopp(kt=kt, c=0.7, Tc=0.1, Tb=0.15)
    _, _, y2 = _karnopp(kt=kt, c=0.7, Tc=0.1, Tb=0.15, th0=0.3)   # another encoder phase
    n = t.size
    rec = RigRecord(t, np.column_stack([u, u]), np.column_stack([y, y2]),
                    np.zeros((n, 3)), np.tile([0.0, 0.0, 9.81], (n, 1)), 'held', STEP)
    path = write_rig_bag(tmp_path / 'ramp', rec)
    out = tmp_path / 'identified.yaml'
    assert identify_main(_args([str(path), '--kind', 'friction', '--json',
                                               '--write', str(out)])) == 0
    doc = json.loads(capsys.readouterr().out)
    got = doc['experiments']['friction']
    for key, truth in (('viscous', 0.7), ('coulomb', 0.1), ('breakaway', 0.15)):
        assert got[key]['value'] == pytest.approx(truth, rel=0.15), key
        assert got[key]['ci95'][0] <= truth <= got[key]['ci95'][1], key
    assert doc['identified']['drive.coulomb_torque']['value'] == got['coulomb']['value']
    # the identified drive goes to plant_sim (its parameters), with its interval
    plant = load_config(out).node_params('plant_sim')
    assert plant['drive.coulomb_torque'] == pytest.approx(got['coulomb']['value'])
    assert plant['drive.breakaway_torque'] == pytest.approx(got['breakaway']['value'])
    assert 'coulomb_torque: ' in out.read_text() and '95 % interval' in out.read_text()
