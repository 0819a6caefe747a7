"""What machine a benchmark ran on, for the tables it writes."""

from __future__ import annotations

import os
import platform


def describe() -> str:
    """CPU model and core count (and the GPU when Warp sees one), one line."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            model = next(line.split(":", 1)[1].strip() for line in f
                         if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    text = f"{model}, {os.cpu_count()} cores, Python {platform.python_version()}"
    try:
        import warp as wp

        wp.config.log_level = wp.LOG_WARNING
        wp.init()
        if wp.is_cuda_available():
            text += f", GPU {wp.get_device('cuda:0').name}"
    except ImportError:
        pass
    return text


def write_doc(name: str, lines: list[str]) -> None:
    """Writes ``docs/<name>`` from a bench's lines and says so."""
    from pathlib import Path

    docs = Path(__file__).resolve().parent.parent / "docs"
    docs.mkdir(exist_ok=True)
    (docs / name).write_text("\n".join(lines) + "\n")
    print(f"wrote {docs / name}")


def device_bench(parser) -> tuple:
    """Adds ``--device`` to a bench's parser, parses, starts Warp quietly; returns the
    arguments and the device kind ('cpu' or 'cuda') that names the bench's doc."""
    import warp as wp

    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    return args, "cuda" if args.device.startswith("cuda") else "cpu"
