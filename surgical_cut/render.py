"""A picture of the tissue surface: an orthographic z-buffer rasteriser in numpy, saved as PNG.

No OpenGL or display is needed, so the main job draws its picture on any machine.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["render_surface", "save_png"]

_TISSUE_RGB = np.array([0.86, 0.48, 0.44])
_BACKGROUND = np.array([0.97, 0.97, 0.97])


def _camera(view_dir: np.ndarray) -> np.ndarray:
    """Rows: right, up, towards the viewer; for a view from ``view_dir`` with +z up
    (+y up when looking straight along z)."""
    back = view_dir / np.linalg.norm(view_dir)
    right = np.cross([0.0, 0.0, 1.0], back)
    if np.linalg.norm(right) < 1e-9:
        right = np.cross([0.0, 1.0, 0.0], back)
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(back, right), back])


def render_surface(vertices: np.ndarray, triangles: np.ndarray, *, width: int = 960,
                   height: int = 640, view_dir=(0.9, -1.4, 1.1),
                   face_rgb: np.ndarray | None = None, frame: np.ndarray | None = None) -> np.ndarray:
    """Renders a triangle surface, shaded by facet, seen from ``view_dir`` (world, +z up).

    Args:
        vertices: [m], (V, 3); triangles: (T, 3) indices, counter-clockwise from outside
            (back faces are not drawn).
        face_rgb: colour of each triangle in [0, 1], (T, 3) (default: tissue pink).
        frame: points [m] (N, 3) the view is fitted to (default: the vertices), so that
            several pictures can share one framing.

    Returns:
        RGB image, (height, width, 3) uint8.
    """
    image = np.tile(_BACKGROUND, (height, width, 1))
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if len(t) == 0:
        return (image * 255).astype(np.uint8)
    cam = _camera(np.asarray(view_dir, dtype=np.float64))
    p = v @ cam.T  # screen x, screen y, depth towards the viewer
    fit = p if frame is None else np.asarray(frame, np.float64).reshape(-1, 3) @ cam.T
    lo, hi = fit[:, :2].min(axis=0), fit[:, :2].max(axis=0)
    scale = 0.9 * min(width / max(hi[0] - lo[0], 1e-12), height / max(hi[1] - lo[1], 1e-12))
    mid = 0.5 * (lo + hi)
    px = (p[:, 0] - mid[0]) * scale + width / 2
    py = height / 2 - (p[:, 1] - mid[1]) * scale
    depth = p[:, 2]

    normals = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    lengths = np.linalg.norm(normals, axis=1)
    facing = normals @ cam[2]
    keep = (facing > 0) & (lengths > 0)
    light = cam.T @ np.array([-0.3, 0.5, 0.8])  # from the upper left of the picture
    light /= np.linalg.norm(light)
    shade = 0.25 + 0.75 * np.clip((normals @ light) / np.maximum(lengths, 1e-30), 0.0, 1.0)
    rgb = np.broadcast_to(_TISSUE_RGB, (len(t), 3)) if face_rgb is None else np.asarray(face_rgb)

    zbuf = np.full((height, width), -np.inf)
    for k in np.flatnonzero(keep):
        a, b, c = t[k]
        x = np.array([px[a], px[b], px[c]])
        y = np.array([py[a], py[b], py[c]])
        x0, x1 = max(int(np.floor(x.min())), 0), min(int(np.ceil(x.max())), width - 1)
        y0, y1 = max(int(np.floor(y.min())), 0), min(int(np.ceil(y.max())), height - 1)
        if x0 > x1 or y0 > y1:
            continue
        gx, gy = np.meshgrid(np.arange(x0, x1 + 1) + 0.5, np.arange(y0, y1 + 1) + 0.5)
        # barycentric coordinates of the pixel centres
        det = (y[1] - y[2]) * (x[0] - x[2]) + (x[2] - x[1]) * (y[0] - y[2])
        if det == 0:
            continue
        l0 = ((y[1] - y[2]) * (gx - x[2]) + (x[2] - x[1]) * (gy - y[2])) / det
        l1 = ((y[2] - y[0]) * (gx - x[2]) + (x[0] - x[2]) * (gy - y[2])) / det
        l2 = 1.0 - l0 - l1
        inside = (l0 >= -1e-9) & (l1 >= -1e-9) & (l2 >= -1e-9)
        z = l0 * depth[a] + l1 * depth[b] + l2 * depth[c]
        window = zbuf[y0:y1 + 1, x0:x1 + 1]
        closer = inside & (z > window)
        window[closer] = z[closer]
        image[y0:y1 + 1, x0:x1 + 1][closer] = rgb[k] * shade[k]
    return (np.clip(image, 0, 1) * 255).astype(np.uint8)


def save_png(image: np.ndarray, path: str | Path) -> Path:
    """Writes an RGB uint8 image (H, W, 3) as PNG; returns the path."""
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image, "RGB").save(path)
    return path
