"""Diagnostics and throttled warnings shared by the nodes."""
from __future__ import annotations

from typing import Any, Iterable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

__all__ = ['diagnostic_array', 'ThrottledWarning', 'DiagnosticStatus']


def diagnostic_array(node: Node, level: int, message: str,
                     values: dict[str, Any] | Iterable[tuple[str, Any]] = (),
                     stamp=None) -> DiagnosticArray:
    """One-status ``DiagnosticArray`` named ``mip_balance/<node>``, stamped now (or ``stamp``)."""
    status = DiagnosticStatus(level=bytes([level]) if isinstance(level, int) else level,
                              name=f'mip_balance/{node.get_name()}', message=message,
                              hardware_id=node.get_fully_qualified_name())
    items = values.items() if isinstance(values, dict) else values
    status.values = [KeyValue(key=str(k), value=str(v)) for k, v in items]
    arr = DiagnosticArray(status=[status])
    arr.header.stamp = node.get_clock().now().to_msg() if stamp is None else stamp
    return arr


class ThrottledWarning:
    """Count dropped messages and warn at most once per ``period`` seconds of node time."""

    def __init__(self, node: Node, period: float = 5.0):
        self.node = node
        self.period = period
        self.count = 0

    def __call__(self, text: str):
        self.count += 1
        self.node.get_logger().warning(f'{text} (dropped {self.count} so far)',
                                       throttle_duration_sec=self.period)
