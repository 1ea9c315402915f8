"""Many robots at once: N iCubs over W worker processes (or Ray actors), batched numpy arrays in and out.

Each robot has its own PyBullet DIRECT client. A worker owns a contiguous slice of robots as one `RobotBatch`: it
steps their physics one after the other, then computes everything else for all of them in one numpy pass; the
workers run in parallel. Episodes are synchronized windows of
`EnvConfig.episode_steps` control steps: every robot starts a window together, a robot that terminates early is reset
in place and keeps counting toward the same window, and at the window's end every robot is truncated and reset.

Transport (process backend): the command travels on a pipe; with `transport="shm"` the actions, observations,
rewards and flags live in shared memory and only the small info dict is pickled, with `"pipe"` everything is pickled.
`repro bench` measures both; shared memory is the default (see the bench figures in the README).

A worker that dies is detected at once (its process sentinel); one that makes no progress (no robot finished its
command) for `hang_timeout` seconds is declared hung. Both raise `WorkerError` naming the worker, its robots and what
it was doing, and every worker is shut down.
"""

from __future__ import annotations

import contextlib
import copy
import multiprocessing as mp
import os
import signal
import time
import traceback
from collections.abc import Callable, Sequence
from multiprocessing.connection import wait
from typing import Any

import numpy as np
from gymnasium.utils import seeding

from repro.envs.batch import RobotBatch
from repro.envs.icub_env import EnvConfig
from repro.envs.joints import JOINT_NAMES
from repro.envs.observation import OBSERVATION_SIZE

ACTION_SIZE = len(JOINT_NAMES)
BACKENDS = ("process", "ray")
TRANSPORTS = ("shm", "pipe")
HANG_TIMEOUT = 20.0  # s a worker may go without finishing any robot's reset or step before it is declared hung
START_TIMEOUT = 120.0  # s for a fresh worker to import its modules (slow on a loaded machine)
POLL_INTERVAL = 0.05  # s between liveness checks while waiting for workers
START_METHOD = "spawn"  # the parent may hold torch threads (rl_games): forking it is unsafe
# One thread per worker: BLAS threads from W workers would fight over the same cores.
SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

RewardSpec = str | Callable[..., Any]


class WorkerError(RuntimeError):
    """A worker died, hung or raised. `worker` is its index, `doing` what it was asked to do."""

    def __init__(self, message: str, worker: int, doing: str):
        super().__init__(message)
        self.worker = worker
        self.doing = doing


def available_cores() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def build_reward(reward: RewardSpec):
    """A fresh reward evaluator for one robot: `make_reward` of a name or structure, a deep copy of a callable."""
    from repro.rewards.structures import RewardStructure, make_reward

    if isinstance(reward, str | RewardStructure):
        return make_reward(reward)
    if callable(reward):
        return copy.deepcopy(reward)  # each robot keeps its own achievement state
    raise TypeError(
        f"reward must be a reward structure name, a RewardStructure or a callable of the robot state, got {reward!r}"
    )


def window_seed(seed: int, robot: int, window: int) -> int:
    """Seed of `robot` at the start of episode window `window`: a run resumed at any window replays it exactly."""
    if window == 0:
        return seed + robot
    return int(np.random.SeedSequence([seed, robot, window]).generate_state(1)[0])


