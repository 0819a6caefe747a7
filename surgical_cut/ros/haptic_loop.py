"""The node's haptic side (``HapticLoop``): the pose subscription on a node of its own and a
thread of its own, so that a pose is taken and answered with a wrench while a frame runs,
whatever the frame is doing.

The thread waits on the subscription alone (an rcl wait set, as ``rclpy.wait_for_message``
does) and takes every message that is there as CDR bytes, without an executor: an
executor's turn costs far more Python than a pose's whole answer, and at 1 kHz beside a
frame it would fall behind and the subscription's queue would overflow. A frame's Python
holds the interpreter lock between its kernel launches (which release it), so the thread
waits at most the interpreter's switch interval for it; the console script shortens that
interval to ``SWITCH_INTERVAL_S`` (the default 5 ms would be five haptic ticks).
"""

from __future__ import annotations

import threading
from typing import Callable

from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node

from .qos import POSE_QOS

__all__ = ["HapticLoop", "SWITCH_INTERVAL_S"]

#: [s] the interpreter's switch interval in the node's process (``sys.setswitchinterval``).
SWITCH_INTERVAL_S = 0.0002
#: [ns] the longest wait for a pose before the thread looks whether the context is still up.
_WAIT_NS = 100_000_000


class HapticLoop:
    """The pose subscription of ``parent`` on its own node and thread.

    Args:
        parent: the node the poses are for (its context, name and namespace are used).
        msg_type: the pose message class.
        topic: the pose topic (resolved like the parent's own topics).
        take_pose: called on the loop's thread with each message's CDR bytes and its rmw
            message info, in the order they came.
    """

    def __init__(self, parent: Node, msg_type, topic: str,
                 take_pose: Callable[[bytes, dict], None]):
        self.node = Node(f"{parent.get_name()}_haptics", namespace=parent.get_namespace(),
                         context=parent.context, start_parameter_services=False)
        #: the pose subscription (raw: CDR bytes); taken by this loop's thread only, as the
        #: loop's node is in no executor
        self.subscription = self.node.create_subscription(msg_type, topic, lambda _: None,
                                                          POSE_QOS, raw=True)
        self._take_pose = take_pose
        self._stop = threading.Event()
        self._wake = GuardCondition(None, None, context=parent.context)
        self._thread = threading.Thread(target=self._run, name="haptic loop", daemon=True)
        self._thread.start()

    @property
    def running(self) -> bool:
        """Whether the loop's thread is taking poses."""
        return self._thread.is_alive()

    def _run(self) -> None:
        context, sub = self.node.context, self.subscription
        wait_set = _rclpy.WaitSet(1, 1, 0, 0, 0, 0, context.handle)
        while not self._stop.is_set() and context.ok():
            wait_set.clear_entities()
            with sub.handle, self._wake.handle:
                wait_set.add_subscription(sub.handle)
                wait_set.add_guard_condition(self._wake.handle)
                wait_set.wait(_WAIT_NS)
            if self._stop.is_set():
                return
            with sub.handle:
                while (taken := sub.handle.take_message(sub.msg_type, True)) is not None:
                    self._take_pose(*taken)

    def close(self) -> None:
        """Stops the thread (after the pose it is answering) and destroys the loop's node."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._wake.trigger()
        self._thread.join()
        self._wake.destroy()
        self.node.destroy_node()
