"""A picture of the tissue surface: an orthographic z-buffer rasteriser in numpy, saved as PNG.

No OpenGL or display is needed, so the main job draws its picture on any machine.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["render_surface", "framing_points", "save_png", "BATCH_PIXELS"]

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


#: Triangles whose clipped screen bounding box covers at most this many pixels are
#: rasterised together (vectorised), larger ones one at a time: past about a thousand
#: pixels the loop's per-triangle overhead no longer matters, and a larger triangle would
#: hold most of a batch's candidate pixels on its own.
BATCH_PIXELS = 1024
_CHUNK_CANDIDATES = 1 << 18  # candidate pixels per vectorised batch: bounds its memory
_NO_TRIANGLE = np.iinfo(np.int64).max  # a pixel's triangle before any covers it


def framing_points(points: np.ndarray, view_dir=(0.9, -1.4, 1.1)) -> np.ndarray:
    """The points that fix a view's framing: the leftmost, rightmost, lowest and highest on
    screen, seen from ``view_dir``.

    ``render_surface(..., frame=...)`` fits the same view to these as to all ``points``, so
    the framing of many surfaces is the union of their few framing points.

    Args:
        points: [m], (N, 3), N > 0.

    Returns:
        [m], (4, 3) float64.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    cam = _camera(np.asarray(view_dir, dtype=np.float64))
    screen = (p @ cam.T)[:, :2]  # as render_surface projects
    rows = [screen[:, 0].argmin(), screen[:, 0].argmax(), screen[:, 1].argmin(),
            screen[:, 1].argmax()]
    return p[rows]


