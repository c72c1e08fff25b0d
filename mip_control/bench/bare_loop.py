"""The bare four-hop loop: what rclpy allows a closed loop like ours, lockstep or real time.

The same graph as ``mip run`` in lockstep -- a time source publishing ``clock``, ``imu``,
``joint_states`` and ``ground_truth/odom`` every period; an estimator answering each
``imu``/``joint_states`` pair with ``odom``; a steering node answering ``odom`` with
``steering_cmd``; a balance node answering ``odom`` and ``steering_cmd`` with ``wheel_cmd``
stamped with the odom's stamp; the time source stepping when that ``wheel_cmd`` arrives
-- with the same message types, the same QoS, sim time from ``/clock`` in the three
followers, and no maths: each node fills one preallocated message with a stamp and
publishes it. The ratio of our loop's real-time factor to this one's says how much of
the framework's allowance our own per-period work takes.

``raw=True`` is the same loop on bytes (subscriptions with ``raw=True``, messages
published serialised, as our nodes do on the hot topics, :mod:`mip_control.ros.cdr`):
the framework's allowance once message objects are out of the way.

:func:`run_bare_realtime` is the same graph the way ``mip run --processes --no-lockstep
--rtf 1`` runs ours: each of the four nodes in its own OS process (:func:`run_bare_node`,
``python -m mip_control.bench.bare_loop ROLE``), the time source paced at real
time (one sample per period of wall time on a steady timer, whether or not the last one
was answered) and measuring, like plant_sim, the wall time from publishing a sample to
its ``wheel_cmd`` arriving: the framework's floor under our loop latency.
"""
from __future__ import annotations

import argparse
import json
import os
import struct
import subprocess
import sys
import tempfile
import time

__all__ = ['run_bare_loop', 'run_bare_node', 'run_bare_realtime', 'ROLES']

#: The four nodes, one process each in :func:`run_bare_realtime` (the time source last).
ROLES = ('estimator', 'steering', 'balance', 'plant')


