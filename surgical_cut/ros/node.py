"""surgical_cut_node: tool poses in, deformed tissue surface, diagnostics out.

Topics, QoS and parameters are listed in README.md ("ROS interface"). The pose callback only
validates and queues; a timer at ``frame_rate`` steps the simulation and publishes the
surface (when it changed) as CDR bytes encoded straight from arrays.
"""

from __future__ import annotations

import json
import math
import sys
import time
from array import array
from collections import defaultdict
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.node import Node
from shape_msgs.msg import Mesh
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker

from msg_adapters import (DiagnosticStatus, PoseValidator, encode_diagnostics,
                          encode_marker_triangles, encode_mesh)
from surgical_cut import Simulation, default_scene_path, load_scene
from surgical_cut.simulation import STAGES
from surgical_cut.timing import summarize

from .console import run_node
from .qos import DIAGNOSTICS_QOS, POSE_QOS, SURFACE_QOS

TISSUE_RGBA = (0.86, 0.48, 0.44, 1.0)
CUT_RGBA = (0.55, 0.10, 0.12, 1.0)  # vertices of cut walls, so RViz shows where it was cut
#: Stages of one timer callback in order: the simulation's, then the node's own.
FRAME_STAGES = STAGES + ("encode", "publish", "frame")
DEVICES_HELP = "'auto' (CUDA when present, else CPU), 'cpu' or 'cuda:N'"


class ParameterValueError(ValueError):
    """A node parameter with a value the node cannot use; the message says why."""


def _number(name: str, low: float, high: float):
    """Check of a number parameter in (low, high]; integers are accepted (``-p rate:=30``)."""
    def check(value) -> str | None:
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value) or not low < value <= high:
            return f"{name} must be a number in ({low:g}, {high:g}], got {value!r}"
        return None
    return check


def _text(name: str):
    def check(value) -> str | None:
        if not isinstance(value, str) or not value.strip():
            return f"{name} must be a non-empty string, got {value!r}"
        return None
    return check


def _check_device(value) -> str | None:
    if value in ("auto", "cpu") or (isinstance(value, str) and value.startswith("cuda:")
                                   and value[5:].isdigit()):
        return None
    return f"device must be {DEVICES_HELP}, got {value!r}"


