"""Ground slope, traction limit and IMU non-idealities of the simulated robot (no ROS).

Oracles: closed-form statics on a slope, the conservation of the whole robot's horizontal
momentum on ice, the no-slip trajectory under a grip that never gives, energy that never
grows through stick-slip, the geometry of a crooked IMU, binomial bounds on lost samples.
"""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from mip_control.config import load_config
from mip_control.parameters.spec import ParameterError
from mip_control.scenario import DEFAULT_SCENARIO, Scenario
from mip_sim.closed_loop import ClosedLoop
from mip_sim.ground import (
    attach_ground,
    check_ground,
    ground_masses,
    stall_torque,
    standing_lean,
)
from mip_sim.integrator import Plant
from mip_sim.simulator import Simulator

CONFIGS = ['mip.yaml', 'twsbt.yaml']
QUIET = ['sensors.gyro_noise_std=0', 'sensors.accel_noise_std=0',
         'sensors.encoder_ticks_per_rev=0', 'sensors.gyro_bias=[0, 0, 0]',
         'sensors.accel_bias=[0, 0, 0]', 'sensors.gyro_bias_random_walk=0']


def snapshot(config, *sets):
    return load_config(config, list(sets)).node_params('plant_sim')


def model_of(config, *sets):
    return load_config(config, list(sets)).model('plant_sim')


def per_wheel_input(model, torque_sum):
    """The input per wheel whose two wheels give the wheel torque sum ``torque_sum`` at
    rest (``dC/du = G[0, 0] r`` of the model's input map)."""
    G = model.mechanical_linearization(0.0)[3]
    return torque_sum / (2 * G[0, 0] * model.wheel_radius)


@pytest.mark.parametrize('config', CONFIGS)
def test_slope_statics_the_closed_form_lean_and_torque_hold_the_robot_still(config):
    """On a slope ``alpha`` (uphill ahead) the robot stands still at the lean ``phi*`` held
    by the wheel torque sum ``C*``.

    Statics of the robot at rest, ``x' = phi' = 0``, ``x'' = phi'' = 0``. Along the slope
    the wheels (torque sum ``C`` between body and wheels) must push the whole mass ``m_t``
    (body and wheels) against its weight's component: the contact force is ``C / r``, so
    ``C* = m_t g r sin(alpha)``. About the axle the body's weight gives ``m g L sin(phi)``
    (``phi`` against the vertical) and the motors' reaction ``-C``: ``sin(phi*) = C* / (m g
    L) = m_t r sin(alpha) / (m L)``. Both models (document 000's Newtonian model with the
    physical reaction; document 003's Lagrangian) give the same two lines.
    """
    model = model_of(config)
    alpha = math.radians(5.0)
    m_t, mgl = ground_masses(model)
    C = m_t * model.gravity * model.wheel_radius * math.sin(alpha)
    lean = math.asin(C / mgl)
    assert standing_lean(model, alpha) == pytest.approx((lean, C), rel=1e-12)
    state = np.zeros(8)
    state[2] = lean
    u = per_wheel_input(model, C)
    plant = attach_ground(Plant(model, 1000.0, 200.0, 0.0, 1.55, initial_state=state), alpha)
    plant.set_command((u, u))
    plant.step_control_period()
    assert np.abs(plant.accel).max() < 1e-12          # at rest: no acceleration
    for _ in range(199):                              # 1 s (an unstable equilibrium)
        plant.step_control_period()
    assert np.abs(plant.state - state).max() < 1e-9
    # the same torque on flat ground, or no torque on the slope: the robot moves
    for slope, torque in ((0.0, u), (alpha, 0.0)):
        other = attach_ground(Plant(model, 1000.0, 200.0, 0.0, 1.55, initial_state=state),
                              slope)
        other.set_command((torque, torque))
        for _ in range(40):
            other.step_control_period()
        assert np.abs(other.state[:4] - state[:4]).max() > 1e-3
    # the accelerometer of the still robot reads gravity alone: its pitch is phi*
    sim = Simulator({**snapshot(config, *QUIET, f'ground.slope={alpha!r}'),
                     'initial_state.phi': lean})
    sim.plant.set_command((u, u))
    sim.plant.step_control_period()
    f = sim.sample().accel
    assert math.atan2(-f[0], f[2]) == pytest.approx(lean, abs=1e-12)
    assert math.hypot(f[0], f[2]) == pytest.approx(model.gravity, rel=1e-12)


