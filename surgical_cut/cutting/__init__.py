"""Cut surfaces: generated cut triangles for scripts, and (later) the blade's sweep."""

from .primitives import cylinder_triangles, plane_triangles
from .sweep import blade_sweep

__all__ = ["blade_sweep", "cylinder_triangles", "plane_triangles"]
