"""The multi-process vector env: equivalence with single-robot envs, episode windows, failures made loud."""

import contextlib
import os
import signal
import time

import numpy as np
import pytest

from repro.envs.icub_env import EnvConfig, ICubDevelopEnv
from repro.envs.pool import WorkerError
from repro.envs.simulation import SimulationConfig
from repro.envs.vector import VectorEnv
from repro.envs.windows import split_robots, window_seed

SEED = 11
WINDOW = 4  # control steps per episode window
# Every robot counts as stagnant, so each terminates after 3 steps of a window: early ends and window ends both occur.
ALWAYS_STAGNANT = dict(stagnation_speed=1e3, stagnation_joint_speed=1e3, stagnation_steps=3, stagnation_min_fraction=0)
CONFIG = EnvConfig(episode_steps=WINDOW, simulation=SimulationConfig(settle_steps=5), **ALWAYS_STAGNANT)


def height_reward(state):
    """A reward of the robot state that reports one skill and one achievement, independent of the reward design."""
    height = state.base_position[:, 2]
    return height, {"skill_rewards": {"height": height}, "achievements": {"a->b": (height > 0.1).astype(float)}}


def failing_reward(state):
    """A reward that always raises, to check that a worker's exception reaches the parent."""
    raise ArithmeticError("reward exploded on purpose")


def random_actions(steps, robots, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (steps, robots, 32))


