"""Fault injection on the ROS graph: kills and restarts, stalls, busy CPUs, bad stamps,
two runs on one domain (marker ``faults``; CI runs them, the 60 s target leaves them out).

The four nodes run as separate processes at real-time pacing (``lockstep: false``,
``real_time_factor: 1``), as on a robot; a test client in this process plays the operator:
it watches ``ground_truth/odom`` and the balance controller's diagnostics, calls
``plant_sim/reset`` and ``balance_controller/arm``, and pushes with ``disturbance``.
Each test prints what it measured (the table of ``docs/reliability.md`` is these lines).
"""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from mip_control.config import load_config
from mip_control.conventions import odom_state
from mip_control.parameters.tables import NODE_NAMES
from mip_control.ros.graph import node_command
from mip_control.ros.lifecycle import make_executor
from mip_control.ros.qos import COMMAND_QOS, SENSOR_QOS

pytestmark = [pytest.mark.faults, pytest.mark.slow]


class Operator(Node):
    """The test's hands and eyes on the graph."""

    def __init__(self, context):
        super().__init__('operator', context=context,
                         parameter_overrides=[Parameter('use_sim_time', value=True)])
        self.truth: list[tuple[float, float]] = []          # (t, pitch)
        self.states: list[tuple[float, str, str]] = []      # balance diagnostics
        self.wheel_cmds = 0
        self.wheel_times: list[float] = []                  # wall arrival of each wheel_cmd
        self.balance: dict[str, str] = {}                   # its last diagnostics values
        self.seen: dict[str, float] = {}                    # topic -> wall arrival, last
        self.create_subscription(Odometry, 'ground_truth/odom', self._on_truth, SENSOR_QOS)
        for topic, kind in (('odom', Odometry), ('steering_cmd', JointState)):
            self.create_subscription(kind, topic, lambda _, t=topic: self._note(t),
                                     COMMAND_QOS, raw=True)
        self.create_subscription(DiagnosticArray, 'diagnostics', self._on_diag, 10)
        self.create_subscription(JointState, 'wheel_cmd', self._on_wheel, COMMAND_QOS)
        self.push_pub = self.create_publisher(WrenchStamped, 'disturbance', 10)
        self.cmd_vel_pub = self.create_publisher(Twist, 'cmd_vel', COMMAND_QOS)
        self.arm_client = self.create_client(SetBool, 'balance_controller/arm')
        self.reset_client = self.create_client(Trigger, 'plant_sim/reset')

    def _note(self, topic):
        self.seen[topic] = time.monotonic()

    def _on_truth(self, msg):
        self._note('ground_truth/odom')
        self.truth.append((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9,
                           odom_state(msg)[1]))

    def _on_diag(self, msg):
        for s in msg.status:
            if s.name == 'mip_balance/balance_controller':
                values = {kv.key: kv.value for kv in s.values}
                self.states.append((time.monotonic(), values.get('state', ''), s.message))
                self.balance = values

    def _on_wheel(self, msg):
        self._note('wheel_cmd')
        self.wheel_cmds += 1
        self.wheel_times.append(time.monotonic())

    @property
    def pitch(self) -> float:
        return self.truth[-1][1] if self.truth else math.nan