def _classes(context, period_ns: int, raw: bool = False) -> dict:
    """The bare nodes by role: ``plant`` (lockstep), ``paced_plant`` (real time, measures
    the loop latency), ``estimator``, ``steering``, ``balance``."""
    from nav_msgs.msg import Odometry
    from rclpy.clock import Clock as NodeClock
    from rclpy.clock import ClockType
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState

    from mip_control.conventions import WHEEL_JOINTS
    from mip_control.ros.cdr import stamp_of
    from mip_control.ros.qos import CLOCK_QOS, COMMAND_QOS, SENSOR_QOS

    sim_time = [Parameter('use_sim_time', value=True)]

    class Out:
        """One message per topic: filled with a stamp, published as an object or bytes."""

        def __init__(self, msg):
            self.msg = msg
            self.buf = bytearray(serialize_message(msg)) if raw else None

        def stamped(self, sec, nsec):
            if raw:
                struct.pack_into('<iI', self.buf, 4, sec, nsec)
                return bytes(self.buf)
            stamp = self.msg.clock if hasattr(self.msg, 'clock') else self.msg.header.stamp
            stamp.sec, stamp.nanosec = sec, nsec
            return self.msg

    def stamp(msg):
        return divmod(stamp_of(msg), 1_000_000_000) if raw else (msg.header.stamp.sec,
                                                                 msg.header.stamp.nanosec)

    def joints(n_fields=3):
        msg = JointState()
        msg.name = list(WHEEL_JOINTS)
        msg.position, msg.velocity, msg.effort = ([0.0, 0.0] for _ in range(3))
        if n_fields == 1:
            msg.position, msg.velocity = [], []
        return msg

    class Source(Node):
        """The time source's topics: ``clock`` and the three samples of stamp ``t_ns``."""

        def __init__(self):
            super().__init__('bare_plant', context=context)
            self.t_ns = 0
            self.outs = [Out(Clock()), Out(Imu()), Out(joints()), Out(Odometry())]
            self.pubs = [self.create_publisher(Clock, 'clock', CLOCK_QOS),
                         self.create_publisher(Imu, 'imu', SENSOR_QOS),
                         self.create_publisher(JointState, 'joint_states', SENSOR_QOS),
                         self.create_publisher(Odometry, 'ground_truth/odom', SENSOR_QOS)]
            self.create_subscription(JointState, 'wheel_cmd', self.on_cmd, COMMAND_QOS,
                                     raw=raw)

        def publish(self):
            sec, nsec = divmod(self.t_ns, 1_000_000_000)
            for pub, out in zip(self.pubs, self.outs):
                pub.publish(out.stamped(sec, nsec))

    class Plant(Source):
        def __init__(self):
            super().__init__()
            self.steps = 0
            self.create_timer(0.05, self.offer)        # until the chain answers

        def offer(self):
            if self.steps == 0:
                self.publish()

        def on_cmd(self, msg):
            sec, nsec = stamp(msg)
            if sec * 1_000_000_000 + nsec == self.t_ns:
                self.t_ns += period_ns
                self.steps += 1
                self.publish()

    class Estimator(Node):
        def __init__(self):
            super().__init__('bare_estimator', context=context, parameter_overrides=sim_time)
            self.odom = Out(Odometry())
            self.pending = {}
            self.pub = self.create_publisher(Odometry, 'odom', COMMAND_QOS)
            self.create_subscription(Imu, 'imu', self.on_msg, SENSOR_QOS, raw=raw)
            self.create_subscription(JointState, 'joint_states', self.on_msg, SENSOR_QOS,
                                     raw=raw)

        def on_msg(self, msg):
            key = stamp(msg)
            if self.pending.pop(key, None) is None:
                self.pending = {key: msg}
                return
            self.pub.publish(self.odom.stamped(*key))

    class Steering(Node):
        def __init__(self):
            super().__init__('bare_steering', context=context, parameter_overrides=sim_time)
            self.cmd = Out(joints(1))
            self.pub = self.create_publisher(JointState, 'steering_cmd', COMMAND_QOS)
            self.create_subscription(Odometry, 'odom', self.on_odom, COMMAND_QOS, raw=raw)

        def on_odom(self, msg):
            self.pub.publish(self.cmd.stamped(*stamp(msg)))

    class Balance(Node):
        def __init__(self):
            super().__init__('bare_balance', context=context, parameter_overrides=sim_time)
            self.cmd = Out(joints(1))
            self.pub = self.create_publisher(JointState, 'wheel_cmd', COMMAND_QOS)
            self.create_subscription(Odometry, 'odom', self.on_odom, COMMAND_QOS, raw=raw)
            self.create_subscription(JointState, 'steering_cmd', self.on_steering,
                                     COMMAND_QOS, raw=raw)

        def on_odom(self, msg):
            self.pub.publish(self.cmd.stamped(*stamp(msg)))

        def on_steering(self, msg):
            pass                         # ours holds the latest steering effort

    class PacedPlant(Source):
        """One sample per period of wall time (a steady timer), stamps one period apart.

        Until a ``wheel_cmd`` first arrives it only offers samples (discovery, start-up);
        from the next period on it publishes ``periods`` samples more and keeps, for each,
        the wall ns (steady clock) from just before its publishing to the first
        ``wheel_cmd`` of its stamp. Unlike plant_sim, which matches only the newest
        sample, an answer after the next sample went out still counts (``late``).
        """

        def __init__(self, periods: int):
            super().__init__()
            self.periods = periods
            self.started_ns = time.monotonic_ns()
            self.answered_ns = None          # the first wheel_cmd (the chain is up)
            self.sent: dict[int, int] = {}   # stamp -> wall ns, measured and unanswered
            self.latencies: list[int] = []
            self.published = 0               # measured samples out
            self.first_ns = self.last_ns = 0
            self.first_due_ns = self.last_due_ns = 0   # when the timer had them due
            self.late = 0
            self.timer = self.create_timer(period_ns * 1e-9, self.tick,
                                           clock=NodeClock(clock_type=ClockType.STEADY_TIME))

        def tick(self):
            if self.published >= self.periods:
                return
            wall = time.monotonic_ns()
            if self.answered_ns is not None:
                # due on the timer's grid (rcl moves the next call on by whole periods);
                # the callback itself runs its dispatch delay after that
                due = wall + self.timer.time_until_next_call() - period_ns
                self.sent[self.t_ns] = wall
                self.first_ns = self.first_ns or wall
                self.first_due_ns = self.first_due_ns or due
                self.last_ns, self.last_due_ns = wall, due
                self.published += 1
            self.publish()
            self.t_ns += period_ns

        def on_cmd(self, msg):
            wall = time.monotonic_ns()
            sec, nsec = stamp(msg)
            key = sec * 1_000_000_000 + nsec
            if self.answered_ns is None:
                self.answered_ns = wall
                return
            sent = self.sent.pop(key, None)
            if sent is None:
                return                       # before the window, or a second answer
            self.latencies.append(wall - sent)
            if key != self.t_ns - period_ns:
                self.late += 1

        def finished(self, grace_ns: int = 250_000_000) -> bool:
            """All samples out and answered, or ``grace_ns`` past the last one."""
            return self.published >= self.periods and (
                not self.sent or time.monotonic_ns() - self.last_ns > grace_ns)

        def result(self) -> dict:
            from mip_control.analysis.metrics import percentiles
            lat = percentiles([v * 1e-6 for v in self.latencies], qs=(50, 99))
            return {**{k: lat.get(k, float('nan')) for k in ('p50', 'p99', 'max', 'mean')},
                    'count': len(self.latencies), 'periods': self.published,
                    'lost': len(self.sent), 'late': self.late,
                    'window_s': (self.last_ns - self.first_ns) * 1e-9 + period_ns * 1e-9,
                    # whole periods: the due times are exact multiples apart, read to
                    # within the few us between the clock read and the timer's
                    'window_periods': round((self.last_due_ns - self.first_due_ns)
                                            / period_ns) + 1,
                    'startup_s': (self.answered_ns - self.started_ns) * 1e-9}

    return {'plant': Plant, 'paced_plant': PacedPlant, 'estimator': Estimator,
            'steering': Steering, 'balance': Balance}


