"""Node ``mip_teleop``: cmd_vel from the keyboard or from a scenario (``mip teleop``).

Interactive: a wall-clock timer polls the terminal with ``select(timeout=0)`` (never
blocking the executor) and feeds :class:`mip_control.ros.teleop_keys.KeyTeleop`;
another wall-clock timer publishes ``cmd_vel`` at ``rate``, the held command or zero, all
the time. Messages are stamped with the node clock (sim time with ``use_sim_time``).

Scripted (a :class:`~mip_control.scenario.Scenario`): the steps are timed on the
node clock from the first tick at which ``cmd_vel`` has a subscriber (so discovery does
not eat the first steps); ``arm`` steps call ``balance_controller/arm``, ``push`` steps
publish ``disturbance``. :attr:`Teleop.done` is set when the scenario has ended
(:attr:`Teleop.exit_code` 1 if an arm request never succeeded).
"""
from __future__ import annotations

import os
import select
import time
from typing import TextIO

from geometry_msgs.msg import Twist, TwistStamped, WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node

from mip_control.parameters.tables import TELEOP
from mip_control.ros.clients import ArmRequest
from mip_control.ros.messages import cmd_vel_message, push_message
from mip_control.ros.parameters import declare_table
from mip_control.ros.qos import COMMAND_QOS
from mip_control.ros.teleop_keys import KeyTeleop, status_line

__all__ = ['Teleop', 'NODE_NAME']

NODE_NAME = 'mip_teleop'
KEY_POLL_PERIOD = 0.01      # s, wall clock: stdin polling (key latency <= 10 ms)
STOP_REPEATS = 3            # zero commands published on exit
ARM_GRACE = 5.0             # s of node time after the scenario end to wait for an arm


class Teleop(Node):
    """cmd_vel publisher driven by the keyboard (``key_fd``) or a scenario."""

    def __init__(self, *, keys: KeyTeleop | None = None, key_fd: int | None = None,
                 scenario=None, out: TextIO | None = None, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        p, _ = declare_table(self, TELEOP)
        self.rate, self.stamped, self.frame_id = p['rate'], p['stamped'], p['frame_id']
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

    # -- output --------------------------------------------------------------------
    def publish(self, v: float, w: float):
        """One cmd_vel (Twist or TwistStamped stamped with the node clock)."""
        stamp = self.get_clock().now().to_msg() if self.stamped else None
        self.pub.publish(cmd_vel_message(v, w, stamp, self.frame_id))
        self.published += 1

    def stop(self, wait: float = 0.5) -> bool:
        """Publish a few zero commands and wait (bounded) until they are delivered; whether
        every subscriber acknowledged them in ``wait`` s (a warning when not)."""
        for _ in range(STOP_REPEATS):
            self.publish(0.0, 0.0)
        acked = self.pub.wait_for_all_acked(Duration(seconds=wait))
        if not acked:
            self.get_logger().warning(f'the last zero cmd_vel were not acknowledged within '
                                      f'{wait:g} s by every subscriber')
        return acked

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
                self.push_pub.publish(push_message(self.get_clock().now().to_msg(), ev.push))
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
