"""Many robots at once: N iCubs over W worker processes (or Ray actors), batched numpy arrays in and out.

Each robot has its own PyBullet DIRECT client. A worker owns a contiguous slice of robots as one `RobotBatch`
(`repro.envs.worker.RobotGroup`): it steps their physics one after the other, then computes everything else for all
of them in one numpy pass; the workers run in parallel. Episodes are synchronized windows (`repro.envs.windows`).
The workers are a `repro.envs.pool.WorkerPool`: processes on this machine (`repro.envs.processes`, shared-memory or
pipe transport) or Ray actors (`repro.envs.ray_backend`); their infos are merged by `repro.envs.infos`.
"""

from __future__ import annotations

import contextlib

import numpy as np

from repro.envs.icub_env import ACTION_SIZE, EnvConfig, action_space, observation_space
from repro.envs.infos import merge_infos
from repro.envs.model import prepare
from repro.envs.pool import HANG_TIMEOUT, WorkerError, WorkerPool, available_cores
from repro.envs.processes import ProcessPool
from repro.envs.ray_backend import RayPool
from repro.envs.windows import split_robots
from repro.envs.worker import RewardSpec, build_reward
from repro.errors import EnvClosedError
from repro.rewards.structures import DEFAULT_STRUCTURE

BACKENDS = ("process", "ray")
TRANSPORTS = ("shm", "pipe")


