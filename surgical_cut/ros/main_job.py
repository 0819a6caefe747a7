"""surgical_cut_demo: the main job. Node + fake tool in their own processes over real DDS.

Starts ``surgical_cut_node`` on a scene, waits for its first surface, runs
``surgical_cut_fake_tool`` along a scripted cut, waits until the node has simulated every
pose, stops it with SIGINT and writes into ``--out``: ``surface.png`` (the last
``tissue/surface`` Marker received over DDS, rendered: the tissue on the left, the walls of
the cuts alone on the right), ``timing.json`` (the node's whole-run stage timings),
``timing.txt`` (the same as a table), ``session/`` (the node's session bag: every pose it
received and everything it published; ``surgical_cut_replay`` drives a node with it again,
to the same surface: the node runs its frames on the poses' stamps) and ``session.gif`` (an
animation of the session's surfaces, rendered from that bag; ``--no-animation`` skips it).
Exits 0 on success, 2 for a bad scene or arguments, 1 when a process fails.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from surgical_cut import SceneError, default_scene_path, load_scene
from surgical_cut.trajectories import TRAJECTORIES

STARTUP_TIMEOUT_S = 120.0  # first start compiles Warp kernels; later starts hit the cache
DRAIN_TIMEOUT_S = 600.0  # how long the node may take to simulate the stream after it ended


def _arguments(argv):
    ap = argparse.ArgumentParser(prog="surgical_cut_demo", description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=str(default_scene_path()), help="scene YAML file")
    ap.add_argument("--device", default="cpu", help="cpu (default), cuda:0 or auto")
    ap.add_argument("--trajectory", default="incision", choices=TRAJECTORIES)
    ap.add_argument("--duration", type=float, default=0.0,
                    help="seconds of tool motion (default: the trajectory's own length)")
    ap.add_argument("--speed", type=float, default=0.02, help="tool speed [m/s]")
    ap.add_argument("--rate", type=float, default=1000.0, help="tool pose rate [Hz]")
    ap.add_argument("--frame-rate", type=float, default=60.0, help="simulation frames/s")
    ap.add_argument("--out", default="output/demo", help="output folder")
    ap.add_argument("--no-animation", action="store_true",
                    help="do not write session.gif (the session's surfaces, animated)")
    return ap.parse_args(argv)


def _table(summary: dict) -> str:
    lines = [f"scene   {summary['scene']}", f"device  {summary['device']}",
             f"frames  {summary['frames']} in {summary['duration_s']:.2f} s "
             f"({summary['frame_rate_hz']:.1f} of {summary['frame_rate_target_hz']:g} frames/s)",
             f"poses   {summary['poses_accepted']} accepted, {summary['poses_lost']} lost, "
             f"rejected: {summary['poses_rejected'] or 'none'}",
             f"start   ready in {summary['startup_s']:.1f} s (kernels "
             f"{summary['kernels_s']:.1f} s); first cutting frame "
             + ("none" if summary["first_cutting_frame_ms"] is None else
                f"{summary['first_cutting_frame_ms']:.1f} ms"),
             f"surface {summary['triangles']} triangles, {summary['phyxels']} phyxels", "",
             f"{'stage':<10}{'frames':>8}{'median ms':>12}{'p95 ms':>10}{'max ms':>10}"]
    for stage, s in summary["stages"].items():
        lines.append(f"{stage:<10}{s['count']:>8}{s['median_ms']:>12.3f}{s['p95_ms']:>10.3f}"
                     f"{s['max_ms']:>10.3f}")
    return "\n".join(lines) + "\n"


class _Listener:
    """A third process's view of the node over real DDS: the latest tissue/surface Marker and
    the node's latest diagnostic values. The Marker is kept as it came and deserialised only
    for the picture: as message objects, each of the demo's 2 MB Markers would take the
    shared 2 cores for longer than a frame of the node."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from visualization_msgs.msg import Marker

        from .qos import DIAGNOSTICS_QOS, SURFACE_QOS

        self._rclpy = rclpy
        rclpy.init()
        self.node = rclpy.create_node("surgical_cut_demo")
        self.marker = None
        self.status: dict[str, str] = {}
        self.node.create_subscription(Marker, "tissue/surface", self._on_marker, SURFACE_QOS,
                                      raw=True)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics,
                                      DIAGNOSTICS_QOS)

    def _on_marker(self, data: bytes):
        self.marker = data

    def _on_diagnostics(self, msg):
        for status in msg.status:
            if status.name.endswith(": simulation"):
                self.status = {kv.key: kv.value for kv in status.values}

    def node_done(self) -> bool:
        """Whether the node has simulated every pose it took and published the result: its
        stream went stale (it has taken all there were), no frame and no surface waits."""
        return self.status.get("stream") == "stale" and \
            self.status.get("frames_queued") == "0" and self.status.get("surfaces_queued") == "0"

    def spin_until(self, done, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while not done() and time.monotonic() < end:
            self._rclpy.spin_once(self.node, timeout_sec=0.05)
        return done()

    def picture(self) -> np.ndarray:
        """The tissue (left) and the cut walls alone (right), as the node coloured them."""
        from surgical_cut.render import render_surface

        from .animation import marker_surface
        from .node import CUT_RGBA, TISSUE_RGBA

        points, face_rgb = marker_surface(self.marker)
        tris = np.arange(len(points)).reshape(-1, 3)
        wall = np.linalg.norm(face_rgb - CUT_RGBA[:3], axis=1) < \
            np.linalg.norm(face_rgb - TISSUE_RGBA[:3], axis=1)
        left = render_surface(points, tris, width=800, height=560, face_rgb=face_rgb)
        # the walls seen from both sides: each wall's two sides face opposite ways
        walls = np.concatenate([tris[wall], tris[wall][:, ::-1]])
        right = render_surface(points, walls, width=800, height=560, frame=points,
                               face_rgb=np.tile(CUT_RGBA[:3], (len(walls), 1)))
        return np.concatenate([left, right], axis=1)

    def close(self):
        self.node.destroy_node()
        self._rclpy.try_shutdown()


def _stop(proc: subprocess.Popen, timeout_s: float = 20.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def main(argv=None) -> int:
    args = _arguments(argv)
    try:
        load_scene(args.scene)
    except SceneError as exc:
        print(f"surgical_cut_demo: error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    summary_path = out / "timing.json"
    summary_path.unlink(missing_ok=True)
    gif_path = out / "session.gif"
    gif_path.unlink(missing_ok=True)  # the last run's: only this run's session is shown
    session = out / "session"
    shutil.rmtree(session, ignore_errors=True)  # the last run's bag: a new one replaces it
    # keep the demo's DDS traffic on this machine unless the user asked otherwise
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

    node_cmd = [sys.executable, "-m", "surgical_cut.ros.node", "--ros-args",
                "-p", f"scene:={Path(args.scene).resolve()}", "-p", f"device:={args.device}",
                "-p", f"frame_rate:={args.frame_rate}", "-p", f"summary_file:={summary_path}",
                "-p", "frame_clock:=stamps", "-p", f"record_bag:={session}",
                "-p", "diagnostics_period:=0.5"]
    tool_cmd = [sys.executable, "-m", "surgical_cut.ros.fake_tool", "--ros-args",
                "-p", f"scene:={Path(args.scene).resolve()}",
                "-p", f"trajectory:={args.trajectory}", "-p", f"duration:={args.duration}",
                "-p", f"speed:={args.speed}", "-p", f"rate:={args.rate}"]
    listener = _Listener()
    node = subprocess.Popen(node_cmd)
    tool = None
    try:
        if not listener.spin_until(lambda: listener.marker is not None or node.poll() is not None,
                                   STARTUP_TIMEOUT_S) or listener.marker is None:
            print(f"surgical_cut_demo: error: the node published no surface "
                  f"(exit status {node.poll()})", file=sys.stderr)
            return 2 if node.poll() == 2 else 1
        print(f"surgical_cut_demo: node is up; tool runs '{args.trajectory}'", flush=True)
        tool = subprocess.Popen(tool_cmd)
        listener.spin_until(lambda: tool.poll() is not None, 3600.0)
        if tool.returncode != 0:
            print(f"surgical_cut_demo: error: fake tool exited with {tool.returncode}",
                  file=sys.stderr)
            return 1
        # a node slower than real time is still simulating the stream's last frames
        listener.spin_until(lambda: False, 0.3)  # statuses from before the tool ended
        listener.status = {}
        if not listener.spin_until(lambda: listener.node_done() or node.poll() is not None,
                                   DRAIN_TIMEOUT_S):
            print("surgical_cut_demo: warning: the node had not simulated every pose after "
                  f"{DRAIN_TIMEOUT_S:g} s; stopping it", file=sys.stderr)
        node_status = _stop(node)
        if node_status != 0 or not summary_path.is_file():
            print(f"surgical_cut_demo: error: node exited with {node_status}", file=sys.stderr)
            return 1
        from surgical_cut.render import save_png

        png = save_png(listener.picture(), out / "surface.png")
        written = [png]
        if not args.no_animation:
            from .animation import animate_session

            try:
                written.append(animate_session(session, gif_path)[0])
            except ValueError as exc:
                print(f"surgical_cut_demo: error: the animation: {exc}", file=sys.stderr)
                return 1
        summary = json.loads(summary_path.read_text())
        table = _table(summary)
        (out / "timing.txt").write_text(table)
        written += [summary_path, out / "timing.txt", f"{session}/"]
        print(table + "\nsurgical_cut_demo: wrote " + ", ".join(map(str, written)))
        return 0
    finally:
        for proc in (tool, node):
            if proc is not None:
                _stop(proc)
        listener.close()


if __name__ == "__main__":
    sys.exit(main())
