"""The Ray backend of the vector env: a real cluster of two nodes started with `ray start` (a smoke training across
them, and one of them killed mid-run), then a real local Ray instance with 2 CPUs."""

import json
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import ray
import ray.cloudpickle
import test_vector  # the same checks as the process backend's (tests/envs is on sys.path under pytest)
from test_vector import CONFIG, SEED, WINDOW, height_reward, random_actions, single_robot_rollout

from repro.cli import main
from repro.envs import ray_backend, vector
from repro.envs.pool import WorkerError
from repro.envs.vector import VectorEnv

# Ray workers do not see the tests folder; ship the test module's reward functions by value.
ray.cloudpickle.register_pickle_by_value(test_vector)

RAY_CPUS = 2
RAY = Path(sys.executable).with_name("ray")  # the venv's `ray` command
CLUSTER_START_TIMEOUT = 240.0  # s for both nodes to join (Python imports on a loaded 2-core machine)
# The head notices a dead node after period x threshold (Ray's defaults, 3 s x 5 after a 5 s delay, are a
# production cluster's; a test wants the WorkerError in seconds).
FAST_NODE_DEATH = {"RAY_health_check_initial_delay_ms": "0", "RAY_health_check_period_ms": "500",
                   "RAY_health_check_timeout_ms": "1000", "RAY_health_check_failure_threshold": "3"}  # fmt: skip
SMOKE_RUN = ["run", "full", "--preset", "smoke", "--quiet"]
CSV_FILES = ("episodes.csv", "epochs.csv", "diagnostics.csv")


@pytest.fixture(scope="module", autouse=True)
def ray_token():
    """One Ray token for the module's clusters and drivers (Ray's token authentication, on by default, would
    otherwise write one to ~/.ray/auth_token)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("RAY_AUTH_TOKEN", secrets.token_hex(32))
        yield


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _session(sid: int) -> list[int]:
    """Every live process of the session `sid` (a node's `ray start` leads one; its raylet's workers stay in it)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()  # after "pid (comm)": state, ppid, pgrp, session
        except (OSError, IndexError):
            continue
        if int(fields[3]) == sid and fields[0] != "Z":
            found.append(int(stat.parent.name))
    return found


class RayNode:
    """One `ray start --block` in a session of its own, so that every process of the node can be found and killed."""

    def __init__(self, name: str, args: list[str], root: Path, env: dict[str, str]):
        self.name = name
        self.log = root / f"{name}.log"
        with open(self.log, "w") as log:
            self.process = subprocess.Popen(
                [str(RAY), "start", "--block", "--num-cpus", "1", "--temp-dir", str(root / name),
                 "--dashboard-agent-listen-port", str(_free_port()), "--disable-usage-stats",
                 "--include-log-monitor", "false", *args],
                stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)  # fmt: skip

    def kill(self) -> None:
        """SIGKILL every process of the node (a machine losing power), and wait for its `ray start`."""
        for _ in range(3):  # a process forked while the first ones die is caught by the next pass
            for pid in _session(self.process.pid):
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            time.sleep(0.1)
        self.process.wait(30)

    def tail(self) -> str:
        return self.log.read_text()[-2000:]