def single_robot_rollout(robot, actions):
    """What robot `robot` of a vector env must see: one env seeded seed + robot, reset if done, reseeded each window."""
    env = ICubDevelopEnv(CONFIG, reward=height_reward)
    obs = [env.reset(seed=SEED + robot)[0]]
    rewards, terminated = [], []
    for t, action in enumerate(actions):
        o, r, term, _, _ = env.step(action)
        if (t + 1) % WINDOW == 0:
            o, _ = env.reset(seed=window_seed(SEED, robot, (t + 1) // WINDOW))
        elif term:
            o, _ = env.reset()
        obs.append(o)
        rewards.append(r)
        terminated.append(term)
    env.close()
    return np.array(obs), np.array(rewards), np.array(terminated)


@pytest.fixture(scope="module")
def pair():
    env = VectorEnv(2, 2, CONFIG, reward=height_reward, seed=SEED)
    yield env
    env.close()


@pytest.mark.parametrize("transport", ["shm", "pipe"])
def test_matches_separate_single_robot_envs(transport):
    """3 robots over 2 workers give exactly the observations, rewards and ends of 3 separate seeded envs."""
    steps, robots = 2 * WINDOW + 1, 3
    actions = random_actions(steps, robots)
    with VectorEnv(robots, 2, CONFIG, reward=height_reward, seed=SEED, transport=transport) as env:
        obs = [env.reset()]
        rewards, terminated, heights = [], [], []
        for t in range(steps):
            o, r, term, _, info = env.step(actions[t])
            obs.append(o)
            rewards.append(r)
            terminated.append(term)
            heights.append(info["skill_rewards"]["height"])
    obs, rewards, terminated = np.stack(obs, 1), np.stack(rewards, 1), np.stack(terminated, 1)
    for i in range(robots):
        ref_obs, ref_rewards, ref_terminated = single_robot_rollout(i, actions[:, i])
        np.testing.assert_array_equal(obs[i], ref_obs)
        np.testing.assert_array_equal(rewards[i], ref_rewards)
        np.testing.assert_array_equal(terminated[i], ref_terminated)
    np.testing.assert_array_equal(np.stack(heights, 1), rewards)  # the skill info is each robot's own
    assert terminated.any(), "the config should make robots terminate early"


def test_episode_windows_are_synchronized(pair):
    """Early ends reset in place inside the window; at the window end all robots are truncated with time_outs."""
    pair.reset()
    start = pair.episode
    zero = np.zeros((2, 32))
    seen = []
    for _ in range(2 * WINDOW):
        _, _, terminated, truncated, info = pair.step(zero)
        seen.append((info["episode"], info["window_step"], terminated.copy(), truncated.copy(), info["time_outs"]))
    for t, (episode, window_step, terminated, truncated, time_outs) in enumerate(seen):
        assert episode == start + t // WINDOW and window_step == t % WINDOW + 1
        at_end = window_step == WINDOW
        assert truncated.tolist() == [at_end] * 2
        assert time_outs.tolist() == (truncated & ~terminated).tolist()
    # stagnant for 3 steps ends the episode at window step 3 of the first window, never before
    assert [s[2].all() for s in seen[:3]] == [False, False, True]
    assert seen[WINDOW - 1][4].all(), "the window end of robots that did not just terminate is a time-out"
    assert pair.episode == start + 2


def test_every_window_start_is_reproducible(pair):
    """A window's start states depend only on (seed, robot, window): a run resumed at window k replays them exactly."""
    pair.reset()
    k = pair.episode
    for _ in range(WINDOW):
        window_end_obs, *_ = pair.step(np.zeros((2, 32)))
    with VectorEnv(2, 2, CONFIG, reward=height_reward, seed=SEED, start_episode=k + 1) as resumed:
        np.testing.assert_array_equal(resumed.reset(), window_end_obs)
        assert resumed.episode == k + 1
    explicit = pair.reset()  # an explicit reset starts window k + 2 with that window's seeds
    assert pair.episode == k + 2
    for robot in range(2):
        env = ICubDevelopEnv(CONFIG, reward=height_reward)
        np.testing.assert_array_equal(explicit[robot], env.reset(seed=window_seed(SEED, robot, k + 2))[0])
        env.close()
    assert not np.array_equal(explicit, window_end_obs)


def test_info_has_per_robot_arrays(pair):
    """The step info carries (N,) arrays for skill rewards, achievements, time_outs and physics_blowup."""
    pair.reset()
    _, reward, _, _, info = pair.step(np.zeros((2, 32)))
    assert reward.shape == (2,)
    assert info["skill_rewards"]["height"].shape == (2,) and info["achievements"]["a->b"].shape == (2,)
    assert info["time_outs"].dtype == bool and info["physics_blowup"].dtype == bool
    assert info["physics_blowup"].shape == (2,) and not info["physics_blowup"].any()


def test_graph_reward_reports_every_skill_per_robot():
    """With the paper's graph reward by name, every skill's reward and every edge's achievement come back per robot."""
    from repro.rewards.skills import SKILL_NAMES

    with VectorEnv(2, 2, CONFIG, reward="graph", seed=SEED) as env:
        env.reset()
        _, reward, _, _, info = env.step(np.zeros((2, 32)))
    assert list(info["skill_rewards"]) == list(SKILL_NAMES)
    assert all(v.shape == (2,) and np.all((v >= 0) & (v <= 1)) for v in info["skill_rewards"].values())
    assert info["achievements"] and all(v.shape == (2,) for v in info["achievements"].values())
    assert reward.shape == (2,) and np.all(np.isfinite(reward))


@pytest.mark.parametrize(
    "actions, problem",
    [(np.zeros((3, 32)), "shape"), (np.zeros((2, 31)), "shape"), (np.full((2, 32), np.nan), "NaN")],
)
def test_bad_actions_are_refused(pair, actions, problem):
    """Actions of the wrong shape or with NaN raise a ValueError naming the problem."""
    pair.reset()
    with pytest.raises(ValueError, match=problem):
        pair.step(actions)


@pytest.mark.parametrize(
    "num_robots, num_workers, match",
    [(0, 1, "num_robots"), (2, 0, "num_workers"), (2, 3, "exceeds"), (2.5, 1, "num_robots"), (True, 1, "num_robots")],
)
def test_invalid_counts_are_refused(num_robots, num_workers, match):
    """Invalid N or W raises a ValueError that names the bad argument."""
    with pytest.raises(ValueError, match=match):
        VectorEnv(num_robots, num_workers, CONFIG, reward=height_reward)


@pytest.mark.parametrize("option, match", [({"backend": "mpi"}, "backend"), ({"transport": "tcp"}, "transport")])
def test_unknown_options_are_refused(option, match):
    """An unknown backend or transport raises and lists the valid ones."""
    with pytest.raises(ValueError, match=f"{match}.*valid"):
        VectorEnv(2, 1, CONFIG, reward=height_reward, **option)


def test_split_is_contiguous_and_balanced():
    """Robots are split into contiguous ranges whose sizes differ by at most one."""
    for robots, workers in [(7, 3), (2, 2), (5, 1), (64, 6)]:
        parts = split_robots(robots, workers)
        assert len(parts) == workers and parts[0].start == 0 and parts[-1].stop == robots
        assert [p.start for p in parts[1:]] == [p.stop for p in parts[:-1]]
        assert max(map(len, parts)) - min(map(len, parts)) <= 1


def test_killed_worker_is_a_clear_error():
    """Killing a worker makes the next step raise a WorkerError naming it and the step, within seconds."""
    env = VectorEnv(2, 2, CONFIG, reward=height_reward)
    env.reset()
    os.kill(env.worker_pids[1], signal.SIGKILL)
    start = time.monotonic()
    with pytest.raises(
        WorkerError, match=r"worker 1 .*robot 1.*SIGKILL (while|before) stepping \(control step 1"
    ) as caught:
        env.step(np.zeros((2, 32)))
    assert time.monotonic() - start < 5.0
    assert caught.value.worker == 1
    with pytest.raises(RuntimeError, match="closed"):
        env.step(np.zeros((2, 32)))


def test_hung_worker_is_a_clear_error():
    """A worker that stops making progress is declared hung after hang_timeout, not waited on forever."""
    env = VectorEnv(2, 2, CONFIG, reward=height_reward, hang_timeout=1.0)
    env.reset()
    pid = env.worker_pids[0]
    os.kill(pid, signal.SIGSTOP)
    start = time.monotonic()
    try:
        with pytest.raises(WorkerError, match=r"worker 0 .*no progress for 1.0 s while stepping .*hung"):
            env.step(np.zeros((2, 32)))
        assert time.monotonic() - start < 5.0
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)  # the env already killed it; make sure


def test_hang_timeout_does_not_cover_the_workers_start():
    """Building a worker's robots (URDF loads, settling) takes longer than a tight hang_timeout: the start has its
    own limit (START_TIMEOUT), as a loaded machine needs."""
    with VectorEnv(2, 2, CONFIG, reward=height_reward, hang_timeout=0.001) as env:
        assert len(env.worker_pids) == 2


def test_worker_exception_reaches_the_parent():
    """An exception inside a worker is raised in the parent with the worker's name and traceback."""
    with VectorEnv(2, 2, CONFIG, reward=failing_reward) as env:
        env.reset()
        with pytest.raises(WorkerError, match=r"(?s)worker [01] .*raised while stepping.*reward exploded on purpose"):
            env.step(np.zeros((2, 32)))
