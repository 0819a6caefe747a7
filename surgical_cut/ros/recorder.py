"""surgical_cut_record: records topics into a rosbag2 folder (MCAP), as they travelled.

Parameters (``--ros-args -p name:=value``): ``topics`` (string array; default the session's
tool poses, surface, mesh, wrench and diagnostics), ``output`` (the bag folder, which must
not exist; default ``session_<date>_<time>`` in the working directory), ``depth`` (each
subscription's queue, default 10000).

A topic is subscribed once a publisher of it appears, raw (the CDR bytes are written as they
came, never deserialised), with the QoS its publishers offer: reliable when all of them are,
transient local when all of them are (so a latched surface published before the recorder
started is still recorded). Each message is logged at its receive time. Ctrl-C or SIGTERM
takes what is still queued, closes the bag (MCAP summary, ``metadata.yaml``) and exits 0.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

from .bag import BagWriter, message_class
from .console import run_node, spin

DEFAULT_TOPICS = ["tool/measured_cp", "tissue/surface", "tissue/mesh", "tool/servo_cf",
                  "/diagnostics"]
DISCOVERY_PERIOD_S = 0.1


def subscription_qos(offered: list[QoSProfile], depth: int) -> QoSProfile:
    """The QoS that receives everything the publishers offer (as ``ros2 bag record`` picks)."""
    reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


class RecorderNode(Node):
    """Records ``topics`` into ``output``; :meth:`close` finishes the bag."""

    def __init__(self, **kwargs):
        super().__init__("surgical_cut_record", **kwargs)
        self.declare_parameter("topics", DEFAULT_TOPICS, ParameterDescriptor(
            read_only=True, type=ParameterType.PARAMETER_STRING_ARRAY,
            description="Topics to record"))
        self.declare_parameter("output", "", ParameterDescriptor(
            read_only=True, type=ParameterType.PARAMETER_STRING,
            description="Bag folder to create (default session_<date>_<time>)"))
        self.declare_parameter("depth", 10000, ParameterDescriptor(
            read_only=True, type=ParameterType.PARAMETER_INTEGER,
            description="Queue depth of each subscription"))
        topics = list(self.get_parameter("topics").value)
        output = self.get_parameter("output").value or \
            time.strftime("session_%Y%m%d_%H%M%S")
        self.depth = int(self.get_parameter("depth").value)
        if not topics or not all(isinstance(t, str) and t.strip() for t in topics):
            raise ValueError(f"topics must be a non-empty list of topic names, got {topics!r}")
        if self.depth < 1:
            raise ValueError(f"depth must be at least 1, got {self.depth}")
        self.wanted = [self.resolve_topic_name(t) for t in topics]
        self.bag = BagWriter(Path(output))
        self._recording = {}
        self.create_timer(DISCOVERY_PERIOD_S, self._discover)
        self._discover()
        self.get_logger().info(f"recording {', '.join(self.wanted)} into {self.bag.path}")

    def _discover(self) -> None:
        for topic in self.wanted:
            if topic in self._recording:
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            msgtype = publishers[0].topic_type
            offered = [p.qos_profile for p in publishers if p.topic_type == msgtype]
            try:
                cls = message_class(msgtype)
            except ValueError as exc:
                self.get_logger().error(f"{topic}: {exc}; not recorded")
                self._recording[topic] = None
                continue
            self.bag.add_topic(topic, msgtype, offered)
            self._recording[topic] = self.create_subscription(
                cls, topic, lambda data, topic=topic: self._write(topic, data),
                subscription_qos(offered, self.depth), raw=True)
            self.get_logger().info(f"recording {topic} ({msgtype})")

    def _write(self, topic: str, data: bytes) -> None:
        self.bag.write(topic, self.get_clock().now().nanoseconds, data)

    def close(self) -> None:
        """Writes what the subscriptions still hold, then finishes the bag."""
        for topic, sub in self._recording.items():
            if sub is None:
                continue
            with sub.handle:
                while (taken := sub.handle.take_message(sub.msg_type, True)) is not None:
                    self._write(topic, taken[0])
        self.bag.close()
        counts = ", ".join(f"{t}: {n}" for t, n in self.bag.counts.items()) or "nothing"
        self.get_logger().info(f"wrote {self.bag.path} ({counts})")


def main(args=None) -> int:
    """Console script: records until Ctrl-C or SIGTERM; exits 2 for unusable parameters."""
    return run_node("surgical_cut_record", RecorderNode, spin, args, finish=RecorderNode.close)


if __name__ == "__main__":
    sys.exit(main())