def split_robots(num_robots: int, num_workers: int) -> list[range]:
    """Contiguous robot index ranges, one per worker, sizes differing by at most one."""
    bounds = np.linspace(0, num_robots, num_workers + 1).round().astype(int)
    return [range(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


def describe_robots(robots: Sequence[int]) -> str:
    return f"robot {robots[0]}" if len(robots) == 1 else f"robots {robots[0]}-{robots[-1]}"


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


class _SharedArrays:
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


def _worker_main(index, conn, robot_ids, env_config, reward, seed, progress_buffer, shared_buffer) -> None:
    """Body of one worker process: build the robots, then serve reset/step/close commands until told to stop."""
    # Stopping is the parent's job (it closes its workers): a Ctrl-C to the whole process group is ignored here, a
    # SIGTERM (the group's, or multiprocessing's at exit) ends the worker at once without a traceback. A training
    # parent starts workers with both blocked (repro.experiments.runs.StopSignals), so none is lost before this.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: os._exit(128 + signal.SIGTERM))
    signal.pthread_sigmask(signal.SIG_UNBLOCK, (signal.SIGINT, signal.SIGTERM))
    progress = np.frombuffer(progress_buffer, np.int64)
    progress[0] += 1  # alive: the imports are done
    shared = _SharedArrays(shared_buffer, len(robot_ids)) if shared_buffer is not None else None
    try:
        group = RobotGroup(robot_ids, env_config, reward, seed, progress)
    except BaseException:
        conn.send(("error", traceback.format_exc()))
        return
    conn.send(("ok", None))
    while True:
        try:
            command, payload = conn.recv()
        except (EOFError, OSError):  # the parent is gone
            break
        try:
            if command == "close":
                group.close()
                conn.send(("ok", None))
                break
            if command == "reset":
                obs = group.reset(payload)
                if shared is None:
                    conn.send(("ok", obs))
                else:
                    shared.obs[:] = obs
                    conn.send(("ok", None))
            elif command == "step":
                if shared is None:
                    actions, window_end = payload
                    conn.send(("ok", group.step(actions, window_end)))
                else:
                    obs, reward_, terminated, truncated, blowup, info = group.step(shared.actions, payload)
                    shared.obs[:] = obs
                    shared.reward[:] = reward_
                    shared.flags[:] = np.stack([terminated, truncated, blowup], axis=1)
                    conn.send(("ok", info))
            else:
                raise ValueError(f"unknown worker command {command!r}")
        except BaseException:
            conn.send(("error", traceback.format_exc()))


@contextlib.contextmanager
def _environment(variables: dict[str, str]):
    """Set environment variables for the children started inside the block, then restore the parent's."""
    saved = {k: os.environ.get(k) for k in variables}
    os.environ.update(variables)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def robot_phrase(robot: int | None) -> str:
    if robot is None:
        return ""
    return " (between robots)" if robot < 0 else f", at robot {robot}"


def _exit_reason(exitcode: int | None) -> str:
    if exitcode is None:
        return "exited"
    if exitcode < 0:
        try:
            return f"was killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"was killed by signal {-exitcode}"
    return f"exited with code {exitcode}"


class ProcessPool:
    """Worker processes on this machine, one pipe (and optionally one shared buffer) each."""

    def __init__(self, slices, env_config, reward, seed, transport="shm", hang_timeout=HANG_TIMEOUT):
        self.slices = slices
        self.transport = transport
        self.hang_timeout = hang_timeout
        ctx = mp.get_context(START_METHOD)
        self.conns, self.processes, self.progress, self.shared = [], [], [], []
        try:
            with _environment(SINGLE_THREAD_ENV):
                for w, robots in enumerate(slices):
                    parent, child = ctx.Pipe()
                    progress_buffer = ctx.RawArray("b", 16)
                    shared_buffer = ctx.RawArray("b", _SharedArrays.size(len(robots))) if transport == "shm" else None
                    process = ctx.Process(
                        target=_worker_main,
                        args=(w, child, list(robots), env_config, reward, seed, progress_buffer, shared_buffer),
                        name=f"repro-robots-{w}",
                        daemon=True,
                    )
                    process.start()
                    child.close()
                    self.conns.append(parent)
                    self.processes.append(process)
                    self.progress.append(np.frombuffer(progress_buffer, np.int64))
                    self.shared.append(_SharedArrays(shared_buffer, len(robots)) if shared_buffer else None)
            self._gather("building its robots", start=True)
        except BaseException:
            self.kill()
            raise

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self.processes]

    def _name(self, w: int) -> str:
        return f"worker {w} (pid {self.processes[w].pid}, {describe_robots(self.slices[w])})"

    def _gather(self, doing: str, start: bool = False) -> list:
        pending = set(range(len(self.processes)))
        results: list = [None] * len(self.processes)
        seen = {w: (int(self.progress[w][0]), time.monotonic()) for w in pending}
        while pending:
            waitables = [self.conns[w] for w in pending] + [self.processes[w].sentinel for w in pending]
            wait(waitables, timeout=POLL_INTERVAL)
            now = time.monotonic()
            for w in sorted(pending):
                if self.conns[w].poll():
                    try:
                        status, payload = self.conns[w].recv()
                    except (EOFError, OSError):
                        self._fail(w, doing, f"{_exit_reason(self.processes[w].exitcode)} while {doing}")
                    if status == "error":
                        self._fail(w, doing, f"raised while {doing}:\n{payload}")
                    results[w] = payload
                    pending.discard(w)
                elif not self.processes[w].is_alive():
                    self.processes[w].join(1.0)
                    self._fail(w, doing, f"{_exit_reason(self.processes[w].exitcode)} while {doing}")
                else:
                    count, robot = int(self.progress[w][0]), int(self.progress[w][1])
                    if count != seen[w][0]:
                        seen[w] = (count, now)
                    limit = START_TIMEOUT if start and count == 0 else self.hang_timeout
                    if now - seen[w][1] > limit:
                        what = "starting (importing modules)" if count == 0 else f"{doing}{robot_phrase(robot)}"
                        self._fail(w, doing, f"made no progress for {limit:.1f} s while {what}: it is hung")
        return results

    def _fail(self, w: int, doing: str, what: str):
        message = f"{self._name(w)} {what}"
        self.kill()
        raise WorkerError(message, w, doing)

    def _send(self, w: int, message: tuple, doing: str) -> None:
        try:
            self.conns[w].send(message)
        except (BrokenPipeError, ConnectionResetError, EOFError):
            self.processes[w].join(1.0)
            self._fail(w, doing, f"{_exit_reason(self.processes[w].exitcode)} before {doing}")

    def reset(self, window: int, doing: str) -> list[np.ndarray]:
        for w in range(len(self.conns)):
            self._send(w, ("reset", window), doing)
        results = self._gather(doing)
        if self.transport == "shm":
            return [s.obs.copy() for s in self.shared]
        return results

    def step(self, actions: list[np.ndarray], window_end: bool, doing: str) -> list[tuple]:
        for w in range(len(self.conns)):
            if self.transport == "shm":
                self.shared[w].actions[:] = actions[w]
                self._send(w, ("step", window_end), doing)
            else:
                self._send(w, ("step", (actions[w], window_end)), doing)
        results = self._gather(doing)
        if self.transport == "pipe":
            return results
        out = []
        for s, info in zip(self.shared, results, strict=True):
            flags = s.flags.copy()
            out.append((s.obs.copy(), s.reward.copy(), flags[:, 0], flags[:, 1], flags[:, 2], info))
        return out

    def close(self) -> None:
        for conn, process in zip(self.conns, self.processes, strict=True):
            if process.is_alive():
                with contextlib.suppress(OSError):
                    conn.send(("close", None))
        deadline = time.monotonic() + 10.0
        for process in self.processes:
            process.join(max(0.0, deadline - time.monotonic()))
        self.kill()

    def kill(self) -> None:
        for process in self.processes:
            if process.is_alive():
                process.kill()
        for process in self.processes:
            process.join(5.0)
        for conn in self.conns:
            conn.close()
        self.processes, self.conns = [], []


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
        reward: RewardSpec = "graph",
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
        self._pool = None

        from repro.envs.model import prepare

        prepare()  # build the model cache once, before the workers race for it
        if backend == "process":
            self._pool = ProcessPool(self.slices, env_config, reward, int(seed), transport, hang_timeout)
        else:
            from repro.envs.ray_backend import RayPool

            self._pool = RayPool(self.slices, env_config, reward, int(seed), hang_timeout, ray_address)

        import gymnasium as gym

        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (OBSERVATION_SIZE,), np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (ACTION_SIZE,), np.float32)

    @property
    def worker_pids(self) -> list[int]:
        """Operating-system process ids of the workers (on their machines, for the Ray backend)."""
        return self._live_pool().pids

    def _live_pool(self):
        if self._pool is None:
            from repro.errors import EnvClosedError  # a RuntimeError too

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
