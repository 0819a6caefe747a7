"""ROS messages <-> numpy: validated pose input, fast CDR encoders for big messages.

Holds no simulation state; imports message packages but never rclpy.
"""

from .encoders import (DiagnosticStatus, encode_diagnostics, encode_marker_triangles,
                       encode_mesh)
from .poses import PoseValidator, ToolPoseSample

__all__ = ["DiagnosticStatus", "encode_diagnostics", "encode_marker_triangles", "encode_mesh",
           "PoseValidator", "ToolPoseSample"]
