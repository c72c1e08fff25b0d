"""``mip teleop``: keyboard teleop in the terminal, or a scripted drive (``--script``).

Interactive: the terminal is put in raw input mode (restored on exit, also after an
error); a wall-clock timer polls stdin with ``select(timeout=0)`` (never blocking the
executor) and feeds :class:`mip_control.teleop.KeyTeleop`; another wall-clock timer
publishes ``cmd_vel`` at ``--rate``, the held command or zero, all the time. Messages are
stamped with the node clock (sim time with ``--use-sim-time``).

Scripted (``--script FILE``, format in :mod:`mip_control.scenario`): the steps are timed
on the node clock from the first tick at which ``cmd_vel`` has a subscriber (so discovery
does not eat the first steps), so with ``--use-sim-time`` they follow ``/clock``;
``arm`` steps call ``balance_controller/arm`` (std_srvs/SetBool), ``push`` steps publish
``disturbance``. The command exits when the scenario has ended (status 1 if an arm request
never succeeded).

Also runnable as ``python -m mip_control.teleop_node [options]``.
"""
from __future__ import annotations

import argparse
import os
import select
import signal
import sys
import termios
import time
from typing import TextIO

from mip_control.tools.teleop_keys import (DEFAULT_RATE, DEFAULT_RELEASE_TIMEOUT, DEFAULT_SPEED, DEFAULT_TURN,
                     KeyTeleop, help_text, raw_attributes, status_line)

__all__ = ['add_teleop_arguments', 'teleop_main', 'main']

NODE_NAME = 'mip_teleop'
KEY_POLL_PERIOD = 0.01      # s, wall clock: stdin polling (key latency <= 10 ms)
STOP_REPEATS = 3            # zero commands published on exit
ARM_GRACE = 5.0             # s of node time after the scenario end to wait for an arm


