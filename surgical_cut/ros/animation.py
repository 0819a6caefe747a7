"""A moving picture of a session: the bag's ``tissue/surface`` Markers as an animated GIF.

The demo calls :func:`animate_session` on the node's session bag, so the animation shows what
went over DDS: the cut opening and, for the ``circle`` trajectory, the piece falling out.
Every frame has the same framing (fitted to all of them), so the view does not jump.

Markers are decoded with numpy straight from their CDR bytes (:func:`marker_surface`):
``rosbags``' deserialiser builds a Python object per point, about 0.4 s for the 99k points
of the default scene after a ``circle``, which would take longer than rendering a frame.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

__all__ = ["animate_session", "marker_surface", "pick_frames", "SURFACE_TOPIC"]

SURFACE_TOPIC = "/tissue/surface"
MARKER_TYPE = "visualization_msgs/msg/Marker"
_TRIANGLE_LIST = 11
_FRAME_MS = 100  # 10 frames/s
_LAST_FRAME_MS = 1500  # the result stays up a little before the GIF starts again


def _aligned(offset: int, size: int) -> int:
    """``offset`` (from the message start) rounded up to ``size``; CDR aligns relative to the
    end of the 4-byte encapsulation header."""
    return offset + (-(offset - 4) % size)


def _skip_string(data: bytes, offset: int) -> int:
    offset = _aligned(offset, 4)
    (length,) = struct.unpack_from("<I", data, offset)
    return offset + 4 + length


def marker_surface(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """The triangles and colours of a visualization_msgs/Marker TRIANGLE_LIST.

    Args:
        data: the Marker's CDR bytes, as published and bagged.

    Returns:
        ``points`` [m], (3 T, 3) float64: each triangle's corners in turn (triangle i is
        rows 3 i .. 3 i + 2); ``face_rgb`` in [0, 1], (T, 3) float64: the mean of each
        triangle's corner colours, or the marker's colour where it has no per-vertex colours.

    Raises:
        ValueError: not a TRIANGLE_LIST Marker.
    """
    if data[:2] != b"\x00\x01":  # not little-endian CDR: take the general deserialiser
        return _marker_surface_rosbags(data)
    o = _skip_string(data, 4 + 8)  # header: stamp (int32 sec, uint32 nanosec), frame_id
    o = _skip_string(data, o)  # ns
    o = _aligned(o, 4)
    _, kind, _ = struct.unpack_from("<iii", data, o)  # id, type, action
    if kind != _TRIANGLE_LIST:
        raise ValueError(f"Marker of type {kind}, not TRIANGLE_LIST ({_TRIANGLE_LIST})")
    o = _aligned(o + 12, 8) + 10 * 8  # pose (7 float64), scale (3 float64)
    color = np.frombuffer(data, "<f4", 4, o).astype(np.float64)
    o += 4 * 4 + 8 + 1  # color, lifetime (int32, uint32), frame_locked (bool)
    o = _aligned(o, 4)
    (n,) = struct.unpack_from("<I", data, o)
    o += 4
    points = np.zeros((0, 3))
    if n:
        o = _aligned(o, 8)
        points = np.frombuffer(data, "<f8", 3 * n, o).reshape(n, 3)
        o += 24 * n
    o = _aligned(o, 4)
    (m,) = struct.unpack_from("<I", data, o)
    colors = np.frombuffer(data, "<f4", 4 * m, o + 4).reshape(m, 4)
    return points, _face_rgb(points, colors, color)


def _marker_surface_rosbags(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """:func:`marker_surface` through rosbags' deserialiser (any CDR encapsulation)."""
    from .bag import TYPESTORE

    msg = TYPESTORE.deserialize_cdr(data, MARKER_TYPE)
    if msg.type != _TRIANGLE_LIST:
        raise ValueError(f"Marker of type {msg.type}, not TRIANGLE_LIST ({_TRIANGLE_LIST})")
    points = np.array([(p.x, p.y, p.z) for p in msg.points], dtype=np.float64).reshape(-1, 3)
    colors = np.array([(c.r, c.g, c.b, c.a) for c in msg.colors],
                      dtype=np.float32).reshape(-1, 4)
    c = msg.color
    return points, _face_rgb(points, colors, np.array([c.r, c.g, c.b, c.a], np.float64))


def _face_rgb(points: np.ndarray, colors: np.ndarray, color: np.ndarray) -> np.ndarray:
    n_faces = len(points) // 3
    if len(colors) == len(points) and len(colors):
        return colors[:3 * n_faces, :3].astype(np.float64).reshape(-1, 3, 3).mean(axis=1)
    return np.tile(color[:3], (n_faces, 1))


