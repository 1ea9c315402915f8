"""Ego-centric against world-frame observations: rotation term, invariance under grid offset and heading."""

import dataclasses

import numpy as np
import pybullet as p
import pytest
from gymnasium.utils import seeding

from repro.envs.batch import GRID_COLUMNS, RobotBatch
from repro.envs.icub_env import EnvConfig
from repro.envs.observation import OBSERVATION_STRUCTURE, build_observation
from repro.envs.simulation import Simulation, SimulationConfig
from repro.robot.state import ROOT_UP_AXIS, RobotState, body_axis, multiply, rotate

FAST = SimulationConfig(settle_steps=10)


def _zero_reward(state):
    return np.zeros(state.num_robots)


def _obs(observation: np.ndarray, name: str) -> np.ndarray:
    return observation[:, OBSERVATION_STRUCTURE[name]]


def test_a_rigidly_spinning_robot_has_no_relative_link_velocities():
    """Thrown spinning with all joints still, every link moves with the root: v_link - v_root - w_root x r and
    w_link - w_root are zero in the ego-centric observation (without the w x r term they would reach ~1 m/s)."""
    sim = Simulation(FAST)
    sim.set_pose([0, 0, 2], p.getQuaternionFromEuler((0.3, -0.5, 1.0)), (sim.lower + sim.upper) / 2)
    spin = np.array([1.5, -2.0, 2.5])  # rad/s
    p.resetBaseVelocity(sim.robot, [0.4, -0.3, 1.0], spin.tolist(), physicsClientId=sim.client)
    state = sim.state()
    sim.close()
    obs = build_observation(state, ego_centric=True, cpg=True)
    np.testing.assert_allclose(_obs(obs, "link_linear_velocity"), 0.0, atol=1e-5)
    np.testing.assert_allclose(_obs(obs, "link_angular_velocity"), 0.0, atol=1e-5)
    naive = state.body_linear_velocity[:, 1:] - state.base_linear_velocity[:, None]
    assert np.linalg.norm(naive, axis=-1).max() > 0.5
    np.testing.assert_allclose(np.linalg.norm(_obs(obs, "root_angular_velocity")), np.linalg.norm(spin), rtol=1e-5)


def _moved(state: RobotState, offset, heading: float) -> RobotState:
    """The same state with the world shifted by `offset` (m) and turned by `heading` (rad) about the vertical.

    Positions move rather than `world_offset`: a shift the ego-centric observation must cancel, not just ignore."""
    turn = np.array([0.0, 0.0, np.sin(heading / 2), np.cos(heading / 2)])

    def place(x):
        return rotate(turn, x) + offset

    def orient(q):
        return multiply(np.broadcast_to(turn, q.shape), q)

    return dataclasses.replace(
        state,
        base_position=place(state.base_position),
        base_orientation=orient(state.base_orientation),
        base_linear_velocity=rotate(turn, state.base_linear_velocity),
        base_angular_velocity=rotate(turn, state.base_angular_velocity),
        body_position=place(state.body_position),
        body_orientation=orient(state.body_orientation),
        body_linear_velocity=rotate(turn, state.body_linear_velocity),
        body_angular_velocity=rotate(turn, state.body_angular_velocity),
        sensor_orientation=orient(state.sensor_orientation),
    )


@pytest.fixture(scope="module")
def moving_state() -> RobotState:
    """A robot flailing on the ground after 15 random steps (contacts, F/T loads, fast links), in grid cell 70."""
    batch = RobotBatch(1, EnvConfig(clamp=False, simulation=FAST), _zero_reward, robot_ids=[70])
    batch.reset([0], [seeding.np_random(3)[0]])
    rng = np.random.default_rng(0)
    for _ in range(15):
        batch.step(rng.uniform(-1, 1, (1, 32)))
    state = batch.state
    batch.close()
    assert np.abs(state.force_torque).max() > 1.0  # loaded sensors
    return state


