"""The Ray backend of the vector env, on a real local Ray instance with 2 CPUs."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import ray
import ray.cloudpickle
import test_vector  # the same checks as the process backend's (tests/envs is on sys.path under pytest)
from test_vector import CONFIG, SEED, WINDOW, height_reward, random_actions, single_robot_rollout

from repro.envs.pool import WorkerError
from repro.envs.vector import VectorEnv

# Ray workers do not see the tests folder; ship the test module's reward functions by value.
ray.cloudpickle.register_pickle_by_value(test_vector)

RAY_CPUS = 2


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
