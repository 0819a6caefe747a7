"""Device functions both integrators use as a step ends: the speed clamp and the tool's
contact capsule (``control.ToolCapsule``): its normal at a point, and the projection of a
phyxel that a step took inside it onto its surface.

The counters they count in are the solvers' ``counters``: [1] clamped speeds, [2] contacts.
"""

from __future__ import annotations

import warp as wp

from .control import ToolCapsule

__all__ = ["compute_closest_on_segment", "compute_speed_clamp", "compute_capsule_normal",
           "compute_tool_contact"]


@wp.func
def compute_closest_on_segment(p: wp.vec3, a: wp.vec3, b: wp.vec3):
    """Closest point to ``p`` on segment ``ab`` [m]."""
    ab = b - a
    denom = wp.dot(ab, ab)
    t = float(0.0)
    if denom > 0.0:
        t = wp.clamp(wp.dot(p - a, ab) / denom, 0.0, 1.0)
    return a + t * ab


@wp.func
def compute_speed_clamp(v: wp.vec3, speed_limit: float, counters: wp.array(dtype=wp.int32)):
    """``v`` [m/s] at most ``speed_limit`` long; a clamp is counted in ``counters[1]``."""
    speed = wp.length(v)
    if speed > speed_limit:
        wp.atomic_add(counters, 1, 1)
        return v * (speed_limit / speed)
    return v


@wp.func
def compute_capsule_normal(p: wp.vec3, tool: ToolCapsule, alpha: float):
    """For a point ``p`` [m] and the tool capsule's axis blended at ``alpha`` [-] between
    the frame's start and end: the closest point on the axis [m], the distance to it [m]
    and the outward unit normal (sideways off the axis for a point on it)."""
    a = wp.lerp(tool.a_start, tool.a_end, alpha)
    b = wp.lerp(tool.b_start, tool.b_end, alpha)
    c = compute_closest_on_segment(p, a, b)
    gap = p - c
    dist = wp.length(gap)
    n = wp.vec3(0.0)
    if dist > 1.0e-9:
        n = gap / dist
    else:  # on the axis: leave sideways
        n = wp.normalize(wp.cross(b - a, wp.vec3(0.577, 0.578, 0.577)))
    return c, dist, n


@wp.func
def compute_tool_contact(p: wp.vec3, v: wp.vec3, m: float, dt: float, tool: ToolCapsule,
                         tool_radius: float, alpha: float, wrench: wp.array(dtype=wp.vec3),
                         counters: wp.array(dtype=wp.int32)):
    """A phyxel of mass ``m`` [kg] that a step of ``dt`` [s] took to ``p`` [m] at velocity
    ``v`` [m/s], inside the tool capsule (blended at ``alpha``), moves onto its surface with
    a velocity that matches; the impulse, with the sign of the tissue's push on the tool, is
    summed into ``wrench`` (force impulse [N s], torque impulse about the tool's origin
    [N m s]) and ``counters[2]`` counts the contact. Returns the new (p, v)."""
    c, dist, n = compute_capsule_normal(p, tool, alpha)
    if dist < tool_radius:
        surface = c + tool_radius * n
        push = surface - p
        impulse = -(m / dt) * push
        wp.atomic_add(wrench, 0, impulse)
        wp.atomic_add(wrench, 1, wp.cross(surface - wp.lerp(tool.origin_start,
                                                             tool.origin_end, alpha),
                                          impulse))
        wp.atomic_add(counters, 2, 1)
        return surface, v + push / dt
    return p, v