@pytest.mark.parametrize('config', CONFIGS)
def test_ice_spins_the_wheels_and_keeps_the_centre_of_mass_momentum(config):
    """Grip 0: a voltage (torque) spins the wheels while the horizontal momentum of the
    whole robot's centre of mass, ``m_t x' + m L cos(phi) phi'``, stays what it was (no
    horizontal force on the robot); the encoders read the spinning wheels."""
    sim = Simulator(snapshot(config, *QUIET, 'ground.grip=0.0'))
    plant, ground = sim.plant, sim.plant.ground
    model = plant.model
    u = 0.1 * model.input_limit
    plant.set_command((u, u))
    p0 = ground.momentum(plant.xp, ground.components(plant.xp, plant.state))
    scale = ground.m_t * 0.1                          # 0.1 m/s of the whole robot
    for _ in range(40):                               # 0.2 s, before the body lands
        plant.step_control_period()
        z = ground.components(plant.xp, plant.state)
        assert abs(ground.momentum(plant.xp, z) - p0) < 1e-9 * scale
    s, s_dot = ground.wheel
    assert ground.slipping and abs(s_dot - plant.state[1]) > 0.01
    m = sim.sample()
    x, x_dot, phi = plant.state[0], plant.state[1], plant.state[2]
    r = model.wheel_radius
    assert m.wheel_pos[0] == pytest.approx(s / r - phi, abs=1e-12)
    assert abs(m.wheel_pos[0] - (x / r - phi)) > 1e-3     # not the travel
    assert x_dot != s_dot


@pytest.mark.parametrize('config', CONFIGS)
def test_a_grip_that_never_gives_is_the_no_slip_trajectory(config):
    """A finite grip never reached (stick mode throughout) runs the documents' no-slip
    trajectory: the demo with a push, against the default ``.inf``, to 1e-9."""
    runs = []
    for grip in ('.inf', '1000000.0'):
        loop = ClosedLoop.from_config(load_config(config, [f'ground.grip={grip}']))
        loop.drive(Scenario(DEFAULT_SCENARIO), end=6.0)
        loop.advance(3.0)
        loop.push(force=(40.0, 0.0, 0.0))
        loop.advance(6.0)
        runs.append(np.array(loop.trace.arrays()[0]['phi']))
        if grip != '.inf':
            assert not loop.plant.ground.slipping and loop.plant.ground.traction
    assert np.abs(runs[0] - runs[1]).max() < 1e-9


@pytest.mark.parametrize('config', CONFIGS)
def test_stick_slip_takes_energy_and_grip_comes_back(config):
    """A wheel spinning on a still robot (zero input): the contact slips, drags the robot
    along and grips again when the speeds meet; the mechanical energy never increases
    (friction and the inelastic catch only take), and after the catch the wheel rolls with
    the robot exactly."""
    model = model_of(config)
    plant = attach_ground(Plant(model, 1000.0, 200.0, 0.0, 1.55, initial_state=np.zeros(8)),
                          grip=0.3)
    g = plant.ground
    g.wheel = [0.0, 1.0]                              # 1 m/s at the tyre, robot at rest
    g.slipping, g.direction = True, 1.0
    plant.set_command((0.0, 0.0))
    energy = [g.energy(model, g.components(plant.xp, plant.state))]
    slipped = 0
    for _ in range(200):
        plant.step_control_period()
        slipped += bool(g.slipping)
        energy.append(g.energy(model, g.components(plant.xp, plant.state)))
    growth = np.diff(energy)
    assert growth.max() <= 1e-9 * energy[0]
    assert 0 < slipped < 200 and not g.slipping
    assert g.wheel[1] == plant.state[1] and plant.state[1] > 0.05


