"""Warp devices by the names users give them."""

from __future__ import annotations

import warp as wp

__all__ = ["resolve_device", "DEVICES_HELP"]

#: What a device setting may be, for help texts and errors.
DEVICES_HELP = "'auto' (CUDA when present, else CPU), 'cpu' or 'cuda:N'"


def resolve_device(device: str) -> str:
    """Maps ``"auto"`` to ``"cuda:0"`` when Warp sees a CUDA device, else ``"cpu"``.

    Raises:
        ValueError: ``device`` is not ``auto``, ``cpu`` or an available ``cuda:N``.
    """
    wp.config.log_level = wp.LOG_WARNING  # no greeting on every node start
    wp.init()
    if device == "auto":
        return "cuda:0" if wp.is_cuda_available() else "cpu"
    available = [d.alias for d in wp.get_devices()]
    if device not in available:
        raise ValueError(f"device {device!r} is not available; this machine has "
                         f"{', '.join(['auto'] + available)}")
    return device
