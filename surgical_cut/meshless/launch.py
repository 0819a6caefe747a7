"""How the meshless kernels are laid out over threads: in lanes (several threads a phyxel,
by device) and over whole blocks (kernels that sum a block at a time)."""

from __future__ import annotations

import warp as wp

__all__ = ["REDUCE_BLOCK", "accumulate_in_block", "launch_over_blocks", "device_lanes"]

#: Threads of a block in the kernels that sum over it (``accumulate_in_block``, the
#: coarse space's ``launch_tiled`` kernels): one width, as Warp builds a module per width.
REDUCE_BLOCK = 256


@wp.func
def accumulate_in_block(part: wp.float64, scalars: wp.array(dtype=wp.float64), slot: int):
    """scalars[slot] += the sum of ``part`` over the thread block: one atomic a block, so
    that a dot product is a by-product of the kernel that makes one of its vectors (no pass
    of its own). Every thread of the block must call it (no return before), so the kernel
    is launched over whole blocks (``launch_over_blocks``)."""
    wp.tile_atomic_add(scalars, wp.tile_sum(wp.tile(part)), offset=slot)


def launch_over_blocks(kernel, count: int, inputs: list, outputs: list, device) -> None:
    """A kernel over ``count`` threads that reduces by blocks (``accumulate_in_block``, a
    block's largest speed): launched over whole blocks of ``REDUCE_BLOCK``, the threads past
    ``count`` taking part with nothing."""
    blocks = -(-count // REDUCE_BLOCK)
    wp.launch(kernel, dim=blocks * REDUCE_BLOCK, inputs=inputs, outputs=outputs,
              block_dim=REDUCE_BLOCK, device=device)


def device_lanes(table: dict[str, int], device, lanes: int | None) -> int:
    """Threads a phyxel for a kernel in lanes: ``lanes``, or when None ``table``'s value for
    the kind of ``device`` ("cpu" or "cuda"). Raises ValueError below 1."""
    chosen = table["cuda" if wp.get_device(device).is_cuda else "cpu"] if lanes is None \
        else int(lanes)
    if chosen < 1:
        raise ValueError(f"lanes must be at least 1, got {lanes!r}")
    return chosen
