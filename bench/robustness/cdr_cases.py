"""Bad pose messages as CDR bytes, seeded: what ``fuzz_poses`` feeds the pose decoders.

Plain numpy generators (no hypothesis: the bench needs none of the test extras), the same
cases for the same seed. Each case is one ``kind`` of bad bytes (``KINDS``), made from a
geometry_msgs PoseStamped or TransformStamped (``source``) that rclpy serialized, as a
publisher sends it, and then broken:

- ``random``: random bytes of a random length, 0 to 4096 (``source`` ``none``);
- ``truncated``: a valid message cut at a random offset (every offset of the layout:
  encapsulation, stamp, string lengths and text, padding, each double);
- ``flipped``: a valid message with 1 to 8 of its bytes xor-ed with a random non-zero byte;
- ``oversized``: a valid message with 1 byte to 64 KiB of random bytes after it;
- ``encapsulation``: a wrong encapsulation header (an unknown kind, or the big-endian kind
  on little-endian bytes), random option bytes, or a valid big-endian message;
- ``string_length``: the frame_id's (or child_frame_id's) length replaced by 0, one past
  the end, a random or a huge value (up to 2**32 - 1);
- ``floats``: a well-formed message whose position and quaternion hold NaN, infinities,
  denormals, the largest doubles or -0.0 among ordinary values;
- ``quaternion``: a well-formed message with a non-unit quaternion (zero, scaled, random);
- ``valid``: well-formed messages with ordinary values (some in another frame), the
  control.

Frames are mostly ``FRAME_ID`` (what a validator expects), so that what is wrong with a
case is what its kind says, not its frame.
"""

from __future__ import annotations

import math
import struct
from typing import Iterator, NamedTuple

import numpy as np
from geometry_msgs.msg import PoseStamped, TransformStamped
from rclpy.serialization import serialize_message

__all__ = ["Case", "KINDS", "SOURCES", "FRAME_ID", "cases", "valid_message"]

KINDS = ("random", "truncated", "flipped", "oversized", "encapsulation", "string_length",
         "floats", "quaternion", "valid")
SOURCES = ("PoseStamped", "TransformStamped")
FRAME_ID = "tissue"
MAX_RANDOM = 4096
MAX_TRAILING = 64 * 1024
#: Values a broken driver or a flipped exponent puts in a double.
SPECIAL_FLOATS = (math.nan, -math.nan, math.inf, -math.inf, 5e-324, -5e-324, 2.2250738585072e-308,
                  1.7976931348623157e308, -1.7976931348623157e308, 1e300, -0.0, 0.0)
_OTHER_FRAMES = ("", "world", "tissue ", "Tissue", "\u00e9t\u00e9", "\U0001f52a")


class Case(NamedTuple):
    """One bad message: its ``kind`` (of ``KINDS``), the message type it was made from
    (``source``, or ``none``) and its bytes."""

    kind: str
    source: str
    data: bytes


def _frame(rng: np.random.Generator) -> str:
    return FRAME_ID if rng.random() < 0.9 else _OTHER_FRAMES[rng.integers(len(_OTHER_FRAMES))]


def _stamp(rng: np.random.Generator) -> tuple[int, int]:
    if rng.random() < 0.9:
        return int(rng.integers(0, 2_000_000_000)), int(rng.integers(0, 1_000_000_000))
    return int(rng.integers(-2**31, 2**31)), int(rng.integers(0, 1_000_000_000))


