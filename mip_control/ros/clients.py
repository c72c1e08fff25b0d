"""Non-blocking service clients used from timer callbacks."""
from __future__ import annotations

from rclpy.node import Node
from std_srvs.srv import SetBool

__all__ = ['ArmRequest']


class ArmRequest:
    """Non-blocking, retried call of ``balance_controller/arm`` from a timer callback.

    Call :meth:`poll` every tick until it returns True: it sends the request once the
    service is there, waits for the answer without blocking, and sends again after a
    refusal. ``result`` keeps the last answer.
    """

    def __init__(self, node: Node, service: str = 'balance_controller/arm'):
        self.node = node
        self.client = node.create_client(SetBool, service)
        self.future = None
        self.result = None

    def poll(self, arm: bool) -> bool:
        """Advance the request; True once the controller accepted it."""
        if self.future is None:
            if not self.client.service_is_ready():
                self.node.get_logger().info(f'waiting for {self.client.srv_name}',
                                            throttle_duration_sec=2.0)
                return False
            self.future = self.client.call_async(SetBool.Request(data=arm))
            return False
        if not self.future.done():
            return False
        self.result = self.future.result()
        self.future = None
        if self.result is None or not self.result.success:
            self.node.get_logger().warning(
                f"{'arm' if arm else 'disarm'} refused: "
                f"{self.result.message if self.result else 'no response'}; retrying",
                throttle_duration_sec=1.0)
            return False
        return True