class TwoNodes:
    """A head and a second node, one CPU each, on this machine: their own temp dirs, ports and sessions."""

    def __init__(self):
        self.root = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))  # short: Ray's socket paths live under it
        self.address = f"127.0.0.1:{_free_port()}"
        self.env = {**os.environ, **FAST_NODE_DEATH, "RAY_USAGE_STATS_ENABLED": "0"}
        self.nodes = [RayNode("head", ["--head", "--port", self.address.rsplit(":", 1)[1], "--include-dashboard",
                                       "false", "--dashboard-port", str(_free_port()), "--ray-client-server-port",
                                       str(_free_port())], self.root, self.env)]  # fmt: skip
        self.node_ids: list[str] = []

    def wait(self) -> list[str]:
        """Start the second node once the head answers; return both nodes' ids once both have joined."""
        if self.node_ids:
            return self.node_ids
        deadline = time.monotonic() + CLUSTER_START_TIMEOUT
        host, port = self.address.rsplit(":", 1)
        while True:
            assert self.nodes[0].process.poll() is None, f"the head exited:\n{self.nodes[0].tail()}"
            assert time.monotonic() < deadline, f"the head did not start:\n{self.nodes[0].tail()}"
            with socket.socket() as probe:
                if probe.connect_ex((host, int(port))) == 0:
                    break
            time.sleep(0.2)
        self.nodes.append(RayNode("node", ["--address", self.address], self.root, self.env))
        ray.init(address=self.address, log_to_driver=False)
        try:
            while len(alive := [n["NodeID"] for n in ray.nodes() if n["Alive"]]) < 2:
                assert self.nodes[1].process.poll() is None, f"the second node exited:\n{self.nodes[1].tail()}"
                assert time.monotonic() < deadline, f"the second node did not join:\n{self.nodes[1].tail()}"
                time.sleep(0.2)
            head = ray.get_runtime_context().get_node_id()  # the driver runs on the head's node
        finally:
            ray.shutdown()  # a run joins through --ray-address, not through this connection
        self.node_ids = [head, *(n for n in alive if n != head)]
        return self.node_ids

    def close(self) -> None:
        if ray.is_initialized():
            ray.shutdown()
        for node in reversed(self.nodes):
            node.kill()
        shutil.rmtree(self.root, ignore_errors=True)


@pytest.fixture(scope="class")
def two_nodes():
    """The cluster, starting in the background while a test does its other work; every process it started is
    killed at the end, whatever happened."""
    cluster = TwoNodes()
    try:
        yield cluster
    finally:
        cluster.close()


@pytest.fixture
def ray_pools(monkeypatch):
    """The Ray pools the vector envs of this test start (to read where their actors ran)."""
    started = []

    class Recorded(ray_backend.RayPool):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            started.append(self)

    monkeypatch.setattr(vector, "RayPool", Recorded)
    return started


def last_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err.strip().splitlines()[-1]


class TestTwoNodes:
    """A head and a second node as separate `ray start` processes; `repro run --backend ray --ray-address` on them."""

    def test_smoke_trains_across_both_nodes_with_the_process_backends_rows(self, two_nodes, ray_pools, tmp_path):
        """The smoke training's two Ray actors run one on each node, and every row it writes is byte for byte the
        row of the same run on the process backend."""
        assert main([*SMOKE_RUN, "--results", str(tmp_path / "process")]) == 0  # while the cluster starts
        head, node = two_nodes.wait()
        assert main([*SMOKE_RUN, "--results", str(tmp_path / "ray"), "--backend", "ray", "--ray-address",
                     two_nodes.address]) == 0  # fmt: skip
        assert not ray.is_initialized(), "the run shuts down the Ray connection it made"
        (pool,) = ray_pools
        assert sorted(node_id for node_id, _ in pool.nodes) == sorted([head, node]), pool.nodes
        run = tmp_path / "ray" / "full" / "smoke-seed0"
        assert json.loads((run / "run.json").read_text())["status"] == "finished"
        for name in CSV_FILES:
            reference = tmp_path / "process" / "full" / "smoke-seed0" / name
            assert (run / name).read_bytes() == reference.read_bytes(), f"{name}: the Ray run's rows differ"

    def test_a_node_killed_mid_run_ends_it_in_one_line_naming_the_worker(self, two_nodes, ray_pools, tmp_path,
                                                                          capsys):  # fmt: skip
        """Killing the second node's processes while the robots step fails the run with one line that names the
        worker, its pid, node and robots and what it was doing, as a dead worker process does; run.json: failed."""
        _, node = two_nodes.wait()
        run = tmp_path / "full" / "smoke-episodes20-seed0"
        stepping = run / "epochs.csv"  # the first epoch is written: the actors are stepping

        def kill_when_stepping():
            deadline = time.monotonic() + 300
            while not stepping.exists() and time.monotonic() < deadline:
                time.sleep(0.05)
            two_nodes.nodes[1].kill()

        killer = threading.Thread(target=kill_when_stepping, daemon=True)
        killer.start()
        start = time.monotonic()
        status = main([*SMOKE_RUN, "--episodes", "20", "--results", str(tmp_path), "--backend", "ray",
                       "--ray-address", two_nodes.address])  # fmt: skip
        killer.join(30)
        assert status == 1
        line = last_line(capsys)
        (pool,) = ray_pools
        worker = [node_id for node_id, _ in pool.nodes].index(node)
        pid, robots = pool.pids[worker], "robots 0-1" if worker == 0 else "robots 2-3"
        named = rf"Ray worker {worker} \(pid {pid} on node \S+ {node[:8]}, {robots}\)"
        doing = r"while stepping \(control step \d+ of episode window \d+\)"
        assert re.fullmatch(rf"repro run: {named} died {doing}: .*node.*", line), line
        assert time.monotonic() - start < 120
        assert json.loads((run / "run.json").read_text())["status"] == "failed"


