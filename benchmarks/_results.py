"""What every benchmark script does with its Markdown: write it (atomically, beside the others) and print it."""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path


def write_results(path: Path, lines: list[str]) -> None:
    """Write ``lines`` to ``path`` (a temporary file renamed into place, so a crash leaves the old results) and
    print them."""
    text = "\n".join(lines).rstrip("\n") + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.part")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    print(text, end="")


def machine() -> str:
    """Where and when a benchmark ran: architecture, OS, Python, cores, load average now, date."""
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "n/a"
    return (f"{platform.machine()} {platform.system()}, Python {platform.python_version()}, {os.cpu_count()} cores "
            f"shared with other jobs (load average {load} at the end), {time.strftime('%Y-%m-%d')}")
