"""surgical_cut: real-time soft-tissue cutting (splitting cubes + meshless MLS, on NVIDIA Warp).

The core (this package, less ``surgical_cut.ros``) needs only numpy, Warp, PyYAML and trimesh;
it never imports rclpy, so it runs on machines without ROS.
"""

from .scene import Scene, SceneError, default_scene_path, load_scene
from .simulation import FrameStats, Simulation, ToolPose

__all__ = ["Scene", "SceneError", "default_scene_path", "load_scene", "FrameStats",
           "Simulation", "ToolPose"]
