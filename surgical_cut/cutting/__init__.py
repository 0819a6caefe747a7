"""Cut surfaces as triangles: generated ones for scripts, and the blade's sweep between
tool poses."""

from .primitives import cylinder_triangles, plane_triangles
from .sweep import blade_sweep

__all__ = ["blade_sweep", "cylinder_triangles", "plane_triangles"]
