"""ROS messages <-> numpy: validated pose input, fast CDR encoders for big messages.

Holds no simulation state; imports message packages but never rclpy.
"""

from .encoders import (DiagnosticStatus, encode_diagnostics, encode_marker_triangles,
                       encode_mesh, encode_wrench_stamped)
from .poses import (POSE_DECODERS, LossCounter, PoseMessage, PoseValidator, ToolPoseSample,
                    decode_pose_stamped, decode_transform_stamped)
from .wrenches import decode_wrench_force

__all__ = ["DiagnosticStatus", "encode_diagnostics", "encode_marker_triangles", "encode_mesh",
           "encode_wrench_stamped", "LossCounter", "POSE_DECODERS", "PoseMessage",
           "PoseValidator", "ToolPoseSample", "decode_pose_stamped", "decode_transform_stamped",
           "decode_wrench_force"]
