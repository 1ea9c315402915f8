"""The worker side of the vector env: one worker's robots as a `RobotGroup`, used in-process by both backends.

`RobotGroup` is the `RobotBatch` of a worker's slice of robots with its episode windows; the process backend runs
one in each worker process (`repro.envs.processes`), the Ray backend one in each actor (`repro.envs.ray_backend`).
"""

from __future__ import annotations

import copy
import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from gymnasium.utils import seeding

from repro.envs.batch import RobotBatch
from repro.envs.icub_env import EnvConfig
from repro.envs.windows import window_seed
from repro.rewards.structures import RewardStructure, make_reward

RewardSpec = str | Callable[..., Any]


def build_reward(reward: RewardSpec):
    """A fresh reward evaluator for one robot: `make_reward` of a name or structure, a deep copy of a callable."""
    if isinstance(reward, str | RewardStructure):
        return make_reward(reward)
    if callable(reward):
        return copy.deepcopy(reward)  # each robot keeps its own achievement state
    raise TypeError(
        f"reward must be a reward structure name, a RewardStructure or a callable of the robot state, got {reward!r}"
    )


class RobotGroup:
    """The robots of one worker: one `RobotBatch`, with episode windows. Used in-process by both backends.

    `progress` (int64, 2) is [operations finished, robot being worked on or -1 between commands]; the parent
    watches it to tell a slow worker from a hung one.
    """

    def __init__(self, robot_ids: Sequence[int], env_config: EnvConfig, reward: RewardSpec, seed: int, progress=None):
        self.robot_ids = list(robot_ids)
        self.progress = np.zeros(2, np.int64) if progress is None else progress
        self.progress[1] = self.robot_ids[0]
        self.batch = RobotBatch(len(self.robot_ids), env_config, build_reward(reward), on_robot=self._robot_done,
                                robot_ids=self.robot_ids)  # fmt: skip
        self._idle()
        self.seed = seed
        self.window = 0
        self.generators: list[np.random.Generator] = []

    def _finish(self) -> None:
        self.progress[0] += 1

    def _robot_done(self, k: int) -> None:
        self._finish()
        self.progress[1] = self.robot_ids[min(k + 1, len(self.robot_ids) - 1)]

    def _idle(self) -> None:
        self.progress[1] = -1

    def ready(self) -> bool:
        return True

    def pid(self) -> int:
        return os.getpid()

    def progress_snapshot(self) -> tuple[int, int]:
        return int(self.progress[0]), int(self.progress[1])

    def _reset_window(self, window: int) -> np.ndarray:
        self.window = window
        self.generators = [seeding.np_random(window_seed(self.seed, i, window))[0] for i in self.robot_ids]
        return self.batch.reset(range(len(self.robot_ids)), self.generators)

    def reset(self, window: int) -> np.ndarray:
        """Reset every robot to start episode window `window`, each seeded with `window_seed`. Returns obs (k, O)."""
        self.progress[1] = self.robot_ids[0]
        obs = self._reset_window(window)
        self._finish()
        self._idle()
        return obs

    def step(self, actions: np.ndarray, window_end: bool):
        """Step every robot; reset those that terminated, or all at the window's end.

        Returns:
            (obs (k, O) float32, reward (k,), terminated (k,), truncated (k,), physics_blowup (k,), info) where
            obs is the fresh observation for robots that were reset, and info maps each key of the step info to a
            (k, ...) array (nested dicts kept nested).
        """
        self.progress[1] = self.robot_ids[0]
        obs, reward, terminated, _, info = self.batch.step(actions)
        blowup = info.pop("physics_blowup")
        if window_end:
            obs = self._reset_window(self.window + 1)
        elif terminated.any():
            done = np.flatnonzero(terminated)  # reset in place: their generators continue within the window
            obs[done] = self.batch.reset(done, [self.generators[i] for i in done])
        self._finish()
        self._idle()
        truncated = np.full(len(self.robot_ids), bool(window_end))
        return obs, reward, terminated, truncated, blowup, info

    def close(self) -> None:
        self.batch.close()
