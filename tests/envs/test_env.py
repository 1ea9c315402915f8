"""The gymnasium environment `repro/ICubDevelop-v0` in real PyBullet."""

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest
from gymnasium.utils.env_checker import check_env

import repro.envs
from repro.envs.icub_env import EnvConfig, ICubDevelopEnv
from repro.envs.observation import (
    CPG_FREQUENCIES,
    OBSERVATION_SIZE,
    OBSERVATION_STRUCTURE,
    build_observation,
    cpg_signals,
)
from repro.robot.joints import NO_LOAD_SPEED
from repro.robot.state import ROOT_FRONT_AXIS, body_axis


def zero_reward(state):
    """A reward that reports one skill, so tests of the env do not depend on the reward design."""
    return np.zeros(state.num_robots), {"skill_rewards": {"height": state.base_position[:, 2]}}


def make(**config) -> ICubDevelopEnv:
    return ICubDevelopEnv(EnvConfig(**config), reward=zero_reward)


@pytest.fixture(scope="module")
def env():
    e = make()
    yield e
    e.close()


def test_check_env_passes():
    """gymnasium's own env checker accepts the registered env."""
    e = gym.make(repro.ENV_ID, reward=zero_reward)
    check_env(e.unwrapped, skip_render_check=True)
    assert e.action_space.shape == (32,) and e.observation_space.shape == (OBSERVATION_SIZE,)
    e.close()


@pytest.mark.parametrize("seed", range(5))
def test_start_is_supine(env, seed):
    """Every seed starts on the back: the root's and the chest's front axes point up, the root is low."""
    env.reset(seed=seed)
    state = env.state
    assert body_axis(state, "root_link", ROOT_FRONT_AXIS)[0, 2] > 0.5
    assert body_axis(state, "chest", 2)[0, 2] > 0.5
    assert state.base_position[0, 2] < 0.2
    assert np.all(state.joint_position[0] >= env.sim.lower - 0.02)
    assert np.all(state.joint_position[0] <= env.sim.upper + 0.02)


def test_zero_action_episode_is_still():
    """Zero action for a whole episode (half the paper's length: the clamp ramps from limp to full strength over
    it all the same): no blow-up and, once settled, the base drifts less than 1 cm."""
    e = make(stagnation_steps=None, episode_steps=1500)
    e.reset(seed=3)
    start = e.state.base_position[0].copy()
    zero = np.zeros(32, np.float32)
    for _ in range(e.config.episode_steps):
        _, _, terminated, truncated, info = e.step(zero)
        assert not info["physics_blowup"]
        if terminated or truncated:
            break
    assert truncated and not terminated
    assert np.linalg.norm(e.state.base_position[0] - start) < 0.01
    e.close()


def test_zero_action_ends_by_stagnation_after_the_ramp_has_begun():
    """A robot that never moves ends its episode by stagnation, but not before the minimum step."""
    e = make()
    e.reset(seed=0)
    zero = np.zeros(32, np.float32)
    for _ in range(e.config.episode_steps):
        _, _, terminated, truncated, _ = e.step(zero)
        if terminated or truncated:
            break
    assert terminated and not truncated
    assert e.config.stagnation_min_step <= e.steps < e.config.episode_steps
    e.close()


def test_random_episode_respects_motor_speeds_and_limits():
    """Random actions for a whole episode (a third of the paper's length, the clamp ramping to full torque over it):
    no blow-up; joint speeds bounded by the motor model; limits hold."""
    e = make(stagnation_steps=None, episode_steps=1000)
    e.reset(seed=0)
    rng = np.random.default_rng(0)
    ratios, excess = [], 0.0
    for _ in range(e.config.episode_steps):
        _, _, terminated, truncated, info = e.step(rng.uniform(-1, 1, 32).astype(np.float32))
        assert not info["physics_blowup"]
        state = e.state
        ratios.append(np.abs(state.joint_velocity[0]) / NO_LOAD_SPEED)
        excess = max(
            excess, (state.joint_position[0] - e.sim.upper).max(), (e.sim.lower - state.joint_position[0]).max()
        )
        if terminated or truncated:
            break
    ratios = np.array(ratios)
    # Impacts with the ground can backdrive a joint past its no-load speed for a step; the motor brakes it at once.
    # Without the motor model the same episode reaches PyBullet's 100 rad/s cap (~20x the no-load speed).
    assert np.quantile(ratios, 0.999) < 1.05
    assert ratios.max() < 2.0
    assert excess < 0.05  # rad


def test_cpg_values_at_known_times():
    """CPG signals are sin(2 pi f t) and sin(2 pi f t - pi) for the paper's eight frequencies."""
    np.testing.assert_allclose(cpg_signals(0.0), 0.0, atol=1e-12)
    at_quarter = cpg_signals(0.5)  # 2 pi f t = pi f
    np.testing.assert_allclose(at_quarter[:8], np.sin(np.pi * CPG_FREQUENCIES))
    np.testing.assert_allclose(at_quarter[8:], -np.sin(np.pi * CPG_FREQUENCIES), atol=1e-12)
    assert cpg_signals(1.0)[0] == pytest.approx(0.0, abs=1e-12)  # 0.5 Hz at 1 s: half a period
    assert cpg_signals(0.5)[0] == pytest.approx(1.0)  # 0.5 Hz at 0.5 s: a quarter period


