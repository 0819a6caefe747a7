"""What machine a bench ran on, where its results go (``docs/results/``), and its progress
while it runs."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

#: The generated results: every bench's table, the suite's JSON and the charts.
RESULTS = Path(__file__).resolve().parent.parent / "docs" / "results"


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


def commit() -> str:
    """The code measured: $BENCH_COMMIT (a checkout copied without .git, as on the GPU
    machine), else git's short HEAD, else 'unknown'."""
    if os.environ.get("BENCH_COMMIT"):
        return os.environ["BENCH_COMMIT"]
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, cwd=Path(__file__).resolve().parent,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def write_doc(name: str, lines: list[str]) -> Path:
    """Writes ``docs/results/<name>`` from a bench's lines, says so and returns its path."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / name
    path.write_text("\n".join(lines) + "\n")
    print(f"wrote {path}")
    return path


def device_bench(parser) -> tuple:
    """Adds ``--device`` to a bench's parser, parses, starts Warp quietly; returns the
    arguments and the device kind ('cpu' or 'cuda') that names the bench's doc."""
    import warp as wp

    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    return args, "cuda" if args.device.startswith("cuda") else "cpu"


class Progress:
    """A progress bar on stderr over a bench's runs (tqdm): ``step(what)`` before each run
    names it and counts the one before as done; ``say`` prints a line above the bar.
    Without tqdm (a GPU machine that cannot install it), each run's name is printed."""

    def __init__(self, total: int, unit: str = "run"):
        try:
            from tqdm import tqdm
        except ImportError:
            tqdm = None
        self._bar = None if tqdm is None else tqdm(total=total, unit=unit, file=sys.stderr,
                                                   dynamic_ncols=True)
        self._total, self._done, self._started = total, 0, False

    def step(self, what: str) -> None:
        if self._started:
            self._advance()
        self._started = True
        if self._bar is None:
            print(f"[{self._done + 1}/{self._total}] {what}", file=sys.stderr, flush=True)
        else:
            self._bar.set_description_str(what[:50])

    def say(self, text: str) -> None:
        if self._bar is None:
            print(text, flush=True)
        else:
            self._bar.write(text)

    def close(self) -> None:
        if self._started:
            self._advance()
        if self._bar is not None:
            self._bar.set_description_str("done")
            self._bar.close()

    def _advance(self) -> None:
        self._done += 1
        if self._bar is not None:
            self._bar.update()
