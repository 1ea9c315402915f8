"""The vectorized per-worker pass: a batch of robots is exactly as many robots stepped one by one."""

import numpy as np
import pytest
from gymnasium.utils import seeding

from repro.envs.batch import RobotBatch
from repro.envs.icub_env import EnvConfig, ICubDevelopEnv
from repro.envs.simulation import SimulationConfig
from repro.rewards.structures import make_reward

CONFIG = EnvConfig(episode_steps=50, simulation=SimulationConfig(settle_steps=5), clamp_ramp_fraction=0.1)
SEEDS = (3, 4, 5)
STEPS = 8
RESET_AT = {4: [1]}  # step -> robots reset in place after it (robot 1 starts over while the others go on)


def _actions():
    return np.random.default_rng(0).uniform(-1, 1, (STEPS, len(SEEDS), 32))


def test_batch_equals_robots_stepped_one_by_one():
    """Observations, graph rewards, achievements and clamp of a 3-robot batch match 3 separate envs bit for bit,
    also after one robot is reset alone (its achievements restart, the others' carry on)."""
    actions = _actions()
    batch = RobotBatch(len(SEEDS), CONFIG, make_reward("graph"))
    generators = [seeding.np_random(s)[0] for s in SEEDS]
    batch_obs = [batch.reset(range(len(SEEDS)), generators)]
    batch_rewards, batch_achievements = [], []
    for t in range(STEPS):
        obs, reward, _, _, info = batch.step(actions[t])
        for i in RESET_AT.get(t, []):
            obs[i] = batch.reset([i], [generators[i]])[0]
        batch_obs.append(obs)
        batch_rewards.append(reward)
        batch_achievements.append(info["achievements"]["roll_over->kneel"])
    batch.close()

    for i, seed in enumerate(SEEDS):
        env = ICubDevelopEnv(CONFIG, reward=make_reward("graph"))
        obs = [env.reset(seed=seed)[0]]
        rewards, achievements = [], []
        for t in range(STEPS):
            o, r, _, _, info = env.step(actions[t, i])
            if i in RESET_AT.get(t, []):
                o, _ = env.reset()
            obs.append(o)
            rewards.append(r)
            achievements.append(info["achievements"]["roll_over->kneel"])
        env.close()
        np.testing.assert_array_equal(np.stack(obs), np.stack(batch_obs)[:, i])
        np.testing.assert_array_equal(rewards, np.stack(batch_rewards)[:, i])
        np.testing.assert_array_equal(achievements, np.stack(batch_achievements)[:, i])


class _CountingReward:
    """A stateful reward without reset_robots: it cannot be told that only some robots restarted."""

    def __init__(self):
        self.calls = 0

    def reset(self):
        self.calls = 0

    def __call__(self, state):
        self.calls += 1
        return np.full(state.num_robots, float(self.calls))


def test_a_stateful_reward_without_reset_robots_is_refused_on_a_partial_reset():
    """Resetting one robot of two with a reward that only knows reset() raises, naming what it needs."""
    batch = RobotBatch(2, CONFIG, _CountingReward())
    generators = [seeding.np_random(s)[0] for s in (0, 1)]
    batch.reset([0, 1], generators)
    batch.step(np.zeros((2, 32)))
    with pytest.raises(TypeError, match="reset_robots"):
        batch.reset([0], generators[:1])
    batch.close()


def test_a_blown_up_robot_ends_alone_and_keeps_its_last_good_observation():
    """A robot whose physics explodes is terminated with reward 0 and its last observation; its neighbour goes on."""
    batch = RobotBatch(2, CONFIG, make_reward("graph"))
    batch.reset([0, 1], [seeding.np_random(s)[0] for s in (0, 1)])
    before = batch.observation.copy()
    sim = batch.sims[1]
    q, _ = sim.joint_state()
    state = batch.state
    sim.set_pose(state.base_position[1], state.base_orientation[1], q, joint_velocity=np.full(32, 500.0))
    obs, reward, terminated, _, info = batch.step(np.zeros((2, 32)))
    assert info["physics_blowup"].tolist() == [False, True]
    assert terminated[1] and reward[1] == 0.0 and np.array_equal(obs[1], before[1])
    assert not terminated[0] and not np.array_equal(obs[0], before[0])
    batch.close()


def test_a_closed_env_says_so_in_one_line():
    """Stepping or resetting a closed env raises EnvClosedError (a RuntimeError), not an IndexError from inside."""
    from repro.errors import EnvClosedError

    env = ICubDevelopEnv(CONFIG, reward=make_reward("graph"))
    env.reset(seed=0)
    env.close()
    with pytest.raises(EnvClosedError, match="closed"):
        env.step(np.zeros(32))
    with pytest.raises(RuntimeError, match="closed"):
        env.reset(seed=0)
