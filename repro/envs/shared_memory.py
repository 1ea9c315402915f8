"""The shared-memory layout of one process-backend worker: its actions, observations, rewards and flags."""

from __future__ import annotations

import numpy as np

from repro.envs.icub_env import ACTION_SIZE
from repro.envs.observation import OBSERVATION_SIZE


class SharedArrays:
    """One worker's actions, observations, rewards and flags in a shared byte buffer."""

    def __init__(self, buffer, num_robots: int):
        layout = [
            ("actions", (num_robots, ACTION_SIZE), np.float64),
            ("obs", (num_robots, OBSERVATION_SIZE), np.float32),
            ("reward", (num_robots,), np.float64),
            ("flags", (num_robots, 3), bool),  # terminated, truncated, physics_blowup
        ]
        offset = 0
        for name, shape, dtype in layout:
            count = int(np.prod(shape))
            setattr(self, name, np.frombuffer(buffer, dtype, count, offset).reshape(shape))
            offset += count * np.dtype(dtype).itemsize
            offset += -offset % 8  # keep every array 8-byte aligned

    @staticmethod
    def size(num_robots: int) -> int:
        sizes = [num_robots * ACTION_SIZE * 8, num_robots * OBSERVATION_SIZE * 4, num_robots * 8, num_robots * 3]
        return sum(s + (-s % 8) for s in sizes)