def _batch_against_single(settings, steps=120):
    """Robot k of a batch (one Plant of N) against its own one-robot Plant, bit for bit."""
    model = model_of('mip.yaml')
    rng = np.random.default_rng(3)
    inputs = rng.uniform(-6, 6, size=(steps, 1)) * np.ones((1, len(settings)))
    slopes = [s for s, _ in settings]
    grips = [g for _, g in settings]
    batch = attach_ground(Plant([model] * len(settings), 1000.0, 200.0, 0.0, 1.55,
                                initial_state=np.zeros((len(settings), 8))), slopes, grips)
    singles = [attach_ground(Plant(model, 1000.0, 200.0, 0.0, 1.55, initial_state=np.zeros(8)),
                             s, g) for s, g in settings]
    slipped = np.zeros(len(settings), bool)
    for k in range(steps):
        batch.set_command((inputs[k], inputs[k]))
        batch.step_control_period()
        slipped |= batch.ground.slipping
        for i, one in enumerate(singles):
            one.set_command((inputs[k, i], inputs[k, i]))
            one.step_control_period()
            assert np.array_equal(batch.state[i], one.state), (k, i)
            if one.ground is not None and one.ground.traction:
                assert batch.ground.wheel[1][i] == one.ground.wheel[1]
    return slipped


def test_robot_k_of_n_is_the_one_robot_ground():
    """Mixed slopes and grips in one batch: each robot is its one-robot run exactly (the
    flat, no-slip robot too, though its batch integrates the wheel apart)."""
    slipped = _batch_against_single([(0.0, math.inf), (0.05, 0.06), (0.0, 0.02),
                                     (-0.03, math.inf)])
    assert list(slipped) == [False, True, True, False]


def test_robot_k_of_n_measures_what_its_one_robot_simulator_measures():
    """A batch Simulator with each robot its own IMU mount, scale errors, range, slope and
    grip: every sample of robot k is its one-robot Simulator's, bit for bit."""
    base = snapshot('mip.yaml')
    extra = [{}, {'sensors.imu_misalignment': [0.1, -0.2], 'sensors.gyro_range': 0.5,
                  'sensors.gyro_scale_error': [0.01, 0.02, -0.03], 'ground.slope': 0.05,
                  'ground.grip': 0.06},
             {'sensors.accel_scale_error': [0.02, 0.0, -0.01], 'ground.grip': 0.02}]
    snaps = [{**base, **e, 'seed': k} for k, e in enumerate(extra)]
    batch, singles = Simulator(snaps), [Simulator(s) for s in snaps]
    rng = np.random.default_rng(5)
    for _ in range(100):
        u = rng.uniform(-6, 6)
        for sim in (batch, *singles):
            sim.plant.set_command((u, u))
            sim.plant.step_control_period()
        m = batch.sample()
        for k, one in enumerate(singles):
            o = one.sample()
            for got, want in ((m.gyro, o.gyro), (m.accel, o.accel), (m.wheel_pos, o.wheel_pos),
                              (m.wheel_vel, o.wheel_vel)):
                assert [float(v[k]) for v in got] == list(want)


# -- the IMU -------------------------------------------------------------------------------

def _quiet_sim(config, *sets, phi=0.0):
    return Simulator({**snapshot(config, *QUIET, *sets), 'initial_state.phi': phi})


@pytest.mark.parametrize('roll,pitch', [(0.0, 0.05), (0.1, -0.2), (-0.3, 0.4)])
def test_a_crooked_imu_reads_its_offset_at_rest(roll, pitch):
    """At rest upright the accelerometer of an IMU mounted with ``[roll, pitch]`` reads
    ``R_x(roll)^T R_y(pitch)^T (0, 0, g)``: its pitch ``atan2(-f_x, |f_yz|)`` is the pitch
    offset and its roll ``atan2(f_y, f_z)`` the roll offset."""
    sim = Simulator({**snapshot('mip.yaml', *QUIET, 'ground_pitch_limit=4.0'),
                     'sensors.imu_misalignment': [roll, pitch]})
    f = sim.sample().accel
    assert math.atan2(-f[0], math.hypot(f[1], f[2])) == pytest.approx(pitch, abs=1e-12)
    assert math.atan2(f[1], f[2]) == pytest.approx(roll, abs=1e-12)
    g = sim.model.gravity
    assert f[0] == pytest.approx(-g * math.sin(pitch), abs=1e-12)


