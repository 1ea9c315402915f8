"""Facts about the machine a run or benchmark ran on, for run.json, `repro bench` and the golden test sets."""

from __future__ import annotations

import contextlib
from pathlib import Path


def cpuinfo(field: str) -> str | None:
    """A field of /proc/cpuinfo's first processor ("model name", "vendor_id", "model"), by its exact name; None where
    there is no such field or file."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            name, _, value = line.partition(":")
            if name.strip() == field:
                return value.strip()
    return None
