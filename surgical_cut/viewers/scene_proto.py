"""The tissue's surface as a ``foxglove.SceneUpdate`` in protobuf wire format, written with
numpy.

The SDK's message classes take one Python object per point and per colour: for the default
scene's surface (8,800 vertices, 17,600 triangles) building and encoding them costs about
20 ms, a frame and more. Written here as fixed-size records the same message takes about
a millisecond. The layout follows the schema the SDK advertises (foxglove/SceneUpdate.proto
and the files it imports); a test decodes both encodings with that schema and compares them.

One entity, one ``TriangleListPrimitive``: identity pose, ``points`` (V), per-vertex
``colors`` (V) and ``indices`` (3 T), so each vertex is sent once.
"""

from __future__ import annotations

import numpy as np

__all__ = ["surface_update"]

# Field tags (field number << 3 | wire type), from the SceneUpdate schema.
_LEN, _I64 = 2, 1  # length-delimited; 64-bit fixed (double)
_UPDATE_ENTITIES = 2 << 3 | _LEN
_ENTITY_TIMESTAMP, _ENTITY_FRAME_ID, _ENTITY_ID = 1 << 3 | _LEN, 2 << 3 | _LEN, 3 << 3 | _LEN
_ENTITY_TRIANGLES = 12 << 3 | _LEN
_TRIS_POSE, _TRIS_POINTS, _TRIS_COLORS, _TRIS_INDICES = (n << 3 | _LEN for n in (1, 2, 4, 5))
_X, _Y, _Z, _W = (n << 3 | _I64 for n in (1, 2, 3, 4))  # Point3 x y z, Color r g b a, ...

# A Point3 and a Color as whole repeated-field entries: tag, length, then each double with
# its own tag. Every field is written, zeros too (valid proto3; decoders read them alike).
_POINT = np.dtype([("tag", "u1"), ("len", "u1"), ("tx", "u1"), ("x", "<f8"), ("ty", "u1"),
                   ("y", "<f8"), ("tz", "u1"), ("z", "<f8")])
_COLOR = np.dtype([("tag", "u1"), ("len", "u1"), ("tr", "u1"), ("r", "<f8"), ("tg", "u1"),
                   ("g", "<f8"), ("tb", "u1"), ("b", "<f8"), ("ta", "u1"), ("a", "<f8")])
# Pose: position = Vector3 (empty: the origin), orientation = Quaternion with w = 1.
_IDENTITY_POSE = bytes([1 << 3 | _LEN, 0, 2 << 3 | _LEN, 9, _W]) + np.float64(1.0).tobytes()


def _varint(n: int) -> bytes:
    out = bytearray()
    while n > 0x7F:
        out.append(n & 0x7F | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


def _field(tag: int, payload: bytes) -> bytes:
    return _varint(tag) + _varint(len(payload)) + payload


def _timestamp(stamp_ns: int) -> bytes:
    """google.protobuf.Timestamp: seconds (1) and nanos (2), varints, zeros left out."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    out = b""
    if sec:
        out += bytes([1 << 3]) + _varint(sec)
    if nsec:
        out += bytes([2 << 3]) + _varint(nsec)
    return out


def surface_update(vertices: np.ndarray, triangles: np.ndarray, colors: np.ndarray, *,
                   frame_id: str, entity_id: str, stamp_ns: int) -> bytes:
    """A ``foxglove.SceneUpdate`` (protobuf bytes) holding one entity with one indexed
    triangle list.

    Args:
        vertices: [m] (V, 3), in ``frame_id``.
        triangles: vertex indices (T, 3), each in [0, V); none gives an empty primitive.
        colors: per-vertex RGBA in [0, 1], (V, 4).
        frame_id, entity_id: the entity's frame and id (an update replaces the entity of
            that id).
        stamp_ns: the entity's timestamp [ns] (>= 0).
    """
    v = np.asarray(vertices, np.float64).reshape(-1, 3)
    tri = np.asarray(triangles).reshape(-1, 3)
    c = np.asarray(colors, np.float64).reshape(-1, 4)
    prim = _field(_TRIS_POSE, _IDENTITY_POSE)
    if len(tri):  # no indices would mean "not indexed": then the points are left out too
        points = np.empty(len(v), _POINT)
        points["tag"], points["len"] = _TRIS_POINTS, _POINT.itemsize - 2
        points["tx"], points["ty"], points["tz"] = _X, _Y, _Z
        points["x"], points["y"], points["z"] = v.T
        rgba = np.empty(len(c), _COLOR)
        rgba["tag"], rgba["len"] = _TRIS_COLORS, _COLOR.itemsize - 2
        rgba["tr"], rgba["tg"], rgba["tb"], rgba["ta"] = _X, _Y, _Z, _W
        rgba["r"], rgba["g"], rgba["b"], rgba["a"] = c.T
        indices = tri.astype("<u4").tobytes()  # packed repeated fixed32
        prim += points.tobytes() + rgba.tobytes() + _field(_TRIS_INDICES, indices)
    entity = (_field(_ENTITY_TIMESTAMP, _timestamp(stamp_ns))
              + _field(_ENTITY_FRAME_ID, frame_id.encode())
              + _field(_ENTITY_ID, entity_id.encode())
              + _field(_ENTITY_TRIANGLES, prim))
    return _field(_UPDATE_ENTITIES, entity)
