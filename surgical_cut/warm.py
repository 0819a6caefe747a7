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

from .cut_surface import coupling_kernels
from .devices import DEVICES_HELP, resolve_device
from .meshless import elasticity, mls_kernels, pieces, rest_map, substepper, tearing
from .meshless.explicit import kernels as explicit_kernels
from .meshless.implicit import cg, coarse
from .meshless.implicit import kernels as implicit_kernels
from .occlusion import kernels as occlusion_kernels
from .splitting_cubes import kernels as splitting_cubes_kernels

__all__ = ["warm_kernels", "KERNEL_MODULES"]

#: Every module that holds kernels a session can launch.
KERNEL_MODULES = (mls_kernels, elasticity, explicit_kernels, implicit_kernels, cg, coarse,
                  substepper, pieces, tearing, rest_map, occlusion_kernels,
                  splitting_cubes_kernels, coupling_kernels)


def warm_kernels(device: str) -> float:
    """Compiles (or loads from the kernel cache) every kernel of the package on ``device``.

    Args:
        device: a Warp device alias, e.g. ``"cpu"`` or ``"cuda:0"``.

    Returns:
        the seconds it took: a few with a full cache, tens on a cold 2-core CPU.
    """
    start = time.perf_counter()
    wp.force_load(device=device, modules=[wp.get_module(m.__name__) for m in KERNEL_MODULES],
                  max_workers=os.cpu_count() or 1)
    return time.perf_counter() - start


def main(argv=None) -> int:
    """Console script ``surgical_cut_warm``: fills the kernel cache for a device."""
    ap = argparse.ArgumentParser(prog="surgical_cut_warm", description=(
        "Compiles every Warp kernel of surgical_cut into the kernel cache, so that the first "
        "session on this machine starts without compiling."))
    ap.add_argument("--device", default="auto", help=DEVICES_HELP)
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
