"""CDR bytes of big ROS messages, built from numpy arrays (publish with ``publish(bytes)``).

Each encoder gives exactly the bytes of ``rclpy.serialization.serialize_message`` for the
equivalent message (test/test_encoders.py checks it on random input). Field order follows the
.msg definitions of ROS 2 Jazzy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from .cdr import CdrWriter

__all__ = ["encode_marker_triangles", "encode_mesh", "encode_wrench_stamped",
           "encode_diagnostics", "DiagnosticStatus",
           "MARKER_TRIANGLE_LIST", "MARKER_ADD"]

MARKER_TRIANGLE_LIST = 11
MARKER_ADD = 0


def _header(w: CdrWriter, stamp_ns: int, frame_id: str) -> None:
    """std_msgs/Header: builtin_interfaces/Time (int32 sec, uint32 nanosec), frame_id."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    w.pack("iI", sec, nanosec, align=4)
    w.string(frame_id)


def encode_marker_triangles(vertices: np.ndarray, triangles: np.ndarray, *, stamp_ns: int,
                            frame_id: str, ns: str = "", marker_id: int = 0,
                            color_rgba: Sequence[float] = (1.0, 1.0, 1.0, 1.0),
                            vertex_colors: np.ndarray | None = None) -> bytes:
    """visualization_msgs/Marker TRIANGLE_LIST of an indexed mesh.

    Args:
        vertices: [m], (V, 3); triangles: (T, 3) indices into ``vertices``.
        stamp_ns: header stamp [ns since the epoch of the node's clock].
        color_rgba: the marker's colour (used by RViz when ``vertex_colors`` is None).
        vertex_colors: optional per-vertex RGBA in [0, 1], (V, 4); expanded per corner.

    Returns:
        CDR bytes; ``points`` has 3 T entries (each triangle's corners), pose is identity,
        scale 1.
    """
    tris = np.asarray(triangles, dtype=np.intp).reshape(-1, 3)
    w = CdrWriter()
    _header(w, stamp_ns, frame_id)
    w.string(ns)
    w.pack("iii", marker_id, MARKER_TRIANGLE_LIST, MARKER_ADD, align=4)  # id, type, action
    w.f64s(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)  # pose: position, orientation xyzw
    w.f64s(1.0, 1.0, 1.0)  # scale
    w.f32s(*color_rgba)
    w.pack("iI", 0, 0, align=4)  # lifetime 0: forever
    w.u8(0)  # frame_locked
    # np.take, not fancy indexing: several times faster for a million corners
    corners = np.take(np.asarray(vertices, dtype="<f8").reshape(-1, 3), tris.ravel(), axis=0)
    w.sequence(corners, "<f8")
    if vertex_colors is None:
        w.u32(0)
    else:
        w.sequence(np.take(np.asarray(vertex_colors, dtype="<f4").reshape(-1, 4), tris.ravel(),
                           axis=0), "<f4")
    w.string("")  # texture_resource
    _header(w, 0, "")  # texture: sensor_msgs/CompressedImage header, format, data
    w.string("")
    w.u32(0)
    w.u32(0)  # uv_coordinates
    w.string("")  # text
    w.string("")  # mesh_resource
    w.string("")  # mesh_file: visualization_msgs/MeshFile filename, data
    w.u32(0)
    w.u8(0)  # mesh_use_embedded_materials
    return w.bytes()


def encode_mesh(vertices: np.ndarray, triangles: np.ndarray) -> bytes:
    """shape_msgs/Mesh: triangles (T, 3) uint32 indices, vertices [m] (V, 3) float64."""
    w = CdrWriter()
    w.sequence(np.asarray(triangles).reshape(-1, 3), "<u4")
    w.sequence(np.asarray(vertices).reshape(-1, 3), "<f8")
    return w.bytes()


def encode_wrench_stamped(force: Sequence[float], torque: Sequence[float], *, stamp_ns: int,
                          frame_id: str) -> bytes:
    """geometry_msgs/WrenchStamped: force [N] (3,), torque [N m] (3,)."""
    w = CdrWriter()
    _header(w, stamp_ns, frame_id)
    w.f64s(*(float(v) for v in force), *(float(v) for v in torque))
    return w.bytes()


@dataclass(frozen=True)
class DiagnosticStatus:
    """One diagnostic_msgs/DiagnosticStatus; ``level`` 0 OK, 1 WARN, 2 ERROR, 3 STALE."""

    level: int
    name: str
    message: str
    hardware_id: str
    values: tuple[tuple[str, str], ...] = ()


def encode_diagnostics(statuses: Iterable[DiagnosticStatus], *, stamp_ns: int,
                       frame_id: str = "") -> bytes:
    """diagnostic_msgs/DiagnosticArray of ``statuses``."""
    statuses = list(statuses)
    w = CdrWriter()
    _header(w, stamp_ns, frame_id)
    w.u32(len(statuses))
    for s in statuses:
        w.u8(s.level)
        w.string(s.name)
        w.string(s.message)
        w.string(s.hardware_id)
        w.u32(len(s.values))
        for key, value in s.values:
            w.string(key)
            w.string(value)
    return w.bytes()
