"""``mip doctor`` and plant_sim's ``driver_faults``: the checks on synthetic samples (closed
forms), the faulty driver's transforms, and the probe on a simulated graph -- each fault
failed by exactly the check that names it, the correct driver by none."""
from __future__ import annotations

import functools
import math
import time
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mip_control.analysis.doctor_checks import (
    Graph,
    Stream,
    rest_checks,
    stream_checks,
    tilt_checks,
    topic_checks,
)
from mip_control.analysis.doctor_wheels import Pulse, fit_pulse, step_response, wheel_checks
from mip_control.parameters.spec import ParameterError, by_name
from mip_control.parameters.tables import DRIVER_FAULTS, PLANT_SIM
from mip_sim.driver_faults import FAULTS, DriverFaults, check_faults

G = 9.81
PERIOD_NS = 5_000_000


def _by(checks):
    return {c.name: c for c in checks}


def _imu(n, accel=(0.0, 0.0, G), gyro=(0.0, 0.0, 0.0), t0=0, step=PERIOD_NS, seq0=0,
         frame='base_link'):
    rows = [(t0 + k * step, seq0 + 2 * k, t0 + k * step, *gyro, *accel) for k in range(n)]
    return Stream.of(rows, {frame})


def _joints(n, t0=0, step=PERIOD_NS, late=0, seq0=1):
    # joint_states of stamp t arrive after the imu of t + late samples
    rows = [(t0 + k * step, seq0 + 2 * (k + late), t0 + (k + late) * step, 0.0, 0.0)
            for k in range(n)]
    return Stream.of(rows, names=('left_wheel_joint', 'right_wheel_joint'))


# --------------------------------------------------------------------------- faulty driver

def test_the_table_describes_every_fault_and_defaults_to_none():
    spec = by_name(PLANT_SIM)['driver_faults']
    assert spec.default == [] and spec.kind == 'string_array' and spec.read_only
    for name in FAULTS:
        assert name in spec.description, name
    assert len(FAULTS) == 9 and spec.choices == tuple(FAULTS) == DRIVER_FAULTS


def test_a_misspelled_fault_is_refused_by_mip_too(capsys):
    from mip_control.cli.main import main
    assert main(['params', '--node', 'plant_sim', '--set', 'driver_faults=[half_rat]']) == 2
    err = capsys.readouterr().err
    assert "unknown 'half_rat'; did you mean half_rate?" in err and len(err.splitlines()) == 1


def test_an_unknown_fault_is_refused_with_the_nearest_names():
    with pytest.raises(ParameterError, match=r"unknown fault 'imu_z_flip'; did you mean "
                                             r'imu_z_flipped'):
        check_faults(['imu_z_flip'])
    assert check_faults(['half_rate']) == ['half_rate']


def test_each_fault_transforms_the_fields_it_names():
    gyro, accel = (0.1, 0.2, 0.3), (1.0, 2.0, 9.8)
    pos, vel = (1.5, -2.5), (0.5, 0.7)
    assert DriverFaults([], PERIOD_NS).imu(gyro, accel) == (gyro, accel)
    assert DriverFaults(['imu_z_flipped'], PERIOD_NS).imu(gyro, accel) == (
        (0.1, 0.2, -0.3), (1.0, 2.0, -9.8))
    assert DriverFaults(['imu_x_flipped'], PERIOD_NS).imu(gyro, accel) == (
        (-0.1, 0.2, 0.3), (-1.0, 2.0, 9.8))
    g, a = DriverFaults(['gyro_deg_per_s'], PERIOD_NS).imu(gyro, accel)
    assert g == pytest.approx(np.degrees(gyro), rel=1e-15) and a == accel
    assert DriverFaults(['wheels_swapped'], PERIOD_NS).wheels(pos, vel) == (
        (-2.5, 1.5), (0.7, 0.5))
    assert DriverFaults(['left_encoder_reversed'], PERIOD_NS).wheels(pos, vel) == (
        (-1.5, -2.5), (-0.5, 0.7))
    f = DriverFaults(['wall_clock_stamps'], PERIOD_NS, wall_offset_ns=1_700_000_000 * 10 ** 9)
    assert f.stamp(15 * PERIOD_NS) == 1_700_000_000 * 10 ** 9 + 15 * PERIOD_NS
    f = DriverFaults(['half_rate'], PERIOD_NS)
    assert [f.publishes(k * PERIOD_NS) for k in range(4)] == [True, False, True, False]
    assert DriverFaults(['wrong_frame_id'], PERIOD_NS).imu_frame == 'imu_link'
    assert DriverFaults([], PERIOD_NS).imu_frame == 'base_link'


