"""``mip teleop`` end to end: the keyboard teleop in a pseudo-terminal, and ``--script``.

The teleop runs as ``python -m mip_control.cli.main teleop`` in a child process with its
stdin/stdout on a pty slave; this process writes keys to the master and listens to
cmd_vel in a private rclpy context (each test on its worker's own domain).
CLOCK_MONOTONIC is system-wide, so the key write times here and the release times in the
child are comparable.
"""
from __future__ import annotations

import os
import select
import subprocess
import sys
import tempfile
import termios
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
RATE = 20.0
#: --release-timeout of the keyboard test: the test repeats its key every 30 ms from the
#: first press (no initial repeat delay to outlast, which the 0.6 s default is for)
RELEASE = 0.3
STARTUP = 60.0          # s, a hang bound for the child to come up (rclpy import + discovery:
#                         about 4 s on a free core, over 30 s at a load average of 15)


def _env(domain: int) -> dict:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')
    env['PYTHONPATH'] = os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')])
    return env


class Listener:
    """Private rclpy context with a cmd_vel subscription recording (wall time, msg)."""

    def __init__(self, domain: int, stamped: bool, topic: str = 'cmd_vel'):
        import rclpy
        from geometry_msgs.msg import Twist, TwistStamped
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        from mip_control.ros.qos import COMMAND_QOS

        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node('teleop_test_listener', context=self.ctx)
        self.msgs: list[tuple[float, float, float, object]] = []   # t, v, w, header
        cls = TwistStamped if stamped else Twist

        def on_msg(m):
            tw = m.twist if stamped else m
            self.msgs.append((time.monotonic(), tw.linear.x, tw.angular.z,
                              m.header if stamped else None))
        self.node.create_subscription(cls, topic, on_msg, COMMAND_QOS)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def spin(self, timeout: float):
        self.executor.spin_once(timeout_sec=max(0.0, timeout))

    def close(self):
        import rclpy
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


class PtyTeleop:
    """The teleop child on a fresh pty."""

    def __init__(self, domain: int, *args: str):
        self.master, self.slave = os.openpty()
        self.before = termios.tcgetattr(self.slave)
        self.err = tempfile.TemporaryFile()
        self.proc = subprocess.Popen(
            [sys.executable, '-m', 'mip_control.cli.main', 'teleop', *args],
            stdin=self.slave, stdout=self.slave, stderr=self.err, env=_env(domain),
            cwd=REPO, start_new_session=True)
        self.output = b''

    def drain(self):
        """Read what the child printed (the pty buffer must not fill up)."""
        while select.select([self.master], [], [], 0)[0]:
            try:
                chunk = os.read(self.master, 65536)
            except OSError:         # EIO: no process has the slave open any more
                return
            if not chunk:
                return
            self.output += chunk

    def stderr(self) -> str:
        self.err.seek(0)
        return self.err.read().decode(errors='replace')

    def close(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        for fd in (self.master, self.slave):
            os.close(fd)
        self.err.close()


def _until(listener, pty, cond, timeout, what):
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out waiting for {what}; child stderr:\n'
                                 f'{pty.stderr() if pty else ""}')
        listener.spin(0.02)
        if pty is not None:
            pty.drain()


