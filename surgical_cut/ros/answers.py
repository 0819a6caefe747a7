"""The node's answers to a scripted publisher: one WrenchStamped per pose it takes, stamped
with that pose's stamp. A best-effort subscriber acknowledges nothing to DDS, so this is how
the fake tool and the replay know their poses arrived before they pace on or exit."""

from __future__ import annotations

import time
from typing import Callable

from geometry_msgs.msg import WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from .qos import WRENCH_QOS

#: How often a wait looks at its subscription [s].
POLL_S = 0.01


class Answers:
    """The latest pose stamp answered on ``topic`` (a node's ``wrench_topic``).

    Args:
        node: the publishing node; its subscription is made here, and spun only inside
            :meth:`wait_for`.
        topic: the answers' topic, resolved in ``node``'s namespace.
    """

    def __init__(self, node: Node, topic: str):
        self.node = node
        self.topic = node.resolve_topic_name(topic)
        self.latest_ns = -1
        node.create_subscription(WrenchStamped, self.topic, self._on_answer, WRENCH_QOS)

    def _on_answer(self, msg: WrenchStamped) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.latest_ns = max(self.latest_ns, stamp)

    def answerers(self) -> int:
        """How many publishers the answers' topic has (0: nobody will answer)."""
        return self.node.count_publishers(self.topic)

    def wait_for(self, stamp_ns: int, timeout_s: float,
                 stopped: Callable[[], bool] = lambda: False) -> bool:
        """Spins until a pose stamped ``stamp_ns`` [ns] or later is answered, for at most
        ``timeout_s`` [s] or until ``stopped()``; True when it was."""
        deadline = time.monotonic() + timeout_s
        executor = SingleThreadedExecutor(context=self.node.context)
        executor.add_node(self.node)
        try:
            while self.latest_ns < stamp_ns and time.monotonic() < deadline and not stopped():
                executor.spin_once(timeout_sec=POLL_S)
        finally:
            executor.remove_node(self.node)
        return self.latest_ns >= stamp_ns
