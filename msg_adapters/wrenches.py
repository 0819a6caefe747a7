"""WrenchStamped CDR bytes -> numbers, without building message objects."""

from __future__ import annotations

import struct

import numpy as np

__all__ = ["decode_wrench_force"]


def decode_wrench_force(data: bytes) -> tuple[int, str, np.ndarray]:
    """geometry_msgs/WrenchStamped CDR bytes (either byte order) -> the stamp [ns], the
    frame and the force [N] (3,); ValueError when they are not the type's. (A typed take
    builds the message's Python objects, many times the cost of this.)"""
    try:
        kind = data[1]
        if data[0] != 0 or kind not in (0, 1):
            raise ValueError(f"unknown CDR encapsulation {bytes(data[:2])!r}")
        order = "<" if kind == 1 else ">"
        sec, nanosec, length = struct.unpack_from(order + "iII", data, 4)
        end = 16 + length
        frame_id = bytes(data[16:end - 1]).decode("utf-8")
        start = 4 + (end - 4 + 7) // 8 * 8  # doubles align to 8 after the encapsulation
        values = struct.unpack_from(order + "6d", data, start)
        if start + 48 != len(data) or length == 0 or nanosec >= 1_000_000_000:
            raise ValueError("size or stamp does not match the message type")
    except (IndexError, struct.error, UnicodeDecodeError) as exc:
        raise ValueError(f"malformed message: {exc}") from None
    return sec * 1_000_000_000 + nanosec, frame_id, np.array(values[:3])
