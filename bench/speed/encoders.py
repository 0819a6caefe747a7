"""Surface encoding: CDR bytes from numpy (msg_adapters) against building rclpy messages.

For 3k, 30k and 300k Marker points (and Mesh vertices), the median time of
(a) building the message from Python objects and serializing it with rclpy, as a node that
publishes message objects pays, and (b) ``encode_marker_triangles`` / ``encode_mesh``.
Both are measured in the same run; the ratio is the number to compare.

    .venv/bin/python -m bench encoders        # writes docs/results/encoders.md
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np
from geometry_msgs.msg import Point
from rclpy.serialization import serialize_message
from shape_msgs.msg import Mesh, MeshTriangle
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker

from bench.machine import describe, write_doc
from msg_adapters import encode_marker_triangles, encode_mesh
from surgical_cut.viewers.style import TISSUE_RGBA

POINTS = (3_000, 30_000, 300_000)


def _median_s(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _rclpy_marker(v, t):
    m = Marker(type=Marker.TRIANGLE_LIST, action=Marker.ADD, ns="surgical_cut")
    m.header.frame_id = "tissue"
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = 1.0
    m.color = ColorRGBA(**dict(zip("rgba", TISSUE_RGBA)))
    m.points = [Point(x=x, y=y, z=z) for x, y, z in v[t.ravel()].tolist()]
    return serialize_message(m)


def _rclpy_mesh(v, t):
    m = Mesh(triangles=[MeshTriangle(vertex_indices=tri) for tri in t.astype(np.uint32)],
             vertices=[Point(x=x, y=y, z=z) for x, y, z in v.tolist()])
    return serialize_message(m)


def run() -> list[dict]:
    rows = []
    rng = np.random.default_rng(0)
    for n in POINTS:
        # a surface-like mesh: T triangles over about T / 2 vertices, 3 T Marker points
        n_tris = n // 3
        v = rng.normal(scale=0.03, size=(n_tris // 2 + 2, 3))
        t = rng.integers(0, len(v), size=(n_tris, 3))
        slow_reps, fast_reps = (3, 30) if n >= 300_000 else (7, 100)
        for kind, slow, fast in (
                ("Marker TRIANGLE_LIST", lambda: _rclpy_marker(v, t),
                 lambda: encode_marker_triangles(v, t, stamp_ns=0, frame_id="tissue",
                                                 ns="surgical_cut",
                                                 color_rgba=TISSUE_RGBA)),
                ("shape_msgs/Mesh", lambda: _rclpy_mesh(v, t), lambda: encode_mesh(v, t))):
            slow_s = _median_s(slow, slow_reps)
            fast_s = _median_s(fast, fast_reps)
            rows.append({"message": kind, "points": n, "vertices": len(v), "triangles": n_tris,
                         "rclpy_ms": slow_s * 1e3, "cdr_ms": fast_s * 1e3,
                         "ratio": slow_s / fast_s, "bytes": len(fast())})
            print(f"{kind:22s} {n:>8d} points: rclpy {slow_s * 1e3:9.2f} ms, "
                  f"cdr {fast_s * 1e3:7.3f} ms, x{slow_s / fast_s:.0f}", flush=True)
    return rows


def write(rows: list[dict], machine: str) -> None:
    lines = [
        "# Surface encoding: CDR from numpy against rclpy messages",
        "",
        "Written by `.venv/bin/python -m bench encoders`; medians of repeated runs, both ways "
        "measured in the same run.",
        f"Machine: {machine}.",
        "",
        "\"rclpy\" builds the message from Python objects and serializes it "
        "(`serialize_message`, what `publish(msg)` does); \"cdr\" writes the same bytes "
        "from arrays (`msg_adapters`, then `publish(bytes)`). Marker points are 3 per "
        "triangle; the mesh has about half as many vertices as triangles.",
        "",
        "| message | Marker points | triangles | vertices | bytes | rclpy [ms] | cdr [ms] | ratio |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r['message']} | {r['points']:,} | {r['triangles']:,} | "
                     f"{r['vertices']:,} | {r['bytes']:,} | {r['rclpy_ms']:.2f} | "
                     f"{r['cdr_ms']:.3f} | {r['ratio']:.0f}x |")
    write_doc("encoders.md", lines)


def main() -> int:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    write(run(), describe())
    return 0


if __name__ == "__main__":
    sys.exit(main())