def add_teleop_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mip teleop`` (the CLI adds ``--config``/``--set``, unused here)."""
    parser.add_argument('--rate', type=float, default=DEFAULT_RATE, metavar='HZ',
                        help=f'cmd_vel publication rate (default: {DEFAULT_RATE:g} Hz)')
    parser.add_argument('--release-timeout', type=float, default=DEFAULT_RELEASE_TIMEOUT,
                        metavar='SECONDS',
                        help='a key counts as released after this long without key '
                             'repeats; keep it above the keyboard\'s initial repeat delay '
                             f'(~0.5 s) (default: {DEFAULT_RELEASE_TIMEOUT:g} s)')
    parser.add_argument('--speed', type=float, default=DEFAULT_SPEED, metavar='M_PER_S',
                        help=f'initial linear speed (default: {DEFAULT_SPEED:g} m/s)')
    parser.add_argument('--turn', type=float, default=DEFAULT_TURN, metavar='RAD_PER_S',
                        help=f'initial angular speed (default: {DEFAULT_TURN:g} rad/s)')
    parser.add_argument('--stamped', action='store_true',
                        help='publish geometry_msgs/TwistStamped (frame base_link) instead '
                             'of Twist (controllers: cmd_vel_stamped: true)')
    parser.add_argument('--script', metavar='FILE', default=None,
                        help='scripted drive from a scenario YAML instead of the keyboard; '
                             'exits when it ends')
    parser.add_argument('--use-sim-time', action='store_true',
                        help='node clock from /clock (stamps; --script timing)')
    parser.add_argument('--ros-args', dest='ros_args', nargs=argparse.REMAINDER, default=[],
                        help='the rest of the command line goes to ROS, e.g. '
                             '--ros-args -r __ns:=/robot2')


def _teleop_class():
    from geometry_msgs.msg import Twist, TwistStamped, WrenchStamped
    from rclpy.clock import Clock, ClockType
    from rclpy.duration import Duration
    from rclpy.node import Node

    from mip_control.ros.common import COMMAND_QOS, ArmRequest, declare, push_message

    class Teleop(Node):
        """cmd_vel publisher driven by the keyboard (``key_fd``) or a scenario."""

        def __init__(self, *, rate: float, stamped: bool, keys: KeyTeleop | None = None,
                     key_fd: int | None = None, scenario=None, out: TextIO | None = None,
                     **kwargs):
            super().__init__(NODE_NAME, **kwargs)
            self.rate = declare(self, 'rate', float(rate), 'cmd_vel rate (Hz)', 0.1, 1000.0)
            self.stamped = declare(self, 'stamped', bool(stamped),
                                   'publish TwistStamped instead of Twist')
            self.frame_id = declare(self, 'frame_id', 'base_link', 'TwistStamped frame')
            self.keys, self.key_fd, self.scenario = keys, key_fd, scenario
            self.out = out
            self.done = False
            self.exit_code = 0
            self.published = 0
            self._line = None
            self.pub = self.create_publisher(TwistStamped if self.stamped else Twist,
                                             'cmd_vel', COMMAND_QOS)
            period = 1.0 / self.rate
            if scenario is None:
                wall = Clock(clock_type=ClockType.STEADY_TIME)
                self.create_timer(KEY_POLL_PERIOD, self._poll_keys, clock=wall)
                self.create_timer(period, self._key_tick, clock=wall)
            else:
                self.push_pub = self.create_publisher(WrenchStamped, 'disturbance', 10)
                self.arm = ArmRequest(self)
                self.events = list(scenario.events())
                self._t0 = None
                self._step = None
                self.create_timer(period, self._script_tick)
            self._Duration = Duration

        # -- output --------------------------------------------------------------------
        def publish(self, v: float, w: float):
            """One cmd_vel (Twist or TwistStamped stamped with the node clock)."""
            if self.stamped:
                msg = TwistStamped()
                msg.header.stamp = self.get_clock().now().to_msg()
                msg.header.frame_id = self.frame_id
                twist = msg.twist
            else:
                msg = twist = Twist()
            twist.linear.x, twist.angular.z = float(v), float(w)
            self.pub.publish(msg)
            self.published += 1

        def stop(self, wait: float = 0.5):
            """Publish a few zero commands and wait (bounded) until they are delivered."""
            for _ in range(STOP_REPEATS):
                self.publish(0.0, 0.0)
            self.pub.wait_for_all_acked(self._Duration(seconds=wait))

        def _write(self, text: str):
            if self.out is not None:
                self.out.write(text)
                self.out.flush()

        # -- keyboard ------------------------------------------------------------------
        def _poll_keys(self):
            if self.done:
                return
            ready, _, _ = select.select([self.key_fd], [], [], 0)
            if not ready:
                return
            data = os.read(self.key_fd, 1024)
            if not data:                       # terminal closed
                self.done = True
                return
            now = time.monotonic()             # same clock as the timers (steady)
            for ch in data.decode('latin-1'):
                if self.keys.press(ch, now) == 'quit':
                    self.done = True
                    return

        def _key_tick(self):
            if self.done:
                return
            now = time.monotonic()
            v, w = self.keys.command(now)
            self.publish(v, w)
            line = status_line(v, w, self.keys.speed, self.keys.turn,
                               self.keys.key if self.keys.held(now) else None)
            if line != self._line:
                self._line = line
                self._write('\r' + line + '\x1b[K')

        # -- script --------------------------------------------------------------------
        def _script_tick(self):
            if self.done:
                return
            t = self.get_clock().now().nanoseconds * 1e-9
            if self._t0 is None:
                # start the clock of the scenario only once a controller listens, so no
                # step is lost to discovery (messages before the match are not delivered)
                if self.pub.get_subscription_count() == 0:
                    self.get_logger().info('waiting for a cmd_vel subscriber',
                                           throttle_duration_sec=2.0)
                    return
                self._t0 = t
            elapsed = t - self._t0
            while self.events and self.events[0].start <= elapsed:
                ev = self.events[0]
                if ev.arm is not None and not self._request_arm(ev.arm):
                    break
                if ev.push is not None:
                    self.push_pub.publish(push_message(self, ev.push))
                    self._write(f'[{elapsed:7.2f} s] push {list(ev.push)}\n')
                self.events.pop(0)
            if elapsed >= self.scenario.duration:
                if not self.events:
                    self.done = True
                elif elapsed >= self.scenario.duration + ARM_GRACE:
                    self.get_logger().error('the scenario ended with its arm request '
                                            'unanswered (is balance_controller running?)')
                    self.exit_code = 1
                    self.done = True
                self.publish(0.0, 0.0)
                return
            v, w = self.scenario.command(elapsed)
            step = next((i for i, s in enumerate(self.scenario.steps)
                         if s.duration > 0 and s.start <= elapsed < s.start + s.duration), None)
            if step != self._step:
                self._step = step
                self._write(f'[{elapsed:7.2f} s] step {step}: linear.x {v:+.3f} m/s  '
                            f'angular.z {w:+.3f} rad/s\n')
            self.publish(v, w)

        def _request_arm(self, arm: bool) -> bool:
            if not self.arm.poll(arm):
                return False
            self._write(f"{'armed' if arm else 'disarmed'}: {self.arm.result.message}\n")
            return True

    return Teleop


def _check(args) -> str | None:
    for name in ('rate', 'release_timeout', 'speed', 'turn'):
        value = getattr(args, name)
        if not (value > 0 and value < float('inf')):
            return f"--{name.replace('_', '-')} must be a positive number, got {value}"
    return None


def teleop_main(args: argparse.Namespace) -> int:
    """Handler of ``mip teleop`` (options: :func:`add_teleop_arguments`); exit status."""
    error = _check(args)
    scenario = None
    if error is None and args.script:
        from mip_control.tools.scenario import load_scenario
        try:
            scenario = load_scenario(args.script)
        except ValueError as exc:
            error = str(exc)
    fd = sys.stdin.fileno() if scenario is None else None
    if error is None and fd is not None and not os.isatty(fd):
        error = 'the keyboard teleop needs a terminal on stdin (or use --script FILE)'
    if error is not None:
        print(f'mip teleop: error: {error}', file=sys.stderr)
        return 2

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from mip_control.parameters.spec import ParameterError

    context = Context()
    rclpy.init(args=[NODE_NAME, '--ros-args', *(args.ros_args or [])], context=context)
    node = None
    saved = None
    handlers = {}
    code = 0
    try:
        overrides = [Parameter('use_sim_time', value=True)] if args.use_sim_time else []
        keys = None if scenario else KeyTeleop(args.speed, args.turn, args.release_timeout)
        node = _teleop_class()(rate=args.rate, stamped=args.stamped, keys=keys, key_fd=fd,
                               scenario=scenario, out=sys.stdout, context=context,
                               parameter_overrides=overrides)
        if fd is not None:
            saved = termios.tcgetattr(fd)
            termios.tcsetattr(fd, termios.TCSADRAIN, raw_attributes(saved))
            node._write(help_text(keys.speed, keys.turn, node.rate, keys.release_timeout,
                                  node.pub.topic_name, node.stamped))
        else:
            node._write(f'mip teleop: scenario {args.script}: {len(scenario.steps)} steps, '
                        f'{scenario.duration:g} s, cmd_vel at {node.rate:g} Hz\n')
        def _finish(signum, frame):          # SIGTERM/SIGHUP: leave the loop, restore tty
            node.done = True
        for sig in (signal.SIGTERM, signal.SIGHUP):
            handlers[sig] = signal.signal(sig, _finish)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        while context.ok() and not node.done:
            executor.spin_once(timeout_sec=0.1)
        code = node.exit_code
    except ParameterError as exc:
        print(f'mip teleop: error: {exc}', file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
        if saved is not None:
            termios.tcsetattr(fd, termios.TCSADRAIN, saved)
        if node is not None:
            if context.ok():
                try:
                    node.stop()
                except Exception:               # shutting down anyway  # noqa: BLE001
                    pass
            if fd is not None:
                node._write('\r\n')
            node.destroy_node()
        rclpy.try_shutdown(context=context)
    return code


def main(argv=None) -> int:
    """``python -m mip_control.teleop_node [options]`` (same options as ``mip teleop``)."""
    parser = argparse.ArgumentParser(
        prog='mip teleop',
        description='Keyboard teleop (cmd_vel) in the terminal, or a scripted drive with '
                    '--script FILE.')
    add_teleop_arguments(parser)
    return teleop_main(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
