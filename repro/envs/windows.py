"""Episode windows: how N robots are seeded window after window, and split into contiguous slices over workers.

Episodes are synchronized windows of `EnvConfig.episode_steps` control steps: every robot starts a window together,
a robot that terminates early is reset in place and keeps counting toward the same window, and at the window's end
every robot is truncated and reset (`repro.envs.worker.RobotGroup` does it; `repro.envs.vector.VectorEnv` counts).
"""

from __future__ import annotations

import numpy as np


def window_seed(seed: int, robot: int, window: int) -> int:
    """Seed of `robot` at the start of episode window `window`: a run resumed at any window replays it exactly."""
    if window == 0:
        return seed + robot
    return int(np.random.SeedSequence([seed, robot, window]).generate_state(1)[0])


def split_robots(num_robots: int, num_workers: int) -> list[range]:
    """Contiguous robot index ranges, one per worker, sizes differing by at most one."""
    bounds = np.linspace(0, num_robots, num_workers + 1).round().astype(int)
    return [range(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
