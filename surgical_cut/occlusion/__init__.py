"""Occlusion disks (§7.1-7.2): how much of a phyxel pair's bond a cut leaves, by ray casts
on a BVH of the cut triangles."""

from .disks import (DISK_RADIUS, OcclusionDisks, OcclusionStats, cut_mesh, disk_samples,
                    obscured_samples)

__all__ = ["DISK_RADIUS", "OcclusionDisks", "OcclusionStats", "cut_mesh", "disk_samples",
           "obscured_samples"]