def test_joint_states_late_holds_back_20_ms_of_samples():
    f = DriverFaults(['joint_states_late'], PERIOD_NS)
    assert f.joint_delay == 4                          # 20 ms / 5 ms
    out = [f.late(k) for k in range(10)]
    assert out == [None] * 4 + list(range(6))
    assert DriverFaults(['joint_states_late'], 50_000_000).joint_delay == 1   # at least one
    assert DriverFaults([], PERIOD_NS).late('x') == 'x'


# --------------------------------------------------------------------------- pure checks

def test_rest_at_upright_passes_and_a_flipped_z_fails_once():
    c = _by(rest_checks(_imu(100), G))
    assert c['gravity'].ok and c['gravity'].value == pytest.approx(G)
    assert c['mount_pitch'].ok and c['mount_pitch'].value == pytest.approx(0.0, abs=1e-12)
    c = _by(rest_checks(_imu(100, accel=(0.0, 0.0, -G)), G))
    assert c['gravity'].ok is False and 'z axis is flipped' in c['gravity'].message
    assert c['mount_pitch'].ok is None                    # skipped, not failed twice
    c = _by(rest_checks(_imu(100, accel=(0.0, 0.0, 1.0)), G))
    assert c['gravity'].ok is False and 'in g' in c['gravity'].message


@pytest.mark.parametrize('deg, ok, trim', [(1.5, True, False), (5.0, True, True),
                                           (-8.0, True, True), (12.0, False, False)])
def test_a_crooked_mount_is_the_angle_to_trim_under_the_bound(deg, ok, trim):
    phi = math.radians(deg)                 # at rest pitched by phi: f = (-g sin, 0, g cos)
    c = _by(rest_checks(_imu(50, accel=(-G * math.sin(phi), 0.0, G * math.cos(phi))), G))
    assert c['gravity'].ok is (abs(G * math.cos(phi) / G - 1) <= 0.03)
    m = c['mount_pitch']
    assert m.value == pytest.approx(deg, abs=1e-9) and m.ok is ok
    assert ('trim' in m.message) is trim
    if trim:
        assert f'{-deg:+.2f} deg' in m.message


def test_a_robot_far_from_upright_fails_gravity_not_the_mount():
    phi = math.radians(20.0)              # f_z = g cos 20 deg, 6 % short; |f| = g
    c = _by(rest_checks(_imu(50, accel=(-G * math.sin(phi), 0.0, G * math.cos(phi))), G))
    assert c['gravity'].ok is False and c['gravity'].value == pytest.approx(G * math.cos(phi))
    assert 'another axis' in c['gravity'].message and c['mount_pitch'].ok is None