def test_scale_errors_multiply_and_the_gyro_saturates_at_its_range():
    """A pendulum falling fast (no ground): each axis reads ``(1 + e)`` times the true
    signal; with a range the gyro reads at most ``+-range``, exactly ``range`` beyond it."""
    def falling(*sets):
        sim = _quiet_sim('mip.yaml', 'ground_pitch_limit=4.0', *sets, phi=0.3)
        sim.plant.state[5] = 2.0                      # yawing too: three gyro axes
        for _ in range(60):                           # 0.3 s: pitch rate beyond 1 rad/s
            sim.plant.step_control_period()
        return sim.sample()
    base = falling()
    scaled = falling('sensors.gyro_scale_error=[0.01, -0.02, 0.03]',
                     'sensors.accel_scale_error=[-0.04, 0.05, 0.06]')
    assert min(abs(w) for w in base.gyro) > 0.1 and min(abs(a) for a in base.accel) > 0.1
    for truth, read, e in zip(base.gyro, scaled.gyro, (0.01, -0.02, 0.03)):
        assert read == pytest.approx((1 + e) * truth, rel=1e-12)
    for truth, read, e in zip(base.accel, scaled.accel, (-0.04, 0.05, 0.06)):
        assert read == pytest.approx((1 + e) * truth, rel=1e-12)
    limit = 1.0
    assert abs(base.gyro[1]) > limit
    clipped = falling(f'sensors.gyro_range={limit}')
    assert clipped.gyro[1] == math.copysign(limit, base.gyro[1])
    for truth, read in zip(base.gyro, clipped.gyro):
        assert read == (truth if abs(truth) <= limit else math.copysign(limit, truth))


@pytest.mark.slow
def test_lost_imu_samples_follow_the_binomial_law_of_their_seed():
    """Over 20000 samples at drop rate 0.1 the lost count is within 4 standard deviations
    of ``n p``; the same seed loses the same samples; the noise is the same with or
    without drops (the draws have a generator of their own)."""
    def lost(seed, rate):
        sim = Simulator({**snapshot('mip.yaml', f'sensors.drop_rate={rate}'), 'seed': seed})
        out = [sim.sample() for _ in range(20000)]
        return np.array([m.imu_lost for m in out]), np.array([m.gyro[1] for m in out])
    n, p = 20000, 0.1
    a, gyro_a = lost(0, p)
    b, _ = lost(0, p)
    c, _ = lost(1, p)
    _, gyro_off = lost(0, 0.0)
    sigma = math.sqrt(n * p * (1 - p))
    assert abs(a.sum() - n * p) < 4 * sigma
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.array_equal(gyro_a, gyro_off)


def test_a_lost_sample_makes_the_loop_coast_one_period():
    """In the closed loop a lost IMU sample leaves the estimator without a pair for that
    period (the balance controller coasts), as in the ROS graph; the robot still
    balances at a 5 % loss. A batch refuses the setting."""
    loop = ClosedLoop.from_config(load_config('mip.yaml', ['sensors.drop_rate=0.05']),
                                  metrics=True)
    loop.run(4.0, Scenario([{'arm': True}, {'duration': 4.0}]))
    r = loop.metrics.results()
    assert r['armed'] and not r['lost'] and r['max_pitch'] < 0.05
    with pytest.raises(ParameterError, match='drop_rate needs one robot'):
        ClosedLoop.from_config(load_config('mip.yaml', ['sensors.drop_rate=0.05']), robots=2)


# -- refusals ------------------------------------------------------------------------------

@pytest.mark.parametrize('sets,match', [
    (['ground.slope=0.3', 'ground.grip=0.2'], r'needs ground.grip >= tan\(slope\) = 0.309'),
    (['ground.slope=0.3', 'actuator.limit=0.5'], 'more than the stall torque'),
    (['ground.grip=-0.1'], "'ground.grip' must be >= 0"),
    (['sensors.imu_misalignment=[0.0, 0.6]'], r'outside \[-0.5, 0.5\]'),
    (['sensors.gyro_lowpass_hz=100.5'], r"'sensors.gyro_lowpass_hz' \(100.5 Hz\) must be 0 "
                                        r'\(off\) or within \(0, 100\] Hz'),
    (['sensors.accel_lowpass_hz=60', 'sensor_rate=100', 'physics_rate=1000'],
     r"'sensors.accel_lowpass_hz' \(60 Hz\).*sensor_rate 100 Hz"),
    (['sensors.gyro_lowpass_hz=-1'], 'sensors.gyro_lowpass_hz'),
])
def test_bad_ground_and_imu_are_refused_in_one_line(sets, match, capsys):
    """The loop refuses them (ClosedLoop.from_config), and ``mip run --set`` with exit
    status 2 and one line, the same message, before any node starts."""
    from mip_control.cli.main import main
    with pytest.raises(ParameterError, match=match):
        ClosedLoop.from_config(load_config('mip.yaml', sets))
    argv = ['run', '--no-record', '--duration', '0.1']
    for s in sets:
        argv += ['--set', s]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'error' in err[0] and re.search(match, err[0]), err


