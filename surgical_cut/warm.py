"""Every Warp kernel of the package, compiled and loaded before a session's first frame.

Warp compiles a module the first time one of its kernels is launched on a device, and keeps
the binary in its kernel cache (``WARP_CACHE_PATH``, by default under the user's cache
folder). Left to itself, a session's first cut would compile the cut's, the occlusion
disks' and the pieces' kernels in the middle of a frame: seconds on a 2-core CPU, during
which a 1 kHz tool stream piles up. :func:`warm_kernels` loads them all at once instead,
in parallel, from the cache when it has them; a :class:`~surgical_cut.Simulation` does so
when it is made, so no frame ever compiles.

``surgical_cut_warm`` (this module's ``main``) fills the cache once after installing::

    surgical_cut_warm --device cpu
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import warp as wp

__all__ = ["warm_kernels"]


def warm_kernels(device: str) -> float:
    """Compiles (or loads from the kernel cache) every kernel of the package on ``device``.

    Args:
        device: a Warp device alias, e.g. ``"cpu"`` or ``"cuda:0"``.

    Returns:
        the seconds it took: a few with a full cache, tens on a cold 2-core CPU.
    """
    from . import simulation  # noqa: F401  (imports every subsystem and its kernels)

    start = time.perf_counter()
    wp.load_module(__package__, device=device, recursive=True, max_workers=os.cpu_count() or 1)
    return time.perf_counter() - start


def main(argv=None) -> int:
    """Console script ``surgical_cut_warm``: fills the kernel cache for a device."""
    from .simulation import resolve_device

    ap = argparse.ArgumentParser(prog="surgical_cut_warm", description=(
        "Compiles every Warp kernel of surgical_cut into the kernel cache, so that the first "
        "session on this machine starts without compiling."))
    ap.add_argument("--device", default="auto", help="'auto' (CUDA when present, else CPU), "
                    "'cpu' or 'cuda:N'")
    args = ap.parse_args(argv)
    try:
        device = resolve_device(args.device)
    except ValueError as exc:
        print(f"surgical_cut_warm: error: {exc}", file=sys.stderr)
        return 2
    seconds = warm_kernels(device)
    print(f"surgical_cut_warm: every kernel ready on {device} in {seconds:.1f} s "
          f"(kernel cache: {wp.config.kernel_cache_dir})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
