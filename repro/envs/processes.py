"""The process backend: worker processes on this machine, supervised (a worker that dies or hangs is named).

The command travels on a pipe; with `transport="shm"` the actions, observations, rewards and flags live in shared
memory (`repro.envs.shared_memory`) and only the small info dict is pickled, with `"pipe"` everything is pickled.
`repro bench` measures both; shared memory is the default (see the bench figures in the README).

A worker that dies is detected at once (its process sentinel); one that makes no progress (no robot finished its
command) for `hang_timeout` seconds is declared hung (`START_TIMEOUT` while it imports and builds its robots). Both
raise `WorkerError` naming the worker, its robots and what it was doing, and every worker is shut down.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import time
import traceback
from multiprocessing.connection import wait

import numpy as np

from repro.envs.pool import HANG_TIMEOUT, SINGLE_THREAD_ENV, START_TIMEOUT, WorkerError, describe_robots, robot_phrase
from repro.envs.shared_memory import SharedArrays
from repro.envs.worker import RobotGroup

POLL_INTERVAL = 0.05  # s between liveness checks while waiting for workers
START_METHOD = "spawn"  # the parent may hold torch threads (rl_games): forking it is unsafe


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
    shared = SharedArrays(shared_buffer, len(robot_ids)) if shared_buffer is not None else None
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
                    shared_buffer = ctx.RawArray("b", SharedArrays.size(len(robots))) if transport == "shm" else None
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
                    self.shared.append(SharedArrays(shared_buffer, len(robots)) if shared_buffer else None)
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
                        self.processes[w].join(1.0)  # the pipe closes before the exit code is collected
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
                    limit = START_TIMEOUT if start else self.hang_timeout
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
