"""Action clamping, the paper's rule: one torque limit for all joints that grows linearly from 0 to 1 over the first
part of each episode. Numpy only, so the figures can say what torque a robot had at a recorded step."""

from __future__ import annotations

import numpy as np


def clamp_coefficient(step, episode_steps: int, ramp_fraction: float, clamp: bool = True) -> np.ndarray:
    """The share of its stall torque a robot has at control step `step` (0-based; an int or an array of them)."""
    step = np.asarray(step, dtype=np.float64)
    if not clamp:
        return np.ones_like(step)
    return np.minimum(1.0, step / (ramp_fraction * episode_steps))
