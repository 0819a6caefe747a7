"""Cut surfaces: generated cut triangles for scripts, and (later) the blade's sweep."""

from .primitives import cylinder_triangles, plane_triangles

__all__ = ["cylinder_triangles", "plane_triangles"]
