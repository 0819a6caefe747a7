"""surgical_cut_replay: publishes a bag's tool poses again, so a recorded session drives the node.

Parameters (``--ros-args -p name:=value``): ``bag`` (a rosbag2 folder), ``topic`` (the bag's
pose topic; default the first PoseStamped or TransformStamped topic in it),
``output_topic`` (default the recorded name), ``factor`` (1.0: the original timing; 2.0
twice as fast), ``fast`` (false; true: as fast as the node takes them, in batches of
``batch`` poses, each sent once the node has answered the last one on ``ack_topic``: the
node must answer as it takes them, ``haptic_process:=false``, as its haptic process answers
each pose at once),
``ack_topic`` (``tool/servo_cf``), ``wait_for_subscriber`` [s] (10). Either way it exits
only once the node has answered the last pose on ``ack_topic`` (or ``ACK_TIMEOUT_S`` has
passed), so that a best-effort node still takes the last poses from this process.

The stored CDR bytes are published as they are, so the node meets the same input, bad
poses included. A progress bar on a terminal's stderr counts the poses out. Exits 0 once
every pose is out, 2 for unusable parameters or bag.
"""

from __future__ import annotations

import sys
import time

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node
from tqdm import tqdm

from msg_adapters import POSE_DECODERS

from .answers import Answers
from .bag import message_class, read_messages
from .console import run_node
from .qos import REPLAY_QOS

POSE_TYPES = {f"geometry_msgs/msg/{name}": name for name in POSE_DECODERS}
#: Wait after the subscriber matched before the first pose, so that its side of discovery
#: completes too and the first poses are not dropped [s].
MATCH_SETTLE_S = 0.5
#: How long a fast replay waits for the node to answer a batch's last pose [s]; it goes on
#: after that (the pose may have been one the node rejected, and answered nothing).
ACK_TIMEOUT_S = 2.0


class ReplayNode(Node):
    """Loads the bag's poses; :meth:`run` publishes them."""

    def __init__(self, **kwargs):
        super().__init__("surgical_cut_replay", **kwargs)
        defaults = {"bag": "", "topic": "", "output_topic": "", "factor": 1.0, "fast": False,
                    "batch": 100, "ack_topic": "tool/servo_cf", "wait_for_subscriber": 10.0}
        for name, default in defaults.items():
            kind = {str: ParameterType.PARAMETER_STRING, bool: ParameterType.PARAMETER_BOOL,
                    int: ParameterType.PARAMETER_INTEGER}.get(type(default))
            self.declare_parameter(name, default, ParameterDescriptor(
                name=name, read_only=True, dynamic_typing=kind is None,
                type=ParameterType.PARAMETER_NOT_SET if kind is None else kind))
        p = {name: self.get_parameter(name).value for name in defaults}
        if not p["bag"]:
            raise ValueError("bag must name a rosbag2 folder")
        factor = p["factor"]
        if isinstance(factor, bool) or not isinstance(factor, (int, float)) or not factor > 0:
            raise ValueError(f"factor must be a number > 0, got {factor!r}")
        if int(p["batch"]) < 1:
            raise ValueError(f"batch must be at least 1, got {p['batch']}")
        self.factor, self.fast, self.batch = float(factor), bool(p["fast"]), int(p["batch"])
        self.wait_for_subscriber = float(p["wait_for_subscriber"])

        topics = {}
        for topic, msgtype, stamp, data in read_messages(p["bag"]):
            if msgtype in POSE_TYPES and (not p["topic"] or topic in
                                          (p["topic"], self.resolve_topic_name(p["topic"]))):
                topics.setdefault((topic, msgtype), []).append((stamp, data))
        if not topics:
            raise ValueError(f"bag {p['bag']} has no PoseStamped or TransformStamped "
                             f"messages{' on ' + p['topic'] if p['topic'] else ''}")
        (topic, msgtype), self.messages = next(iter(topics.items()))
        self._decode = POSE_DECODERS[POSE_TYPES[msgtype]]
        self.publisher = self.create_publisher(message_class(msgtype),
                                               p["output_topic"] or topic, REPLAY_QOS)
        self.answers = Answers(self, p["ack_topic"])
        self.published = 0

    def _stamp_ns(self, data: bytes) -> int | None:
        try:
            return self._decode(data).stamp_ns
        except ValueError:
            return None

    def run(self, stopped=lambda: False) -> int:
        """Publishes every pose (or until ``stopped()``); returns how many were published."""
        self.get_logger().info(
            f"{len(self.messages)} poses on {self.publisher.topic_name}, "
            + ("as fast as the node takes them" if self.fast else f"at {self.factor:g}x"))
        deadline = time.monotonic() + self.wait_for_subscriber
        while (self.publisher.get_subscription_count() == 0
               or self.fast and self.answers.answerers() == 0) \
                and time.monotonic() < deadline and not stopped():
            time.sleep(0.01)
        time.sleep(MATCH_SETTLE_S)
        with tqdm(total=len(self.messages), unit="pose", disable=None,
                  desc=f"replaying {self.publisher.topic_name}") as progress:
            if self.fast:
                self._run_fast(stopped, progress)
            else:
                self._run_timed(stopped, progress)
            # a best-effort node acknowledges nothing: stay up until it has the last pose
            if self.answers.answerers():
                self._wait_for_answer(self.messages, stopped)
        self.publisher.wait_for_all_acked(rclpy.duration.Duration(seconds=5.0))
        return self.published

    def _run_timed(self, stopped, progress: tqdm) -> None:
        first, start = self.messages[0][0], time.monotonic()
        for stamp, data in self.messages:
            if stopped():
                return
            delay = start + (stamp - first) * 1e-9 / self.factor - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            self.publisher.publish(data)
            self.published += 1
            progress.update()

    def _run_fast(self, stopped, progress: tqdm) -> None:
        for begin in range(0, len(self.messages), self.batch):
            batch = self.messages[begin:begin + self.batch]
            for _, data in batch:
                self.publisher.publish(data)
            self.published += len(batch)
            progress.update(len(batch))
            self._wait_for_answer(batch, stopped)
            if stopped():
                return

    def _wait_for_answer(self, messages, stopped) -> None:
        """Until the node answered the last decodable pose of ``messages``, at most
        ``ACK_TIMEOUT_S``."""
        last = next((s for s in (self._stamp_ns(d) for _, d in reversed(messages))
                     if s is not None), None)
        if last is not None:
            self.answers.wait_for(last, ACK_TIMEOUT_S, stopped)


def main(args=None) -> int:
    """Console script; exits 0 when every pose is published, 2 for unusable parameters."""
    return run_node("surgical_cut_replay", ReplayNode, ReplayNode.run, args)


if __name__ == "__main__":
    sys.exit(main())
