"""The tool as the node sees it, for RViz and Foxglove: its blade, the shaft's contact capsule
and the contact force, as visualization_msgs in the tissue frame."""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from visualization_msgs.msg import Marker, MarkerArray

from surgical_cut.quaternions import shortest_arc
from surgical_cut.viewers.style import (CAPSULE_ALPHA, FORCE_ARROW_M_PER_N, FORCE_RGBA,
                                        LINE_WIDTH, STATE_RGBA, TOOL_STATES)

__all__ = ["tool_markers", "force_marker", "status_text"]

#: The status text's height [m].
TEXT_HEIGHT = 0.004


def _marker(kind: int, ns: str, stamp_ns: int, frame_id: str, rgba) -> Marker:
    m = Marker()
    m.header.frame_id = frame_id
    m.header.stamp = Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
    m.ns, m.id, m.type, m.action = ns, 0, kind, Marker.ADD
    m.color.r, m.color.g, m.color.b, m.color.a = (float(c) for c in rgba)
    m.pose.orientation.w = 1.0
    return m


def _point(p) -> Point:
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def tool_markers(blade: np.ndarray, shaft_radius: float, state: str, *, stamp_ns: int,
                 frame_id: str) -> MarkerArray:
    """The blade (a line, namespace ``blade``) and the shaft's contact capsule around it (a
    translucent cylinder, ``capsule``), coloured by ``state`` (``style.TOOL_STATES``).

    Args:
        blade: the blade's ends [m] (2, 3), tissue frame (``style.blade_segment``).
        shaft_radius: the capsule's radius [m].
    """
    if state not in STATE_RGBA:
        raise ValueError(f"tool state must be one of {', '.join(TOOL_STATES)}, got {state!r}")
    rgba = STATE_RGBA[state]
    line = _marker(Marker.LINE_LIST, "blade", stamp_ns, frame_id, rgba)
    line.scale.x = LINE_WIDTH
    line.points = [_point(blade[0]), _point(blade[1])]
    capsule = _marker(Marker.CYLINDER, "capsule", stamp_ns, frame_id, rgba[:3] + (CAPSULE_ALPHA,))
    axis = blade[1] - blade[0]
    length = float(np.linalg.norm(axis))
    centre = 0.5 * (blade[0] + blade[1])
    q = shortest_arc([0.0, 0.0, 1.0], axis) if length > 0 else np.array([0.0, 0.0, 0.0, 1.0])
    capsule.pose.position = _point(centre)
    o = capsule.pose.orientation
    o.x, o.y, o.z, o.w = (float(c) for c in q)
    capsule.scale.x = capsule.scale.y = 2.0 * float(shaft_radius)
    capsule.scale.z = length
    return MarkerArray(markers=[line, capsule])


def force_marker(tip: np.ndarray, force: np.ndarray, *, stamp_ns: int,
                 frame_id: str) -> Marker:
    """The contact force [N] (3,) on the tool as an arrow from its tip [m] (3,),
    ``FORCE_ARROW_M_PER_N`` long per newton; deleted (``Marker.DELETE``) while there is
    none."""
    arrow = _marker(Marker.ARROW, "force", stamp_ns, frame_id, FORCE_RGBA)
    f = np.asarray(force, np.float64)
    if not np.linalg.norm(f) > 0:
        arrow.action = Marker.DELETE
        return arrow
    arrow.points = [_point(tip), _point(np.asarray(tip) + FORCE_ARROW_M_PER_N * f)]
    arrow.scale.x, arrow.scale.y, arrow.scale.z = LINE_WIDTH * 2, LINE_WIDTH * 4, 0.0
    return arrow


def status_text(text: str, position: np.ndarray, *, stamp_ns: int, frame_id: str) -> Marker:
    """A line of text facing the viewer at ``position`` [m] (3,) (namespace ``status``): what
    the node reports, e.g. its frame rate, where a viewer without a diagnostics panel
    (RViz) shows it."""
    label = _marker(Marker.TEXT_VIEW_FACING, "status", stamp_ns, frame_id, (0.1, 0.1, 0.1, 1.0))
    label.text = text
    label.pose.position = _point(position)
    label.scale.z = TEXT_HEIGHT
    return label
