"""surgical_cut_node: tool poses in; deformed tissue surface, contact wrench, diagnostics out.

Topics, QoS and parameters are listed in README.md ("ROS interface"). Poses arrive raw (CDR
bytes, decoded without building message objects); the pose callback only validates and
queues. Frames run on the wall clock (a timer at ``frame_rate``) or on the poses' own
stamps (``frame_clock: stamps``: the same poses give the same frames, so a replay is exact),
and publish the surface (when it changed) as CDR bytes encoded straight from arrays, on
the output thread (``surface_output``) while the next frame simulates. Every kernel is
compiled (or loaded from the kernel cache) before the node reports ready: no frame compiles.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from array import array
from collections import defaultdict
from pathlib import Path
from typing import Callable

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TransformStamped, WrenchStamped
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.node import Node
from rclpy.serialization import serialize_message
from shape_msgs.msg import Mesh
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from msg_adapters import (POSE_DECODERS, DiagnosticStatus, LossCounter, PoseValidator,
                          decode_wrench_force, encode_diagnostics)
from surgical_cut import Simulation, default_scene_path, load_scene
from surgical_cut.devices import DEVICES_HELP
from surgical_cut.haptics import DEFAULT_MAX_STIFFNESS, RENDER_MODES
from surgical_cut.simulation import STAGES, WORKSPACE_RADIUS_M
from surgical_cut.stamp_frames import StampFrames
from surgical_cut.timing import summarize
from surgical_cut.transforms import RigidTransform
from surgical_cut.viewers import FoxgloveView
from surgical_cut.viewers.style import CUT_RGBA, TISSUE_RGBA, blade_segment, tool_state

from .bag import BagWriter
from .console import run_node
from .haptic_process import HapticEndpoints, HapticProcess
from .wrench_server import WrenchConfig, WrenchServer
from .qos import DIAGNOSTICS_QOS, POSE_QOS, SURFACE_QOS, TOOL_QOS, WRENCH_QOS
from .surface_output import SurfaceFrame, SurfaceOutput
from .take import NeverExecuted, SerializedTaker, TakeWaitable, gid_text
from .tool_markers import force_marker, status_text, tool_markers

#: Stages in order: the simulation's, then the output thread's (per surface published), then
#: the whole frame (the simulation's stages and the frame's own work, not the output's).
#: ``wrench``: from a pose's arrival (the middleware's reception stamp) to its wrench's
#: publication, in the haptic process (or the node's thread, ``haptic_process: false``).
FRAME_STAGES = STAGES + ("encode", "publish", "frame", "wrench")
POSE_TYPES = {"PoseStamped": PoseStamped, "TransformStamped": TransformStamped}
FRAME_CLOCKS = ("wall", "stamps")
#: How often the node looks for complete frames when they run on the poses' stamps [s].
STAMPS_POLL_S = 0.005
#: On the stamps clock, the last frame of a stream runs after this many stale_timeouts of
#: silence.
STAMPS_END_FACTOR = 4.0
#: Longest run of stamps frames in one timer callback [s].
STAMPS_BATCH_S = 0.5
#: Most poses waiting for frames (a minute of a 1 kHz stream); beyond, a pose is rejected
#: and counted as ``queue_full`` (frames that fall that far behind never catch up).
MAX_QUEUED_POSES = 60_000
#: Most publishers of the pose topic the diagnostics list, one by one (the latest to appear).
LISTED_POSE_PUBLISHERS = 8
#: The haptic process's real-time priority (SCHED_FIFO), as ros2_control's controller
#: manager takes for its loop: above a normal process, below the kernel's own threads.
DEFAULT_HAPTIC_PRIORITY = 50
REJECT_QUEUE_FULL = "queue_full"
IDENTITY = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]


class ParameterValueError(ValueError):
    """A node parameter with a value the node cannot use; the message says why."""


def _number(name: str, low: float, high: float, low_included: bool = False):
    """Check of a number parameter in (low, high] (or [low, high]); integers are accepted
    (``-p rate:=30``)."""
    def check(value) -> str | None:
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value) or not (low <= value if low_included
                                                    else low < value) or not value <= high:
            return (f"{name} must be a number in {'[' if low_included else '('}{low:g}, "
                    f"{high:g}], got {value!r}")
        return None
    return check


def _wrench_rate(value) -> str | None:
    """0 (a wrench per pose) or a rate in [0.001, 10000] Hz."""
    if value == 0 and not isinstance(value, bool):
        return None
    problem = _number("wrench_rate", 0.001, 10000.0, low_included=True)(value)
    return problem and f"{problem}, or 0 (one per accepted pose)"


def _integer(name: str, low: int, high: int):
    def check(value) -> str | None:
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            return f"{name} must be an integer in [{low}, {high}], got {value!r}"
        return None
    return check


def _boolean(name: str):
    def check(value) -> str | None:
        if not isinstance(value, bool):
            return f"{name} must be true or false, got {value!r}"
        return None
    return check


def _choice(name: str, choices):
    def check(value) -> str | None:
        if value not in choices:
            return f"{name} must be one of {', '.join(choices)}, got {value!r}"
        return None
    return check


def _check_transform(value) -> str | None:
    try:
        RigidTransform(value[:3], value[3:])
    except (TypeError, ValueError) as exc:
        return f"pose_frame_transform must be [x, y, z, qx, qy, qz, qw]: {exc}"
    return None


def _text(name: str):
    def check(value) -> str | None:
        if not isinstance(value, str) or not value.strip():
            return f"{name} must be a non-empty string, got {value!r}"
        return None
    return check


def _optional_text(name: str):
    def check(value) -> str | None:
        return None if isinstance(value, str) else f"{name} must be a string, got {value!r}"
    return check


def _check_port(value) -> str | None:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 65535:
        return f"foxglove_port must be an integer in [0, 65535] (0: off), got {value!r}"
    return None


def _check_device(value) -> str | None:
    if value in ("auto", "cpu") or (isinstance(value, str) and value.startswith("cuda:")
                                   and value[5:].isdigit()):
        return None
    return f"device must be {DEVICES_HELP}, got {value!r}"


class SurgicalCutNode(Node):
    """The simulation node. Raises SceneError or ParameterValueError for unusable settings.

    ``stopwatch``: the monotonic clock [s] the node times its frames, its diagnostics'
    windows and the stream's silence with (``time.perf_counter``); a test hook, so that tests
    of what depends on time (the budget warning, a stale stream) run on a clock they drive.
    Other keyword arguments go to ``rclpy.node.Node``.
    """

    def __init__(self, stopwatch: Callable[[], float] = time.perf_counter, **kwargs):
        super().__init__("surgical_cut", **kwargs)
        self._stopwatch = stopwatch
        string = ParameterType.PARAMETER_STRING
        # name, default, read-only, description, check; numbers take ints or floats
        params = [
            ("scene", str(default_scene_path()), True, "Scene YAML file", _text("scene")),
            ("device", "auto", True, f"Warp device: {DEVICES_HELP}", _check_device),
            ("frame_rate", 60.0, False, "Simulation frames per second [Hz], in [0.001, 1000]",
             _number("frame_rate", 0.001, 1000.0, low_included=True)),
            ("surface_rate", 0.0, False,
             "Most surfaces sent a second [Hz], in [0, 1000], the newest each time; 0: every "
             "frame's, as fast as the transport takes them (the frames never wait for it)",
             _number("surface_rate", 0.0, 1000.0, low_included=True)),
            ("frame_id", "tissue", True, "Frame of the tissue, its surface and the tool poses",
             _text("frame_id")),
            ("pose_topic", "tool/measured_cp", True, "Tool pose input (PoseStamped)",
             _text("pose_topic")),
            ("surface_topic", "tissue/surface", True, "Surface Marker output",
             _text("surface_topic")),
            ("mesh_topic", "tissue/mesh", True, "Surface shape_msgs/Mesh output",
             _text("mesh_topic")),
            ("tool_markers_topic", "tool/markers", True,
             "The tool as the node sees it (visualization_msgs/MarkerArray)",
             _text("tool_markers_topic")),
            ("force_topic", "tool/force", True,
             "The contact force as an arrow at the blade tip (visualization_msgs/Marker)",
             _text("force_topic")),
            ("quaternion_tolerance", 0.01, True,
             "Largest accepted | |q| - 1 |, in (0, 1]; closer quaternions are normalised",
             _number("quaternion_tolerance", 0.0, 1.0)),
            ("diagnostics_period", 1.0, True, "Seconds between /diagnostics messages, in (0, 60]",
             _number("diagnostics_period", 0.0, 60.0)),
            ("summary_file", "", True,
             "If set, a JSON timing summary of the whole run is written there at shutdown",
             _optional_text("summary_file")),
            ("pose_type", "PoseStamped", True,
             "Pose input message: PoseStamped, or TransformStamped (older CRTK drivers)",
             _choice("pose_type", tuple(POSE_TYPES))),
            ("pose_frame_id", "", True,
             "Frame the poses are in ('' for frame_id); poses in other frames are rejected",
             _optional_text("pose_frame_id")),
            ("pose_frame_transform", IDENTITY, True,
             "Pose of pose_frame_id in frame_id: x y z [m], qx qy qz qw", _check_transform),
            ("stale_timeout", 0.25, True,
             "Seconds without a pose after which the stream is stale and the tool held",
             _number("stale_timeout", 0.001, 60.0, low_included=True)),
            ("wrench_topic", "tool/servo_cf", True, "Contact wrench output (WrenchStamped)",
             _text("wrench_topic")),
            ("wrench_rate", 0.0, True,
             "Wrenches per second [Hz], in [0, 10000]; 0: one per accepted pose",
             _wrench_rate),
            ("haptic_mode", "local", True,
             "local: each pose's wrench from the frame's local contact model and the force "
             "of cutting; hold: the frame's force until the next frame",
             _choice("haptic_mode", RENDER_MODES)),
            ("haptic_process", True, True,
             "Answer poses with wrenches in a process of the node's own, at once whatever a "
             "frame does (false: in the node's thread, as the frames take the poses)",
             _boolean("haptic_process")),
            ("frame_niceness", 0, True,
             "Niceness added to the node's main thread (its frames and pose intake), [0, 19]: "
             "the haptic process, a device's driver and the viewers get the CPU first",
             _integer("frame_niceness", 0, 19)),
            ("haptic_priority", DEFAULT_HAPTIC_PRIORITY, True,
             "Real-time priority (SCHED_FIFO) of the haptic process, [0, 99]; 0: a normal "
             "process. Needs an rtprio limit or CAP_SYS_NICE; where refused, the process "
             "runs without it and a warning says so",
             _integer("haptic_priority", 0, 99)),
            ("haptic_max_stiffness", DEFAULT_MAX_STIFFNESS, True,
             "Stiffest contact and cutting spring rendered [N/m], in (0, 1e6]: what the "
             "device renders stably at its rate", _number("haptic_max_stiffness", 0.0, 1e6)),
            ("frame_clock", "wall", True,
             "wall: frames at frame_rate of wall time; stamps: frames of 1/frame_rate of the "
             "poses' stamps (exact replays)", _choice("frame_clock", FRAME_CLOCKS)),
            ("foxglove_port", 0, True,
             "Port of a Foxglove WebSocket server showing tissue, tool, force and timings "
             "(needs foxglove-sdk); 0: none", _check_port),
            ("foxglove_host", "127.0.0.1", True,
             "Address the Foxglove server binds (0.0.0.0: every interface)",
             _text("foxglove_host")),
            ("record_bag", "", True,
             "If set, the node's inputs and outputs are recorded into this new bag folder",
             _optional_text("record_bag")),
        ]
        self._checks = {}
        for name, default, read_only, text, check in params:
            dynamic = not isinstance(default, str)  # numbers: ints or floats; the transform
            self.declare_parameter(name, default, ParameterDescriptor(
                name=name, description=text, read_only=read_only,
                type=ParameterType.PARAMETER_NOT_SET if dynamic else string,
                dynamic_typing=dynamic))
            self._checks[name] = check
        p = {name: self.get_parameter(name).value for name in self._checks}
        for name, check in self._checks.items():
            problem = check(p[name])
            if problem:
                raise ParameterValueError(problem)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self.frame_id = p["frame_id"]
        self.scene = load_scene(p["scene"])
        #: the scene file's bytes as last read: ``~/reset`` rebuilds the tissue if they changed
        self._scene_bytes = Path(self.scene.source).read_bytes()
        started = self._stopwatch()
        try:
            self.sim = Simulation(self.scene, device=p["device"])
        except ValueError as exc:
            raise ParameterValueError(str(exc)) from None
        self.pose_frame_id = p["pose_frame_id"] or self.frame_id
        transform = RigidTransform(p["pose_frame_transform"][:3], p["pose_frame_transform"][3:])
        if self.pose_frame_id == self.frame_id and not transform.is_identity:
            raise ParameterValueError(
                "pose_frame_transform is set but pose_frame_id is the tissue's frame "
                f"{self.frame_id!r}: name the frame the transform comes from")
        self.pose_frame = None if transform.is_identity else transform
        self.pose_type = p["pose_type"]
        self._decode = POSE_DECODERS[self.pose_type]
        self.poses = PoseValidator(float(p["quaternion_tolerance"]), self.pose_frame_id,
                                   self._reaches)
        self.lost = LossCounter()
        self.summary_file = p["summary_file"]
        self.stale_timeout = float(p["stale_timeout"])
        self.frame_clock = p["frame_clock"]

        self.surface_pub = self.create_publisher(Marker, p["surface_topic"], SURFACE_QOS)
        self.mesh_pub = self.create_publisher(Mesh, p["mesh_topic"], SURFACE_QOS)
        self.wrench_pub = self.create_publisher(WrenchStamped, p["wrench_topic"], WRENCH_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
        self.tool_pub = self.create_publisher(MarkerArray, p["tool_markers_topic"], TOOL_QOS)
        self.force_pub = self.create_publisher(Marker, p["force_topic"], TOOL_QOS)
        # poses are taken with their publisher's GID (take.py), by the executor through a
        # waitable and between frames by _drain_poses: nothing takes them without it
        self._pose_sub = self.create_subscription(POSE_TYPES[self.pose_type], p["pose_topic"],
                                                  self.take_pose, POSE_QOS, raw=True,
                                                  callback_group=NeverExecuted())
        self._pose_taker = SerializedTaker(self._pose_sub)
        self._pose_waitable = TakeWaitable(self._pose_taker, self.take_pose,
                                           self.default_callback_group, self._count_burst)
        self.add_waitable(self._pose_waitable)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.pose_topic = self._pose_sub.topic_name
        self.bag = self._open_bag(p) if p["record_bag"] else None

        self.frame_rate = float(p["frame_rate"])
        self._frames = StampFrames(self._period_ns(), max_gap_ns=int(self.stale_timeout * 1e9))
        self._frame_timer = self._create_frame_timer()
        self.wrench_rate = float(p["wrench_rate"])
        #: the timer that sends the latest wrench at ``wrench_rate`` when the node answers
        #: poses itself (None: one per pose, or the haptic process keeps the rate)
        self.wrench_timer = self.create_timer(1.0 / self.wrench_rate,
                                              self._publish_latest_wrench) \
            if self.wrench_rate > 0 and not p["haptic_process"] else None
        self.create_timer(float(p["diagnostics_period"]), self.publish_diagnostics)
        self._last_pose_ns: int | None = None  # stamp of the newest accepted pose
        self._surface_stamp_ns: int | None = None  # ... of those the simulation has taken
        self._last_pose_wall = None  # monotonic time the newest accepted pose came
        self.stale = False
        self.stale_events = self.bursts = self.wrenches = 0
        self.queue_full = 0  # poses rejected because MAX_QUEUED_POSES were waiting
        self._pose_publishers = 0  # publishers matched on the pose topic, as of the last frame
        self.first_cut_frame_s: float | None = None  # the first frame that cut [s]

        self._window: dict[str, list[float]] = defaultdict(list)  # since the last diagnostics
        self._window_start = self._stopwatch()
        self._window_frames = self._window_missed = self._window_poses = 0
        self._run: dict[str, array] = defaultdict(lambda: array("d"))  # whole run, for the summary
        self._run_start = self._stopwatch()
        self.frames = 0
        self._cut_totals = {"cut_edges": 0, "cut_edges_already_cut": 0}
        #: seconds from the node's start to ready, and of those the kernels' compile or load
        self.startup_s = self._stopwatch() - started
        self.get_logger().info(
            f"ready in {self.startup_s:.1f} s (kernels {self.sim.kernels_s:.1f} s): scene "
            f"{self.scene.source} on {self.sim.device}, {len(self.sim.surface()[1])} "
            f"surface triangles, {self.frame_rate:g} frames/s; poses on "
            f"{self.pose_topic}")
        self.foxglove = None
        if p["foxglove_port"]:
            try:
                self.foxglove = FoxgloveView(port=p["foxglove_port"], host=p["foxglove_host"],
                                             frame_id=self.frame_id)
            except RuntimeError as exc:  # no SDK, or the port is taken
                raise ParameterValueError(f"foxglove_port: {exc}") from None
            self.foxglove.show_surface(*self.sim.surface(), self.sim.cut_walls())  # rest shape
            self.get_logger().info(f"Foxglove view on {self.foxglove.url}")
        self.output = SurfaceOutput(
            lambda data: self._publish(self.surface_pub, data),
            lambda data: self._publish(self.mesh_pub, data), self.frame_id, TISSUE_RGBA,
            CUT_RGBA, lambda exc: self.get_logger().error(f"publishing the surface: {exc!r}"))
        self.output.set_rate(float(p["surface_rate"]))
        self._window_skipped = 0  # output.skipped at the window's start
        self._window_published = 0  # output.published at the window's start
        self.publish_surface()  # the rest shape, for whoever joins before the first frame
        self._force = np.zeros(3)  # the force of the newest wrench, tissue frame [N]
        self._answers = self._start_answers(p)
        if p["frame_niceness"]:  # after the haptic process started: it keeps its own
            os.nice(int(p["frame_niceness"]))

    # -- parameters --------------------------------------------------------------------------

    def _validate_parameters(self, params) -> SetParametersResult:
        for param in params:
            check = self._checks.get(param.name)
            problem = check(param.value) if check else None
            if problem:
                return SetParametersResult(successful=False, reason=problem)
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params) -> None:
        for param in params:
            if param.name == "surface_rate":
                self.output.set_rate(float(param.value))
            if param.name == "frame_rate":
                self.frame_rate = float(param.value)
                self._frame_timer.cancel()
                self.destroy_timer(self._frame_timer)
                self._frames.close()  # the open frame ends at the old period; a new grid
                self._frames.period_ns = self._period_ns()
                self._frame_timer = self._create_frame_timer()

    def _period_ns(self) -> int:
        return int(round(1e9 / self.frame_rate))

    def _create_frame_timer(self):
        period = 1.0 / self.frame_rate if self.frame_clock == "wall" else \
            min(STAMPS_POLL_S, 1.0 / self.frame_rate)
        return self.create_timer(period, self.run_frames)

    def _open_bag(self, p) -> BagWriter:
        """The node's own session bag: every pose message it received (as it came, rejected
        ones too, so a replay meets the same input) and everything it published."""
        try:
            bag = BagWriter(p["record_bag"], on_error=self.get_logger().error)
        except ValueError as exc:
            raise ParameterValueError(f"record_bag: {exc}") from None
        bag.add_topic(self.pose_topic, f"geometry_msgs/msg/{self.pose_type}", [POSE_QOS])
        for pub, msgtype, qos in [
                (self.surface_pub, "visualization_msgs/msg/Marker", SURFACE_QOS),
                (self.mesh_pub, "shape_msgs/msg/Mesh", SURFACE_QOS),
                (self.wrench_pub, "geometry_msgs/msg/WrenchStamped", WRENCH_QOS),
                (self.diag_pub, "diagnostic_msgs/msg/DiagnosticArray", DIAGNOSTICS_QOS),
                (self.tool_pub, "visualization_msgs/msg/MarkerArray", TOOL_QOS),
                (self.force_pub, "visualization_msgs/msg/Marker", TOOL_QOS)]:
            bag.add_topic(pub.topic_name, msgtype, [qos])
        return bag

    def _publish(self, publisher, data: bytes) -> None:
        publisher.publish(data)
        if self.bag is not None:
            self.bag.write(publisher.topic_name, self.get_clock().now().nanoseconds, data)

    # -- callbacks ---------------------------------------------------------------------------

    def take_pose(self, data: bytes, info: dict) -> None:
        """One pose message as it came (CDR bytes) with its rmw message info
        (``publication_sequence_number``, ``received_timestamp`` [ns] and ``publisher_gid``,
        as ``take.SerializedTaker`` gives them; any may be missing): what the pose
        subscription hands the node. It validates, counts (per publisher) and queues the
        pose; with ``haptic_process: false`` it also answers it with its wrench (else the
        haptic process has answered it already). Tests feed the node through it without DDS:
        an info without a GID is one anonymous publisher's, whose numbers are not counted
        while several publishers are matched (they would interleave)."""
        if self.bag is not None:
            self.bag.write(self.pose_topic, self.get_clock().now().nanoseconds, data)
        publisher = info.get("publisher_gid")
        number = info.get("publication_sequence_number")
        if publisher is None and self._pose_publishers > 1:
            number = None  # whose it is is unknown: the publishers' numbers interleave
        waiting = self.sim.queued_poses if self.frame_clock == "wall" else self._frames.poses
        full = waiting >= MAX_QUEUED_POSES  # before the validator: counted once, as this
        msg = None if full else self.poses.decode(data, self._decode)
        sample = None if msg is None else self.poses.check(msg)
        self.lost.receive(number, publisher, None if msg is None else msg.stamp_ns,
                          info.get("received_timestamp"), accepted=sample is not None)
        self.queue_full += full
        if sample is None:
            return
        if self.pose_frame is not None:
            position, quat = self.pose_frame.apply(sample.position, sample.quat_xyzw)
            sample = sample._replace(position=position, quat_xyzw=quat)

        self._last_pose_ns = sample.stamp_ns
        self._last_pose_wall = self._stopwatch()
        if self.stale:
            self.stale = False
            self.get_logger().info("tool stream is live again")
        if self.frame_clock == "wall":
            self.sim.push_tool_pose(sample.stamp_s, sample.position, sample.quat_xyzw)
        else:
            self._frames.push(sample.stamp_ns, sample)
        self._window_poses += 1
        if isinstance(self._answers, WrenchServer):
            answer = self._answers.answer(data)  # with a wrench_rate, the timer sends it
            if answer is not None and self.wrench_rate == 0:
                received = info.get("received_timestamp")
                self._take_answers([answer + ((time.time_ns() - received) * 1e-9
                                              if received else None,)], publish=True)

    def _reaches(self, position: np.ndarray) -> bool:
        """Whether a pose's position [m], in the poses' frame, is within the simulation's
        reach (``Simulation.reaches``)."""
        if self.pose_frame is not None:
            position = self.pose_frame.apply(position, np.array([0.0, 0.0, 0.0, 1.0]))[0]
        return self.sim.reaches(position)

    def _start_answers(self, p) -> HapticProcess | WrenchServer:
        """What answers poses with wrenches: the haptic process (``haptic_process``), or
        a ``WrenchServer`` in the node's own thread."""
        config = WrenchConfig(self.pose_type, self.pose_frame_id,
                              tuple(float(v) for v in p["pose_frame_transform"]),
                              float(p["quaternion_tolerance"]), p["haptic_mode"],
                              1.0 / self.frame_rate, float(p["haptic_max_stiffness"]),
                              tuple(float(v) for v in self.sim.workspace_center),
                              WORKSPACE_RADIUS_M)
        if not p["haptic_process"]:
            return WrenchServer(config)
        endpoints = HapticEndpoints(f"{self.get_name()}_haptics", self.get_namespace(),
                                    self.pose_topic, self.wrench_pub.topic_name,
                                    self.context.get_domain_id(), self.wrench_rate,
                                    int(p["haptic_priority"]))
        try:
            process = HapticProcess(config, endpoints)
        except RuntimeError as exc:
            raise ParameterValueError(f"haptic_process: {exc}") from None
        if process.warning is not None:
            self.get_logger().warning(process.warning)
        return process

    def _publish_latest_wrench(self) -> None:
        """The newest pose's wrench again (``wrench_rate`` > 0, in the node's thread)."""
        if (answer := self._answers.latest()) is not None:
            self._take_answers([answer + (None,)], publish=True)

    def _take_answers(self, answers, publish: bool = False) -> None:
        """Wrench answers (stamp [ns], CDR bytes, seconds from the pose's reception or None)
        counted, timed, recorded in the bag (and published, when the node answers itself);
        the newest one's force is what the tool's force marker shows."""
        for stamp_ns, data, late in answers:
            if publish:
                self.wrench_pub.publish(data)
            if self.bag is not None:
                self.bag.write(self.wrench_pub.topic_name, self.get_clock().now().nanoseconds,
                               data)
            if late is not None:
                self._record({"wrench": late})
        if answers:
            self.wrenches += len(answers)
            force = decode_wrench_force(answers[-1][1])[2]
            self._force = force if self.pose_frame is None else self.pose_frame.rotation @ force

    def _on_reset(self, request, response):
        """``~/reset``: the tissue back to its rest shape. The scene file is read again: if
        it changed since it was last read, the simulation (and the haptic process, whose
        workspace follows the tissue) is built anew from it; a file that no longer loads
        resets nothing and says why."""
        try:
            changed = self._reload_scene()
        except Exception as exc:  # noqa: BLE001 - a bad file or a failed build: reported
            response.success = False
            response.message = (f"nothing reset: the scene file {self.scene.source} could "
                                f"not be loaded or built ({exc})")
            self.get_logger().error(response.message)
            return response
        if not changed:
            self.sim.reset()
        self.poses.restart()
        self._frames.restart()
        self._answers.reset()
        self._surface_stamp_ns = None
        response.success = True
        response.message = (f"tissue rebuilt from the changed scene file {self.scene.source}"
                            if changed else "tissue reset to its rest shape")
        self.get_logger().info(response.message)
        if changed:
            self.publish_surface()
        return response

    def _reload_scene(self) -> bool:
        """Reads the scene file again; when its bytes changed, builds the simulation and the
        haptic answers from it and returns True (False: unchanged, nothing built). Raises
        what ``load_scene`` or ``Simulation`` raise for a file they cannot use."""
        text = Path(self.scene.source).read_bytes()
        if text == self._scene_bytes:
            return False
        scene = load_scene(self.scene.source)
        sim = Simulation(scene, device=self.sim.device)  # a failure here changes nothing
        p = {name: self.get_parameter(name).value for name in self._checks}
        if isinstance(self._answers, HapticProcess):
            self._answers.close()  # its last answers counted and recorded
            self._take_answers(self._answers.take_answers())
        old = self.scene, self.sim
        self.scene, self.sim = scene, sim
        try:
            self._answers = self._start_answers(p)
        except Exception:
            self.scene, self.sim = old  # the tissue as it was, answered as before
            self._answers = self._start_answers(p)
            raise
        self._scene_bytes = text
        return True

    def _drain_poses(self) -> None:
        """Takes every pose waiting in the subscription's queue. The executor takes them as
        they come, but not while a frame runs: a frame takes those that came before it, and
        the stamps clock's frames take new ones between them, or a run of long frames would
        overflow the queue. A full queue counts as a burst (poses may have been lost:
        ``lost`` counts them)."""
        n = 0
        while (taken := self._pose_taker.take()) is not None:
            self.take_pose(*taken)
            n += 1
        self._count_burst(n)

    def _count_burst(self, taken: int) -> None:
        """``taken`` poses came out of the subscription at once: a full queue's worth is a
        burst (the middleware may have dropped the newest)."""
        self.bursts += taken >= POSE_QOS.depth

    def _check_stale(self) -> None:
        """A stream silent for ``stale_timeout`` is stale: the tool is held where it was
        (the simulation gets no new pose). On the stamps clock, the frame that waits for
        more poses runs once the stream has been silent for ``STAMPS_END_FACTOR`` times
        longer: a pause that short must not end a frame, or a replay without the pause
        would cut the stream into other frames (a pause the stamps show, longer than
        ``stale_timeout``, starts a new grid in both)."""
        if self._last_pose_wall is None:
            return
        silent = self._stopwatch() - self._last_pose_wall
        if self._frames.open and silent > STAMPS_END_FACTOR * self.stale_timeout:
            self._frames.close()
        if self.stale or silent <= self.stale_timeout:
            return
        self.stale = True
        self.stale_events += 1
        self.get_logger().warning(f"tool stream stale (no pose for {self.stale_timeout:g} s): "
                                  "the tool is held still")

    def run_frames(self) -> None:
        """The frame timer's callback: the poses waiting in the subscription taken, then one
        frame on the wall clock, or every frame the poses' stamps have completed. Tests
        drive frames through it without a timer."""
        start = self._stopwatch()
        self._pose_publishers = self._pose_sub.get_publisher_count()
        self._drain_poses()
        self._check_stale()
        if self.frame_clock == "wall":
            self._run_frame(start, [])
            return
        # Every complete frame, taking new poses between them (a node slower than the stream
        # would overflow the queue), for at most STAMPS_BATCH_S so that the diagnostics and
        # the reset service still get their turn.
        begin = start
        while (poses := self._frames.next_frame()) is not None:
            for pose in poses:
                self.sim.push_tool_pose(pose.stamp_s, pose.position, pose.quat_xyzw)
            self._run_frame(start, poses)
            self._drain_poses()
            start = self._stopwatch()
            if start - begin > STAMPS_BATCH_S:
                return

    def _run_frame(self, start: float, poses) -> None:
        """One simulation frame of 1 / ``frame_rate`` seconds, then its surface; ``poses``:
        what a stamps frame holds (the wall clock's frames take the simulation's queue)."""
        # the wall clock's frame takes every pose accepted so far
        newest = self._last_pose_ns if self.frame_clock == "wall" else \
            (poses[-1].stamp_ns if poses else None)
        stats = self.sim.step(1.0 / self.frame_rate)
        self._answers.update(self.sim.local_model())
        if isinstance(self._answers, HapticProcess):
            self._take_answers(self._answers.take_answers())
        if newest is not None:
            self._surface_stamp_ns = newest
        timings = dict(stats.timings)
        if stats.cut is not None:
            self._cut_totals["cut_edges"] += stats.cut.new_edges
            self._cut_totals["cut_edges_already_cut"] += stats.cut.already_cut
        if stats.surface_changed:
            self.publish_surface()
        if self.sim.tool_pose is not None and (self.bag is not None or
                                               self.tool_pub.get_subscription_count() or
                                               self.force_pub.get_subscription_count()):
            self._publish_tool(stats)  # built only for a listener or the session bag
        timings["frame"] = self._stopwatch() - start
        if self.foxglove is not None:
            self.foxglove.show_simulation(self.sim, stats, stamp_ns=self._surface_stamp_ns,
                                          timings=timings, force=self._force)
        self.frames += 1
        self._window_frames += 1
        self._window_missed += timings["frame"] > 1.0 / self.frame_rate
        if "cut" in timings and self.first_cut_frame_s is None:
            self.first_cut_frame_s = timings["frame"]
        self._record(timings)

    def _publish_tool(self, stats) -> None:
        """The tool as the last frame left it: blade and capsule coloured by what it did, and
        the force last rendered at its tip (contact and cutting), stamped with the newest
        pose the frame took."""
        pose, tool = self.sim.tool_pose, self.scene.tool
        stamp_ns = self._surface_stamp_ns or 0
        blade = blade_segment(pose, tool.blade_start, tool.blade_end)
        state = tool_state(stats)
        markers = tool_markers(blade, tool.shaft_radius, state, stamp_ns=stamp_ns,
                               frame_id=self.frame_id)
        rate = self._window_frames / max(self._stopwatch() - self._window_start, 1e-9)
        lo, hi = self.scene.bounds
        above = np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), hi[2] + 0.01])
        markers.markers.append(status_text(f"{rate:.0f} of {self.frame_rate:g} frames/s, tool "
                                           f"{state}", above, stamp_ns=stamp_ns,
                                           frame_id=self.frame_id))
        self._publish(self.tool_pub, serialize_message(markers))
        self._publish(self.force_pub, serialize_message(force_marker(
            pose.position, self._force, stamp_ns=stamp_ns,
            frame_id=self.frame_id)))

    def _record(self, timings: dict) -> None:
        """Stage timings [s] into the diagnostics' window and the run's summary."""
        for stage, seconds in timings.items():
            self._window[stage].append(seconds)
            if self.summary_file:
                self._run[stage].append(seconds)

    def _record_output(self) -> None:
        """The output thread's timings of the surfaces sent since (diagnostics, shutdown)."""
        for encode, publish in self.output.take_timings():
            self._record({"encode": encode, "publish": publish})

    def publish_surface(self) -> None:
        """Hands the surface to the output thread, stamped with the newest pose it includes
        (the node's clock before any)."""
        vertices, triangles = self.sim.surface()
        stamp_ns = self._surface_stamp_ns if self._surface_stamp_ns is not None else \
            self.get_clock().now().nanoseconds
        self.output.submit(SurfaceFrame(vertices, triangles, self.sim.cut_walls(), stamp_ns))

    # -- diagnostics -------------------------------------------------------------------------

    def diagnostic_status(self) -> DiagnosticStatus:
        """The status of the frames (and the surfaces sent) since the last diagnostics; WARN
        when a frame missed its budget, a surface was replaced before it went out or the
        stream is stale."""
        self._record_output()
        elapsed = max(self._stopwatch() - self._window_start, 1e-9)
        budget_ms = 1e3 / self.frame_rate
        sim = self.sim.status()
        values = [
            ("device", sim.device),
            ("frame_rate_target_hz", f"{self.frame_rate:g}"),
            ("frame_rate_hz", f"{self._window_frames / elapsed:.1f}"),
            ("pose_rate_hz", f"{self._window_poses / elapsed:.1f}"),
            ("frames_over_budget", str(self._window_missed)),
            ("phyxels", str(sim.phyxels)),
            ("triangles", str(sim.triangles)),
            ("nonmanifold_centres", str(sim.nonmanifold_centres)),
            ("poses_accepted", str(self.poses.accepted)),
            ("pose_publishers", str(self._pose_publishers)),
            ("pose_type", self.pose_type),
            ("frame_clock", self.frame_clock),
            ("stream", self.stream_state),
            ("frames_queued", str(len(self._frames) + self._frames.open)),
            ("poses_queued", str(sim.queued_poses + self._frames.poses)),
            ("surfaces_queued", str(self.output.queued)),
            ("surfaces_skipped", str(self.output.skipped)),
            ("surfaces_thinned", str(self.output.thinned)),
            ("surface_rate_hz", f"{(self.output.published - self._window_published) / elapsed:.1f}"),
            ("stale_events", str(self.stale_events)),
            ("poses_lost", str(self.lost.lost)),
            ("startup_s", f"{self.startup_s:.2f}"),
            ("kernels_s", f"{sim.kernels_s:.2f}"),
            ("bursts", str(self.bursts)),
            ("wrenches_published", str(self.wrenches)),
            ("bonds_severed", str(sim.bonds_severed)),
            ("bonds_torn", str(sim.bonds_torn)),
            ("pieces", str(sim.pieces)),
            ("rigid_pieces", str(sim.rigid_pieces)),
            ("parked_pieces", str(sim.parked_pieces)),
            ("softened_phyxels", str(sim.softened_phyxels)),
            ("integrator", sim.integrator),
            ("substep_ms", f"{1e3 * sim.substep_s:.4f}"),
        ]
        values += [(k, str(v)) for k, v in self._cut_totals.items()]
        values += [(f"poses_rejected_{reason}", str(n)) for reason, n in
                   sorted(self.rejected.items())]
        values += self._publisher_values()
        if self.bag is not None:
            values += [("bag_messages_written", str(sum(self.bag.counts.values()))),
                       ("bag_messages_flushed", str(sum(self.bag.flushed_counts.values()))),
                       ("bag_messages_dropped", str(self.bag.dropped))]
            if self.bag.error is not None:
                values.append(("bag_error", self.bag.error))
        for stage, s in self._summarize(self._window).items():
            values += [(f"{stage}_ms_{k[:-3]}", f"{s[k]:.3f}")
                       for k in ("median_ms", "p95_ms", "p99_ms", "max_ms")]
        if self._window_missed:
            level, message = 1, (f"{self._window_missed} of {self._window_frames} frames over "
                                 f"the {budget_ms:.1f} ms budget")
        else:
            level, message = 0, f"{self._window_frames} frames within the {budget_ms:.1f} ms budget"
        skipped = self.output.skipped - self._window_skipped
        if skipped:
            level, message = 1, (f"{message}; {skipped} surfaces replaced before they went "
                                 "out (the transport takes fewer than the frames make: a "
                                 "surface_rate below surface_rate_hz sends them evenly)")
        if self._pose_publishers > 1:
            level, message = 1, (f"{self._pose_publishers} publishers on the pose topic: the "
                                 f"poses of all are simulated (each one's counts: "
                                 f"pose_publisher_*); {message}")
        if self.stale:
            level, message = 1, f"tool stream stale: tool held; {message}"
        if isinstance(self._answers, HapticProcess) and not self._answers.alive:
            level, message = 2, f"the haptic process has stopped: no wrenches go out; {message}"
        if self.bag is not None and self.bag.error is not None:
            level, message = 2, (f"session bag not recorded any more (the simulation goes "
                                 f"on): {self.bag.error}; {message}")
        return DiagnosticStatus(level, f"{self.get_name()}: simulation", message,
                                sim.device, tuple(values))

    def _publisher_values(self) -> list[tuple[str, str]]:
        """``pose_publisher_<k>_*``: the counts of each publisher the poses came from (the
        ``LISTED_POSE_PUBLISHERS`` latest to appear), k from 1 in the order they did."""
        values = []
        for k, c in enumerate(self.lost.publishers()[-LISTED_POSE_PUBLISHERS:], 1):
            key = f"pose_publisher_{k}"
            values += [(f"{key}_gid", gid_text(c.publisher)),
                       (f"{key}_received", str(c.received)), (f"{key}_accepted", str(c.accepted)),
                       (f"{key}_lost", str(c.lost)), (f"{key}_before_first", str(c.before_first)),
                       (f"{key}_out_of_order", str(c.out_of_order)),
                       (f"{key}_rate_hz", f"{c.rate_hz:.1f}")]
        return values

    @property
    def rejected(self) -> dict[str, int]:
        """Poses rejected, by reason: the validator's and ``queue_full``."""
        counts = dict(self.poses.rejected)
        if self.queue_full:
            counts[REJECT_QUEUE_FULL] = self.queue_full

        return counts

    @property
    def stream_state(self) -> str:
        """``waiting`` (no pose yet), ``live`` or ``stale`` (silent for ``stale_timeout``)."""
        return "waiting" if self._last_pose_wall is None else "stale" if self.stale else "live"

    def publish_diagnostics(self) -> None:
        """Publishes the status of the window since the last diagnostics, and starts a new
        window (the diagnostics timer's callback)."""
        self._publish(self.diag_pub, encode_diagnostics(
            [self.diagnostic_status()], stamp_ns=self.get_clock().now().nanoseconds))
        self._window.clear()
        self._window_start = self._stopwatch()
        self._window_frames = self._window_missed = self._window_poses = 0
        self._window_skipped = self.output.skipped
        self._window_published = self.output.published

    @staticmethod
    def _summarize(samples) -> dict:
        return summarize({stage: samples[stage] for stage in FRAME_STAGES if stage in samples})

    def timing_summary(self) -> dict:
        """The whole run: per-stage median/p95/max [ms], frame and pose counts, device."""
        duration = self._stopwatch() - self._run_start
        return {
            "scene": self.scene.source,
            "device": self.sim.device,
            "frame_rate_target_hz": self.frame_rate,
            "frames": self.frames,
            "duration_s": duration,
            "frame_rate_hz": self.frames / duration if duration > 0 else 0.0,
            "poses_accepted": self.poses.accepted,
            "poses_rejected": self.rejected,
            "poses_lost": self.lost.lost,
            "pose_publishers": [dict(c._asdict(), publisher=gid_text(c.publisher))
                                for c in self.lost.publishers()],
            "startup_s": self.startup_s,
            "kernels_s": self.sim.kernels_s,
            "first_cutting_frame_ms": None if self.first_cut_frame_s is None else
            1e3 * self.first_cut_frame_s,
            "triangles": int(len(self.sim.surface()[1])),
            "phyxels": self.sim.phyxel_count,
            "stages": self._summarize(self._run),
        }

    def close(self) -> None:
        """At shutdown: the haptic process stopped (its last answers counted and recorded),
        the last surface out, the timing summary (if asked for) and the session bag,
        finished."""
        if isinstance(self._answers, HapticProcess):
            self._answers.close()
            self._take_answers(self._answers.take_answers())
        self.output.close()
        self._record_output()
        if self.summary_file:
            path = Path(self.summary_file)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(self.timing_summary(), indent=2) + "\n")
        if self.bag is not None:
            self.bag.close()
        if self.foxglove is not None:
            self.foxglove.close()

    def destroy_node(self) -> None:
        if isinstance(self._answers, HapticProcess):
            self._answers.close()
        self.output.close()
        if self.foxglove is not None:
            self.foxglove.close()
        # out of the executors' sight before its subscription goes (an executor that still
        # spins other nodes would otherwise wait on a destroyed handle)
        if self._pose_waitable in self.waitables:
            self.remove_waitable(self._pose_waitable)
        super().destroy_node()
        self._pose_taker.close()  # its subscription is gone: nothing takes any more


def main(args=None) -> int:
    """Console script: runs the node until Ctrl-C or SIGTERM; exits 2 for unusable settings."""
    return run_node("surgical_cut_node", SurgicalCutNode, args=args,
                    finish=SurgicalCutNode.close)


if __name__ == "__main__":
    sys.exit(main())
