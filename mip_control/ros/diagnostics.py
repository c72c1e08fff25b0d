"""Diagnostics and throttled warnings shared by the nodes."""
from __future__ import annotations

import time
from typing import Any, Iterable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from mip_control.ros.cdr import CdrError

__all__ = ['diagnostic_array', 'status_values', 'sibling_id', 'ThrottledWarning',
           'DiagnosticStatus', 'pair_checked', 'decoded']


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


def status_values(msg: DiagnosticArray, node_name: str,
                  hardware_id: str | None = None) -> dict[str, str] | None:
    """The values of the (last) status :func:`diagnostic_array` made for node ``node_name``
    in ``msg`` -- of that ``hardware_id`` (a fully qualified node name) if given -- or
    ``None``."""
    found = None
    for status in msg.status:
        if (status.name == f'mip_balance/{node_name}'
                and (hardware_id is None or status.hardware_id == hardware_id)):
            found = {kv.key: kv.value for kv in status.values}
    return found


def sibling_id(node: Node, name: str) -> str:
    """The fully qualified name of node ``name`` in ``node``'s namespace: the hardware_id
    of its diagnostics."""
    return node.get_namespace().rstrip('/') + '/' + name


class ThrottledWarning:
    """Count dropped messages and warn at most once per ``period`` wall seconds per cause.

    A cause is what went wrong (``cause``; by default the text up to its first colon, e.g.
    the topic): a burst of one cause writes one line per period, with how many it stood
    for, and never hides the first line of another cause.
    """

    def __init__(self, node: Node, period: float = 5.0):
        self.node = node
        self.period = period
        self.count = 0
        self._last: dict[str, list] = {}     # cause -> [monotonic s of its line, held back]

    def __call__(self, text: str, cause: str | None = None, count: bool = True):
        if count:
            self.count += 1
            text = f'{text} (dropped {self.count} so far)'
        self.log(text, text.split(':')[0] if cause is None else cause)

    def log(self, text: str, cause: str, info: bool = False) -> bool:
        """Warn (``info``: inform) ``text`` unless ``cause`` had its line within ``period``;
        True if written."""
        now = time.monotonic()
        last = self._last.get(cause)
        if last is not None and now - last[0] < self.period:
            last[1] += 1
            return False
        held = 0 if last is None else last[1]
        self._last[cause] = [now, 0]
        more = f' [{held} more like it in the last {self.period:g} s]' if held else ''
        logger = self.node.get_logger()
        if info:                              # (rclpy wants one severity per call site)
            logger.info(text + more)
        else:
            logger.warning(text + more)
        return True


def pair_checked(node: Node, pairer, warn: ThrottledWarning, stream: str, stamp: int,
                 value, now: int | None = None):
    """``pairer.add`` against the node's clock (``now``, ns, if the caller has read it); a
    bad stamp is dropped with a throttled warning (``None``), anything else returned as
    the :class:`Pairing`."""
    if now is None:
        now = node.get_clock().now().nanoseconds
    result = pairer.add(stream, stamp, value, now)
    if result.kind == 'bad':
        why = pairer.check(stamp, now)
        warn(f'{stream}: stamp {stamp * 1e-9:.3f} s is {why} against the clock '
             f'({now * 1e-9:.3f} s): dropped', cause=f'{stream} {why}')
        return None
    return result


def decoded(reader, raw: bytes, warn: ThrottledWarning, topic: str):
    """``reader(raw)`` (:mod:`mip_control.ros.cdr`), or ``None`` after a throttled warning
    naming ``topic`` when the bytes are not such a message."""
    try:
        return reader(raw)
    except CdrError as exc:
        warn(f'{topic}: {exc}')
        return None