def _unit_quaternion(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def valid_message(source: str, stamp: tuple[int, int], frame_id: str, position, quat_xyzw,
                  child_frame_id: str = "tool") -> bytes:
    """``source`` (PoseStamped or TransformStamped) with these fields, serialized by rclpy
    (little-endian CDR, as a publisher sends it)."""
    msg = PoseStamped() if source == "PoseStamped" else TransformStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    msg.header.frame_id = frame_id
    if source == "PoseStamped":
        p, q = msg.pose.position, msg.pose.orientation
    else:
        msg.child_frame_id = child_frame_id
        p, q = msg.transform.translation, msg.transform.rotation
    p.x, p.y, p.z = (float(v) for v in position)
    q.x, q.y, q.z, q.w = (float(v) for v in quat_xyzw)
    return serialize_message(msg)


def big_endian_message(source: str, stamp: tuple[int, int], frame_id: str, position,
                       quat_xyzw, child_frame_id: str = "tool") -> bytes:
    """The same message as :func:`valid_message`, in big-endian CDR (encapsulation 0x0000;
    rclpy writes only little-endian)."""
    out = bytearray(b"\x00\x00\x00\x00")

    def align(n: int) -> None:
        out.extend(b"\x00" * (-(len(out) - 4) % n))

    def string(text: str) -> None:
        data = text.encode("utf-8") + b"\x00"
        align(4)
        out.extend(struct.pack(">I", len(data)) + data)

    out.extend(struct.pack(">iI", *stamp))
    string(frame_id)
    if source == "TransformStamped":
        string(child_frame_id)
    align(8)
    out.extend(struct.pack(">7d", *position, *quat_xyzw))
    return bytes(out)


def _ordinary(rng: np.random.Generator, source: str, frame_id: str | None = None) -> bytes:
    return valid_message(source, _stamp(rng), _frame(rng) if frame_id is None else frame_id,
                         rng.uniform(-0.2, 0.2, 3), _unit_quaternion(rng))


def _string_offsets(data: bytes, source: str) -> list[int]:
    """Offsets of the string length fields in little-endian ``data`` (rclpy's)."""
    (length,) = struct.unpack_from("<I", data, 12)
    offsets = [12]
    if source == "TransformStamped":
        offsets.append(4 + (16 + length - 4 + 3) // 4 * 4)
    return offsets


def _case(kind: str, source: str, rng: np.random.Generator) -> bytes:
    if kind == "random":
        return rng.bytes(int(rng.integers(0, MAX_RANDOM + 1)))
    if kind == "valid":
        return _ordinary(rng, source)
    if kind == "floats":
        values = rng.uniform(-1.0, 1.0, 7)
        special = rng.random(7) < 0.4
        special[rng.integers(7)] = True  # at least one
        for i in np.flatnonzero(special):
            values[i] = SPECIAL_FLOATS[rng.integers(len(SPECIAL_FLOATS))]
        return valid_message(source, _stamp(rng), FRAME_ID, values[:3], values[3:])
    if kind == "quaternion":
        shape = rng.integers(3)
        if shape == 0:
            q = np.zeros(4)
        elif shape == 1:  # a unit quaternion scaled: too short, too long, absurd
            q = _unit_quaternion(rng) * [rng.uniform(0.0, 0.98), rng.uniform(1.02, 10.0),
                                         10.0 ** rng.uniform(-300, 300)][rng.integers(3)]
        else:  # any four numbers
            q = rng.normal(size=4) * 10.0 ** rng.uniform(-3, 3)
        return valid_message(source, _stamp(rng), FRAME_ID, rng.uniform(-0.2, 0.2, 3), q)
    data = bytearray(_ordinary(rng, source, FRAME_ID))
    if kind == "truncated":
        return bytes(data[:int(rng.integers(0, len(data)))])
    if kind == "flipped":
        for i in rng.integers(0, len(data), int(rng.integers(1, 9))):
            data[i] ^= int(rng.integers(1, 256))
        return bytes(data)
    if kind == "oversized":
        return bytes(data) + rng.bytes(int(rng.integers(1, MAX_TRAILING + 1)))
    if kind == "encapsulation":
        variant = rng.integers(4)
        if variant == 0:  # an unknown representation
            while (head := rng.bytes(2)) in (b"\x00\x00", b"\x00\x01"):
                pass
            data[0:2] = head
        elif variant == 1:  # says big-endian, is little-endian
            data[1] = 0
        elif variant == 2:  # options (ignored by readers): the message stays valid
            data[2:4] = rng.bytes(2)
        else:
            return big_endian_message(source, _stamp(rng), FRAME_ID, rng.uniform(-0.2, 0.2, 3),
                                      _unit_quaternion(rng))
        return bytes(data)
    if kind == "string_length":
        offsets = _string_offsets(bytes(data), source)
        offset = offsets[rng.integers(len(offsets))]
        length = int(rng.choice([0, len(data) - offset - 3, 2**31 - 1, 2**31, 2**32 - 1,
                                 int(rng.integers(0, 2**32)), int(rng.integers(0, 256))]))
        data[offset:offset + 4] = struct.pack("<I", length)
        return bytes(data)
    raise ValueError(f"unknown kind {kind!r}")


def cases(n: int, seed: int = 0) -> Iterator[Case]:
    """``n`` bad messages, the kinds in turn (each gets n / len(KINDS)), each made from a
    PoseStamped or a TransformStamped at random; the same for the same ``seed``."""
    rng = np.random.default_rng(seed)
    for i in range(n):
        kind = KINDS[i % len(KINDS)]
        source = SOURCES[rng.integers(len(SOURCES))]
        yield Case(kind, "none" if kind == "random" else source, _case(kind, source, rng))
