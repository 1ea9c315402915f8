"""The F/T slots read the wrench the iCub's six-axis sensors would: checked against statics on both models."""

import numpy as np
import pybullet as p
import pytest

from repro.envs.robots import ROBOTS
from repro.envs.simulation import Simulation, SimulationConfig
from repro.robot.state import FORCE_TORQUE_SENSORS, conjugate, cross, multiply, rotate

LOCK_TORQUE = 5000.0  # N m: velocity motors this strong hold every joint still (a statue)
G = np.array([0.0, 0.0, -9.81])


@pytest.fixture(scope="module", params=list(ROBOTS), ids=str)
def sim(request):
    s = Simulation(SimulationConfig(robot=request.param))
    yield s
    s.close()


def _lock(sim: Simulation) -> None:
    for joint in sim.joint_ids:
        p.setJointMotorControl2(sim.robot, joint, p.VELOCITY_CONTROL, targetVelocity=0, force=LOCK_TORQUE,
                                physicsClientId=sim.client)  # fmt: skip


def _unlock(sim: Simulation) -> None:
    for joint, friction in zip(sim.joint_ids, sim.model.friction_torque, strict=True):
        p.setJointMotorControl2(sim.robot, joint, p.VELOCITY_CONTROL, targetVelocity=0, force=friction,
                                physicsClientId=sim.client)  # fmt: skip


def _settled_locked_state(sim: Simulation):
    """The state after 30 zero-torque steps with every joint locked (the joints' friction restored after)."""
    _lock(sim)
    try:
        for _ in range(30):
            sim.step(np.zeros(32))
        return sim.state()
    finally:
        _unlock(sim)


def _world_wrench(state, slot: int) -> tuple[np.ndarray, np.ndarray]:
    frame = state.sensor_orientation[0, slot]
    return rotate(frame, state.force_torque[0, slot, :3]), rotate(frame, state.force_torque[0, slot, 3:])


def _subtree(sim: Simulation, link: int) -> list[int]:
    children = [i for i in range(p.getNumJoints(sim.robot, physicsClientId=sim.client))
                if p.getJointInfo(sim.robot, i, physicsClientId=sim.client)[16] == link]  # fmt: skip
    return [link] + [j for c in children for j in _subtree(sim, c)]


def test_a_hanging_robot_reads_the_weight_and_moment_of_what_hangs_below_each_sensor(sim):
    """Base welded in the air, joints locked mid-range: each sensor carries the weight of the links below it, and
    the moment of that weight about the sensor, to 0.2% of the robot's weight (and x 0.1 m); measured: < 0.05%."""
    c = sim.client
    p.restoreState(sim._fresh, physicsClientId=c)
    orientation = p.getQuaternionFromEuler((0.4, 0.3, 0.2))
    sim.set_pose([0, 0, 2], orientation, (sim.lower + sim.upper) / 2)
    weld = p.createConstraint(sim.robot, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], [0, 0, 2],
                              childFrameOrientation=orientation, physicsClientId=c)  # fmt: skip
    try:
        state = _settled_locked_state(sim)
        weight = sim.model.weight
        for slot, name in enumerate(FORCE_TORQUE_SENSORS):
            link = sim.joint_ids[sim.ft_joint[slot]]  # the sensor's parent link P, with its child merged in
            below = _subtree(sim, link)
            masses = np.array([p.getDynamicsInfo(sim.robot, i, physicsClientId=c)[0] for i in below])
            centres = np.array([p.getLinkState(sim.robot, i, physicsClientId=c)[0] for i in below])
            frame_position, frame_orientation = p.getLinkState(sim.robot, link, physicsClientId=c)[4:6]
            parent_com = frame_position + rotate(np.array(frame_orientation), sim.ft_parent_com[slot])
            mass = masses.sum() - sim.ft_parent_mass[slot]
            com = ((masses[:, None] * centres).sum(0) - sim.ft_parent_mass[slot] * parent_com) / mass
            point = frame_position + rotate(np.array(frame_orientation), sim.ft_point[slot])
            force, moment = _world_wrench(state, slot)
            np.testing.assert_allclose(force, mass * G, atol=0.002 * weight, err_msg=name)
            np.testing.assert_allclose(moment, cross(com - point, mass * G), atol=0.002 * weight * 0.1, err_msg=name)
            assert mass > 0.2  # something hangs below every sensor
    finally:
        p.removeConstraint(weld, physicsClientId=c)


def test_a_standing_robot_reads_its_weight_on_its_feet(sim):
    """Placed upright on its soles and settled (joints locked), the two foot sensors together carry its weight
    within 10% (the feet below the sensors weigh a few percent), pushing up on the ankles; the arms hang."""
    c = sim.client
    p.restoreState(sim._fresh, physicsClientId=c)
    upright = np.array([0.5, 0.5, 0.5, 0.5])  # root frame (left, up, front) -> world (y, z, x)
    orientation = multiply(upright, conjugate(sim.body_frames[0]))
    q = np.clip(np.zeros(32), sim.lower, sim.upper)
    sim.set_pose([0, 0, 1.5], orientation, q)
    sim.set_pose([0, 0, 1.5 - sim.ground_clearance() - 0.001], orientation, q)
    state = _settled_locked_state(sim)
    weight = sim.model.weight
    feet = [_world_wrench(state, FORCE_TORQUE_SENSORS.index(f"{side}_foot"))[0] for side in "lr"]
    total = feet[0] + feet[1]
    assert total[2] == pytest.approx(weight, rel=0.10)
    assert np.linalg.norm(total[:2]) < 0.05 * weight
    arm = _world_wrench(state, FORCE_TORQUE_SENSORS.index("l_arm"))[0]
    assert -0.1 * weight < arm[2] < 0  # the hanging arm pulls down on the shoulder
    assert state.body_position[0, 0, 2] > 0.4  # still upright