class Graph:
    """Four node processes at real-time pacing, plus the operator, on a private domain."""

    def __init__(self, ros_context, domain_id, config='mip.yaml', sets=()):
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
                        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
        self.cfg = load_config(config, list(sets))
        self.procs: dict[str, subprocess.Popen] = {}
        self.op = Operator(ros_context)
        self.executor = make_executor('events', ros_context)
        self.executor.add_node(self.op)
        for node in NODE_NAMES:
            self.start(node)

    def command(self, node):
        cmd = node_command(self.cfg, node, False, 1.0, 0)
        if node == 'plant_sim':
            cmd += ['-p', 'plant_sim:paused:=false']
        return cmd

    def start(self, node):
        self.procs[node] = subprocess.Popen(self.command(node), env=self.env,
                                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                            start_new_session=True)

    def kill(self, node, sig=signal.SIGKILL):
        p = self.procs[node]
        os.killpg(p.pid, sig)
        if sig in (signal.SIGKILL, signal.SIGTERM, signal.SIGINT):
            p.wait(10)

    def spin_until(self, condition, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return condition()

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def call(self, client, request, timeout=10.0):
        """Call, sending again every second: after a restart the graph still shows the
        dead server for a while, and a request sent to it is lost."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if not self.spin_until(client.service_is_ready, deadline - time.monotonic()):
                break
            fut = client.call_async(request)
            if self.spin_until(fut.done, min(1.0, max(0.0, deadline - time.monotonic()))):
                return fut.result()
            client.remove_pending_request(fut)
        raise AssertionError(f'{client.srv_name}: no answer within {timeout} s')

    def arm(self, timeout=5.0) -> float:
        """Arm, retrying while the controller refuses (estimate not converged yet)."""
        start = time.monotonic()
        while time.monotonic() - start < timeout:
            res = self.call(self.op.arm_client, SetBool.Request(data=True))
            if res.success:
                return time.monotonic() - start
            self.spin_for(0.05)
        raise AssertionError(f'arm refused for {timeout} s: {res.message}')

    def reset(self):
        assert self.call(self.op.reset_client, Trigger.Request()).success

    def push(self, force):
        w = WrenchStamped()
        w.header.stamp = self.op.get_clock().now().to_msg()
        w.wrench.force.x = float(force)
        self.op.push_pub.publish(w)

    def drive(self, speed: float, seconds: float) -> None:
        """Send cmd_vel linear.x = ``speed`` at 20 Hz of wall time for ``seconds``."""
        msg = Twist()
        msg.linear.x = float(speed)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.op.cmd_vel_pub.publish(msg)
            self.spin_for(0.05)

    def balanced_for(self, seconds: float, band: float = 0.05) -> float:
        """Watch for ``seconds``; the largest |pitch| seen."""
        n = len(self.op.truth)
        self.spin_for(seconds)
        pitch = [abs(p) for _, p in self.op.truth[n:]]
        assert pitch, 'no ground truth while watching'
        return max(pitch)

    def output(self, node) -> str:
        p = self.procs[node]
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
        out, _ = p.communicate(timeout=10)
        return out.decode(errors='replace')

    def close(self):
        for p in self.procs.values():
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGCONT)
                    os.killpg(p.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        for p in self.procs.values():
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        self.executor.shutdown()
        self.op.destroy_node()


@pytest.fixture
def graph(ros_context, domain_id):
    made = []

    def make(*args, **kw):
        made.append(Graph(ros_context, domain_id, *args, **kw))
        return made[-1]
    yield make
    for g in made:
        g.close()


def _up_and_armed(g):
    assert g.spin_until(lambda: len(g.op.truth) > 20, 30), 'the graph did not start'
    g.reset()
    g.arm()
    assert g.balanced_for(1.0) < 0.05


# --------------------------------------------------------------------------- restarts

#: What each node publishes for every sample: its first message says it runs again.
OUTPUT = {'plant_sim': 'ground_truth/odom', 'state_estimator': 'odom',
          'steering_controller': 'steering_cmd', 'balance_controller': 'wheel_cmd'}
#: Wall seconds a node process may take to start: the interpreter and its imports (numpy,
#: scipy.linalg, rclpy: 1.3 s on a free core, 4-5.5 s at a load average of 13), then DDS
#: discovery. Not the loop's recovery, which is timed from the node's first output.
STARTUP = 15.0


@pytest.mark.parametrize('victim', NODE_NAMES)
def test_a_killed_node_restarted_the_loop_recovers(graph, victim):
    """SIGKILL one node, start it again, put the robot upright (reset) and arm: within 3 s
    of its first output it balances and rides out a push; the other nodes were not
    touched. (The start-up of the process is timed apart: a busy machine stretches the
    interpreter's imports, not the recovery.)"""
    g = graph()
    _up_and_armed(g)
    g.kill(victim)
    g.spin_for(0.5)
    n0 = len(g.op.truth)
    g.start(victim)
    t0 = time.monotonic()
    topic = OUTPUT[victim]
    assert g.spin_until(lambda: g.op.seen.get(topic, 0.0) > t0, STARTUP), 'no restart'
    t_up = g.op.seen[topic]                    # (within a spin, 20 ms, of the first)
    assert g.spin_until(lambda: len(g.op.truth) > n0 + 10, 10)   # the plant is stepping
    if victim == 'plant_sim':
        # the others adopt the new time line once they hear the new plant (DDS discovery
        # of a new participant: within 0.2 s with config/fastdds_discovery.xml); until then
        # their clock stands still
        assert g.spin_until(lambda: int(g.op.balance.get('time_restarts', 0)) >= 1, 10)
    g.reset()
    g.arm()
    armed_after = time.monotonic() - t_up
    g.spin_for(0.8)                            # past the soft start (0.7 s) of the output
    g.push(40.0)
    worst = g.balanced_for(1.5, band=0.3)
    steady = g.balanced_for(0.5)
    recovered = time.monotonic() - t0
    print(f'\nkill -9 {victim}, restart: up (first {topic}) {t_up - t0:.2f} s after the '
          f'start, armed {armed_after:.2f} s after that, push ridden out (max |pitch| '
          f'{worst:.3f} rad), steady {steady:.4f} rad at {recovered:.1f} s')
    assert t_up - t0 < STARTUP
    assert armed_after < 3.0
    assert worst < 0.3 and steady < 0.05
    assert all(p.poll() is None for p in g.procs.values())      # nobody else died


def test_plant_restart_resets_every_time_base_and_never_claims_armed_without_output(graph):
    g = graph()
    _up_and_armed(g)
    g.kill('plant_sim')
    t_kill = time.monotonic()
    g.spin_for(2.0)
    # while no plant runs, no wheel_cmd goes out (once what was in flight has drained);
    # diagnostics say 'armed' only within stale_timeout (0.5 s) of a wheel_cmd (+0.2 s for
    # delivery on a busy machine), and 'idle' once the output has stopped
    after_kill = [s for s in g.op.states if s[0] > t_kill + 0.7]
    assert after_kill
    for t, state, message in after_kill:
        if state == 'armed':
            assert any(t - 0.7 <= w <= t for w in g.op.wheel_times), (t - t_kill, message)
    assert after_kill[-1][1] != 'armed', after_kill
    n0 = len(g.op.truth)
    g.start('plant_sim')                       # sim time starts again at 0
    assert g.spin_until(lambda: len(g.op.truth) > n0
                        and g.op.truth[-1][0] < g.op.truth[n0 - 1][0], 10)
    assert g.spin_until(lambda: g.op.balance.get('time_restarts') == '1', 10)
    g.reset()
    g.arm()
    assert g.balanced_for(1.0) < 0.05
    out = g.output('balance_controller')
    assert 'jumped back' in out or 'stale' in out, out[-2000:]


@pytest.mark.parametrize('config', ['mip.yaml', 'twsbt.yaml'])
def test_a_reset_while_driving_far_from_the_origin_keeps_the_robot_up(graph, config):
    """Reset an armed robot that drove 1 m or more: it is put back at the origin, the
    estimator starts over there, the controller's position reference follows (no metre
    of position error to correct at once) and the robot balances on."""
    g = graph(config)
    _up_and_armed(g)
    g.drive(0.3, 4.0)
    g.reset()
    worst = g.balanced_for(3.0, band=0.3)
    late = max(_reset_after_driving_in_the_loop(config, latency=k * 0.005) for k in range(9))
    print(f'\nreset after 4 s at 0.3 m/s ({config}): max |pitch| {worst:.3f} rad '
          f'(the lockstep loop, samples 0-40 ms late: up to {late:.3f})')
    # The oracle is the lockstep loop with the reset right after the last cmd_vel (the
    # reference still asks 0.3 m/s of a robot at rest: the catch-up leans to max_lean; a
    # reset later in the cmd_vel timeout leans less) with every sample late by each whole
    # number of periods up to 40 ms, the largest lean of those: a graph at real time on a
    # loaded machine answers late by varying amounts, and 40 ms is within both designs'
    # delay margins (47 and 50 ms). The lean is not monotonic in the lateness (the
    # transporter: 0.023 rad on time, 0.027 at 20 ms, 0.065 at 35, 0.024 at 40; the MIP
    # 0.148 on time rising to 0.177 at 40 ms); a robot whose reference stayed at the old
    # pose or whose loop is beyond its margin leans further.
    assert worst < late
    assert g.op.balance.get('state') == 'armed'


def _reset_after_driving_in_the_loop(config: str, latency: float) -> float:
    """The ROS-free loop's largest |pitch| over 3 s after a reset that comes right after
    4 s of cmd_vel at 0.3 m/s (20 Hz), the robot armed at rest before, each sample
    ``latency`` s late (``sensors.latency``)."""
    from mip_sim.closed_loop import ClosedLoop
    loop = ClosedLoop.from_config(load_config(config),
                                  overrides={'plant_sim': {'sensors.latency': latency}})
    loop.advance(1.5)
    assert loop.request_arm(True)[0]
    start = loop.t
    loop.drive(_Constant(0.3), cmd_until=start + 4.0)
    loop.advance(start + 4.0)
    loop.reset()
    n = len(loop.trace.truth)
    loop.advance(loop.t + 3.0)
    assert loop.balance.safety.armed
    return max(abs(row[2]) for row in loop.trace.truth[n:])


class _Constant:
    """A scenario of one constant cmd_vel and no events."""

    def __init__(self, speed: float):
        self.speed = speed

    def events(self):
        return ()

    def command(self, t):
        return self.speed, 0.0


# --------------------------------------------------------------------------- stalls

def test_an_estimator_stall_of_0_2_s_is_bridged_and_a_long_one_disarms_once(graph):
    g = graph()
    _up_and_armed(g)
    g.kill('state_estimator', signal.SIGSTOP)
    g.spin_for(0.2)
    g.kill('state_estimator', signal.SIGCONT)
    worst = g.balanced_for(2.0, band=0.3)
    assert g.op.states[-1][1] == 'armed'
    assert worst < 0.1, worst
    g.kill('state_estimator', signal.SIGSTOP)
    g.spin_for(1.5)
    g.kill('state_estimator', signal.SIGCONT)
    g.spin_for(0.5)
    out = g.output('balance_controller')
    lines = [ln for ln in out.splitlines() if 'disarmed at' in ln and 'stale' in ln]
    print(f'\nestimator stopped 0.2 s: balanced, max |pitch| {worst:.3f} rad; stopped 1.5 s: '
          f'{lines}')
    assert len(lines) == 1, out[-3000:]


def test_two_busy_loops_on_both_cores_do_not_drop_the_robot(graph):
    g = graph()
    _up_and_armed(g)
    busy = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(2)]
    try:
        worst = g.balanced_for(30.0, band=0.3)
    finally:
        for p in busy:
            p.kill()
            p.wait()
    states = {s for _, s, _ in g.op.states[-20:]}
    print(f'\n30 s with two busy loops: max |pitch| {worst:.3f} rad, states {states}')
    assert states == {'armed'}
    assert worst < 0.1


# --------------------------------------------------------------------------- stamps

def test_bad_stamps_on_the_topics_are_dropped_counted_and_harmless(graph):
    """A rogue publisher sends imu with zero, far-past, far-future stamps for 1 s: the
    estimator drops them (counted on diagnostics), keeps pairing the real samples, does not
    re-initialise, and the robot stays balanced."""
    from sensor_msgs.msg import Imu
    g = graph()
    _up_and_armed(g)
    rogue = g.op.create_publisher(Imu, 'imu', SENSOR_QOS)
    diag = []
    g.op.create_subscription(DiagnosticArray, 'diagnostics', lambda m: diag.extend(
        s for s in m.status if s.name == 'mip_balance/state_estimator'), 10)
    g.spin_for(1.2)                            # a report made after the set-up settled
    diag.clear()
    assert g.spin_until(lambda: diag, 3)
    before = {kv.key: kv.value for kv in diag[-1].values}
    start = time.monotonic()
    k = 0
    while time.monotonic() - start < 1.0:
        msg = Imu()
        now = g.op.get_clock().now().nanoseconds
        stamp = [0, now - 3_000_000_000, now + 3_600_000_000_000,
                 int(time.time() * 1e9)][k % 4]
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        msg.linear_acceleration.z = 9.81
        rogue.publish(msg)
        k += 1
        g.spin_for(0.005)
    worst = g.balanced_for(1.5)
    values = {kv.key: kv.value for kv in diag[-1].values}
    dropped = sum(int(values[f'dropped_{w}']) - int(before[f'dropped_{w}'])
                  for w in ('zero', 'past', 'future', 'old'))
    print(f'\n{k} rogue imu messages in 1 s: {dropped} dropped as bad stamps, '
          f"re-initialisations {values['reinitialisations']} {values['reinit_reason']}, "
          f"time restarts {values['time_restarts']}, max |pitch| {worst:.3f} rad")
    assert dropped >= 0.7 * k          # best effort: a few never arrive (depth 5)
    assert values['reinitialisations'] == before['reinitialisations']
    assert values['time_restarts'] == before['time_restarts']
    assert int(values['updates']) > int(before['updates']) + 300    # real pairs went on
    assert worst < 0.05


# --------------------------------------------------------------------------- two runs

def test_a_second_run_on_the_same_domain_refuses_and_a_namespace_runs_beside(tmp_path,
                                                                             domain_id):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    mip = [sys.executable, '-m', 'mip_control.cli.main', 'run', '--no-record']
    first = subprocess.Popen(mip + ['--rtf', '1', '--duration', '12'], env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for line in first.stdout:
            if line.strip().startswith('t ='):
                break
        second = subprocess.run(mip + ['--duration', '2'], env=env, capture_output=True,
                                text=True, timeout=60)
        assert second.returncode == 2, second.stderr
        errors = [ln for ln in second.stderr.splitlines() if 'error' in ln]
        assert len(errors) == 1 and '--namespace' in errors[0] \
            and 'ROS_DOMAIN_ID' in errors[0], second.stderr
        beside = subprocess.run(mip + ['--duration', '2', '--namespace', 'robot2'], env=env,
                                capture_output=True, text=True, timeout=60)
        assert beside.returncode == 0, beside.stderr
        pitch = float(next(ln for ln in beside.stdout.splitlines()
                           if 'max |pitch|' in ln).split()[2])
        assert pitch < 0.05
    finally:
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=30)
    assert np.isfinite(pitch)
