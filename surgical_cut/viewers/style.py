"""What every view of the simulation draws alike, with no ROS and no viewer package: the
tissue's colours, the tool's states and colours, the force arrow's scale, and the two
things a view derives from a frame (the tool's state, its blade in the tissue frame).

Colours are RGBA in [0, 1].
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from surgical_cut.quaternions import quat_to_matrix

if TYPE_CHECKING:  # annotations only: importing the simulation here is not needed
    from surgical_cut.simulation import FrameStats, ToolPose

__all__ = ["TISSUE_RGBA", "CUT_RGBA", "TOOL_STATES", "STATE_RGBA", "CAPSULE_ALPHA",
           "FORCE_RGBA", "FORCE_ARROW_M_PER_N", "LINE_WIDTH", "tool_state", "blade_segment",
           "vertex_colors"]

TISSUE_RGBA = (0.86, 0.48, 0.44, 1.0)
CUT_RGBA = (0.55, 0.10, 0.12, 1.0)  # vertices of cut walls, so a view shows where it was cut
TOOL_STATES = ("free", "pushing", "cutting")
#: The tool's colour by state: grey in the air, blue where it pushes, orange where it cuts.
STATE_RGBA = {"free": (0.75, 0.75, 0.75, 1.0), "pushing": (0.2, 0.55, 1.0, 1.0),
              "cutting": (1.0, 0.35, 0.1, 1.0)}
#: The shaft's contact capsule is drawn translucent, in the state's colour.
CAPSULE_ALPHA = 0.35
FORCE_RGBA = (1.0, 0.85, 0.1, 1.0)
#: The force arrow's length per newton of contact force [m/N]: 1 N draws 50 mm.
FORCE_ARROW_M_PER_N = 0.05
#: The blade's line width and the force arrow's shaft diameter [m].
LINE_WIDTH = 0.0005


def tool_state(stats: FrameStats) -> str:
    """``cutting`` when the frame's sweep crossed grid edges of the body, ``pushing`` when the
    tissue pushed back on the tool (a contact force), else ``free``."""
    if stats.cut is not None and stats.cut.new_edges + stats.cut.already_cut > 0:
        return "cutting"
    if stats.solver is not None and stats.solver.force is not None and \
            np.linalg.norm(stats.solver.force) > 0:
        return "pushing"
    return "free"


def blade_segment(pose: ToolPose, blade_start, blade_end) -> np.ndarray:
    """The blade's ends in the tissue frame [m] (2, 3), for a tool pose and the blade's ends
    in the tool frame [m] (3,)."""
    ends = np.array([blade_start, blade_end], np.float64)
    return pose.position + ends @ quat_to_matrix(pose.quat_xyzw).T


def vertex_colors(n_vertices: int, triangles: np.ndarray, walls: np.ndarray,
                  rgba=TISSUE_RGBA, wall_rgba=CUT_RGBA) -> np.ndarray:
    """Per-vertex RGBA (V, 4) float32: ``rgba``, and ``wall_rgba`` on every vertex of a wall
    triangle (``triangles`` (T, 3), ``walls`` (T,) bool; the walls of a cut have their own
    vertices, so the colours do not bleed onto the tissue's surface)."""
    colors = np.tile(np.float32(rgba), (n_vertices, 1))
    colors[np.asarray(triangles)[np.asarray(walls, bool)].ravel()] = np.float32(wall_rgba)
    return colors
