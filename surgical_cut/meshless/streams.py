"""A CUDA stream that host read-backs do not wait for, so that host work overlaps a frame.

Warp's streams are blocking and ``array.numpy()`` copies on CUDA's null stream, so any
read-back waits for whatever any Warp stream is running: host work queued beside the
solver's frame (the splitting cubes' update of a cut, which reads back several times)
would wait for the whole frame at its first read-back. A stream made with the driver's
``CU_STREAM_NON_BLOCKING`` is not ordered after the null stream, nor the null stream after
it; work on it is ordered with the rest only through events (``wait_stream``) and
``synchronize_stream``.
"""

from __future__ import annotations

import ctypes

import warp as wp

__all__ = ["detached_stream"]

_CU_STREAM_NON_BLOCKING = 0x1

#: One stream per CUDA device for the process (the driver's; never destroyed).
_streams: dict[str, wp.Stream | None] = {}


def detached_stream(device) -> wp.Stream | None:
    """The non-blocking stream of a CUDA ``device`` (made on first use), or None on a CPU,
    where launches run at once, or where the CUDA driver cannot make one."""
    device = wp.get_device(device)
    if not device.is_cuda:
        return None
    if device.alias not in _streams:
        _streams[device.alias] = _create(device)
    return _streams[device.alias]


def _create(device) -> wp.Stream | None:
    try:
        cuda = ctypes.CDLL("libcuda.so.1")
    except OSError:
        return None
    handle = ctypes.c_void_p()
    with wp.ScopedDevice(device):  # makes the device's context current on this thread
        if cuda.cuStreamCreate(ctypes.byref(handle), _CU_STREAM_NON_BLOCKING) != 0:
            return None
    return wp.Stream(device, cuda_stream=handle.value)
