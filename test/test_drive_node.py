"""plant_sim with a battery: battery_state at >= 10 Hz of sim time, numbers consistent with
the plant's battery and circuit (rclpy, private context)."""
from __future__ import annotations

import time

import pytest

pytestmark = pytest.mark.slow

RATE = 200.0


def test_battery_state_arrives_at_20_hz_with_consistent_numbers(ros_context, repo_root):
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import BatteryState, JointState

    from mip_control.conventions import WHEEL_JOINTS
    from mip_control.ros.lifecycle import make_executor
    from mip_control.ros.qos import COMMAND_QOS, SENSOR_QOS
    from mip_sim.plant_sim import PlantSimNode

    full, empty, R, cap, s0 = 12.6, 9.9, 0.3, 0.02, 0.9
    plant = PlantSimNode(context=ros_context,
                         cli_args=['--ros-args', '--params-file',
                                   str(repo_root / 'config' / 'mip.yaml')],
                         parameter_overrides=[
                             Parameter('lockstep', value=True),
                             Parameter('real_time_factor', value=0.0),
                             Parameter('lockstep_timeout', value=0.2),
                             Parameter('held', value=True),
                             Parameter('battery.capacity', value=cap),
                             Parameter('battery.full_voltage', value=full),
                             Parameter('battery.empty_voltage', value=empty),
                             Parameter('battery.internal_resistance', value=R),
                             Parameter('battery.initial_charge', value=s0)])
    test = Node('battery_tester', context=ros_context)
    got: list = []
    cmd_pub = test.create_publisher(JointState, 'wheel_cmd', COMMAND_QOS)
    u = 6.0

    def on_joints(msg):
        cmd = JointState()
        cmd.header.stamp = msg.header.stamp
        cmd.name = list(WHEEL_JOINTS)
        cmd.effort = [u, u]
        cmd_pub.publish(cmd)

    test.create_subscription(JointState, 'joint_states', on_joints, SENSOR_QOS)
    test.create_subscription(BatteryState, 'battery_state', got.append, 10)
    ex = make_executor('events', ros_context)
    ex.add_node(plant)
    ex.add_node(test)
    try:
        end = time.monotonic() + 30.0
        while plant.plant.t < 2.0 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        for _ in range(20):
            ex.spin_once(timeout_sec=0.01)
        assert plant.plant.t >= 2.0
        stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in got]
        assert len(got) >= 10 * 2.0                      # >= 10 Hz of sim time
        gaps = [b - a for a, b in zip(stamps, stamps[1:])]
        assert max(gaps) <= 0.1 + 1e-9 and min(gaps) > 0
        last = got[-1]
        drive = plant.plant.drive
        assert last.capacity == pytest.approx(cap)
        assert last.percentage < s0                       # discharging
        assert last.charge == pytest.approx(last.percentage * cap, rel=1e-6)   # float32 fields
        assert last.current < 0                           # ROS: negative discharging
        # the open-circuit voltage of the charge left less the sag I R
        ocv = empty + (full - empty) * last.percentage
        assert last.voltage == pytest.approx(ocv + last.current * R, rel=1e-3)
        # the charge drawn is the integral of the current (1 sample every 0.05 s)
        drawn = (s0 - last.percentage) * cap * 3600
        integral = sum(-0.5 * (a.current + b.current) * 0.05 for a, b in zip(got, got[1:]))
        integral += -got[0].current * stamps[0]
        assert drawn == pytest.approx(integral, rel=0.05)
        assert drive.battery
    finally:
        ex.remove_node(plant)
        ex.remove_node(test)
        plant.destroy_node()
        test.destroy_node()
        ex.shutdown()


@pytest.mark.parametrize('items, message', [
    (['drive.coulomb_torque=0.3', 'drive.breakaway_torque=0.1'], "'drive.breakaway_torque'"),
    (['battery.capacity=1', 'battery.empty_voltage=13'], "'battery.empty_voltage'"),
    (['drive.coulomb_torque=-1'], "'drive.coulomb_torque' must be >= 0"),
])
def test_mip_run_refuses_bad_drive_values_in_one_line(capfd, domain_id, monkeypatch, items,
                                                      message):
    from mip_control.cli.main import main

    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    argv = ['run', '--no-record', '--duration', '0.1']
    for item in items:
        argv += ['--set', item]
    assert main(argv) == 2
    err = [ln for ln in capfd.readouterr().err.strip().splitlines() if ln]
    assert len(err) == 1 and message in err[0], err