@pytest.mark.parametrize('stamped', [False, True])
def test_keyboard_teleop_in_a_pty(stamped, domain_id):
    domain = domain_id
    listener = Listener(domain, stamped)
    pty = PtyTeleop(domain, '--release-timeout', str(RELEASE),
                    *(['--stamped'] if stamped else []))
    try:
        # up: banner printed, zeros arriving at the rate before any key
        _until(listener, pty, lambda: b'Ctrl-C quit' in pty.output and len(listener.msgs) >= 3,
               STARTUP, 'the banner and the first cmd_vel')
        assert b'speed 0.500 m/s' in pty.output
        assert all(v == 0.0 and w == 0.0 for _, v, w, _ in listener.msgs)
        raw = termios.tcgetattr(pty.slave)          # the child put the tty in raw mode
        assert raw[3] & (termios.ECHO | termios.ICANON | termios.ISIG) == 0
        assert raw[1] & termios.OPOST

        # hold 'i': a repeat every 30 ms for 0.5 s
        n0 = len(listener.msgs)
        t_start = time.monotonic()
        next_write = t_start
        last_write = None
        while True:
            now = time.monotonic()
            if now >= next_write:
                if now - t_start > 0.5:
                    break
                os.write(pty.master, b'i')
                last_write = now
                next_write += 0.03
            listener.spin(next_write - time.monotonic())
            pty.drain()
        # release: wait for zeros, then a few more periods of zeros
        _until(listener, pty, lambda: time.monotonic() > last_write + RELEASE + 0.3,
               RELEASE + 5.0, 'the release')

        msgs = listener.msgs[n0:]
        nonzero = [m for m in msgs if m[1] != 0.0]
        assert nonzero, f'no command while i was held; stderr:\n{pty.stderr()}'
        t1 = nonzero[0][0]
        assert t1 - t_start < 0.1 + 1 / RATE                       # prompt start
        held = [m for m in msgs if t1 <= m[0] <= last_write + RELEASE - 0.1]
        # no stutter while held (repeats every 30 ms keep it held), the default speed
        assert all((v, w) == (0.5, 0.0) for _, v, w, _ in held), held
        # the steady rate while held
        span = held[-1][0] - held[0][0]
        assert span > 0.5 + RELEASE - 0.3                 # held 0.5 s, released after RELEASE
        assert (len(held) - 1) / span == pytest.approx(RATE, rel=0.25)
        # released within release_timeout + margin of the last key, and zeros go on
        first_zero = next(m[0] for m in msgs if m[0] > t1 and m[1] == 0.0)
        assert last_write + RELEASE - 0.05 < first_zero < last_write + RELEASE + 0.25
        after = [m for m in msgs if m[0] >= first_zero]
        assert all((v, w) == (0.0, 0.0) for _, v, w, _ in after)
        assert len(after) >= 0.2 * RATE                   # 0.3 s of zeros: 5 or 6
        assert b"linear.x +0.500 m/s" in pty.output                # the status line

        if stamped:
            stamps = [h.stamp.sec + h.stamp.nanosec * 1e-9 for _, _, _, h in msgs]
            assert all(h.frame_id == 'base_link' for _, _, _, h in msgs)
            assert all(b > a for a, b in zip(stamps, stamps[1:]))
            assert abs(stamps[-1] - time.time()) < 2.0            # node clock = system time

        # Ctrl-C: exits 0, a last zero, terminal settings restored
        os.write(pty.master, b'\x03')
        _until(listener, pty, lambda: pty.proc.poll() is not None, 10.0, 'exit on Ctrl-C')
        assert pty.proc.returncode == 0, pty.stderr()
        assert 'not acknowledged' not in pty.stderr()      # the last zeros, within 0.5 s
        assert termios.tcgetattr(pty.slave) == pty.before
        assert listener.msgs[-1][1:3] == (0.0, 0.0)
    finally:
        pty.close()
        listener.close()


class ArmService:
    """A stand-in balance_controller/arm service counting the requests."""

    def __init__(self, listener: Listener, name: str):
        from std_srvs.srv import SetBool
        self.requests = []

        def on_arm(req, res):
            self.requests.append((time.monotonic(), req.data))
            res.success, res.message = True, 'armed (test)'
            return res
        listener.node.create_service(SetBool, name, on_arm)


def test_script_arms_drives_and_exits(tmp_path, domain_id):
    domain = domain_id
    script = tmp_path / 'drive.yaml'
    script.write_text('steps:\n  - {arm: true}\n  - {duration: 0.5, linear: 0.3}\n'
                      '  - {duration: 0.3, angular: -0.4}\n')
    listener = Listener(domain, False, topic='/robot2/cmd_vel')
    arm = ArmService(listener, '/robot2/balance_controller/arm')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'mip_control.cli.main', 'teleop', '--script', str(script),
         '--ros-args', '-r', '__ns:=/robot2'],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        env=_env(domain), cwd=REPO)
    try:
        _until(listener, None, lambda: proc.poll() is not None, STARTUP, 'the script end')
        out, err = proc.communicate()
        assert proc.returncode == 0, err.decode()
        assert [data for _, data in arm.requests] == [True]
        cmds = [(v, w) for _, v, w, _ in listener.msgs]
        forward = cmds.count((0.3, 0.0))
        turn = cmds.count((0.0, -0.4))
        assert forward == pytest.approx(0.5 * RATE, abs=2)
        assert turn == pytest.approx(0.3 * RATE, abs=2)
        assert set(cmds) <= {(0.3, 0.0), (0.0, -0.4), (0.0, 0.0)}
        assert cmds[-1] == (0.0, 0.0)
        first_fwd = next(t for t, v, _, _ in listener.msgs if v == 0.3)
        assert arm.requests[0][0] <= first_fwd + 0.1       # armed at the start
        assert b'step 2: linear.x +0.000 m/s  angular.z -0.400 rad/s' in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        listener.close()


