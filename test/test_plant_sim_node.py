"""plant_sim node: lockstep stepping, clock, physics against direct integration, reset,
bad commands (rclpy, private context)."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
from scipy.integrate import solve_ivp

pytestmark = pytest.mark.slow

PERIOD_NS = 5_000_000


@pytest.fixture
def world(ros_context, repo_root):
    """A lockstep PlantSim (hanging start) and a test node answering wheel_cmd."""
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState

    from mip_control.conventions import WHEEL_JOINTS
    from mip_control.ros.lifecycle import make_executor
    from mip_control.ros.qos import COMMAND_QOS, SENSOR_QOS
    from mip_sim.plant_sim import PlantSimNode as PlantSim

    params = str(repo_root / 'config' / 'mip.yaml')
    plant = PlantSim(context=ros_context,
                     cli_args=['--ros-args', '--params-file', params],
                     parameter_overrides=[
                         Parameter('lockstep', value=True),
                         Parameter('real_time_factor', value=0.0),
                         Parameter('lockstep_timeout', value=0.2),
                         Parameter('initial_state.phi', value=math.pi - 0.5),
                         Parameter('ground_pitch_limit', value=math.pi),   # no ground
                     ])
    test = Node('plant_sim_tester', context=ros_context)

    class W:
        answer = True
        effort = [0.0, 0.0]
        clocks: list = []
        joints: list = []
        imus: list = []
        truth: list = []

    w = W()
    w.plant, w.node, w.JointState, w.WHEEL_JOINTS = plant, test, JointState, WHEEL_JOINTS
    w.cmd_pub = test.create_publisher(JointState, 'wheel_cmd', COMMAND_QOS)

    def on_joints(msg):
        w.joints.append(msg)
        if w.answer:
            cmd = JointState()
            cmd.header.stamp = msg.header.stamp
            cmd.name = list(WHEEL_JOINTS)
            cmd.effort = list(w.effort)
            w.cmd_pub.publish(cmd)

    test.create_subscription(Clock, 'clock', lambda m: w.clocks.append(m), 10)
    test.create_subscription(JointState, 'joint_states', on_joints, SENSOR_QOS)
    test.create_subscription(Imu, 'imu', lambda m: w.imus.append(m), SENSOR_QOS)
    test.create_subscription(Odometry, 'ground_truth/odom', lambda m: w.truth.append(m),
                             SENSOR_QOS)
    ex = make_executor('events', ros_context)
    ex.add_node(plant)
    ex.add_node(test)

    def spin_until(cond, timeout=10.0):
        end = time.monotonic() + timeout
        while not cond() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        return cond()

    w.spin_until = spin_until
    w.ex = ex
    yield w
    ex.remove_node(plant)
    ex.remove_node(test)
    plant.destroy_node()
    test.destroy_node()
    ex.shutdown()


def _ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _pitch(odom):
    q = odom.pose.pose.orientation       # yaw 0: q = (0, sin(phi/2), 0, cos(phi/2))
    return 2 * math.atan2(q.y, q.w)


def test_lockstep_clock_and_zero_input_swing(world):
    w = world
    assert w.spin_until(lambda: w.plant.steps >= 100), w.plant.steps
    w.answer = False
    steps = w.plant.steps
    assert w.spin_until(lambda: _ns(w.clocks[-1].clock) == steps * PERIOD_NS)
    # exactly one sensor period per answered command, no gaps, no repeats
    stamps = sorted({_ns(c.clock) for c in w.clocks})
    assert stamps == [k * PERIOD_NS for k in range(steps + 1)]
    assert w.plant.lockstep_timeouts == 0
    # zero input (0 V, back-emf braking) from hanging - 0.5 rad: the model integrated
    # directly with an adaptive solver gives the same pitch
    model = w.plant.model
    x0 = np.array([0, 0, math.pi - 0.5, 0, 0, 0.0])
    T = steps * PERIOD_NS * 1e-9
    ref = solve_ivp(lambda t, y: model.derivative(y, np.zeros(2)), (0, T), x0,
                    rtol=1e-10, atol=1e-12).y[:, -1]
    assert w.spin_until(lambda: w.truth and _ns(w.truth[-1].header.stamp) == steps * PERIOD_NS)
    truth = w.truth[-1]
    phi = _pitch(truth) % (2 * math.pi)
    assert phi == pytest.approx(ref[2], abs=1e-7)
    assert truth.twist.twist.angular.y == pytest.approx(ref[3], abs=1e-6)
    assert truth.twist.twist.linear.x == pytest.approx(ref[1], abs=1e-6)
    assert abs(ref[2] - (math.pi - 0.5)) > 0.05          # it did swing
    # the imu of the same stamp: gyro y = pitch rate + configured bias (noise 0.002)
    imu = [m for m in w.imus if _ns(m.header.stamp) == steps * PERIOD_NS][0]
    assert imu.angular_velocity.y == pytest.approx(ref[3] + 0.005, abs=0.01)
    assert imu.orientation_covariance[0] == -1.0


def test_upright_fall_reaches_ground(world):
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger
    w = world
    w.plant.plant.ground_pitch_limit = 1.55       # read-only parameter: set the plant's
    w.plant.set_parameters([Parameter('initial_state.phi', value=0.05)])
    cli = w.node.create_client(Trigger, 'plant_sim/reset')
    assert cli.wait_for_service(timeout_sec=5.0)
    fut = cli.call_async(Trigger.Request())
    assert w.spin_until(fut.done)
    assert fut.result().success
    np.testing.assert_array_equal(w.plant.plant.state, [0, 0, 0.05, 0, 0, 0, 0, 0])
    t_reset = w.plant.plant.t_ns
    assert w.spin_until(lambda: w.plant.plant.t_ns - t_reset >= 400 * PERIOD_NS, 30)
    w.answer = False
    s = w.plant.plant.state
    assert s[2] == pytest.approx(1.55)                    # resting on the ground
    assert s[3] == 0.0
    assert w.plant.fallen_since_ns is not None


def test_reset_restores_initial_state(world):
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger
    w = world
    assert w.spin_until(lambda: w.plant.steps >= 50)
    assert abs(w.plant.plant.state[2] - (math.pi - 0.5)) > 1e-3
    w.plant.set_parameters([Parameter('initial_state.phi', value=3.0),
                            Parameter('initial_state.x', value=0.25)])
    cli = w.node.create_client(Trigger, 'plant_sim/reset')
    assert cli.wait_for_service(timeout_sec=5.0)
    fut = cli.call_async(Trigger.Request())
    assert w.spin_until(fut.done)
    assert fut.result().success and 'phi=3' in fut.result().message
    t_reset = w.plant.plant.t_ns
    assert w.spin_until(lambda: w.truth and _ns(w.truth[-1].header.stamp) > t_reset)
    truth = [m for m in w.truth if _ns(m.header.stamp) == t_reset + PERIOD_NS][0]
    # one period after the reset: still within a few mrad of the new initial pitch
    assert _pitch(truth) % (2 * math.pi) == pytest.approx(3.0, abs=2e-3)
    assert truth.pose.pose.position.x == pytest.approx(0.0, abs=1e-3)   # X, not x
    assert w.plant.plant.state[0] == pytest.approx(0.25, abs=1e-3)


def test_bad_wheel_cmd_dropped(world):
    w = world
    assert w.spin_until(lambda: w.plant.steps >= 5)
    w.answer = False
    assert w.spin_until(lambda: _ns(w.joints[-1].header.stamp) == w.plant.plant.t_ns)
    w.spin_until(lambda: False, 0.05)     # let the last answer land
    t = w.plant.plant.t_ns
    steps = w.plant.steps

    def send(names, effort):
        cmd = w.JointState()
        cmd.header.stamp = w.joints[-1].header.stamp
        cmd.name, cmd.effort = names, effort
        w.cmd_pub.publish(cmd)

    send(list(w.WHEEL_JOINTS), [float('nan'), 0.0])
    send(['a', 'b'], [1.0, 1.0])
    send(list(w.WHEEL_JOINTS), [1.0])
    assert w.spin_until(lambda: w.plant.dropped_commands >= 3)
    assert w.plant.steps == steps and w.plant.plant.t_ns == t      # not advanced
    send(['right_wheel_joint', 'left_wheel_joint'], [2.0, -1.0])    # reordered by name
    assert w.spin_until(lambda: w.plant.steps == steps + 1)
    np.testing.assert_array_equal(w.plant.plant.u_applied, [-1.0, 2.0])
    assert w.plant.dropped_commands == 3


def test_free_running_real_time(ros_context, repo_root):
    """Non-lockstep at rtf 1: sim time follows wall time, zero input without wheel_cmd."""
    from rclpy.parameter import Parameter

    from mip_control.ros.lifecycle import make_executor
    from mip_sim.plant_sim import PlantSimNode as PlantSim
    plant = PlantSim(context=ros_context, cli_args=[
        '--ros-args', '--params-file', str(repo_root / 'config' / 'twsbt.yaml')],
        parameter_overrides=[Parameter('real_time_factor', value=2.0)])
    ex = make_executor('events', ros_context)
    ex.add_node(plant)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 0.5:
        ex.spin_once(timeout_sec=0.01)
    wall = time.monotonic() - t0
    assert plant.plant.t == pytest.approx(2.0 * wall, abs=0.1)
    assert plant.plant.timed_out and plant.model.name == 'twsbt'
    ex.remove_node(plant)
    plant.destroy_node()
    ex.shutdown()


def test_a_plant_started_paused_is_silent_until_unpaused(world, ros_context, repo_root):
    """Started paused (as mip run starts it), the plant publishes nothing -- no t = 0
    offers that another robot's nodes on the same topics would take -- and on unpausing
    it sends the t = 0 sample at once and runs."""
    from rclpy.parameter import Parameter

    from mip_sim.plant_sim import PlantSimNode as PlantSim
    w = world                                     # its tester node counts what arrives
    w.ex.remove_node(w.plant)
    w.plant.destroy_node()
    w.plant = plant = PlantSim(context=ros_context, cli_args=[
        '--ros-args', '--params-file', str(repo_root / 'config' / 'mip.yaml')],
        parameter_overrides=[Parameter('lockstep', value=True),
                             Parameter('real_time_factor', value=0.0),
                             Parameter('paused', value=True)])
    w.ex.add_node(plant)
    w.clocks.clear(), w.truth.clear(), w.joints.clear(), w.imus.clear()
    assert w.spin_until(lambda: plant.count_subscribers('ground_truth/odom') >= 1)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 0.5:            # five resend periods of the old offers
        w.ex.spin_once(timeout_sec=0.01)
    assert (len(w.clocks), len(w.truth), len(w.joints), len(w.imus)) == (0, 0, 0, 0)
    plant.set_parameters([Parameter('paused', value=False)])
    assert w.spin_until(lambda: w.plant.steps >= 20)       # the tester answers: lockstep
    assert _ns(w.truth[0].header.stamp) == 0 and _ns(w.clocks[0].clock) == 0


def test_lockstep_timeout_holds_last_command(world):
    from rclpy.parameter import Parameter
    w = world
    w.effort = [1.5, 1.5]
    assert w.spin_until(lambda: w.plant.steps >= 10)
    w.answer = False
    w.plant.set_parameters([Parameter('lockstep_timeout', value=0.05)])
    steps = w.plant.steps
    t0 = time.monotonic()
    # no answer: the sample offered once more after lockstep_timeout (0.05 s wall), then
    # after another one the plant advances with the held command
    assert w.spin_until(lambda: w.plant.lockstep_timeouts >= 1, 5.0)
    assert time.monotonic() - t0 >= 2 * 0.05 - 0.01
    assert w.plant.steps == steps + 1
    np.testing.assert_array_equal(w.plant.plant.u_applied, [1.5, 1.5])
