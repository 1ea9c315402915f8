"""The interface a vector env's workers implement, and what every backend shares.

`VectorEnv` drives a `WorkerPool`: the process backend (`repro.envs.processes.ProcessPool`, worker processes on this
machine) and the Ray backend (`repro.envs.ray_backend.RayPool`, Ray actors) both implement it, and neither imports
the vector env. A pool holds one worker per contiguous slice of robots; each call returns one part per worker, in
worker order, and a worker that dies, hangs or raises surfaces as `WorkerError` after every worker is shut down.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Protocol

import numpy as np

HANG_TIMEOUT = 20.0  # s a worker may go without finishing any robot's reset or step before it is declared hung
START_TIMEOUT = 120.0  # s for a fresh worker to import its modules and build its robots (slow on a loaded machine)
# One thread per worker: BLAS threads from W workers would fight over the same cores.
SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def available_cores() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class WorkerPool(Protocol):
    """Workers stepping slices of robots. `doing` says what the call is for, in the error a failure raises."""

    @property
    def pids(self) -> list[int]:
        """Operating-system process ids of the workers (on their machines)."""

    def reset(self, window: int, doing: str) -> list[np.ndarray]:
        """`RobotGroup.reset(window)` in every worker: one obs (k, O) per worker."""

    def step(self, actions: list[np.ndarray], window_end: bool, doing: str) -> list[tuple]:
        """`RobotGroup.step(actions[w], window_end)` in every worker w: one tuple per worker."""

    def close(self) -> None:
        """Stop every worker (their robots closed first when they still answer)."""


class WorkerError(RuntimeError):
    """A worker died, hung or raised. `worker` is its index, `doing` what it was asked to do."""

    def __init__(self, message: str, worker: int, doing: str):
        super().__init__(message)
        self.worker = worker
        self.doing = doing



def describe_robots(robots: Sequence[int]) -> str:
    return f"robot {robots[0]}" if len(robots) == 1 else f"robots {robots[0]}-{robots[-1]}"



def robot_phrase(robot: int | None) -> str:
    if robot is None:
        return ""
    return " (between robots)" if robot < 0 else f", at robot {robot}"

