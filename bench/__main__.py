"""Runs one bench by name: ``python -m bench <name> [args]``; the arguments after the name
go to the bench (``python -m bench <name> --help`` shows them). With no name, or with
``--help``, lists the benches, each with the first sentence of its module's docstring (read
from its source: listing imports none of them)."""

from __future__ import annotations

import ast
import importlib
import importlib.util
import re
import shutil
import sys
import textwrap

#: name -> module, grouped as the packages are; every module has a ``main()``.
BENCHES = {
    "suite": "bench.suite.runner",
    "cutting_speed": "bench.speed.cutting_speed",
    "kernel_times": "bench.speed.kernel_times",
    "frame_overheads": "bench.speed.frame_overheads",
    "meshless_speed": "bench.speed.meshless_speed",
    "splitting_cubes_speed": "bench.speed.splitting_cubes_speed",
    "encoders": "bench.speed.encoders",
    "latency": "bench.speed.latency",
    "cg_preconditioners": "bench.convergence.cg_preconditioners",
    "coarse_spaces": "bench.convergence.coarse_spaces",
    "meshless_accuracy": "bench.accuracy.meshless_accuracy",
    "splitting_cubes_accuracy": "bench.accuracy.splitting_cubes_accuracy",
    "occlusion_compare": "bench.accuracy.occlusion_compare",
    "mls_error_sources": "bench.accuracy.mls_error_sources",
    "cut_body_fem": "bench.accuracy.cut_body_fem",
    "cut_body_geometry": "bench.accuracy.cut_body_geometry",
    "dynamics": "bench.accuracy.dynamics",
    "haptic_feedback": "bench.haptics.feedback",
    "newton_peer": "bench.peers.newton_peer",
    "fuzz_poses": "bench.robustness.fuzz_poses",
    "stress_paths": "bench.robustness.stress_paths",
    "soak": "bench.robustness.soak",
    "recorder_load": "bench.robustness.recorder_load",
    "gpu_check": "bench.checks.gpu_check",
}
PROG = "python -m bench"


def summary(module: str) -> str:
    """The first sentence of ``module``'s docstring, from its source."""
    spec = importlib.util.find_spec(module)
    with open(spec.origin, encoding="utf-8") as f:
        doc = ast.get_docstring(ast.parse(f.read())) or ""
    paragraph = " ".join(doc.split("\n\n")[0].split()).replace("``", "")
    return re.split(r"\.\s+(?=[A-Z])", paragraph, maxsplit=1)[0].rstrip(".")


def usage() -> str:
    width = max(map(len, BENCHES))
    indent = " " * (6 + width)
    columns = max(60, shutil.get_terminal_size().columns - 1)
    lines = [f"usage: {PROG} <name> [args]", "",
             f"Runs one bench, passing it the arguments after its name ({PROG} <name> --help:",
             "the bench's own). Results go to docs/results/, docs/benchmarks.md links them.",
             "", "benches:"]
    group = None
    for name, module in BENCHES.items():
        package = module.split(".")[1]
        if package != group:
            group = package
            lines.append(f"  {package}:")
        lines.append(textwrap.fill(summary(module), columns,
                                   initial_indent=f"    {name:<{width}}  ",
                                   subsequent_indent=indent))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in BENCHES:
        print(f"{PROG}: no bench {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    sys.argv = [f"{PROG} {name}", *rest]  # the bench's parser reads them, and names itself so
    return importlib.import_module(BENCHES[name]).main() or 0


if __name__ == "__main__":
    sys.exit(main())
