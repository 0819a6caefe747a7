"""End-to-end latency: from a pose's publication to the first published surface that includes it.

The node (default scene, wall frame clock) and the fake tool (the incision at 1 kHz) run as
their own processes over real DDS; this process listens. The fake tool stamps each pose as
it publishes it, and the node stamps each surface with the newest pose it includes, so a
pose's latency is the arrival here of the first surface stamped at or after it, less its
stamp. The same for the wrench that answers each pose (what a haptic device waits for).
The node's own stage timings tell where a frame's time goes.

    .venv/bin/python -m bench latency [--device cpu] [--duration 3] [--tool incision|hand]
    # writes docs/results/latency-<device>.md (the hand: latency-<device>-hand.md)

``--tool hand`` drives the node with the fake tool's simulated hand on a haptic device
(``device:=hand``: press, hold, cut sideways, withdraw, the device moved by the wrenches).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.machine import commit, describe, write_doc
from bench.scenes import FRAME_RATE, POSE_RATE

LEAD_IN_S = 0.5


def _stamp_ns(data: bytes) -> int:
    """The header stamp of a CDR message that starts with a std_msgs/Header."""
    sec, nanosec = struct.unpack_from("<iI", data, 4)
    return sec * 1_000_000_000 + nanosec


def _percentiles(ms: np.ndarray) -> str:
    return " | ".join(f"{np.percentile(ms, q):.1f}" for q in (50, 95, 99)) + \
        f" | {ms.max():.1f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--duration", type=float, default=3.0, help="seconds of tool motion")
    ap.add_argument("--tool", choices=("incision", "hand"), default="incision",
                    help="the fake tool's scripted incision, or its hand on a device")
    ap.add_argument("--param", action="append", default=[], metavar="NAME:=VALUE",
                    help="a node parameter (repeatable), e.g. frame_niceness:=0")
    args = ap.parse_args()

    import rclpy
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from visualization_msgs.msg import Marker

    from surgical_cut.ros.qos import SURFACE_QOS

    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_DOMAIN_ID=os.environ.get("ROS_DOMAIN_ID", str(150 + os.getpid() % 80)))
    os.environ.update(env)
    summary = Path(tempfile.mkdtemp()) / "timing.json"
    rclpy.init()
    listener = rclpy.create_node("latency_bench")
    surfaces, wrenches, poses = [], [], []
    clock = listener.get_clock()
    listener.create_subscription(PoseStamped, "tool/measured_cp",
                                 lambda data: poses.append(_stamp_ns(data)),
                                 QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE),
                                 raw=True)
    listener.create_subscription(
        Marker, "tissue/surface",
        lambda data: surfaces.append((_stamp_ns(data), clock.now().nanoseconds)),
        SURFACE_QOS, raw=True)
    listener.create_subscription(
        WrenchStamped, "tool/servo_cf",
        lambda data: wrenches.append((_stamp_ns(data), clock.now().nanoseconds)),
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)
    node = subprocess.Popen([sys.executable, "-m", "surgical_cut.ros.node", "--ros-args",
                             "-p", f"device:={args.device}", "-p", f"summary_file:={summary}",
                             "-p", f"frame_rate:={FRAME_RATE}",
                             *(a for param in args.param for a in ("-p", param))], env=env)
    tool = None
    try:
        end = time.monotonic() + 180
        while not surfaces and time.monotonic() < end and node.poll() is None:
            rclpy.spin_once(listener, timeout_sec=0.05)
        if not surfaces:
            print("bench latency: the node published no surface", file=sys.stderr)
            return 1
        surfaces.clear()
        script = ["-p", "device:=hand"] if args.tool == "hand" else \
            ["-p", "trajectory:=incision", "-p", f"duration:={args.duration}"]
        tool = subprocess.Popen([sys.executable, "-m", "surgical_cut.ros.fake_tool",
                                 "--ros-args", *script, "-p", f"rate:={POSE_RATE}",
                                 "-p", f"lead_in:={LEAD_IN_S}", "-p", "subscribers:=3"],
                                env=env)
        while tool.poll() is None:
            rclpy.spin_once(listener, timeout_sec=0.01)
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            rclpy.spin_once(listener, timeout_sec=0.01)
    finally:
        for proc in (tool, node):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                proc.wait(30)
        listener.destroy_node()
        rclpy.try_shutdown()

    stages = json.loads(summary.read_text())
    # the moving poses (after the lead-in, where the held tool changes no surface)
    pose_stamps = np.array(sorted(poses))
    pose_stamps = pose_stamps[pose_stamps >= pose_stamps[0] + LEAD_IN_S * 1e9]
    surf = np.array(sorted(surfaces))
    # each pose: the first surface stamped at or after it
    first = np.searchsorted(surf[:, 0], pose_stamps)  # surfaces arrive in stamp order
    covered = first < len(surf)
    surface_ms = (surf[first[covered], 1] - pose_stamps[covered]) * 1e-6
    inside = stages["stages"]["wrench"]
    wrench = np.array(wrenches)
    wrench_ms = (wrench[:, 1] - wrench[:, 0]) * 1e-6
    period = 1e3 / FRAME_RATE

    what = ("the fake tool's hand on a device (press 4 mm, hold, cut 20 mm sideways at "
            "20 mm/s, withdraw; the device moved by the wrenches)" if args.tool == "hand"
            else f"the `incision` for {args.duration:g} s")
    lines = [
        f"# Latency of the node at {POSE_RATE / 1e3:g} kHz input (bench/speed/latency.py)",
        "",
        f"Machine: {describe()}. Device: {stages['device']}. Default scene "
        f"({stages['phyxels']} phyxels), {what} at {POSE_RATE / 1e3:g} kHz, frames "
        f"at {FRAME_RATE:g} Hz on the wall clock; node (and its haptic process), fake tool "
        f"and this listener share the machine; code at commit {commit()}"
        + "".join(f", node parameter `{param}`" for param in args.param) + ". Regenerate: "
        f"`.venv/bin/python -m bench latency{' --tool hand' if args.tool == 'hand' else ''}`.",
        "",
        "| from a pose's publication to | poses | median ms | p95 ms | p99 ms | max ms |",
        "|---|---|---|---|---|---|",
        f"| the first surface that includes it (`tissue/surface`) | {covered.sum()} | "
        f"{_percentiles(surface_ms)} |",
        f"| the wrench that answers it (`tool/servo_cf`) | {len(wrench)} | "
        f"{_percentiles(wrench_ms)} |",
        f"| (in the node) from its arrival to its wrench's publication | "
        f"{inside['count']} | {inside['median_ms']:.2f} | {inside['p95_ms']:.2f} | "
        f"{inside['p99_ms']:.2f} | {inside['max_ms']:.2f} |",
        "",
        "Goal for the wrench: p99 within 1 ms of the pose's arrival: "
        + ("met" if inside["p99_ms"] <= 1.0 else "**missed**")
        + f" ({inside['p99_ms']:.2f} ms; the node's `wrench` stage, from the middleware's "
        "reception stamp to the publication, in the node's haptic process). The round trip "
        "adds the two DDS hops and the listener's own turn.",
        "",
        f"Goal: p99 below two frame periods ({2 * period:.1f} ms). "
        + (f"Met ({np.percentile(surface_ms, 99):.1f} ms)." if
           np.percentile(surface_ms, 99) < 2 * period else
           f"**Missed by {np.percentile(surface_ms, 99) / (2 * period):.1f}x**: a pose waits "
           "for the next frame (up to a period), is simulated (the frame's p95: "
           f"{stages['stages']['frame']['p95_ms']:.0f} ms below; its median counts the frames "
           "asleep after the tool stopped), then encoded, published and delivered over DDS, "
           "with the node, the fake tool at 1 kHz and this listener sharing the cores."),
        "",
        "Where a frame's time goes (the node's own timings of the same run; `poses` is the "
        "frame's own take of the queued poses, `cut` to `haptics` the simulation step, `wrench` "
        "each pose's answer in the haptic process):",
        "",
        "| stage | samples | median ms | p95 ms | p99 ms | max ms |",
        "|---|---|---|---|---|---|",
    ]
    for stage, s in stages["stages"].items():
        lines.append(f"| {stage} | {s['count']} | {s['median_ms']:.2f} | {s['p95_ms']:.2f} | "
                     f"{s['p99_ms']:.2f} | {s['max_ms']:.2f} |")
    lines += ["", f"Frames: {stages['frames']} at {stages['frame_rate_hz']:.1f} frames/s "
              f"(target {FRAME_RATE:g}); poses accepted {stages['poses_accepted']}, lost "
              f"{stages['poses_lost']}."]
    device = 'cuda' if args.device.startswith('cuda') else 'cpu'
    write_doc(f"latency-{device}{'-hand' if args.tool == 'hand' else ''}.md", lines)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
