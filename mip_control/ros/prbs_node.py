"""Node ``mip_prbs``: a PRBS voltage on both wheels for motor identification (document 000, §4.2).

Publishes ``wheel_cmd`` (sensor_msgs/JointState, names ``WHEEL_JOINTS``, ``effort = [V, V]``)
holding each level of a maximum-length PRBS (:class:`mip_control.identify.LfsrBits`,
levels ``+-amplitude``) for ``sample_time`` seconds (0.04 s as in §4.2), on the node clock
(``use_sim_time``: the plant's sim time).

Two ways to pace it:

- ``lockstep: false`` (default): a node-clock timer every ``sample_time``; each command is
  stamped with the node clock.
- ``lockstep: true``: it answers every ``joint_states`` sample with the level of the bit
  that sample falls in (bit ``k`` covers ``[t_0 + k Ts, t_0 + (k + 1) Ts)``, ``t_0`` the
  first sample), stamped with that sample's stamp -- what plant_sim's lockstep waits for,
  so each period's input is exactly the recorded command.
"""
from __future__ import annotations

import math
import sys

from rclpy.node import Node
from sensor_msgs.msg import JointState

from mip_control.tools.identify import LfsrBits
from mip_control.ros.common import COMMAND_QOS, SENSOR_QOS, WHEEL_JOINTS, declare, run_node, stamp_to_ns

__all__ = ['PrbsNode', 'main']


class PrbsNode(Node):
    """PRBS wheel-voltage source (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('mip_prbs', **kwargs)
        self.sample_time = declare(self, 'sample_time', 0.04, 'PRBS bit time (s)',
                                   1e-4, 3600.0, read_only=True)
        self.amplitude = declare(self, 'amplitude', 6.0, 'PRBS levels +-amplitude (V)',
                                 0.0, 1000.0, read_only=True)
        seed = declare(self, 'seed', 0, 'PRBS seed (phase of the sequence)', read_only=True)
        order = declare(self, 'order', 11, 'LFSR length m: period 2^m - 1 bits (2..32)',
                        read_only=True)
        self.lockstep = declare(self, 'lockstep', False, 'answer each joint_states sample '
                                '(stamped like it) instead of a timer', read_only=True)
        self._bits = LfsrBits(int(order), int(seed))
        self._levels: list[float] = []
        self.published = 0
        self._t0_ns = None
        self._pub = self.create_publisher(JointState, 'wheel_cmd', COMMAND_QOS)
        if self.lockstep:
            self.create_subscription(JointState, 'joint_states', self._on_sample, SENSOR_QOS)
        else:
            self._k = 0
            self.create_timer(self.sample_time, self._on_timer)

    def level(self, k: int) -> float:
        """Voltage of bit ``k`` (0-based) of the sequence."""
        while len(self._levels) <= k:
            self._levels.append(self.amplitude if self._bits.next() else -self.amplitude)
        return self._levels[k]

    def _publish(self, stamp, volts: float) -> None:
        msg = JointState()
        msg.header.stamp = stamp
        msg.name = list(WHEEL_JOINTS)
        msg.effort = [float(volts), float(volts)]
        self._pub.publish(msg)
        self.published += 1

    def _on_timer(self) -> None:
        self._publish(self.get_clock().now().to_msg(), self.level(self._k))
        self._k += 1

    def _on_sample(self, msg: JointState) -> None:
        t = stamp_to_ns(msg.header.stamp)
        if self._t0_ns is None:
            self._t0_ns = t
        k = max(0, int(math.floor((t - self._t0_ns) * 1e-9 / self.sample_time + 1e-9)))
        self._publish(msg.header.stamp, self.level(k))


def main(args=None):
    """Console script ``mip_prbs``."""
    sys.exit(run_node(PrbsNode, args))


if __name__ == '__main__':
    main()
