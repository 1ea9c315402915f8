"""The vector env's workers as Ray actors (a `repro.envs.pool.WorkerPool`), so one run can span a Ray cluster.

Each actor is a `RobotGroup` (the same class the process backend runs) holding one CPU; Ray places them on the
cluster's nodes, and `RayPool.nodes` says where each one went. The run joins a cluster through `ray_address` or
`RAY_ADDRESS`; without either it starts a local Ray instance with one CPU per worker. Actors are threaded (two calls
at a time) so the parent can read a busy actor's progress and tell a slow actor from a hung one; a dead actor (its
process killed, or its node gone) surfaces as Ray's `RayActorError`. Both become `WorkerError`, whose first line names
the worker, its pid and node, its robots, what it was doing and why it died, as the process backend's does.
"""

from __future__ import annotations

import os
import re
import time

import numpy as np

from repro.envs.pool import HANG_TIMEOUT, SINGLE_THREAD_ENV, START_TIMEOUT, WorkerError, describe_robots, robot_phrase
from repro.envs.worker import RobotGroup

RAY_POLL_INTERVAL = 0.5  # s between progress checks while waiting for actors
PROGRESS_QUERY_TIMEOUT = 5.0  # s to answer a progress query; a busy actor answers in milliseconds
CLOSE_TIMEOUT = 10.0  # s for actors to close their PyBullet clients before they are killed
NODE_ID_CHARS = 8  # of a node's hex id in messages (as `ray status` abbreviates them)


def connect(address: str | None = None, num_cpus: int | None = None) -> bool:
    """Join the Ray cluster at `address` (or `RAY_ADDRESS`), else start a local instance with `num_cpus`.

    Returns:
        True when this call started Ray (the caller then shuts it down), False when Ray was already running.
    """
    import ray

    if ray.is_initialized():
        return False
    address = address or os.environ.get("RAY_ADDRESS")
    if address:
        ray.init(address=address, log_to_driver=False)
    else:
        ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
    return True


class RayRobotGroup(RobotGroup):
    """The `RobotGroup` of a Ray actor, which also says where it runs."""

    def where(self) -> tuple[int, str, str]:
        """(pid, Ray node id, node IP address) of this actor."""
        import ray

        return os.getpid(), ray.get_runtime_context().get_node_id(), ray.util.get_node_ip_address()


def death(error: Exception) -> str:
    """The line of a `RayActorError` that says why the actor died ("The actor died because its node has died"),
    without the ids the worker's name already gives; Ray's whole message is a dozen lines."""
    lines = [line.strip() for line in str(error).splitlines()]
    causes = [line for line in lines if line and not line.startswith(("The actor died unexpectedly", "class_name:",
                                                                      "actor_id:", "pid:", "name:", "namespace:",
                                                                      "ip:"))]  # fmt: skip
    return re.sub(r"\.? Node Id: [0-9a-f]+$", "", (causes or lines or [type(error).__name__])[0])


class RayPool:  # a repro.envs.pool.WorkerPool
    """One Ray actor per worker, each owning a contiguous slice of robots."""

    def __init__(self, slices, env_config, reward, seed, hang_timeout=HANG_TIMEOUT, address=None):
        import ray

        self.ray = ray
        self.slices = slices
        self.hang_timeout = hang_timeout
        self._owns_ray = connect(address, num_cpus=len(slices))
        actor = ray.remote(num_cpus=1, max_concurrency=2)(RayRobotGroup)
        runtime_env = {"env_vars": SINGLE_THREAD_ENV}
        self.actors = [
            actor.options(runtime_env=runtime_env).remote(list(robots), env_config, reward, seed) for robots in slices
        ]
        self._where: list[tuple[int, str, str]] = []
        try:
            self._gather([a.ready.remote() for a in self.actors], "building its robots", START_TIMEOUT)
            self._where = self._gather([a.where.remote() for a in self.actors], "reporting its node", START_TIMEOUT)
        except BaseException:
            self.kill()
            raise

    @property
    def pids(self) -> list[int]:
        return [pid for pid, _, _ in self._where]

    @property
    def nodes(self) -> list[tuple[str, str]]:
        """(Ray node id, IP address) of each worker's node, in worker order."""
        return [(node, ip) for _, node, ip in self._where]

    def _name(self, w: int) -> str:
        if not self._where:
            return f"Ray worker {w} ({describe_robots(self.slices[w])})"
        pid, node, ip = self._where[w]
        return f"Ray worker {w} (pid {pid} on node {ip} {node[:NODE_ID_CHARS]}, {describe_robots(self.slices[w])})"

    def _fail(self, w: int, doing: str, what: str):
        message = f"{self._name(w)} {what}"
        self.kill()
        raise WorkerError(message, w, doing)

    def _gather(self, refs: list, doing: str, timeout: float | None = None) -> list:
        ray = self.ray
        limit = self.hang_timeout if timeout is None else timeout
        pending = dict(enumerate(refs))
        results: list = [None] * len(refs)
        seen = {w: (None, time.monotonic()) for w in pending}
        while pending:
            ready, _ = ray.wait(list(pending.values()), num_returns=len(pending), timeout=RAY_POLL_INTERVAL)
            ready = set(ready)
            for w, ref in list(pending.items()):
                if ref not in ready:
                    continue
                try:
                    results[w] = ray.get(ref)
                except ray.exceptions.RayActorError as error:
                    self._fail(w, doing, f"died while {doing}: {death(error)}\n{error}")
                except ray.exceptions.RayTaskError as error:
                    self._fail(w, doing, f"raised while {doing}:\n{error}")
                del pending[w]
            now = time.monotonic()
            for w in pending:
                progress = self._progress(w, doing)
                if progress is not None and progress[0] != seen[w][0]:
                    seen[w] = (progress[0], now)
                if now - seen[w][1] > limit:
                    where = robot_phrase(None if progress is None else progress[1])
                    self._fail(w, doing, f"made no progress for {limit:.1f} s while {doing}{where}: it is hung")
        return results

    def _progress(self, w: int, doing: str) -> tuple[int, int] | None:
        """The actor's progress counter, or None if it did not answer in time (busy in C code, or hung)."""
        ray = self.ray
        try:
            return ray.get(self.actors[w].progress_snapshot.remote(), timeout=PROGRESS_QUERY_TIMEOUT)
        except ray.exceptions.GetTimeoutError:
            return None
        except ray.exceptions.RayActorError as error:
            self._fail(w, doing, f"died while {doing}: {death(error)}\n{error}")

    def reset(self, window: int, doing: str) -> list[np.ndarray]:
        return self._gather([a.reset.remote(window) for a in self.actors], doing)

    def step(self, actions: list[np.ndarray], window_end: bool, doing: str) -> list[tuple]:
        return self._gather([a.step.remote(x, window_end) for a, x in zip(self.actors, actions, strict=True)], doing)

    def close(self) -> None:
        ray = self.ray
        try:
            ray.wait([a.close.remote() for a in self.actors], num_returns=len(self.actors), timeout=CLOSE_TIMEOUT)
        except Exception:  # an actor already dead cannot close; it is killed below
            pass
        self.kill()

    def kill(self) -> None:
        for a in self.actors:
            try:
                self.ray.kill(a)
            except Exception:  # already gone
                pass
        self.actors = []
        if self._owns_ray and self.ray.is_initialized():
            self.ray.shutdown()
            self._owns_ray = False