def render_surface(vertices: np.ndarray, triangles: np.ndarray, *, width: int = 960,
                   height: int = 640, view_dir=(0.9, -1.4, 1.1),
                   face_rgb: np.ndarray | None = None, frame: np.ndarray | None = None,
                   batch_pixels: int = BATCH_PIXELS) -> np.ndarray:
    """Renders a triangle surface, shaded by facet, seen from ``view_dir`` (world, +z up).

    A pixel shows the triangle nearest the viewer at its centre; of triangles at equal
    depth, the first in ``triangles``.

    Args:
        vertices: [m], (V, 3); triangles: (T, 3) indices, counter-clockwise from outside
            (back faces are not drawn).
        face_rgb: colour of each triangle in [0, 1], (T, 3) (default: tissue pink).
        frame: points [m] (N, 3) the view is fitted to (default: the vertices), so that
            several pictures can share one framing (see :func:`framing_points`).
        batch_pixels: triangles whose clipped screen bounding box covers at most this many
            pixels are rasterised together, the rest one at a time; both give the same
            image. 0 draws every triangle one at a time (the reference the tests compare
            the vectorised path with).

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

    tris = _ScreenTriangles(np.flatnonzero(keep), t, px, py, depth, width, height)
    # per pixel (row-major): the nearest depth so far and the triangle that has it
    zbuf = np.full(height * width, -np.inf)
    kbuf = np.full(height * width, _NO_TRIANGLE, dtype=np.int64)
    batched = tris.area <= batch_pixels
    for i in np.flatnonzero(~batched):
        tris.draw_one(i, zbuf.reshape(height, width), kbuf.reshape(height, width))
    tris.draw_batched(np.flatnonzero(batched), zbuf, kbuf)

    hit = np.flatnonzero(kbuf != _NO_TRIANGLE)
    winner = kbuf[hit]
    image.reshape(-1, 3)[hit] = rgb[winner] * shade[winner, None]
    return (np.clip(image, 0, 1) * 255).astype(np.uint8)


class _ScreenTriangles:
    """The drawable triangles on screen, for both rasterising paths.

    Both compute a pixel's barycentric coordinates and depth with the same floating-point
    operations in the same order, so they agree bit for bit, and both keep for each pixel
    the largest depth (nearest the viewer) with, on ties, the lowest triangle index: the
    result does not depend on the order in which triangles are drawn.
    """

    def __init__(self, drawn, t, px, py, depth, width, height):
        """drawn: (D,) indices of the front-facing triangles in t (T, 3); px, py: (V,) the
        vertices on screen [px], y down; depth: (V,) towards the viewer [m]; width,
        height: the picture [px]. Triangles off screen or of zero area on it are dropped."""
        corners = t[drawn]
        x, y = px[corners], py[corners]  # (D, 3) screen corners [px], y down
        x0 = np.maximum(np.floor(x.min(axis=1)), 0)
        x1 = np.minimum(np.ceil(x.max(axis=1)), width - 1)
        y0 = np.maximum(np.floor(y.min(axis=1)), 0)
        y1 = np.minimum(np.ceil(y.max(axis=1)), height - 1)
        det = (y[:, 1] - y[:, 2]) * (x[:, 0] - x[:, 2]) + \
            (x[:, 2] - x[:, 1]) * (y[:, 0] - y[:, 2])
        ok = (x0 <= x1) & (y0 <= y1) & (det != 0)  # on screen, not degenerate
        self.index = drawn[ok]  # (n,) triangle indices into t
        self.x, self.y, self.det = x[ok], y[ok], det[ok]
        self.z = depth[corners[ok]]
        self.x0, self.y0 = x0[ok].astype(np.int64), y0[ok].astype(np.int64)
        self.w = x1[ok].astype(np.int64) - self.x0 + 1  # bounding box [px]
        self.h = y1[ok].astype(np.int64) - self.y0 + 1
        self.area = self.w * self.h
        self.width = width

    def _depths(self, j, gx, gy):
        """Inside mask and depth at pixel centres (gx, gy) of triangles j (all broadcast)."""
        x, y, z = self.x, self.y, self.z
        det = self.det[j]
        l0 = ((y[j, 1] - y[j, 2]) * (gx - x[j, 2]) + (x[j, 2] - x[j, 1]) * (gy - y[j, 2])) / det
        l1 = ((y[j, 2] - y[j, 0]) * (gx - x[j, 2]) + (x[j, 0] - x[j, 2]) * (gy - y[j, 2])) / det
        l2 = 1.0 - l0 - l1
        inside = (l0 >= -1e-9) & (l1 >= -1e-9) & (l2 >= -1e-9)
        depth = l0 * z[j, 0] + l1 * z[j, 1] + l2 * z[j, 2]
        return inside & (depth > -np.inf), depth

    def draw_one(self, i, zbuf, kbuf):
        """Triangle i over its bounding box; zbuf, kbuf: (height, width) views."""
        x0, y0, w, h, k = self.x0[i], self.y0[i], self.w[i], self.h[i], self.index[i]
        gx, gy = np.meshgrid(np.arange(x0, x0 + w) + 0.5, np.arange(y0, y0 + h) + 0.5)
        inside, depth = self._depths(i, gx, gy)
        zwin, kwin = zbuf[y0:y0 + h, x0:x0 + w], kbuf[y0:y0 + h, x0:x0 + w]
        wins = inside & ((depth > zwin) | ((depth == zwin) & (k < kwin)))
        zwin[wins] = depth[wins]
        kwin[wins] = k

    def draw_batched(self, rows, zbuf, kbuf):
        """Triangles ``rows`` together, in chunks: each triangle's bounding-box pixels as one
        flat list of candidates, merged into the flat buffers zbuf, kbuf (height * width)."""
        if len(rows) == 0:
            return
        ends = np.cumsum(self.area[rows])
        start = 0
        while start < len(rows):
            base = ends[start - 1] if start else 0
            stop = max(int(np.searchsorted(ends, base + _CHUNK_CANDIDATES, side="right")),
                       start + 1)
            self._draw_chunk(rows[start:stop], zbuf, kbuf)
            start = stop

    def _draw_chunk(self, rows, zbuf, kbuf):
        """Triangles ``rows``: the candidates (C,) are every pixel of each one's bounding box;
        the nearest inside candidate of each pixel, the lowest triangle index on ties, is
        merged into zbuf, kbuf with the same rule, by scattered maximum and minimum."""
        area, w = self.area[rows], self.w[rows]
        j = np.repeat(rows, area)  # (C,) the triangle of each candidate pixel
        local = np.arange(len(j)) - np.repeat(np.cumsum(area) - area, area)
        row_w = np.repeat(w, area)
        gx = self.x0[j] + local % row_w
        gy = self.y0[j] + local // row_w
        inside, depth = self._depths(j, gx + 0.5, gy + 0.5)
        pixel = (gy * self.width + gx)[inside]
        depth = depth[inside]
        k = self.index[j[inside]]
        before = zbuf[pixel]
        np.maximum.at(zbuf, pixel, depth)
        after = zbuf[pixel]
        kbuf[pixel[after > before]] = _NO_TRIANGLE  # beaten: a nearer candidate takes it
        nearest = depth == after
        np.minimum.at(kbuf, pixel[nearest], k[nearest])


def save_png(image: np.ndarray, path: str | Path) -> Path:
    """Writes an RGB uint8 image (H, W, 3) as PNG; returns the path."""
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image, "RGB").save(path)
    return path