def test_rates_jitter_stamps_and_skew_of_synthetic_streams():
    imu, joints = _imu(400), _joints(400)
    c = _by(stream_checks(imu, joints, 200.0, True, 1.0))
    assert all(x.ok for x in c.values()), [x.line() for x in c.values() if not x.ok]
    assert c['rate'].value == pytest.approx(200.0) and c['skew'].value == 0.0
    # half rate: 100 Hz on both topics, one FAIL line naming it
    c = _by(stream_checks(_imu(200, step=2 * PERIOD_NS), _joints(200, step=2 * PERIOD_NS),
                          200.0, True, 1.0))
    assert [x.name for x in c.values() if x.ok is False] == ['rate']
    assert c['rate'].value == pytest.approx(100.0) and 'half the rate' in c['rate'].message
    # 4 samples late: 20 ms skew
    c = _by(stream_checks(imu, _joints(400, late=4), 200.0, True, 1.0))
    assert [x.name for x in c.values() if x.ok is False] == ['skew']
    assert c['skew'].value == pytest.approx(20.0)
    # one sample late (the order of two topics of one instant) is within one period
    assert _by(stream_checks(imu, _joints(400, late=1), 200.0, True, 1.0))['skew'].ok
    # a lost sample is not jitter; a stamp repeated is a step back
    rows = [(k * PERIOD_NS, 2 * k, k * PERIOD_NS, 0, 0, 0, 0, 0, G) for k in range(400)
            if k != 100]
    c = _by(stream_checks(Stream.of(rows, {'base_link'}), joints, 200.0, True, 1.0))
    assert c['jitter'].ok and c['jitter'].value == pytest.approx(0.0) and c['rate'].ok
    rows[50] = (rows[49][0],) + rows[50][1:]
    c = _by(stream_checks(Stream.of(rows, {'base_link'}), joints, 200.0, True, 1.0))
    assert c['stamp_order'].ok is False and c['stamp_order'].value == 1.0
    # a sampling jitter of +-1.2 ms (intervals 2.6 to 7.4 ms) against the 1.25 ms bound
    rng = np.random.default_rng(3)
    t = np.arange(400) * PERIOD_NS + rng.uniform(-1.2e6, 1.2e6, 400).astype(np.int64)
    rows = [(int(s), 2 * k, int(s), 0, 0, 0, 0, 0, G) for k, s in enumerate(t)]
    c = _by(stream_checks(Stream.of(rows, {'base_link'}), joints, 200.0, True, 1.0))
    dt = np.diff(t) * 1e-9
    step = np.median(dt)
    assert c['jitter'].value == pytest.approx(1e3 * np.percentile(np.abs(dt - step), 99))
    assert c['jitter'].ok is False


def test_wall_clock_stamps_under_sim_time_fail_the_time_base_only():
    wall = 1_798_000_000 * 10 ** 9
    imu = _imu(400, t0=0)
    rows = [(wall + s, q, r, *d) for s, q, r, d in zip(imu.stamp, imu.seq, imu.recv, imu.data)]
    j = _joints(400)
    jrows = [(wall + s, q, r, *d) for s, q, r, d in zip(j.stamp, j.seq, j.recv, j.data)]
    c = _by(stream_checks(Stream.of(rows, {'base_link'}), Stream.of(jrows, names=j.names),
                          200.0, True, 1.0))
    assert [x.name for x in c.values() if x.ok is False] == ['stamp_clock']
    assert c['stamp_clock'].value == pytest.approx(-wall * 1e-9)
    assert 'wall clock under sim time' in c['stamp_clock'].message
    # 0.5 s behind: within stamp_tolerance 1 s
    late = [(s - 500_000_000, q, r, *d) for s, q, r, d in
            zip(imu.stamp, imu.seq, imu.recv, imu.data)]
    c = _by(stream_checks(Stream.of(late, {'base_link'}), _joints(400), 200.0, False, 1.0))
    assert c['stamp_clock'].ok and c['stamp_clock'].value == pytest.approx(0.5)


def test_topics_types_frame_and_joint_names():
    imu, joints = _imu(10), _joints(10)
    good = Graph(['sensor_msgs/msg/Imu'], ['sensor_msgs/msg/JointState'],
                 ['sensor_msgs/msg/JointState'])
    assert all(c.ok for c in topic_checks(good, imu, joints, 1.0))
    bad = Graph([], ['std_msgs/msg/String'], [])
    c = _by(topic_checks(bad, Stream.of([]), joints, 1.0))
    assert not c['imu_topic'].ok and not c['joint_states_topic'].ok
    assert not c['wheel_cmd_topic'].ok
    named = Stream.of([(0, 1, 0, 0.0, 0.0)], names=('wheel_l', 'wheel_r'))
    assert not _by(topic_checks(good, imu, named, 1.0))['joint_names'].ok
    c = _by(stream_checks(_imu(10, frame='imu_link'), joints, 200.0, True, 1.0))
    assert c['imu_frame'].ok is False and 'imu_link' in c['imu_frame'].message


def _tilt(turn: float, gyro_scale: float = 1.0, x_sign: float = 1.0, n: int = 600):
    """At rest for 0.5 s, a smooth tilt to ``turn`` rad over 1 s, held 1.5 s (200 Hz)."""
    t = np.arange(n) * 5e-3
    s = np.clip(t - 0.5, 0.0, 1.0)
    phi = turn * (10 * s**3 - 15 * s**4 + 6 * s**5)              # quintic: rest to rest
    rate = turn * (30 * s**2 - 60 * s**3 + 30 * s**4) * ((t > 0.5) & (t < 1.5))
    rows = [(int(round(k * PERIOD_NS)), 2 * k, int(round(k * PERIOD_NS)), 0.0,
             gyro_scale * (w + 0.005), 0.0, -x_sign * G * math.sin(p), 0.0, G * math.cos(p))
            for k, (p, w) in enumerate(zip(phi, rate))]
    return Stream.of(rows, {'base_link'})