class SurgicalCutNode(Node):
    """The simulation node. Raises SceneError or ParameterValueError for unusable settings."""

    def __init__(self, **kwargs):
        super().__init__("surgical_cut", **kwargs)
        string = ParameterType.PARAMETER_STRING
        # name, default, read-only, description, check; numbers take ints or floats
        params = [
            ("scene", str(default_scene_path()), True, "Scene YAML file", _text("scene")),
            ("device", "auto", True, f"Warp device: {DEVICES_HELP}", _check_device),
            ("frame_rate", 60.0, False, "Simulation frames per second [Hz], in (0, 1000]",
             _number("frame_rate", 0.0, 1000.0)),
            ("frame_id", "tissue", True, "Frame of the tissue, its surface and the tool poses",
             _text("frame_id")),
            ("pose_topic", "tool/measured_cp", True, "Tool pose input (PoseStamped)",
             _text("pose_topic")),
            ("surface_topic", "tissue/surface", True, "Surface Marker output",
             _text("surface_topic")),
            ("mesh_topic", "tissue/mesh", True, "Surface shape_msgs/Mesh output",
             _text("mesh_topic")),
            ("quaternion_tolerance", 0.01, True,
             "Largest accepted | |q| - 1 |, in (0, 1]; closer quaternions are normalised",
             _number("quaternion_tolerance", 0.0, 1.0)),
            ("diagnostics_period", 1.0, True, "Seconds between /diagnostics messages, in (0, 60]",
             _number("diagnostics_period", 0.0, 60.0)),
            ("summary_file", "", True,
             "If set, a JSON timing summary of the whole run is written there at shutdown",
             lambda value: None if isinstance(value, str) else "summary_file must be a string"),
        ]
        self._checks = {}
        for name, default, read_only, text, check in params:
            is_number = isinstance(default, float)
            self.declare_parameter(name, default, ParameterDescriptor(
                name=name, description=text, read_only=read_only,
                type=ParameterType.PARAMETER_NOT_SET if is_number else string,
                dynamic_typing=is_number))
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
        try:
            self.sim = Simulation(self.scene, device=p["device"])
        except ValueError as exc:
            raise ParameterValueError(str(exc)) from None
        self.poses = PoseValidator(float(p["quaternion_tolerance"]))
        self.summary_file = p["summary_file"]

        self.surface_pub = self.create_publisher(Marker, p["surface_topic"], SURFACE_QOS)
        self.mesh_pub = self.create_publisher(Mesh, p["mesh_topic"], SURFACE_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
        self._pose_sub = self.create_subscription(PoseStamped, p["pose_topic"], self._on_pose,
                                                  POSE_QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)

        self.frame_rate = float(p["frame_rate"])
        self._frame_timer = self.create_timer(1.0 / self.frame_rate, self._on_frame)
        self.create_timer(float(p["diagnostics_period"]), self._publish_diagnostics)

        self._window: dict[str, list[float]] = defaultdict(list)  # since the last diagnostics
        self._window_start = time.monotonic()
        self._window_frames = self._window_missed = self._window_poses = 0
        self._run: dict[str, array] = defaultdict(lambda: array("d"))  # whole run, for the summary
        self._run_start = time.monotonic()
        self.frames = 0
        self._cut_totals = {"cut_edges": 0, "cut_edges_already_cut": 0}
        self.get_logger().info(
            f"scene {self.scene.source} on {self.sim.device}: {len(self.sim.surface()[1])} "
            f"surface triangles, {self.frame_rate:g} frames/s; poses on "
            f"{self.resolve_topic_name(p['pose_topic'])}")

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
            if param.name == "frame_rate":
                self.frame_rate = float(param.value)
                self._frame_timer.cancel()
                self.destroy_timer(self._frame_timer)
                self._frame_timer = self.create_timer(1.0 / self.frame_rate, self._on_frame)

    # -- callbacks ---------------------------------------------------------------------------

    def _on_pose(self, msg: PoseStamped) -> None:
        sample = self.poses.from_pose_stamped(msg)
        if sample is not None:
            self.sim.push_tool_pose(*sample)
            self._window_poses += 1

    def _on_reset(self, request, response):
        self.sim.reset()
        response.success, response.message = True, "tissue reset to its rest shape"
        self.get_logger().info(response.message)
        return response

    def _drain_poses(self) -> None:
        """Takes every pose waiting in the subscription's queue. The executor takes one
        message per subscription between timer callbacks, so a frame longer than the input's
        period would otherwise see one pose per frame and the queue would overflow."""
        sub = self._pose_sub
        with sub.handle:
            while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                self._on_pose(taken[0])

    def _on_frame(self) -> None:
        start = time.perf_counter()
        self._drain_poses()
        stats = self.sim.step(1.0 / self.frame_rate)
        timings = dict(stats.timings)
        if stats.cut is not None:
            self._cut_totals["cut_edges"] += stats.cut.new_edges
            self._cut_totals["cut_edges_already_cut"] += stats.cut.already_cut
        if stats.surface_changed:
            t0 = time.perf_counter()
            vertices, triangles = self.sim.surface()
            colors = np.tile(np.float32(TISSUE_RGBA), (len(vertices), 1))
            colors[triangles[self.sim.cut_walls()].ravel()] = CUT_RGBA
            stamp_ns = self.get_clock().now().nanoseconds
            marker = encode_marker_triangles(vertices, triangles, stamp_ns=stamp_ns,
                                             frame_id=self.frame_id, ns="surgical_cut",
                                             color_rgba=TISSUE_RGBA, vertex_colors=colors)
            mesh = encode_mesh(vertices, triangles)
            t1 = time.perf_counter()
            self.surface_pub.publish(marker)
            self.mesh_pub.publish(mesh)
            timings["encode"], timings["publish"] = t1 - t0, time.perf_counter() - t1
        timings["frame"] = time.perf_counter() - start
        self.frames += 1
        self._window_frames += 1
        self._window_missed += timings["frame"] > 1.0 / self.frame_rate
        for stage, seconds in timings.items():
            self._window[stage].append(seconds)
            if self.summary_file:
                self._run[stage].append(seconds)

    # -- diagnostics -------------------------------------------------------------------------

    def diagnostic_status(self) -> DiagnosticStatus:
        """The status of the frames since the last diagnostics; WARN when any missed its budget."""
        elapsed = max(time.monotonic() - self._window_start, 1e-9)
        budget_ms = 1e3 / self.frame_rate
        values = [
            ("device", self.sim.device),
            ("frame_rate_target_hz", f"{self.frame_rate:g}"),
            ("frame_rate_hz", f"{self._window_frames / elapsed:.1f}"),
            ("pose_rate_hz", f"{self._window_poses / elapsed:.1f}"),
            ("frames_over_budget", str(self._window_missed)),
            ("phyxels", str(self.sim.phyxel_count)),
            ("triangles", str(len(self.sim.surface()[1]))),
            ("nonmanifold_centres", str(self.sim.body.rest_surface.nonmanifold_centres)),
            ("poses_accepted", str(self.poses.accepted)),
            ("bonds_severed", str(self.sim.occlusion.severed)),
            ("pieces", str(self.sim.solver.pieces.stats.pieces)),
            ("rigid_pieces", str(self.sim.solver.pieces.stats.rigid_pieces)),
            ("softened_phyxels", str(self.sim.model.softened)),
            ("substep_ms", f"{1e3 * self.sim.solver.stable_dt:.4f}"),
        ]
        values += [(k, str(v)) for k, v in self._cut_totals.items()]
        values += [(f"poses_rejected_{reason}", str(n)) for reason, n in
                   sorted(self.poses.rejected.items())]
        for stage, s in self._summarize(self._window).items():
            values += [(f"{stage}_ms_{k[:-3]}", f"{s[k]:.3f}")
                       for k in ("median_ms", "p95_ms", "max_ms")]
        if self._window_missed:
            level, message = 1, (f"{self._window_missed} of {self._window_frames} frames over "
                                 f"the {budget_ms:.1f} ms budget")
        else:
            level, message = 0, f"{self._window_frames} frames within the {budget_ms:.1f} ms budget"
        return DiagnosticStatus(level, f"{self.get_name()}: simulation", message,
                                self.sim.device, tuple(values))

    def _publish_diagnostics(self) -> None:
        self.diag_pub.publish(encode_diagnostics(
            [self.diagnostic_status()], stamp_ns=self.get_clock().now().nanoseconds))
        self._window.clear()
        self._window_start = time.monotonic()
        self._window_frames = self._window_missed = self._window_poses = 0

    @staticmethod
    def _summarize(samples) -> dict:
        return summarize({stage: samples[stage] for stage in FRAME_STAGES if stage in samples})

    def timing_summary(self) -> dict:
        """The whole run: per-stage median/p95/max [ms], frame and pose counts, device."""
        duration = time.monotonic() - self._run_start
        return {
            "scene": self.scene.source,
            "device": self.sim.device,
            "frame_rate_target_hz": self.frame_rate,
            "frames": self.frames,
            "duration_s": duration,
            "frame_rate_hz": self.frames / duration if duration > 0 else 0.0,
            "poses_accepted": self.poses.accepted,
            "poses_rejected": dict(self.poses.rejected),
            "triangles": int(len(self.sim.surface()[1])),
            "phyxels": self.sim.phyxel_count,
            "stages": self._summarize(self._run),
        }

    def write_summary(self) -> None:
        if self.summary_file:
            path = Path(self.summary_file)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(self.timing_summary(), indent=2) + "\n")


def main(args=None) -> int:
    """Console script: runs the node until Ctrl-C or SIGTERM; exits 2 for unusable settings."""
    return run_node("surgical_cut_node", SurgicalCutNode, rclpy.spin, args,
                    finish=SurgicalCutNode.write_summary)


if __name__ == "__main__":
    sys.exit(main())
