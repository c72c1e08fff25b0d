"""In-process taps on a node's publishers: observers in the same process, without DDS.

A :class:`Tap` stands in for an rclpy ``Publisher``: :meth:`Tap.publish` hands the message
to the in-process listeners first, then publishes it -- only when a subscription is
matched (``get_subscription_count``): every topic here is volatile, so a subscriber that
joins later gets the following messages either way, and a message nobody listens to is
not serialised. ``mip run`` logs the run this way when all nodes share its process (a
subscription costs a deserialisation per message, the largest per-period cost after the
nodes' own work); one process per node, it subscribes as any other node would.

A listener gets the very message object that is published; nodes fill one message per
topic again every period, so a listener that keeps a message sees it change: copy what
is needed.
"""
from __future__ import annotations

from typing import Callable

__all__ = ['Tap', 'taps_of']


class Tap:
    """A publisher with in-process listeners (see the module docstring).

    Parameters
    ----------
    publisher : rclpy.publisher.Publisher
    """

    def __init__(self, publisher):
        self.publisher = publisher
        self.listeners: list[Callable] = []

    @property
    def topic_name(self) -> str:
        """The publisher's fully qualified topic."""
        return self.publisher.topic_name

    def publish(self, msg) -> None:
        """To the listeners, then to DDS if anyone there listens."""
        for listener in self.listeners:
            listener(msg)
        if self.publisher.get_subscription_count():
            self.publisher.publish(msg)

    def get_subscription_count(self) -> int:
        """Matched DDS subscriptions (listeners not counted)."""
        return self.publisher.get_subscription_count()


def taps_of(node) -> dict[str, Tap]:
    """``{topic relative to the node's namespace: Tap}`` of a node's tapped publishers."""
    ns = node.get_namespace().rstrip('/') + '/'
    return {tap.topic_name.removeprefix(ns): tap
            for tap in vars(node).values() if isinstance(tap, Tap)}
