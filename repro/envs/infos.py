"""Worker info dicts merged into one over all robots."""

from __future__ import annotations

import numpy as np


def merge_infos(parts: list[dict], slices: list[range], num_robots: int) -> dict:
    """Worker info dicts -> one dict over all robots (0 where a worker's robots did not report a key)."""
    out: dict = {}
    for part, robots in zip(parts, slices, strict=True):
        _merge_into(out, part, slice(robots.start, robots.stop), num_robots)
    return out


def _merge_into(out: dict, part: dict, where: slice, n: int) -> None:
    for key, value in part.items():
        if isinstance(value, dict):
            _merge_into(out.setdefault(key, {}), value, where, n)
            continue
        if key not in out:
            out[key] = np.zeros((n, *value.shape[1:]), value.dtype)
        out[key][where] = value
