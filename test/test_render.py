"""The surface picture: shaded tissue where the surface is, background elsewhere."""

import numpy as np

from surgical_cut import default_scene_path, load_scene
from surgical_cut.render import render_surface, save_png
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