def test_script_follows_sim_time(domain_id):
    """--use-sim-time: a 1 s scenario takes 1 s of /clock, one cmd_vel per 50 ms of it.

    The test is the time source, in lockstep with the teleop: each /clock advances 50 ms
    once the teleop has answered the last one (a wall-clock loop of /clock outran a loaded
    teleop, whose time source keeps only the newest /clock: 14 messages instead of 20).
    While the clock stands still for 0.3 s of wall time nothing is published (a wall-clock
    timer would send six)."""
    from rosgraph_msgs.msg import Clock

    domain = domain_id
    with tempfile.NamedTemporaryFile('w', suffix='.yaml', delete=False) as f:
        f.write('steps:\n  - {duration: 1.0, linear: 0.2}\n')
    listener = Listener(domain, True)
    clock_pub = listener.node.create_publisher(Clock, 'clock', 10)
    proc = subprocess.Popen(
        [sys.executable, '-m', 'mip_control.cli.main', 'teleop', '--script', f.name,
         '--use-sim-time', '--stamped'],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        env=_env(domain), cwd=REPO)
    sim = [100.0]

    def tick():
        sim[0] += 0.05
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = int(sim[0]), int(round(sim[0] % 1 * 1e9))
        clock_pub.publish(msg)

    def driving():
        return sum(1 for _, v, _, _ in listener.msgs if v == 0.2)
    held = None
    try:
        deadline = time.monotonic() + STARTUP
        while proc.poll() is None and not driving():      # until its first step is out
            assert time.monotonic() < deadline, 'the scripted teleop did not start'
            tick()
            listener.spin(0.01)
        deadline = time.monotonic() + STARTUP
        while proc.poll() is None:
            assert time.monotonic() < deadline, 'the scripted teleop did not end'
            n = len(listener.msgs)
            if held is None and driving() >= 10:           # half way: the clock stands still
                quiet = time.monotonic() + 0.1             # (what is still on its way)
                while time.monotonic() < quiet:
                    m = len(listener.msgs)
                    listener.spin(0.01)
                    if len(listener.msgs) > m:
                        quiet = time.monotonic() + 0.1
                n = len(listener.msgs)
                end = time.monotonic() + 0.3
                while time.monotonic() < end:
                    listener.spin(0.01)
                held = len(listener.msgs) - n
                n = len(listener.msgs)
            tick()
            answer = time.monotonic() + 2.0                # lost /clock: the next one goes
            while len(listener.msgs) == n and proc.poll() is None and \
                    time.monotonic() < answer:
                listener.spin(0.005)
        assert proc.returncode == 0, proc.stderr.read().decode()
        drive = [h.stamp.sec + h.stamp.nanosec * 1e-9 for t, v, _, h in listener.msgs
                 if v == 0.2]
        assert held == 0                                   # no wall-clock publishing
        assert len(drive) == pytest.approx(RATE, abs=3)
        assert 0.85 <= drive[-1] - drive[0] < 1.0          # 1 s of sim time
        assert all(100.0 < s <= sim[0] for s in drive)     # stamped with sim time
        # each stamp a tick of the test's clock: 50 ms steps of sim time
        assert all(abs((s - 100.0) / 0.05 - round((s - 100.0) / 0.05)) < 1e-6
                   for s in drive)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        proc.stderr.close()
        os.unlink(f.name)
        listener.close()
