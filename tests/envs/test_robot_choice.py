"""Either robot model in the env: its own joint table, body slots, root frame and start orientations."""

import dataclasses
import pickle

import numpy as np
import pybullet as p
import pytest
from gymnasium.utils import seeding

from repro.envs.batch import RobotBatch
from repro.envs.icub_env import EnvConfig
from repro.envs.robots import ROBOTS, V2_7, V3
from repro.envs.simulation import Simulation, SimulationConfig
from repro.robot.joints import JOINT_NAMES
from repro.robot.state import BODY_NAMES, ROOT_FRONT_AXIS, ROOT_UP_AXIS, body_axis, conjugate, multiply

UPRIGHT = np.array([0.5, 0.5, 0.5, 0.5])  # the state's root frame (left, up, front) -> world (y, z, x)


def _config(robot: str, **changes) -> EnvConfig:
    return EnvConfig(simulation=SimulationConfig(robot=robot, settle_steps=30), stagnation_steps=None, **changes)


@pytest.fixture(scope="module", params=list(ROBOTS), ids=str)
def batch(request):
    b = RobotBatch(2, _config(request.param, clamp=False), lambda state: np.zeros(state.num_robots))
    yield b
    b.close()


def test_each_robot_resets_supine_with_its_true_mass_and_steps_without_blowing_up(batch):
    """Chest and root front face up after a supine reset; the mass is the URDF's; random full actions for 20 steps
    keep every speed finite and below the blow-up limit; the action scale is the model's own stall torque."""
    sim = batch.sims[0]
    assert sim.mass == pytest.approx(sim.model.mass, rel=1e-3)
    assert batch.stall_torque is sim.model.stall_torque
    batch.reset([0, 1], [seeding.np_random(s)[0] for s in (0, 1)])
    state = batch.state
    assert np.all(body_axis(state, "chest", 2)[:, 2] > 0.7)  # chest +z (front) up
    assert np.all(body_axis(state, "root_link", ROOT_FRONT_AXIS)[:, 2] > 0.7)
    assert np.all(state.base_position[:, 2] < 0.2)  # lying
    rng = np.random.default_rng(0)
    for _ in range(20):
        _, _, _, _, info = batch.step(rng.uniform(-1, 1, (2, 32)))
        assert not info["physics_blowup"].any()
    assert np.all(np.isfinite(batch.observation))


def test_v3_uses_its_own_joint_table():
    """The motor model of a V3 simulation clips to V3's stall torques, not V2_7's: commanded far beyond stall,
    its knees and ankle pitches push harder than V2_7's 37 N m would allow, and no joint beyond V3's table."""
    stronger = np.array([name.endswith(("knee", "ankle_pitch")) for name in JOINT_NAMES])
    assert np.all(V3.stall_torque[stronger] > V2_7.stall_torque[stronger] + 10)
    sim = Simulation(SimulationConfig(robot="icub-v3"))
    sim.set_pose([0, 0, 2], [0, 0, 0, 1], (sim.lower + sim.upper) / 2)
    applied = sim.step(1e3 * np.ones(32))  # mean over the control step's physics steps
    sim.close()
    assert np.all(np.abs(applied) <= V3.stall_torque + 1e-9)
    assert np.all(applied[stronger] > V2_7.stall_torque[stronger] + 5)


@pytest.mark.parametrize("robot", list(ROBOTS))
def test_body_slots_carry_v2_7_frames_on_both_models(robot):
    """Standing at q = 0 with the root frame upright, every slot's frame is within 35 deg of V2_7's (the arms'
    zero poses differ), and the chest's exactly: +x left, +y up, +z front, as the rewards read it."""
    sim = Simulation(SimulationConfig(robot=robot, self_collision=False))
    q = np.clip(np.zeros(32), sim.lower, sim.upper)
    sim.set_pose([0, 0, 2], multiply(UPRIGHT, conjugate(sim.body_frames[0])), q)
    state = sim.state()
    sim.close()
    chest = state.body("chest")
    np.testing.assert_allclose(body_axis(state, "chest", 0)[0], [0, 1, 0], atol=0.05)
    np.testing.assert_allclose(body_axis(state, "chest", 1)[0], [0, 0, 1], atol=0.05)
    reference = _reference_orientations()
    angle = 2 * np.arccos(np.clip(np.abs(np.sum(state.body_orientation[0] * reference, axis=-1)), 0, 1))
    assert np.degrees(angle).max() < 35, dict(zip(BODY_NAMES, np.degrees(angle).round(), strict=True))
    assert np.degrees(angle[chest]) < 3


_REFERENCE: list = []


def _reference_orientations() -> np.ndarray:
    if not _REFERENCE:
        sim = Simulation(SimulationConfig(robot=V2_7.name, self_collision=False))
        q = np.clip(np.zeros(32), sim.lower, sim.upper)
        sim.set_pose([0, 0, 2], multiply(UPRIGHT, conjugate(sim.body_frames[0])), q)
        _REFERENCE.append(sim.state().body_orientation[0])
        sim.close()
    return _REFERENCE[0]


@pytest.mark.parametrize("robot", list(ROBOTS))
def test_prone_and_random_starts(robot):
    """Prone lies the robot on its front; random draws both supine and prone and spreads the headings."""
    sim = Simulation(SimulationConfig(robot=robot, settle_steps=5))
    sim.reset(np.random.default_rng(0), start="prone")
    assert body_axis(sim.state(), "chest", 2)[0, 2] < -0.7
    faces, headings = [], []
    for seed in range(8):
        sim.reset(np.random.default_rng(seed), start="random")
        state = sim.state()
        faces.append(body_axis(state, "chest", 2)[0, 2])
        up = body_axis(state, "root_link", ROOT_UP_AXIS)[0]
        headings.append(np.arctan2(up[1], up[0]))
    sim.close()
    assert min(faces) < -0.7 and max(faces) > 0.7
    assert np.ptp(np.unwrap(np.sort(headings))) > np.pi / 2
    with pytest.raises(ValueError, match="supine, prone, random"):
        EnvConfig(start="sideways")


def test_env_config_with_the_new_options_pickles():
    """The vector env sends EnvConfig to its workers: every new option survives pickling."""
    config = dataclasses.replace(_config("icub-v3", start="random", random_heading=False), robot_spacing=3.0)
    again = pickle.loads(pickle.dumps(config))
    assert again == config and again.robot == "icub-v3" and again.start == "random"


def test_sensor_joints_are_enabled_on_both_models():
    """Every F/T slot reads a joint whose child is the URDF sensor's parent link."""
    for robot in ROBOTS.values():
        sim = Simulation(SimulationConfig(robot=robot.name, self_collision=False))
        for k in sim.ft_joint:
            info = p.getJointInfo(sim.robot, sim.joint_ids[k], physicsClientId=sim.client)
            assert info[12].decode() in {"hip_2", "ankle_2", "shoulder_3", "shoulder_2"} | {
                f"{s}_{n}" for s in "lr" for n in ("hip_2", "ankle_2", "shoulder_3", "shoulder_2")
            }
        sim.close()
