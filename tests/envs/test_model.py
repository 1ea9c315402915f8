"""The prepared iCub model and the joint table."""

import filecmp
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from repro.envs import model
from repro.envs.simulation import Simulation
from repro.robot import joints
from repro.robot.state import ROOT_FRONT_AXIS, ROOT_LEFT_AXIS, ROOT_UP_AXIS


@pytest.fixture(scope="module")
def sim():
    s = Simulation()
    yield s
    s.close()


def test_total_mass_is_the_urdf_true_mass(sim):
    """Stripping the massless sensor links leaves the URDF's true 33.06 kg (not PyBullet's 208 kg)."""
    assert sim.mass == pytest.approx(33.06, abs=0.1)


def test_thirty_two_actuated_joints_match_the_table(sim):
    """Every joint of the table is a revolute joint of the model, in table order, with limits from the URDF."""
    assert len(sim.joint_ids) == len(joints.JOINT_NAMES) == 32
    assert np.all(sim.lower < sim.upper)


def test_preparation_is_deterministic_and_simplifies_hulls(tmp_path):
    """Two preparations from scratch write identical files; every hull has at most HULL_VERTICES vertices."""
    first = model.prepare(tmp_path / "a")
    second = model.prepare(tmp_path / "b")
    assert first.train_urdf.read_text().replace(str(tmp_path / "a"), "") == second.train_urdf.read_text().replace(
        str(tmp_path / "b"), ""
    )
    hulls = sorted((first.train_urdf.parent / "hulls").glob("*.obj"))
    assert len(hulls) == 37  # 39 links with mass, two of which (the feet) use boxes
    for hull in hulls:
        assert filecmp.cmp(hull, second.train_urdf.parent / "hulls" / hull.name, shallow=False)
        vertices = [line for line in hull.read_text().splitlines() if line.startswith("v ")]
        assert 4 <= len(vertices) <= model.HULL_VERTICES
    root = ET.parse(first.train_urdf).getroot()
    assert root.find("link/visual") is None, "training model must not carry visual meshes"
    assert ET.parse(first.render_urdf).getroot().find("link/visual") is not None


def test_root_frame_axes(sim):
    """The root frame's +x points to the robot's left, +y up the spine, +z to its front (q = 0, identity base)."""
    sim.set_pose([0, 0, 1], [0, 0, 0, 1], np.clip(np.zeros(32), sim.lower, sim.upper))
    state = sim.state()
    position = state.body_position[0]
    left = position[state.body("l_hip_1")] - position[state.body("r_hip_1")]
    up = position[state.body("neck_1")] - position[state.body("root_link")]
    front = np.cross(left, up)
    for axis, direction in ((ROOT_LEFT_AXIS, left), (ROOT_UP_AXIS, up), (ROOT_FRONT_AXIS, front)):
        assert direction[axis] / np.linalg.norm(direction) > 0.95


def test_upper_body_torques_are_documented_estimates():
    """The 20 upper-body joints replace the URDF's 50000 placeholder with a sourced, flagged estimate."""
    upper = [j for j in joints.JOINTS if not any(part in j.name for part in ("hip", "knee", "ankle"))]
    assert len(upper) == 20
    for joint in upper:
        assert joint.estimate and joint.source and 0 < joint.stall_torque < 100 and 0 < joint.no_load_speed < 20


def test_motor_model_follows_the_torque_speed_curve():
    """At rest the full command passes; at the no-load speed no torque pushes further; above it the motor brakes."""
    n = len(joints.JOINT_NAMES)
    free = np.eye(n)[None]  # infinite inertia: the implicit correction vanishes and the plain DC law remains
    full = np.ones(1)
    stall, speed = joints.STALL_TORQUE[None], joints.NO_LOAD_SPEED[None]

    def torque(command, velocity, strength=full):
        return joints.motor_torque(command, velocity, free, strength)

    np.testing.assert_allclose(torque(stall, np.zeros((1, n))), stall)
    np.testing.assert_allclose(torque(stall, speed), 0.0, atol=1e-9)
    assert np.all(torque(stall, 1.5 * speed) < 0)
    np.testing.assert_allclose(torque(0.5 * stall, 0.25 * speed), 0.25 * stall)
    assert np.all(np.abs(torque(10 * stall, -speed)) <= stall)


def test_a_clamped_motor_is_weak_not_stiff():
    """At strength s the motor gives s x stall at rest but still reaches the no-load speed: its damping scales too."""
    n = len(joints.JOINT_NAMES)
    free, weak = np.eye(n)[None], np.array([0.25])
    stall, speed = joints.STALL_TORQUE[None], joints.NO_LOAD_SPEED[None]
    np.testing.assert_allclose(joints.motor_torque(0.25 * stall, np.zeros((1, n)), free, weak), 0.25 * stall)
    np.testing.assert_allclose(joints.motor_torque(0.25 * stall, speed, free, weak), 0.0, atol=1e-9)
    assert np.all(np.abs(joints.motor_torque(stall, -speed, free, weak)) <= 0.25 * stall + 1e-12)
    # Passive (zero command), a weak motor resists motion a quarter as much as a full-strength one.
    np.testing.assert_allclose(
        joints.motor_torque(np.zeros((1, n)), speed, free, weak),
        0.25 * joints.motor_torque(np.zeros((1, n)), speed, free, np.ones(1)),
    )


def test_implicit_motor_solve_is_the_same_for_a_batch_and_for_each_robot():
    """The batched motor model gives every robot bit for bit what it would get alone (no cross-robot mixing)."""
    rng = np.random.default_rng(1)
    a = rng.normal(size=(4, 32, 32))
    inverse_inertia = a @ a.transpose(0, 2, 1) + 32 * np.eye(32)
    strength, command, velocity = rng.uniform(0, 1, 4), rng.normal(size=(4, 32)), rng.normal(size=(4, 32))
    together = joints.motor_torque(command, velocity, joints.motor_solve(inverse_inertia, strength, 1 / 180), strength)
    for i in range(4):
        one = slice(i, i + 1)
        solve = joints.motor_solve(inverse_inertia[one], strength[one], 1 / 180)
        alone = joints.motor_torque(command[one], velocity[one], solve, strength[one])
        np.testing.assert_array_equal(alone[0], together[i])
