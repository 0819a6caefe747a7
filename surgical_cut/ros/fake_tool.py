"""surgical_cut_fake_tool: publishes a scripted tool trajectory as PoseStamped, as a haptic
device does.

Parameters (all ``--ros-args -p name:=value``): ``trajectory`` (incision, circle, random),
``rate`` [Hz] (default 1000), ``speed`` [m/s] (0.02), ``depth`` [m] (0.010), ``seed`` (0),
``duration`` [s] (0: the trajectory's own length), ``scene`` (its tissue bounds place the
path), ``frame_id`` ('tissue'), ``topic`` ('tool/measured_cp'), ``wait_for_subscriber`` [s]
(10: the trajectory starts once ``subscribers`` (1) subscribers are matched, such as the node
and a recorder; 0 starts at once, like a real device), ``lead_in`` [s] (1.0: the start pose
is held that long first, while the subscriber's side of DDS discovery completes, so a
scripted test loses no moving poses),
``ack_topic`` ('tool/servo_cf') and ``linger`` [s] (2.0): after the last pose it stays up
until the node has answered that pose on ``ack_topic`` (the node's wrench carries the pose's
stamp), at most ``linger``, so that a best-effort subscriber still takes the last poses
from this process (one that exits at once loses them under load); with nothing publishing
on ``ack_topic`` it stays ``NO_ANSWER_SETTLE_S``. Reliable subscribers' acknowledgements
are waited for too.
It exits 0 once the trajectory is done; poses are published on a wall-clock schedule,
catching up after a stall instead of drifting.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node

from surgical_cut import default_scene_path, load_scene
from surgical_cut.trajectories import TRAJECTORIES, make_trajectory

from .answers import Answers
from .console import run_node
from .qos import FAKE_TOOL_QOS

#: How long the tool stays up after its last pose when nothing answers poses [s].
NO_ANSWER_SETTLE_S = 0.5


class FakeToolNode(Node):
    """Publishes ``trajectory`` at ``rate``; :meth:`run` blocks until it is done."""

    def __init__(self, **kwargs):
        super().__init__("surgical_cut_fake_tool", **kwargs)
        defaults = {"trajectory": "incision", "rate": 1000.0, "speed": 0.02, "depth": 0.010,
                    "seed": 0, "duration": 0.0, "scene": str(default_scene_path()),
                    "frame_id": "tissue", "topic": "tool/measured_cp",
                    "wait_for_subscriber": 10.0, "lead_in": 1.0, "subscribers": 1,
                    "ack_topic": "tool/servo_cf", "linger": 2.0}
        for name, default in defaults.items():
            number = isinstance(default, float)
            self.declare_parameter(name, default, ParameterDescriptor(
                name=name, read_only=True, dynamic_typing=number,
                type=ParameterType.PARAMETER_NOT_SET if number else ParameterType.PARAMETER_STRING
                if isinstance(default, str) else ParameterType.PARAMETER_INTEGER))
        p = {name: self.get_parameter(name).value for name in defaults}
        for name in ("rate", "speed", "depth", "duration", "wait_for_subscriber", "lead_in",
                     "linger"):
            v = p[name]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0 or \
                    (v == 0 and name in ("rate", "speed", "depth")):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if p["trajectory"] not in TRAJECTORIES:
            raise ValueError(f"trajectory must be one of {', '.join(TRAJECTORIES)}, "
                             f"got {p['trajectory']!r}")
        scene = load_scene(p["scene"])
        blade = np.subtract(scene.tool.blade_end, scene.tool.blade_start)
        self.trajectory = make_trajectory(p["trajectory"], scene.bounds, speed=float(p["speed"]),
                                          depth=float(p["depth"]), seed=int(p["seed"]),
                                          blade_length=float(np.linalg.norm(blade)))
        self.rate = float(p["rate"])
        self.duration = float(p["duration"]) or self.trajectory.duration
        self.frame_id = p["frame_id"]
        self.wait_for_subscriber = float(p["wait_for_subscriber"])
        self.subscribers = int(p["subscribers"])
        self.lead_in = float(p["lead_in"])
        self.linger = float(p["linger"])
        self.publisher = self.create_publisher(PoseStamped, p["topic"], FAKE_TOOL_QOS)
        self.answers = Answers(self, p["ack_topic"])
        self.published = 0
        self.last_stamp_ns = -1

    def run(self, stopped=lambda: False) -> int:
        """Publishes until the duration is over (or ``stopped()``); returns the number
        published."""
        self.get_logger().info(
            f"{self.trajectory.name} for {self.duration:.2f} s at {self.rate:g} Hz on "
            f"{self.publisher.topic_name}")
        deadline = time.monotonic() + self.wait_for_subscriber
        while self.publisher.get_subscription_count() < self.subscribers and \
                time.monotonic() < deadline and not stopped():
            time.sleep(0.01)
        period = 1.0 / self.rate
        n_lead = int(self.lead_in * self.rate)
        n_total = n_lead + int(self.duration * self.rate) + 1
        start = time.monotonic()
        msg = PoseStamped()
        msg.header.frame_id = self.frame_id
        while self.published < n_total and rclpy.ok(context=self.context) and not stopped():
            due = min(n_total, int((time.monotonic() - start) / period) + 1)
            k = np.arange(self.published, due)
            positions, quats = self.trajectory.pose(np.maximum(k - n_lead, 0) * period)
            for pos, quat in zip(positions.tolist(), quats.tolist()):
                now = self.get_clock().now()
                msg.header.stamp = now.to_msg()
                self.last_stamp_ns = now.nanoseconds
                o, q = msg.pose.position, msg.pose.orientation
                o.x, o.y, o.z = pos
                q.x, q.y, q.z, q.w = quat
                self.publisher.publish(msg)
            self.published = due
            time.sleep(max(0.0, start + due * period - time.monotonic()))
        if self.published and not stopped():
            self._linger(stopped)
        return self.published

    def _linger(self, stopped) -> None:
        """Stays up until the subscribers have the last pose (see the module's ``linger``)."""
        if self.answers.answerers() == 0:
            time.sleep(NO_ANSWER_SETTLE_S)
        elif not self.answers.wait_for(self.last_stamp_ns, self.linger, stopped):
            self.get_logger().warning(
                f"no answer to the last pose on {self.answers.topic} within {self.linger:g} s "
                "(rejected by the node, or lost)")
        self.publisher.wait_for_all_acked(rclpy.duration.Duration(seconds=self.linger))


def main(args=None) -> int:
    """Console script; exits 0 when the trajectory is done, 2 for unusable parameters."""
    return run_node("surgical_cut_fake_tool", FakeToolNode, FakeToolNode.run, args)


if __name__ == "__main__":
    sys.exit(main())