def test_gyro_units_from_a_tilt_by_hand():
    rest = _imu(100, gyro=(0.0, 0.005, 0.0))
    c = _by(tilt_checks(rest, _tilt(0.5)))
    assert c['tilt_sign'].ok and c['gyro_units'].ok
    assert c['gyro_units'].value == pytest.approx(1.0, abs=2e-3)    # trapezoid on 5 ms
    deg = _by(tilt_checks(_imu(100, gyro=(0.0, math.degrees(0.005), 0.0)),
                          _tilt(0.5, gyro_scale=math.degrees(1.0))))
    assert deg['tilt_sign'].ok and deg['gyro_units'].ok is False
    assert deg['gyro_units'].value == pytest.approx(57.2958, rel=2e-3)
    assert 'deg/s' in deg['gyro_units'].message
    flipped = _by(tilt_checks(rest, _tilt(0.5, x_sign=-1.0)))
    assert flipped['tilt_sign'].ok is False and flipped['gyro_units'].ok
    assert flipped['tilt_sign'].value == pytest.approx(-1.0, abs=2e-3)
    assert 'x axis is flipped' in flipped['tilt_sign'].message
    none = _by(tilt_checks(rest, _tilt(0.05)))
    assert none['tilt_sign'].ok is False and 'no tilt' in none['tilt_sign'].message
    assert none['gyro_units'].ok is None


def test_the_step_response_is_the_held_wheel_model():
    a, b, volts = -2.299, 3.002, 3.0
    t = np.linspace(0.0, 0.5, 51)
    ref = solve_ivp(lambda _, y: [y[1], a * y[1] + b * volts], (0, 0.5), [0.0, 0.0],
                    t_eval=t, rtol=1e-11, atol=1e-13).y[0]
    np.testing.assert_allclose(step_response(t, a, b, volts), ref, atol=1e-9)
    np.testing.assert_allclose(step_response(t, 0.0, b, volts), 0.5 * b * volts * t**2)


def test_the_pulse_fit_recovers_the_motor_and_the_dead_time():
    a, b, d, volts = -2.299, 3.002, 0.0123, 3.0
    t = np.arange(0, 0.5, 5e-3)
    a_, b_, d_ = fit_pulse(t, step_response(t - d, a, b, volts), volts, -1.5, 2.0)
    assert (a_, b_, d_) == pytest.approx((a, b, d), rel=1e-5)


def _pulse(wheel, a=-2.299, b=3.002, d=0.004, volts=3.0, swap=False, reverse=False):
    t = np.arange(-40, 100) * PERIOD_NS
    theta = step_response(t * 1e-9 - d, a, b, volts)
    pos = np.zeros((len(t), 2))
    pos[:, wheel] = theta
    if reverse:
        pos[:, 0] *= -1
    if swap:
        pos = pos[:, ::-1]
    return Pulse(wheel, volts, 0, int(t[-1]), t, pos)


def test_wheel_checks_name_the_wheel_the_sign_the_dead_time_and_the_gain():
    ab, margin, tick = (-2.299, 3.002), 47.3, 3 * 2 * math.pi / 4096
    c = _by(wheel_checks([_pulse(0), _pulse(1)], ab, margin, tick))
    assert all(x.ok for x in c.values())
    assert c['dead_time'].value == pytest.approx(4.0, rel=1e-4)
    assert c['speed_per_volt'].value == pytest.approx(1.0, rel=1e-5)
    swapped = _by(wheel_checks([_pulse(0, swap=True), _pulse(1, swap=True)], ab, margin, tick))
    assert list(swapped) == ['wheel_mapping'] and 'swapped' in swapped['wheel_mapping'].message
    rev = _by(wheel_checks([_pulse(0, reverse=True), _pulse(1, reverse=True)], ab, margin,
                           tick))
    assert [n for n, x in rev.items() if x.ok is False] == ['encoder_sign']
    assert 'left_wheel_joint' in rev['encoder_sign'].message
    slow = _by(wheel_checks([_pulse(0, d=0.06), _pulse(1, d=0.06)], ab, margin, tick))
    assert [n for n, x in slow.items() if x.ok is False] == ['dead_time']
    weak = _by(wheel_checks([_pulse(0, b=2.0), _pulse(1, b=2.0)], ab, margin, tick))
    assert [n for n, x in weak.items() if x.ok is False] == ['speed_per_volt']
    assert weak['speed_per_volt'].value == pytest.approx(2.0 / 3.002, rel=1e-4)
    dead = _by(wheel_checks([_pulse(0, volts=0.0), _pulse(1)], ab, margin, tick))
    assert dead['wheel_mapping'].ok is False and 'no wheel moved' in dead[
        'wheel_mapping'].message


