"""Little-endian CDR (XCDR1, the ROS 2 default encapsulation) written straight from numpy.

Building big ROS messages as Python objects is slow (rclpy builds and serialises an object
per point of a Marker); writing the same bytes from arrays is two orders of magnitude
faster, and ``Publisher.publish(bytes)`` sends them as they are. Alignment is relative to
the end of the 4-byte encapsulation header, as in Fast CDR.

Fast CDR leaves alignment padding uninitialised (whatever was in its buffer), so two
serializations of one message agree on every byte except the padding. This writer zeroes it;
tests locate it by writing once more with another ``pad_byte`` and compare the rest.
"""

from __future__ import annotations

import struct

import numpy as np

__all__ = ["CdrWriter", "read_header"]

_HEADER = b"\x00\x01\x00\x00"  # CDR_LE, options 0


class CdrWriter:
    """Appends CDR primitives and arrays; :meth:`bytes` joins them once at the end."""

    __slots__ = ("_chunks", "_offset")

    #: Value of alignment padding bytes (tests set another one to find the padding).
    pad_byte = b"\x00"

    def __init__(self) -> None:
        self._chunks: list[bytes] = [_HEADER]
        self._offset = 0  # bytes written after the encapsulation header

    def _align(self, n: int) -> None:
        pad = -self._offset % n
        if pad:
            self._chunks.append(self.pad_byte * pad)
            self._offset += pad

    def _put(self, data: bytes | memoryview) -> None:
        self._chunks.append(data)
        self._offset += len(data)

    def pack(self, fmt: str, *values, align: int) -> None:
        """Writes ``values`` with a ``struct`` format whose fields all have size ``align``."""
        self._align(align)
        self._put(struct.pack("<" + fmt, *values))

    def u8(self, value: int) -> None:
        self._put(struct.pack("<B", value))

    def u32(self, value: int) -> None:
        self.pack("I", value, align=4)

    def f32s(self, *values: float) -> None:
        self.pack(f"{len(values)}f", *values, align=4)

    def f64s(self, *values: float) -> None:
        self.pack(f"{len(values)}d", *values, align=8)

    def string(self, text: str) -> None:
        """A string: uint32 length including the terminating NUL, the UTF-8 bytes, NUL."""
        data = text.encode("utf-8") + b"\x00"
        self.u32(len(data))
        self._put(data)

    def sequence(self, array: np.ndarray, dtype: str, *, count: int | None = None) -> None:
        """A sequence of fixed-size elements: uint32 element count, then the raw array.

        Args:
            array: elements as rows (N, k) or flat (N,); converted to ``dtype`` (e.g. '<f8').
            dtype: little-endian numpy dtype of one scalar; fixes the alignment of the data.
            count: element count when one element spans several rows of ``array``.
        """
        data = np.ascontiguousarray(array, dtype=dtype)
        n = len(data) if count is None else count
        self.u32(n)
        if n:
            self._align(data.dtype.itemsize)
            self._put(memoryview(data).cast("B"))  # joined once by bytes(): no copy here

    def bytes(self) -> bytes:
        """The serialized message (no trailing padding, as rclpy writes it)."""
        return b"".join(self._chunks)


def read_header(data: bytes) -> tuple[str, int, int, int, str]:
    """The start of a message that begins with a std_msgs/Header, CDR bytes of either byte
    order: the struct byte order (``<`` or ``>``), the stamp's sec and nanosec, the end of
    the frame_id string (offset, encapsulation included) and the frame_id. Raises
    ValueError for an unknown encapsulation, and IndexError, struct.error or
    UnicodeDecodeError for bytes too short or broken (the caller's to report)."""
    kind = data[1]
    if data[0] != 0 or kind not in (0, 1):
        raise ValueError(f"unknown CDR encapsulation {bytes(data[:2])!r}")
    order = "<" if kind == 1 else ">"
    sec, nanosec, length = struct.unpack_from(order + "iII", data, 4)
    end = 16 + length
    return order, sec, nanosec, end, bytes(data[16:end - 1]).decode("utf-8")