def pick_frames(count: int, frames: int) -> np.ndarray:
    """Indices of ``frames`` messages out of ``count``, evenly spread, first and last
    included (all of them when there are fewer); (min(count, frames),) int, ascending."""
    if count <= 0:
        return np.zeros(0, dtype=np.int64)
    return np.unique(np.round(np.linspace(0, count - 1, max(min(frames, count), 1)))
                     .astype(np.int64))


def _message_count(bag_path: Path, topic: str) -> int:
    """Messages on ``topic`` by the bag's metadata (no message is read)."""
    from rosbags.rosbag2 import Reader

    try:
        with Reader(bag_path) as reader:
            return sum(c.msgcount for c in reader.connections if c.topic == topic)
    except Exception as exc:  # rosbags raises its own ReaderError
        raise ValueError(f"cannot read a bag at {bag_path}: {exc}") from None


def _palette(images: list[np.ndarray]):
    """One 256-colour palette for all frames (from the first, middle and last), so that a
    colour does not flicker between frames."""
    from PIL import Image

    sample = np.concatenate([images[0], images[len(images) // 2], images[-1]], axis=0)
    return Image.fromarray(sample, "RGB").quantize(256, method=Image.Quantize.MEDIANCUT,
                                                   dither=Image.Dither.NONE)


def animate_session(bag_path: str | Path, gif_path: str | Path, *, frames: int = 40,
                    width: int = 480, height: int = 360, view_dir=(0.9, -1.4, 1.1),
                    topic: str = SURFACE_TOPIC) -> tuple[Path, int]:
    """Writes an animated GIF of a session bag's surface Markers.

    The frames are ``frames`` of the bag's Markers on ``topic``, evenly spread over them in
    order, the first and the last always among them. The node publishes a surface only when
    it changed, so a stretch where nothing moved takes no frames. Each frame shows the
    tissue seen from ``view_dir`` in the Marker's colours (cut walls dark red), all in one
    framing: the union of every frame's points, so that a falling piece stays in view. The
    GIF plays at 10 frames/s, holds the last frame 1.5 s, and loops.

    Args:
        bag_path: a rosbag2 folder (the node's ``record_bag``).
        gif_path: the GIF to write; its folder is made if needed.
        frames: how many Markers to show, at most.
        width, height: frame size [px].
        view_dir: the direction the tissue is seen from (world, +z up).
        topic: the Marker topic.

    Returns:
        The GIF's path and its frame count (a Marker drawn exactly like the one before it
        only lengthens that frame).

    Raises:
        ValueError: the bag cannot be read, or has no Marker on ``topic``.
    """
    from PIL import Image

    from surgical_cut.render import framing_points, render_surface

    from .bag import read_messages

    bag_path, gif_path = Path(bag_path), Path(gif_path)
    wanted = set(pick_frames(_message_count(bag_path, topic), frames).tolist())
    if not wanted:
        raise ValueError(f"the bag at {bag_path} has no message on {topic}")
    # float32 copies: the frames wait in memory until the framing is known
    surfaces, framing = [], []
    for i, (_, msgtype, _, data) in enumerate(read_messages(bag_path, [topic])):
        if i in wanted:
            if msgtype != MARKER_TYPE:
                raise ValueError(f"{topic} carries {msgtype}, not {MARKER_TYPE}")
            points, face_rgb = marker_surface(data)
            surfaces.append((points.astype(np.float32), face_rgb.astype(np.float32)))
            if len(points):
                framing.append(framing_points(points, view_dir))
    frame = np.concatenate(framing) if framing else None
    images = [render_surface(points, np.arange(len(points) - len(points) % 3).reshape(-1, 3),
                             width=width, height=height, view_dir=view_dir,
                             face_rgb=face_rgb, frame=frame)
              for points, face_rgb in surfaces]
    palette = _palette(images)
    pictures = [Image.fromarray(image, "RGB").quantize(palette=palette, dither=Image.Dither.NONE)
                for image in images]
    durations = [_FRAME_MS] * (len(pictures) - 1) + [_LAST_FRAME_MS]
    gif_path.parent.mkdir(parents=True, exist_ok=True)
    pictures[0].save(gif_path, save_all=True, append_images=pictures[1:], duration=durations,
                     loop=0)
    with Image.open(gif_path) as gif:  # Pillow merges a frame equal to the one before it
        return gif_path, gif.n_frames