# --------------------------------------------------------------------------- the graph

#: Each fault, the one check that must fail, a phrase of its line, and whether it takes the
#: active run (wheels off the ground: plant_sim held).
FAULT_CHECKS = {
    'imu_z_flipped': ('gravity', 'z axis is flipped', False),
    'imu_x_flipped': ('tilt_sign', 'x axis is flipped', False),
    'gyro_deg_per_s': ('gyro_units', 'gyro is in deg/s', False),
    'wheels_swapped': ('wheel_mapping', 'wheels are swapped', True),
    'left_encoder_reversed': ('encoder_sign', 'encoder is reversed', True),
    'wall_clock_stamps': ('stamp_clock', 'wall clock under sim time', False),
    'half_rate': ('rate', 'half the rate', False),
    'joint_states_late': ('skew', 'joint_states are late', False),
    'wrong_frame_id': ('imu_frame', 'wrong frame id', False),
}


@functools.lru_cache
def _settings(repo_root, config, duration, active):
    """doctor_settings once per case (the design's delay margin takes seconds)."""
    from mip_control.config import load_config
    from mip_control.ros.doctor_probe import doctor_settings
    return doctor_settings(load_config(repo_root / 'config' / config), duration, active)


def doctor_on_sim(context, repo_root, faults=(), active=False, seed=0, config='mip.yaml',
                  duration=1.0, namespace='', plant=()):
    """``mip doctor``'s probe against plant_sim in this process, in lockstep (the plant
    steps on the answer to each sample, as fast as the machine allows: every sample is
    taken and the dead time is the plant's own, whatever the machine's load). Passive: the
    robot upright (at rest: an equilibrium without input), pushed over when the probe asks
    for the tilt (it falls onto the ground and lies still, as a tilt held by hand); a node
    of the test answers every ``clock`` with 0 V (the input nobody commands; on the clock,
    which every step publishes whatever the driver's faults do to its samples). Active:
    plant_sim ``held`` (wheels off the ground), the probe answers every sample itself;
    ``plant``: more plant_sim parameters ``(name, value)``."""
    from geometry_msgs.msg import WrenchStamped
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from mip_control.config import load_config
    from mip_control.ros.doctor_probe import DoctorNode, run_doctor
    from mip_control.ros.graph import namespace_args
    from mip_control.ros.lifecycle import RosSession
    from mip_control.ros.messages import wheel_message
    from mip_control.ros.qos import CLOCK_QOS, COMMAND_QOS
    from mip_sim.plant_sim import PlantSimNode

    cfg = load_config(repo_root / 'config' / config)
    with RosSession(context=context, signals=False) as ros:
        sim = PlantSimNode(context=context, cli_args=[
            '--ros-args', '--params-file', str(cfg.path), *namespace_args(namespace)],
            parameter_overrides=[
            Parameter('held', value=active), Parameter('seed', value=seed),
            Parameter('real_time_factor', value=0.0), Parameter('lockstep', value=True),
            Parameter('paused', value=True),
            *([Parameter('driver_faults', value=list(faults))] if faults else []),
            *[Parameter(name, value=value) for name, value in plant]])
        ros.add(sim)
        if not active:
            zero = Node('zero_input', context=context,
                        cli_args=['--ros-args', *namespace_args(namespace)])
            answer = zero.create_publisher(JointState, 'wheel_cmd', COMMAND_QOS)
            zero.create_subscription(Clock, 'clock', lambda m: answer.publish(
                wheel_message(m.clock, 0.0, 0.0)), CLOCK_QOS)
            ros.add(zero)
        node = DoctorNode(namespace, context=context)
        ros.add(node)
        push = node.create_publisher(WrenchStamped, 'disturbance', 10)
        asked = []
        # unpaused once the probe listens and the answers can come (the probe's wheel_cmd
        # publisher, and the zero input's): its t = 0 sample goes out at once then, not
        # at the plant's next offer of it
        end = time.monotonic() + 10.0
        while not (sim.count_subscribers('imu') and sim.count_subscribers('joint_states')
                   and sim.count_publishers('wheel_cmd') == (1 if active else 2)):
            assert time.monotonic() < end
            ros.spin_once(0.01)
        sim.set_parameters([Parameter('paused', value=False)])

        def prompt(phase, text):
            asked.append(phase)
            msg = WrenchStamped()
            msg.wrench.torque.y = 3.0           # N m for 0.1 s: it falls forward
            push.publish(msg)
        report = run_doctor(ros, node, _settings(repo_root, config, duration, active), prompt)
    report['asked'] = asked
    return report