@pytest.mark.parametrize(
    "offset, heading", [((40.0, -15.0, 0.0), 0.0), ((0.0, 0.0, 0.0), 2.0), ((5.0, 5.0, 0.0), -2.5)]
)
def test_ego_centric_observation_ignores_offset_and_heading_the_world_frame_one_does_not(moving_state, offset, heading):
    """Shifting the world by a grid offset and turning it leaves every ego-centric slot (F/T included) unchanged;
    the world-frame observation changes (positions, orientations, velocities, F/T axes)."""
    moved = _moved(moving_state, np.array(offset), heading)
    ego = [build_observation(s, ego_centric=True, cpg=True) for s in (moving_state, moved)]
    world = [build_observation(s, ego_centric=False, cpg=True) for s in (moving_state, moved)]
    np.testing.assert_allclose(ego[0], ego[1], atol=2e-5)
    assert np.abs(world[0] - world[1]).max() > 0.5
    if heading:
        assert np.abs(_obs(world[0], "force_torque") - _obs(world[1], "force_torque")).max() > 0.01


def test_root_height_adds_only_the_roots_height_to_the_ego_centric_observation(moving_state):
    """With root_height the ego-centric observation differs only in root_position's z, which is the root's height,
    and still ignores a grid offset and heading; the world frame, which has the height anyway, is unchanged."""
    plain, tall = (build_observation(moving_state, True, True, root_height=h) for h in (False, True))
    z = OBSERVATION_STRUCTURE["root_position"].start + 2
    np.testing.assert_array_equal(np.unique(np.nonzero(plain != tall)[1]), [z])
    np.testing.assert_allclose(tall[:, z], moving_state.base_position[:, 2], rtol=1e-6)
    moved = _moved(moving_state, np.array((5.0, -5.0, 0.0)), 1.0)
    np.testing.assert_allclose(build_observation(moved, True, True, root_height=True), tall, atol=2e-5)
    world = [build_observation(moving_state, False, True, root_height=h) for h in (False, True)]
    np.testing.assert_array_equal(world[0], world[1])


def test_a_batch_with_root_height_observes_its_robots_heights():
    """EnvConfig.root_height reaches the observation of real simulated robots."""
    batch = RobotBatch(2, EnvConfig(root_height=True, simulation=FAST), _zero_reward, robot_ids=[0, 1])
    batch.reset([0, 1], [seeding.np_random(s)[0] for s in (3, 4)])
    heights, expected = _obs(batch.observation, "root_position")[:, 2], batch.state.base_position[:, 2]
    batch.close()
    np.testing.assert_allclose(heights, expected, rtol=1e-6)
    assert (heights > 0.02).all()


def test_full_and_no_ego_robots_share_offsets_headings_and_physics():
    """The same seeds give full and no-ego batches bit-identical states (grid offsets and headings included): only
    the observation differs. Robots sit on the grid by their global index; the world-frame root position shows it."""
    ids = [1, GRID_COLUMNS + 2]
    states, observations = [], []
    for ego in (True, False):
        batch = RobotBatch(2, EnvConfig(ego_centric=ego, simulation=FAST), _zero_reward, robot_ids=ids)
        batch.reset([0, 1], [seeding.np_random(s)[0] for s in (7, 8)])
        batch.step(np.random.default_rng(0).uniform(-1, 1, (2, 32)))
        states.append(batch.state)
        observations.append(batch.observation.copy())
        batch.close()
    for field in dataclasses.fields(RobotState):
        np.testing.assert_array_equal(getattr(states[0], field.name), getattr(states[1], field.name))
    spacing = EnvConfig().robot_spacing
    np.testing.assert_array_equal(states[0].world_offset, [[spacing, 0, 0], [2 * spacing, spacing, 0]])
    world = states[1].base_position + states[1].world_offset
    np.testing.assert_allclose(_obs(observations[1], "root_position"), world, atol=1e-4)
    assert np.all(_obs(observations[0], "root_position") == 0)
    assert not np.allclose(observations[0], observations[1])


def test_heading_is_drawn_per_episode_from_the_robot_generator():
    """Reset with different generators, the robot lies at different headings; with the same seed, the same one;
    random_heading off always puts the head toward world +y."""
    sim = Simulation(FAST)

    def heading(seed, random_heading=True):
        sim.reset(np.random.default_rng(seed), random_heading=random_heading)
        up = body_axis(sim.state(), "root_link", ROOT_UP_AXIS)[0]
        return np.arctan2(up[1], up[0])

    spread = [heading(s) for s in range(5)]
    assert np.ptp(np.unwrap(np.sort(spread))) > 1.0
    assert heading(3) == pytest.approx(spread[3], abs=1e-9)
    fixed = [heading(s, random_heading=False) for s in range(3)]
    sim.close()
    np.testing.assert_allclose(fixed, np.pi / 2, atol=0.35)  # settled on its back, head toward +y