class VectorEnv:
    """N iCubs in W workers with synchronized episode windows. Batched numpy in and out.

    Args:
        num_robots: N >= 1.
        num_workers: W in [1, N]; default min(cores available, N).
        env_config: the task (`EnvConfig`); `episode_steps` is the window length in control steps.
        reward: a reward structure name for `repro.rewards.structures.make_reward`, or a picklable callable of the
            robot state (each robot gets its own deep copy).
        seed: robot i is seeded with seed + i at its first reset, then with `window_seed` at each window's start.
        start_episode: index of the first window (a resumed run restarts at its checkpoint's episode).
        backend: "process" (worker processes on this machine) or "ray" (Ray actors, local or a cluster).
        transport: process backend only: "shm" (shared memory) or "pipe" (everything pickled).
        hang_timeout: s a worker may go without finishing one robot's reset or step before it is declared hung.
        ray_address: Ray backend only: cluster to join (default `RAY_ADDRESS`, else a local Ray is started).

    `reset() -> obs (N, O) float32` (O = OBSERVATION_SIZE); `step(actions (N, 32)) -> obs, reward (N,), terminated (N,),
    truncated (N,), info`, where info has per robot "skill_rewards" {skill: (N,)}, "achievements" {edge: (N,)} (and
    every other numeric key of the single-robot step info), "time_outs" (N,) bool (truncated by the window, not
    terminated), "physics_blowup" (N,) bool, and the window counters "episode" (index k of the window this step
    belongs to) and "window_step" (control steps taken in it, `episode_steps` at its last step). The returned
    observation of a robot that terminated, or of every robot at the window's end, is the fresh one after its reset.
    """

    def __init__(
        self,
        num_robots: int,
        num_workers: int | None = None,
        env_config: EnvConfig | None = None,
        reward: RewardSpec = DEFAULT_STRUCTURE,
        seed: int = 0,
        backend: str = "process",
        transport: str = "shm",
        hang_timeout: float = HANG_TIMEOUT,
        ray_address: str | None = None,
        start_episode: int = 0,
    ):
        env_config = EnvConfig() if env_config is None else env_config
        _check_count("num_robots", num_robots)
        if num_workers is None:
            num_workers = min(available_cores(), num_robots)
        _check_count("num_workers", num_workers)
        if num_workers > num_robots:
            raise ValueError(
                f"num_workers ({num_workers}) exceeds num_robots ({num_robots}): every worker needs at least one "
                f"robot; use num_workers between 1 and {num_robots}"
            )
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
        if transport not in TRANSPORTS:
            raise ValueError(f"unknown transport {transport!r}; valid: {', '.join(TRANSPORTS)}")
        if not isinstance(env_config, EnvConfig):
            raise TypeError(f"env_config must be an EnvConfig, got {type(env_config).__name__}")
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
            raise TypeError(f"seed must be an integer, got {seed!r}")
        if not hang_timeout > 0:
            raise ValueError(f"hang_timeout must be a positive number of seconds, got {hang_timeout!r}")
        build_reward(reward)  # an unknown name or a bad value fails here, with the valid ones, not in every worker

        self.num_robots = num_robots
        self.num_workers = num_workers
        self.env_config = env_config
        self.episode_steps = env_config.episode_steps
        self.backend = backend
        self.slices = split_robots(num_robots, num_workers)
        self.episode = start_episode - 1  # index of the current window; start_episode - 1 before the first reset
        self.window_step = -1  # -1 before the first reset
        self._pool: WorkerPool | None = None

        prepare()  # build the model cache once, before the workers race for it
        if backend == "process":
            self._pool = ProcessPool(self.slices, env_config, reward, int(seed), transport, hang_timeout)
        else:
            self._pool = RayPool(self.slices, env_config, reward, int(seed), hang_timeout, ray_address)
        self.single_observation_space = observation_space()
        self.single_action_space = action_space()

    @property
    def worker_pids(self) -> list[int]:
        """Operating-system process ids of the workers (on their machines, for the Ray backend)."""
        return self._live_pool().pids

    def _live_pool(self):
        if self._pool is None:  # EnvClosedError is a RuntimeError too
            raise EnvClosedError("the vector env is closed (or a worker failed and every worker was shut down)")
        return self._pool

    def _call(self, method: str, *args):
        pool = self._live_pool()
        try:
            return getattr(pool, method)(*args)
        except WorkerError:
            self._pool = None  # the pool has already shut its workers down
            raise

    def reset(self) -> np.ndarray:
        """Reset every robot together and start a new episode window. Returns obs (N, O) float32."""
        self.episode += 1
        self.window_step = 0
        parts = self._call("reset", self.episode, f"resetting for episode window {self.episode}")
        return np.concatenate(parts, axis=0)

    def step(self, actions):
        """Advance every robot one control step (see the class docstring for what comes back)."""
        if self.window_step < 0:
            raise RuntimeError("call reset() before step()")
        actions = self._check_actions(actions)
        self.window_step += 1
        window_end = self.window_step >= self.episode_steps
        doing = f"stepping (control step {self.window_step} of episode window {self.episode})"
        parts = self._call("step", [actions[r.start : r.stop] for r in self.slices], window_end, doing)
        obs = np.concatenate([p[0] for p in parts], axis=0)
        reward = np.concatenate([p[1] for p in parts], axis=0)
        terminated = np.concatenate([p[2] for p in parts], axis=0)
        truncated = np.concatenate([p[3] for p in parts], axis=0)
        info = merge_infos([p[5] for p in parts], self.slices, self.num_robots)
        info["physics_blowup"] = np.concatenate([p[4] for p in parts], axis=0)
        info["time_outs"] = truncated & ~terminated
        info["episode"] = self.episode
        info["window_step"] = self.window_step
        if window_end:
            self.episode += 1
            self.window_step = 0
        return obs, reward, terminated, truncated, info

    def _check_actions(self, actions) -> np.ndarray:
        actions = np.asarray(actions, dtype=np.float64)
        expected = (self.num_robots, ACTION_SIZE)
        if actions.shape != expected:
            raise ValueError(f"actions have shape {actions.shape}; expected {expected} (robots, joints)")
        bad = ~np.isfinite(actions)
        if bad.any():
            robots = sorted(set(np.nonzero(bad)[0].tolist()))
            raise ValueError(f"actions contain NaN or inf for robots {robots[:10]}{'...' if len(robots) > 10 else ''}")
        return actions

    def close(self) -> None:
        """Stop every worker (idempotent)."""
        if self._pool is not None:
            pool, self._pool = self._pool, None
            pool.close()

    def __enter__(self) -> VectorEnv:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        with contextlib.suppress(Exception):
            self.close()


def _check_count(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