def _failed(report):
    return [c for c in report['checks'] if c.ok is False]


@pytest.mark.slow
@pytest.mark.parametrize('fault', sorted(FAULT_CHECKS))
def test_each_fault_fails_exactly_the_check_that_names_it(ros_context, repo_root, fault):
    check, phrase, active = FAULT_CHECKS[fault]
    report = doctor_on_sim(ros_context, repo_root, [fault], active=active)
    failed = _failed(report)
    assert [c.name for c in failed] == [check], [c.line() for c in failed]
    assert phrase in failed[0].line()
    assert report['use_sim_time'] and report['asked'] == ([] if active else ['tilt'])


@pytest.mark.slow
@pytest.mark.parametrize('seed', [1, 2, 3])
def test_the_correct_driver_passes_every_check(ros_context, repo_root, seed):
    report = doctor_on_sim(ros_context, repo_root, seed=seed)
    assert not _failed(report), [c.line() for c in _failed(report)]
    c = _by(report['checks'])
    assert {'rate', 'jitter', 'stamp_clock', 'skew', 'gravity', 'mount_pitch', 'tilt_sign',
            'gyro_units', 'imu_frame', 'wheel_cmd_topic'} <= set(c)
    assert all(x.ok for x in c.values())                    # nothing skipped either
    assert c['rate'].value == pytest.approx(200.0, rel=1e-6)
    # the fall from upright onto the ground (1.55 rad): gyro and accelerometer agree
    assert c['gyro_units'].value == pytest.approx(1.0, abs=0.03)
    assert c['gravity'].value == pytest.approx(9.81, abs=0.02)   # noise 0.04 / sqrt(200)


@pytest.mark.slow
@pytest.mark.parametrize('active', [False, True])
def test_the_real_robot_profile_is_not_a_faulty_driver(ros_context, repo_root, active):
    """mip_real.yaml's non-idealities (IMU misalignment and scale errors, lost samples,
    the drive's friction, backlash and battery) are the robot's, not the driver's: no FAIL.
    The active run without the gears' free play: a wheel pulse cannot tell the motor's
    crossing of the gap from a driver's delay (the next test)."""
    report = doctor_on_sim(ros_context, repo_root, config='mip_real.yaml', active=active,
                           plant=[('drive.backlash', 0.0)] if active else ())
    assert not _failed(report), [c.line() for c in _failed(report)]
    c = _by(report['checks'])
    assert c['gravity'].value != pytest.approx(9.81, abs=0.02)      # the scale errors show


@pytest.mark.slow
def test_a_gears_free_play_reads_as_the_rotors_crossing_of_half_the_gap(ros_context,
                                                                         repo_root):
    """The wheels start mid-gap: the pulse's dead time grows by the time the free rotor
    (``J w' = k V - c w`` from rest, :func:`mip_sim.backlash.motor_side`) takes to turn
    through half the play; the check fails and its fix names the gear."""
    from scipy.optimize import brentq

    from mip_control.config import load_config
    from mip_control.ros.doctor_probe import doctor_settings
    from mip_sim.backlash import motor_side
    cfg = load_config(repo_root / 'config' / 'mip_real.yaml')
    b = cfg.node_params('plant_sim')['drive.backlash']
    assert b > 0
    model = cfg.model('plant_sim')
    J, c = motor_side(model)
    w, tau = model.motor.torque_per_volt * doctor_settings(cfg, 1.0, False).volts / c, J / c
    crossing = brentq(lambda t: w * (t - tau * (1 - math.exp(-t / tau))) - b / 2, 1e-6, 1.0)
    free = _by(doctor_on_sim(ros_context, repo_root, config='mip_real.yaml', active=True,
                             plant=[('drive.backlash', 0.0)])['checks'])['dead_time']
    gap = _by(doctor_on_sim(ros_context, repo_root, config='mip_real.yaml', active=True)[
        'checks'])['dead_time']
    assert free.ok and free.value < 5.0
    assert gap.value - free.value == pytest.approx(1e3 * crossing, rel=0.05)
    assert gap.ok is False and 'free play' in gap.fix


