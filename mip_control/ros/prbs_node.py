"""Node ``mip_prbs``: a PRBS voltage on both wheels for motor identification (document 000, §4.2).

Publishes ``wheel_cmd`` (sensor_msgs/JointState, names ``WHEEL_JOINTS``, ``effort = [V, V]``)
holding each level of a maximum-length PRBS (:class:`mip_control.identify.prbs.LfsrBits`,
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

from mip_control.conventions import stamp_ns
from mip_control.identify.prbs import LfsrBits
from mip_control.parameters.tables import PRBS
from mip_control.ros.lifecycle import node_usage, run_node
from mip_control.ros.messages import wheel_message
from mip_control.ros.parameters import declare_table
from mip_control.ros.qos import COMMAND_QOS, SENSOR_QOS

__all__ = ['PrbsNode', 'main']


class PrbsNode(Node):
    """PRBS wheel-voltage source (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('mip_prbs', **kwargs)
        p, _ = declare_table(self, PRBS)
        self.sample_time, self.amplitude, self.lockstep = (p['sample_time'], p['amplitude'],
                                                           p['lockstep'])
        seed, order = p['seed'], p['order']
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
        self._pub.publish(wheel_message(stamp, volts, volts))
        self.published += 1

    def _on_timer(self) -> None:
        self._publish(self.get_clock().now().to_msg(), self.level(self._k))
        self._k += 1

    def _on_sample(self, msg: JointState) -> None:
        t = stamp_ns(msg.header.stamp)
        if self._t0_ns is None:
            self._t0_ns = t
        k = max(0, int(math.floor((t - self._t0_ns) * 1e-9 / self.sample_time + 1e-9)))
        self._publish(msg.header.stamp, self.level(k))


USAGE = node_usage(
    'mip_prbs', 'mip_prbs (mip_balance): a PRBS voltage on both wheels for motor '
    'identification\n(document 000 section 4.2).',
    subscribes=['joint_states (sensor_msgs/JointState; lockstep only)'],
    publishes=['wheel_cmd (sensor_msgs/JointState)'])


def main(args=None):
    """Console script ``mip_prbs``."""
    sys.exit(run_node(PrbsNode, args, usage=USAGE))


if __name__ == '__main__':
    main()
