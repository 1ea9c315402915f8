"""Facts about the machine a run or benchmark ran on, for run.json, `repro bench` and the golden test sets."""

from __future__ import annotations

import contextlib
from pathlib import Path


def cpuinfo(field: str) -> str | None:
    """A field of /proc/cpuinfo's first processor ("model name", "vendor_id"); None where there is no such file."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(field):
                return line.split(":", 1)[1].strip()
    return None