def test_the_criteria_of_a_slope_the_robot_can_stand_on():
    """The stall criterion is the statics' torque ``m_t g r sin(alpha)`` against both
    motors' stall torque: just inside it a slope is accepted, just outside refused."""
    model = model_of('mip.yaml', 'actuator.limit=2.0')
    m_t, _ = ground_masses(model)
    edge = math.asin(stall_torque(model) / (m_t * model.gravity * model.wheel_radius))
    params = snapshot('mip.yaml', 'actuator.limit=2.0')
    check_ground({**params, 'ground.slope': 0.999 * edge}, model)
    with pytest.raises(ParameterError, match='stall torque'):
        check_ground({**params, 'ground.slope': -1.001 * edge}, model)


@pytest.mark.slow
def test_plant_sim_refuses_a_slope_it_cannot_stand_on(ros_context, repo_root):
    """The node refuses at start-up with the same line (run_node: exit status 2)."""
    from rclpy.parameter import Parameter

    from mip_sim.plant_sim import PlantSimNode
    with pytest.raises(ParameterError, match=r'needs ground.grip >= tan\(slope\)'):
        PlantSimNode(context=ros_context, cli_args=[
            '--ros-args', '--params-file', str(repo_root / 'config' / 'twsbt.yaml')],
            parameter_overrides=[Parameter('ground.slope', value=0.3),
                                 Parameter('ground.grip', value=0.1)])


# -- the closed loop -------------------------------------------------------------------------

@pytest.mark.parametrize('config', CONFIGS)
def test_todays_lqr_on_a_5_degree_slope_leans_at_the_standing_lean_and_drifts_down(config):
    """Without integral action the LQR cannot hold position on a slope: it balances at
    about the standing lean ``phi*`` of the statics and rolls downhill (its position error
    is clamped at max_position_error, so the drift does not stop)."""
    alpha = math.radians(5.0)
    loop = ClosedLoop.from_config(load_config(config, [f'ground.slope={alpha!r}']),
                                  metrics=True)
    truth = loop.run(10.0, Scenario([{'arm': True}, {'duration': 10.0}])).arrays()[0]
    r = loop.metrics.results()
    assert r['armed'] and not r['lost']
    lean, _ = standing_lean(loop.plant.model, alpha)
    late = truth['t'] > 5.0
    assert np.mean(truth['phi'][late]) == pytest.approx(lean, rel=0.15)
    assert truth['X'][-1] < -0.3 and np.mean(truth['v'][late]) < -0.02


@pytest.mark.parametrize('config', CONFIGS)
def test_the_accelerometer_on_a_slope_is_the_imu_s_world_acceleration_minus_gravity(config):
    """A robot falling on a slope (constant input, no ground contact, no yaw): the
    accelerometer reads ``R^T (a_w + (0, g))`` of the IMU's world position ``(x cos(alpha) +
    h sin(phi), x sin(alpha) + h cos(phi))`` (horizontal, up), differentiated twice from the
    trajectory -- an independent route through the world frame."""
    alpha = 0.1
    sim = Simulator({**snapshot(config, *QUIET, f'ground.slope={alpha!r}',
                                'ground_pitch_limit=4.0', 'sensor_rate=1000.0'),
                     'initial_state.phi': 0.2})
    h, g = sim.sensors.h, sim.model.gravity
    u = 0.05 * sim.model.input_limit
    states, reads = [], []
    for _ in range(600):
        sim.plant.set_command((u, u))
        sim.plant.step_control_period()
        states.append(sim.plant.state.copy())
        reads.append(sim.sample().accel)
    states, reads = np.array(states), np.array(reads)
    x, phi = states[:, 0], states[:, 2]
    pos = np.stack([x * math.cos(alpha) + h * np.sin(phi), x * math.sin(alpha) + h * np.cos(phi)])
    dt = 1e-3
    acc = (pos[:, 2:] - 2 * pos[:, 1:-1] + pos[:, :-2]) / dt ** 2
    f_fwd, f_up = acc[0], acc[1] + g
    c, s = np.cos(phi[1:-1]), np.sin(phi[1:-1])
    expect_x, expect_z = c * f_fwd - s * f_up, s * f_fwd + c * f_up
    assert np.abs(phi[-1] - phi[0]) > 0.15               # it really falls
    assert np.abs(reads[1:-1, 0] - expect_x).max() < 1e-4 * g      # (second differences)
    assert np.abs(reads[1:-1, 2] - expect_z).max() < 1e-4 * g