@pytest.mark.slow
def test_a_robot_in_a_namespace_is_checked_there(ros_context, repo_root):
    report = doctor_on_sim(ros_context, repo_root, ['half_rate'], namespace='robot2')
    assert [c.name for c in _failed(report)] == ['rate']      # its own topics and clock
    assert report['use_sim_time'] and report['counts']['imu'] > 100


@pytest.mark.slow
@pytest.mark.parametrize('config', ['mip.yaml', 'twsbt.yaml'])
def test_the_correct_driver_passes_the_active_checks(ros_context, repo_root, config):
    report = doctor_on_sim(ros_context, repo_root, active=True, config=config)
    assert not _failed(report), [c.line() for c in _failed(report)]
    c = _by(report['checks'])
    # held wheels of the params' motor: the fitted static speed per input is the model's
    assert c['speed_per_volt'].value == pytest.approx(1.0, abs=0.05), c['speed_per_volt'].line()
    # lockstep: the answer to the sample of t is the input from t on, the encoder moves by
    # the next sample; the fit puts the start of the motion within a period of t
    assert 0.0 <= c['dead_time'].value <= 5.0
    assert 'gyro_units' not in c                # the tilt belongs to the passive run


@pytest.mark.slow
def test_an_unknown_fault_stops_plant_sim_at_start_up(ros_context, repo_root):
    from rclpy.parameter import Parameter

    from mip_sim.plant_sim import PlantSimNode
    with pytest.raises(ParameterError, match="'driver_faults': unknown 'half_rat'; did you "
                                             'mean half_rate'):
        PlantSimNode(context=ros_context, cli_args=[
            '--ros-args', '--params-file', str(repo_root / 'config' / 'mip.yaml')],
            parameter_overrides=[Parameter('driver_faults', value=['half_rat'])])


# --------------------------------------------------------------------------- the command

def test_active_without_confirmation_sends_nothing(monkeypatch, capsys):
    from mip_control.cli.main import main

    def no_answer(prompt=''):
        raise EOFError
    monkeypatch.setattr('builtins.input', no_answer)
    assert main(['doctor', '--active']) == 2
    out, err = capsys.readouterr()
    assert 'wheels must be off the ground' in out and 'not confirmed' in err


def test_a_bad_duration_is_one_line_and_status_2(capsys):
    from mip_control.cli.main import main
    with pytest.raises(SystemExit) as exc:
        main(['doctor', '--duration', '0'])
    assert exc.value.code == 2
    assert 'greater than 0' in capsys.readouterr().err


