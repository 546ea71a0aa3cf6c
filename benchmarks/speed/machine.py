"""The machine a speed table was measured on, and where the table goes, for the ``bench_*.py``
scripts beside this file (run as ``python benchmarks/speed/<script>.py``, which puts this folder
on ``sys.path``)."""

from __future__ import annotations

import platform
from pathlib import Path


def cpu_name() -> str:
    """The CPU's model name from ``/proc/cpuinfo``; else ``platform.processor()``; else ``"unknown CPU"``."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def write_report(path: Path, text: str) -> None:
    """Print a finished results table and write it to ``path`` (its folder created if missing)."""
    print(text)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