def test_cpg_in_observation_follows_episode_time_and_switch(env):
    """The observation carries the CPG of the episode time; with CPG off the slot is zero and the shape is kept."""
    env.reset(seed=1)
    for _ in range(30):
        obs, *_ = env.step(np.zeros(32, np.float32))
    cpg = env.observation_structure["cpg"]
    np.testing.assert_allclose(obs[cpg], cpg_signals(30 / 60), atol=1e-6)
    off = build_observation(env.state, ego_centric=True, cpg=False)
    assert off.shape == (1, OBSERVATION_SIZE) and np.all(off[0, cpg] == 0)


def test_clamp_coefficient_at_known_steps():
    """The clamp grows linearly from 0 to 1 over the first half of the episode, then stays 1; off means 1."""
    config = EnvConfig()
    assert [config.clamp_coefficient(k) for k in (0, 750, 1500, 2999)] == [0.0, 0.5, 1.0, 1.0]
    assert EnvConfig(clamp=False).clamp_coefficient(0) == 1.0


def test_clamp_switch_reaches_the_torque(env):
    """With clamping the first action has no effect (coefficient 0); without it the same action moves the joints."""
    action = np.full(32, 0.8, np.float32)
    env.reset(seed=2)
    _, _, _, _, info = env.step(action)
    clamped_speed = np.abs(env.state.joint_velocity).max()
    unclamped = make(clamp=False)
    unclamped.reset(seed=2)
    _, _, _, _, info_off = unclamped.step(action)
    assert info["clamp_coefficient"] == 0.0 and info_off["clamp_coefficient"] == 1.0
    assert np.abs(unclamped.state.joint_velocity).max() > 10 * clamped_speed
    unclamped.close()


def _place(sim, position, yaw, joint_position, base_velocity, base_angular_velocity):
    orientation = p.getQuaternionFromEuler([0, 0, yaw])
    rotation = np.array(p.getMatrixFromQuaternion(orientation)).reshape(3, 3)
    sim.set_pose(position, orientation, joint_position, base_velocity=rotation @ base_velocity)
    p.resetBaseVelocity(
        sim.robot, rotation @ base_velocity, rotation @ base_angular_velocity, physicsClientId=sim.client
    )
    return sim.state()


def test_ego_centric_observation_is_invariant_to_translation_and_yaw(env):
    """Moving the robot on the ground and turning it about the vertical leaves the ego-centric observation unchanged."""
    rng = np.random.default_rng(0)
    q = rng.uniform(env.sim.lower, env.sim.upper)
    velocity, spin = np.array([0.3, -0.2, 0.1]), np.array([0.5, 0.1, -0.4])
    a = _place(env.sim, [0, 0, 0.4], 0.0, q, velocity, spin)
    b = _place(env.sim, [2.5, -1.0, 0.4], 1.1, q, velocity, spin)
    ego_a, ego_b = (build_observation(s, ego_centric=True, cpg=True) for s in (a, b))
    world_a, world_b = (build_observation(s, ego_centric=False, cpg=True) for s in (a, b))
    moved = np.ones(OBSERVATION_SIZE, bool)
    moved[OBSERVATION_STRUCTURE["force_torque"]] = False  # a teleported pose has no forces until the next step
    np.testing.assert_allclose(ego_a[:, moved], ego_b[:, moved], atol=1e-4)
    assert np.abs(world_a - world_b).max() > 0.5


def test_same_seed_same_actions_bitwise_identical():
    """Two envs with the same seed and actions produce bitwise-identical observations, also after a reset."""
    rng = np.random.default_rng(5)
    actions = rng.uniform(-1, 1, (40, 32)).astype(np.float32)
    runs = []
    for _ in range(2):
        e = make()
        trace = [e.reset(seed=11)[0]]
        trace += [e.step(a)[0] for a in actions]
        trace.append(e.reset(seed=11)[0])
        trace += [e.step(a)[0] for a in actions[:5]]
        runs.append(np.array(trace))
        e.close()
    assert np.array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[0][41:], runs[0][:6])  # a reseeded reset replays the episode exactly


@pytest.mark.parametrize(
    "action, message",
    [
        (np.zeros(31), "shape"),
        (np.zeros((2, 32)), "shape"),
        (np.full(32, np.nan), "NaN"),
        (np.r_[np.zeros(31), np.inf], "inf"),
    ],
)
def test_bad_actions_raise(env, action, message):
    """An action of the wrong shape, or with NaN or inf, raises a ValueError that names the problem."""
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)


def test_physics_blowup_ends_the_episode_with_a_flag(env):
    """An absurd velocity ends the episode with info['physics_blowup'] and a finite observation."""
    obs, _ = env.reset(seed=0)
    sim = env.sim
    joints = p.getJointStates(sim.robot, sim.joint_ids, physicsClientId=sim.client)
    sim.set_pose(env.state.base_position[0], env.state.base_orientation[0], [s[0] for s in joints],
                 joint_velocity=np.full(32, 500.0))  # fmt: skip
    obs, reward, terminated, _, info = env.step(np.zeros(32, np.float32))
    assert terminated and info["physics_blowup"] and np.all(np.isfinite(obs)) and reward == 0.0


def test_reward_info_is_passed_through(env):
    """The reward callable's info reaches the step info, reduced to plain floats for one robot."""
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(32, np.float32))
    assert info["skill_rewards"]["height"] == pytest.approx(env.state.base_position[0, 2])