def _nodes(context, period_ns: int, raw: bool = False):
    classes = _classes(context, period_ns, raw)
    return tuple(classes[r]() for r in ('plant', 'estimator', 'steering', 'balance'))


def run_bare_loop(sim_seconds: float, period: float = 0.005, executor: str = 'events',
                  wall_timeout: float = 120.0, raw: bool = False) -> dict:
    """Run the bare loop for ``sim_seconds`` of sim time; return its real-time factor.

    Returns
    -------
    dict
        ``rtf`` (sim seconds per wall second, from the first answered period),
        ``periods``, ``wall`` (s).
    """
    from mip_control.ros.lifecycle import RosSession

    period_ns = int(round(period * 1e9))
    with RosSession(executor=executor, signals=False) as ros:
        nodes = _nodes(ros.context, period_ns, raw)
        ros.add(*nodes)
        plant = nodes[0]
        ros.spin_until(lambda: plant.steps > 0, wall_timeout=wall_timeout)
        start, t0 = time.monotonic(), plant.t_ns
        end_ns = t0 + int(round(sim_seconds * 1e9))
        ros.spin_until(lambda: plant.t_ns >= end_ns, wall_timeout=wall_timeout)
        wall = time.monotonic() - start
        sim = (plant.t_ns - t0) * 1e-9
    return {'rtf': sim / wall, 'periods': int(round(sim / period)), 'wall': wall}


def run_bare_node(role: str, *, raw: bool = False, seconds: float = 10.0,
                  period: float = 0.005, executor: str = 'events',
                  wall_timeout: float = 60.0, parent: int | None = None) -> dict | None:
    """Run one bare node of :func:`run_bare_realtime` in this process.

    Parameters
    ----------
    role : {'estimator', 'steering', 'balance', 'plant'}
        ``plant`` is the real-time time source: it returns its latency figures
        (:func:`run_bare_realtime`) after ``seconds`` of wall time measured. The other
        three spin until SIGINT/SIGTERM and return None.
    raw, period, executor
        As in :func:`run_bare_loop`.
    wall_timeout : float
        How long the time source waits for the chain to answer (``TimeoutError``).
    parent : int, optional
        The runner's pid: the node ends as soon as it is no longer this process's
        parent (the runner was killed), so no node outlives its runner.
    """
    from rclpy.executors import ExternalShutdownException

    from mip_control.ros.lifecycle import RosSession

    period_ns = int(round(period * 1e9))

    def orphaned() -> bool:
        return parent is not None and os.getppid() != parent

    with RosSession(executor=executor) as ros:
        classes = _classes(ros.context, period_ns, raw)
        if role != 'plant':
            ros.add(classes[role]())
            try:
                ros.spin_until(orphaned, poll=0.1)
            except (KeyboardInterrupt, ExternalShutdownException):
                pass
            return None
        plant = classes['paced_plant'](int(round(seconds / period)))
        ros.add(plant)
        ros.spin_until(lambda: plant.answered_ns is not None or orphaned(),
                       wall_timeout=wall_timeout)
        ros.spin_until(lambda: plant.finished() or orphaned(),
                       wall_timeout=2 * seconds + wall_timeout)
        if orphaned():
            raise RuntimeError('the runner is gone')
        return plant.result()