@pytest.fixture(scope="module")
def local_ray():
    if ray.is_initialized():
        ray.shutdown()
    ray.init(num_cpus=RAY_CPUS, include_dashboard=False, log_to_driver=False)
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()


def test_ray_matches_separate_single_robot_envs(local_ray):
    """3 robots over 2 Ray actors give exactly the observations and rewards of 3 separate seeded envs."""
    steps, robots = WINDOW + 2, 3
    actions = random_actions(steps, robots, seed=1)
    with VectorEnv(robots, 2, CONFIG, reward=height_reward, seed=SEED, backend="ray") as env:
        obs = [env.reset()]
        rewards, truncated = [], []
        for t in range(steps):
            o, r, _, trunc, info = env.step(actions[t])
            obs.append(o)
            rewards.append(r)
            truncated.append(trunc)
            np.testing.assert_array_equal(info["skill_rewards"]["height"], r)
    assert ray.is_initialized(), "a Ray instance the env did not start must survive its close()"
    obs, rewards = np.stack(obs, 1), np.stack(rewards, 1)
    for i in range(robots):
        ref_obs, ref_rewards, _ = single_robot_rollout(i, actions[:, i])
        np.testing.assert_array_equal(obs[i], ref_obs)
        np.testing.assert_array_equal(rewards[i], ref_rewards)
    assert np.stack(truncated)[WINDOW - 1].all()


def test_ray_killed_actor_is_a_clear_error(local_ray):
    """Killing an actor's process makes the next step raise a WorkerError naming the actor, within seconds."""
    env = VectorEnv(2, 2, CONFIG, reward=height_reward, backend="ray")
    env.reset()
    os.kill(env.worker_pids[1], signal.SIGKILL)
    start = time.monotonic()
    with pytest.raises(WorkerError, match=r"Ray worker 1 .*robot 1.* died while stepping \(control step 1"):
        env.step(np.zeros((2, 32)))
    assert time.monotonic() - start < 15.0
    env.close()


def test_ray_joins_a_running_cluster_through_ray_address(local_ray, tmp_path):
    """A separate driver with RAY_ADDRESS set runs its robots on that cluster instead of starting its own Ray."""
    script = textwrap.dedent(
        """
        import numpy as np, ray
        from repro.envs.icub_env import EnvConfig
        from repro.envs.simulation import SimulationConfig
        from repro.envs.vector import VectorEnv

        def constant_reward(state):
            return np.ones(state.num_robots), {}

        config = EnvConfig(episode_steps=3, simulation=SimulationConfig(settle_steps=2))
        with VectorEnv(1, 1, config, reward=constant_reward, backend="ray") as env:
            env.reset()
            _, reward, *_ = env.step(np.zeros((1, 32)))
            print("address", ray.get_runtime_context().gcs_address, "reward", reward[0])
        """
    )
    env = dict(os.environ, RAY_ADDRESS=local_ray)
    result = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=90, cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert f"address {local_ray} reward 1.0" in result.stdout