@pytest.mark.slow
def test_mip_doctor_against_a_plant_sim_process(domain_id, repo_root, monkeypatch, capfd):
    """The command on a driver in another process: passive on a plant nobody tilts (the
    tilt check names it, status 1), then --active --yes --json on the same plant switched
    to lockstep (the probe answers every sample): every check passes, status 0."""
    import json
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from mip_control.cli.main import main
    from mip_control.ros.graph import stop_processes

    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    exe = shutil.which('plant_sim') or str(Path(sys.executable).parent / 'plant_sim')
    proc = subprocess.Popen([exe, '--ros-args', '--params-file',
                             str(repo_root / 'config' / 'mip.yaml'), '-p', 'held:=true',
                             # 4x real time: the probe of this process takes every sample
                             '-p', 'plant_sim:real_time_factor:=4.0'],
                            start_new_session=True)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    try:
        probe = Node('doctor_test', context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(probe)
        end = time.monotonic() + 30
        while probe.count_publishers('imu') == 0 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert probe.count_publishers('imu') == 1
        assert main(['doctor', '--duration', '1']) == 1
        out = capfd.readouterr().out
        fails = [line for line in out.splitlines() if line.startswith('FAIL')]
        assert len(fails) == 1 and fails[0].startswith('FAIL tilt_sign') and 'no tilt' in fails[0]
        assert 'ok   gravity' in out and 'time base: sim time' in out
        client = AsyncParameterClient(probe, 'plant_sim')
        assert client.wait_for_services(timeout_sec=10.0)
        fut = client.set_parameters([Parameter('lockstep', value=True)])
        ex.spin_until_future_complete(fut, timeout_sec=10.0)
        assert fut.result().results[0].successful
        assert main(['doctor', '--duration', '1', '--active', '--yes', '--json']) == 0
        report = json.loads(capfd.readouterr().out)
        assert report['ok'] and report['use_sim_time'] and report['settings']['volts'] == 3.0
        checks = {c['name']: c for c in report['checks']}
        assert {'wheel_mapping', 'encoder_sign', 'dead_time', 'speed_per_volt', 'rate',
                'gravity'} <= set(checks)
        assert all(c['verdict'] == 'ok' and c['message'] for c in checks.values())
        assert checks['rate']['value'] == pytest.approx(200.0) and checks['rate']['unit'] == 'Hz'
        ex.shutdown()
        probe.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
        stop_processes([proc])


@pytest.mark.slow
def test_active_sends_nothing_while_our_balance_controller_runs(ros_context, repo_root):
    from mip_control.config import load_config
    from mip_control.ros.doctor_probe import DoctorNode, doctor_settings, run_doctor
    from mip_control.ros.graph import build_nodes
    from mip_control.ros.lifecycle import RosSession

    cfg = load_config(repo_root / 'config' / 'mip.yaml')
    with RosSession(context=ros_context, signals=False) as ros:
        ros.add(*build_nodes(cfg, context=ros_context, lockstep=False, rtf=2.0,
                             node_extra={'plant_sim': {'paused': False}}))
        node = DoctorNode(context=ros_context)
        ros.add(node)
        sent = []
        node.pub_cmd.publish = sent.append                  # what the probe would send
        report = run_doctor(ros, node, doctor_settings(cfg, 1.0, True))
    failed = _failed(report)
    assert [c.name for c in failed] == ['wheel_mapping'], [c.line() for c in failed]
    assert 'balance_controller is running' in failed[0].message and not sent
    c = _by(report['checks'])
    assert 'balance_controller' in c['wheel_cmd_topic'].message


def test_the_ros_free_loop_refuses_driver_faults(repo_root):
    from mip_control.config import load_config
    from mip_sim.closed_loop import ClosedLoop
    cfg = load_config(repo_root / 'config' / 'mip.yaml', ['driver_faults=[half_rate]'])
    with pytest.raises(ParameterError, match="driver_faults are mistakes of plant_sim's "
                                             'messages'):
        ClosedLoop.from_config(cfg, record=False)
    assert ClosedLoop.from_config(load_config(repo_root / 'config' / 'mip.yaml'),
                                  record=False).robots is None


@pytest.mark.slow
def test_no_driver_at_all_is_named_not_a_traceback(ros_context, repo_root):
    from mip_control.ros.doctor_probe import DoctorNode, run_doctor
    from mip_control.ros.lifecycle import RosSession
    with RosSession(context=ros_context, signals=False) as ros:
        node = DoctorNode(context=ros_context)
        ros.add(node)
        asked = []
        # nobody to discover: the wait for a driver (3 s by default) and the window at
        # rest, short
        settings = replace(_settings(repo_root, 'mip.yaml', 0.1, False), discovery=0.1)
        start = time.monotonic()
        report = run_doctor(ros, node, settings, lambda phase, text: asked.append(phase))
        assert time.monotonic() - start < 2.5     # the default wait alone is 3 s
    failed = {c.name: c for c in _failed(report)}
    assert list(failed) == ['imu_topic', 'joint_states_topic', 'wheel_cmd_topic']
    assert asked == []                          # no imu: nobody is asked to tilt for nothing
    assert 'nobody publishes imu' in failed['imu_topic'].message
    assert not report['use_sim_time'] and report['counts'] == {'imu': 0, 'joint_states': 0}
