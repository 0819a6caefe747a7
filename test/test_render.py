"""The surface picture: shaded tissue where the surface is, background elsewhere; the
vectorised rasteriser draws the same picture as the per-triangle one."""

import numpy as np

from surgical_cut import default_scene_path, load_scene
from surgical_cut import render
from surgical_cut.render import framing_points, render_surface, save_png
from surgical_cut.shapes import shape_surface


def _tissue_fraction(image):
    background = (image == image[0, 0]).all(axis=2)
    return 1.0 - background.mean()


def test_box_fills_the_frame_with_three_shaded_faces(tmp_path):
    v, t = shape_surface(load_scene(default_scene_path()))
    image = render_surface(v, t, width=320, height=200)
    assert image.shape == (200, 320, 3) and image.dtype == np.uint8
    assert 0.3 < _tissue_fraction(image) < 0.9
    # three visible faces of a box, each flat-shaded in its own tone
    tones = {tuple(c) for c in image.reshape(-1, 3)} - {tuple(image[0, 0])}
    assert len(tones) >= 3
    path = save_png(image, tmp_path / "pic" / "surface.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_triangle_facing_away_is_culled():
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # normal +z
    front = render_surface(v, np.array([[0, 1, 2]]), width=80, height=60, view_dir=(0, 0, 1))
    back = render_surface(v, np.array([[0, 2, 1]]), width=80, height=60, view_dir=(0.1, 0, 1))
    assert _tissue_fraction(front) > 0.2 and _tissue_fraction(back) == 0.0


def test_empty_surface_gives_the_background():
    image = render_surface(np.zeros((0, 3)), np.zeros((0, 3), int), width=40, height=30)
    assert _tissue_fraction(image) == 0.0


def _mixed_mesh(seed=3):
    """Random triangles from below a pixel to wider than the picture, facing either way,
    plus a layer in the plane z = 0 where large and small triangles overlap at exactly
    equal depth (0) in interleaved order, so the tie rule decides between the two paths."""
    rng = np.random.default_rng(seed)
    n = 300
    centres = rng.uniform(-1, 1, (n, 3))
    sizes = 10 ** rng.uniform(-3, -0.5, n)  # the picture is about 2 wide
    corners = centres[:, None, :] + sizes[:, None, None] * rng.normal(size=(n, 3, 3))
    layer = []
    for i in range(60):
        c = np.append(rng.uniform(-1, 1, 2), 0.0)
        r = 1.2 if i % 4 == 0 else 10 ** rng.uniform(-2.5, -1)
        a = rng.uniform(0, 2 * np.pi)
        angles = a + np.array([0, 2 * np.pi / 3, 4 * np.pi / 3])  # counter-clockwise: +z
        layer.append(c + r * np.stack([np.cos(angles), np.sin(angles), 0 * angles], axis=1))
    corners = np.concatenate([corners, np.array(layer)])
    corners = np.concatenate([corners, corners[:5]])  # exact duplicates: the first wins
    vertices = corners.reshape(-1, 3)
    triangles = np.arange(len(vertices)).reshape(-1, 3)
    return vertices, triangles, rng.uniform(0, 1, (len(triangles), 3))


def test_vectorised_path_draws_what_the_per_triangle_path_draws(monkeypatch):
    v, t, rgb = _mixed_mesh()
    for view_dir in [(0.0, 0.0, 1.0), (0.9, -1.4, 1.1)]:
        kw = dict(width=160, height=120, view_dir=view_dir, face_rgb=rgb)
        reference = render_surface(v, t, batch_pixels=0, **kw)  # every triangle on its own
        assert _tissue_fraction(reference) > 0.2
        mixed = render_surface(v, t, **kw)  # small ones batched, large ones one by one
        batched = render_surface(v, t, batch_pixels=10 ** 9, **kw)  # every one batched
        assert np.array_equal(mixed, reference) and np.array_equal(batched, reference)
        monkeypatch.setattr(render, "_CHUNK_CANDIDATES", 97)  # many small chunks
        chunked = render_surface(v, t, batch_pixels=10 ** 9, **kw)
        monkeypatch.undo()
        assert np.array_equal(chunked, reference)


def test_default_scene_is_drawn_the_same_by_both_paths():
    v, t = shape_surface(load_scene(default_scene_path()))
    image = render_surface(v, t, width=320, height=200)
    assert np.array_equal(image, render_surface(v, t, width=320, height=200, batch_pixels=0))


def test_framing_points_frame_the_view_like_all_points():
    v, t, rgb = _mixed_mesh()
    picked = framing_points(v)
    assert picked.shape == (4, 3)
    assert np.array_equal(render_surface(v, t, width=120, height=90, frame=picked),
                          render_surface(v, t, width=120, height=90))