@pytest.mark.parametrize('config', CONFIGS)
def test_the_parked_robot_slides_exactly_when_the_grip_is_below_tan_slope(config):
    """Parked on the slope at the standing lean with the holding torque, the contact must
    carry ``m_t g sin(alpha)`` against ``mu N = mu m_t g cos(alpha)``: 1 % above ``tan(alpha)``
    the robot stays put (to 1e-9), 1 % below it the wheels slip at once and it slides down."""
    model = model_of(config)
    alpha = math.radians(5.0)
    lean, C = standing_lean(model, alpha)
    u = per_wheel_input(model, C)
    state = np.zeros(8)
    state[2] = lean
    for factor, slides in ((1.01, False), (0.99, True)):
        plant = attach_ground(Plant(model, 1000.0, 200.0, 0.0, 1.55, initial_state=state),
                              alpha, factor * math.tan(alpha))
        plant.set_command((u, u))
        plant.step_control_period()
        assert plant.ground.slipping == slides
        for _ in range(99):
            plant.step_control_period()
        if slides:
            assert plant.state[1] < -1e-3 and plant.ground.wheel[1] != plant.state[1]
        else:
            assert np.abs(plant.state - state).max() < 1e-9


@pytest.mark.slow
def test_plant_sim_drops_imu_samples_and_lockstep_runs_on(ros_context, repo_root):
    """plant_sim with a drop rate publishes no ``imu`` for a lost sample, counts it on
    diagnostics, and in lockstep advances on the held command (the wheel_cmd of a lost
    sample never comes: here a tester answers each ``imu``, as the estimator pairs them)
    at once: neither ``lockstep_timeout`` nor the pacing timer's next tick is waited out
    (the timer is gone once the chain of answers started)."""
    import time

    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Imu, JointState

    from mip_control.conventions import WHEEL_JOINTS
    from mip_control.ros.lifecycle import make_executor
    from mip_control.ros.qos import COMMAND_QOS, SENSOR_QOS
    from mip_sim.plant_sim import PlantSimNode
    plant = PlantSimNode(context=ros_context, cli_args=[
        '--ros-args', '--params-file', str(repo_root / 'config' / 'mip.yaml')],
        parameter_overrides=[Parameter('lockstep', value=True),
                             Parameter('real_time_factor', value=0.0),
                             Parameter('lockstep_timeout', value=5.0),
                             Parameter('sensors.drop_rate', value=0.2)])
    tester = Node('drop_tester', context=ros_context)
    pub = tester.create_publisher(JointState, 'wheel_cmd', COMMAND_QOS)
    stamps = []

    def on_imu(msg):
        stamps.append(msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec)
        cmd = JointState()
        cmd.header.stamp = msg.header.stamp
        cmd.name, cmd.effort = list(WHEEL_JOINTS), [0.0, 0.0]
        pub.publish(cmd)
    tester.create_subscription(Imu, 'imu', on_imu, SENSOR_QOS)
    ex = make_executor('events', ros_context)
    ex.add_node(plant)
    ex.add_node(tester)
    try:
        end = time.monotonic() + 20.0
        while not plant.chain_started and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert plant.chain_started
        plant.destroy_timer(plant._timer)             # from here on only the answers
        while plant.steps < 200 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert plant.steps >= 200 and plant.lockstep_timeouts == 0
        assert 20 <= plant.imu_lost <= 70                 # 0.2 of about 200
        period = plant.plant.period_ns
        heard = {s // period for s in stamps}
        assert len(heard) <= plant.steps + 1 - plant.imu_lost + 1
        assert plant._ground_values()['imu_samples_lost'] == plant.imu_lost
    finally:
        ex.remove_node(plant)
        ex.remove_node(tester)
        plant.destroy_node()
        tester.destroy_node()
        ex.shutdown()
