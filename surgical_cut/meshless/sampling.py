"""Phyxels that fill a scene's shape: a cell-centred lattice clipped to the watertight shape."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from ..scene import Scene
from ..shapes import shape_surface
from ..splitting_cubes.kernels import label_inside_points

__all__ = ["PhyxelSamples", "sample_phyxels", "inside_shape", "clamp_anchors"]


@dataclass(frozen=True)
class PhyxelSamples:
    """Rest positions [m] (N, 3) float64, volume [m^3] and mass [kg] per phyxel (N,),
    whether each is clamped by the scene's fixed region (N,) bool, and where each stands in
    the MLS fits of its unclamped neighbours [m] (N, 3) (``clamp_anchors``)."""

    positions: np.ndarray
    volume: np.ndarray
    mass: np.ndarray
    fixed: np.ndarray
    anchors: np.ndarray


def inside_shape(scene: Scene, points: np.ndarray, device: str = "cpu") -> np.ndarray:
    """Whether points [m] (N, 3) lie inside the scene's rest shape (winding number > 1/2)."""
    vertices, triangles = shape_surface(scene)
    mesh = wp.Mesh(points=wp.array(vertices, dtype=wp.vec3, device=device),
                   indices=wp.array(triangles.ravel(), dtype=wp.int32, device=device),
                   support_winding_number=True)
    out = wp.zeros(len(points), dtype=wp.int32, device=device)
    wp.launch(label_inside_points, dim=len(points),
              inputs=[mesh.id, wp.array(np.asarray(points, np.float64), dtype=wp.vec3,
                                        device=device)],
              outputs=[out], device=device)
    return out.numpy().astype(bool)


def sample_phyxels(scene: Scene, jitter: float = 0.0, seed: int = 0,
                   device: str = "cpu") -> PhyxelSamples:
    """Phyxels at the centres of a lattice of cells fitted to the shape's bounds.

    The lattice has ``round(extent / phyxel_spacing)`` cells along each axis (at least one),
    so a box is tiled exactly and each phyxel carries its cell's volume; other shapes keep the
    cells whose centre is inside (a midpoint rule for their volume).

    Args:
        jitter: random offset of each centre, as a fraction of the cell (0 for a regular
            lattice, which is the default and what scenes use).
        seed: seed of the jitter.
    """
    lo, hi = scene.bounds
    counts = np.maximum(np.rint((hi - lo) / scene.resolution.phyxel_spacing), 1).astype(int)
    cell = (hi - lo) / counts
    axes = [lo[a] + (np.arange(counts[a]) + 0.5) * cell[a] for a in range(3)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    if jitter > 0:
        points = points + np.random.default_rng(seed).uniform(-0.5, 0.5, points.shape) * (
            jitter * cell)
    points = points[inside_shape(scene, points, device)]
    volume = np.full(len(points), float(np.prod(cell)))
    fixed = fixed_phyxels(scene, points)
    return PhyxelSamples(points, volume, volume * scene.material.density, fixed,
                         clamp_anchors(points, fixed, scene.fixed_region.axis))


def fixed_phyxels(scene: Scene, points: np.ndarray) -> np.ndarray:
    """Phyxels inside the scene's fixed region, (N,) bool."""
    region = scene.fixed_region
    if region.type == "none":
        return np.zeros(len(points), bool)
    lo, hi = scene.bounds[:, region.axis]
    coord = points[:, region.axis]
    low = coord < lo + region.depth
    high = coord > hi - region.depth
    return {"both": low | high, "low": low, "high": high}[region.ends]


def clamp_anchors(positions: np.ndarray, fixed: np.ndarray, axis: int) -> np.ndarray:
    """Where each phyxel stands in the MLS fits of its unclamped neighbours [m] (N, 3): at
    its position, except a clamped one, moved along ``axis`` onto the face of its clamp
    (halfway between the last clamped and the first free layer at its end of the body).

    The clamp holds the body in front of that face at u = 0 while the body bends: the
    displacement has a kink there. A fit that took the clamped phyxels' zeros at their
    centres, behind the face, would smear the kink into the first free layers (their
    gradient about half the true one at 5 phyxels across a cantilever,
    ``docs/accuracy_mls.md``); on the face, the zeros are samples of the body's own smooth
    field, its boundary values.
    """
    out = np.array(positions, np.float64)
    fixed = np.asarray(fixed, bool)
    if not fixed.any() or fixed.all():
        return out
    coord = out[:, axis].copy()
    free = coord[~fixed]
    low = fixed & (coord < free.min())
    high = fixed & (coord > free.max())
    if low.any():
        out[low, axis] = 0.5 * (coord[low].max() + free.min())
    if high.any():
        out[high, axis] = 0.5 * (coord[high].min() + free.max())
    return out
