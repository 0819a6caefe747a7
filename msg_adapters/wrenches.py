"""WrenchStamped CDR bytes -> numbers, without building message objects."""

from __future__ import annotations

import struct

import numpy as np

from .cdr import read_header

__all__ = ["decode_wrench_force"]


def decode_wrench_force(data: bytes) -> tuple[int, str, np.ndarray]:
    """geometry_msgs/WrenchStamped CDR bytes (either byte order) -> the stamp [ns], the
    frame and the force [N] (3,); ValueError when they are not the type's. (A typed take
    builds the message's Python objects, many times the cost of this.)"""
    try:
        order, sec, nanosec, end, frame_id = read_header(data)
        length = end - 16
        start = 4 + (end - 4 + 7) // 8 * 8  # doubles align to 8 after the encapsulation
        values = struct.unpack_from(order + "6d", data, start)
        if start + 48 != len(data) or length == 0 or nanosec >= 1_000_000_000:
            raise ValueError("size or stamp does not match the message type")
    except (IndexError, struct.error, UnicodeDecodeError) as exc:
        raise ValueError(f"malformed message: {exc}") from None
    return sec * 1_000_000_000 + nanosec, frame_id, np.array(values[:3])