def run_bare_realtime(seconds: float, raw: bool = False, period: float = 0.005,
                      executor: str = 'events', wall_timeout: float = 60.0) -> dict:
    """The bare loop across processes at real-time pacing: its loop latency.

    Starts the four nodes (:data:`ROLES`), each in an OS process and session of its own,
    the time source publishing one sample per ``period`` of wall time. Samples before
    the chain first answers do not count (start-up and discovery are left out of every
    figure, ``max`` included: plant_sim's max includes them); after that ``seconds`` of
    samples are measured. The processes are ended (SIGINT, then SIGKILL) however this
    returns.

    Returns
    -------
    dict
        ``p50``, ``p99``, ``max``, ``mean`` (ms, wall time from publishing a sample to its
        first ``wheel_cmd``), ``count`` (samples answered, one latency each),
        ``periods`` (samples measured: ``round(seconds / period)``), ``lost``
        (unanswered), ``late`` (answered after the next sample went out), ``window_s``
        (wall seconds the measured samples took, from the first one's publishing to one
        period after the last one's), ``window_periods`` (the timer's periods from the
        one the first was due in to the one the last was due in, both included: the
        window without the callbacks' dispatch delays), ``startup_s`` (the time source's
        start to the first answer).
    """
    from mip_control.ros.graph import stop_processes

    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    args = ['--seconds', repr(seconds), '--period', repr(period), '--executor', executor,
            '--wall-timeout', repr(wall_timeout), '--parent', str(os.getpid())]
    args += ['--raw'] if raw else []
    procs, logs = [], []
    try:
        for role in ROLES:
            out, err = tempfile.TemporaryFile(), tempfile.TemporaryFile()
            logs.append((out, err))
            procs.append(subprocess.Popen([sys.executable, '-m', __name__, role, *args],
                                          env=env, stdout=out, stderr=err,
                                          start_new_session=True))
        plant = procs[-1]
        budget = 2 * seconds + 2 * wall_timeout
        deadline = time.monotonic() + budget
        while plant.poll() is None:
            for role, p, (_, err) in zip(ROLES, procs, logs):
                if p.poll() is not None:
                    raise RuntimeError(f'bare {role} exited with {p.returncode}: '
                                       f'{_tail(err)}')
            if time.monotonic() > deadline:
                raise TimeoutError(f'the bare loop took more than {budget:g} s')
            time.sleep(0.05)
        if plant.returncode:
            raise RuntimeError(f'bare plant exited with {plant.returncode}: '
                               f'{_tail(logs[-1][1])}')
        lines = _tail(logs[-1][0], None).splitlines()
        if not lines:
            raise RuntimeError(f'bare plant printed nothing: {_tail(logs[-1][1])}')
        return json.loads(lines[-1])
    finally:
        stop_processes(procs)
        for out, err in logs:
            out.close()
            err.close()


def _tail(f, chars: int | None = 800) -> str:
    f.seek(0)
    text = f.read().decode(errors='replace').strip()
    return text if chars is None else text[-chars:]


def main(argv=None) -> int:
    """``python -m mip_control.bench.bare_loop ROLE ...``: :func:`run_bare_node`;
    the time source prints its figures as one JSON line."""
    parser = argparse.ArgumentParser(prog='python -m mip_control.bench.bare_loop')
    parser.add_argument('role', choices=ROLES)
    parser.add_argument('--raw', action='store_true')
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--period', type=float, default=0.005)
    parser.add_argument('--executor', default='events')
    parser.add_argument('--wall-timeout', type=float, default=60.0)
    parser.add_argument('--parent', type=int, default=None)
    a = parser.parse_args(argv)
    out = run_bare_node(a.role, raw=a.raw, seconds=a.seconds, period=a.period,
                        executor=a.executor, wall_timeout=a.wall_timeout, parent=a.parent)
    if out is not None:
        print(json.dumps(out), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
