"""The cut surface: splitting cubes moved with the body by the node coupling (eq. 5, §7)."""

from .coupling import NODE_POINTS, NodeCoupling
from .surface import CutSurface

__all__ = ["CutSurface", "NodeCoupling", "NODE_POINTS"]
