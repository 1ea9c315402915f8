"""Both robot models load with their true mass, 32 revolute joints in table order, and their own joint tables."""

import xml.etree.ElementTree as ET

import numpy as np
import pybullet as p
import pytest

from repro.envs import model, robots
from repro.robot.joints import JOINT_NAMES

ALL = list(robots.ROBOTS.values())


@pytest.fixture(scope="module", params=ALL, ids=lambda r: r.name)
def loaded(request):
    """A robot loaded as the simulation loads it, at q = 0 (clipped into limits) with the identity base pose."""
    robot = request.param
    prepared = model.prepare(robot=robot.model)  # cached in ~/.cache/repro after the first run
    client = p.connect(p.DIRECT)
    flags = p.URDF_USE_INERTIA_FROM_FILE | p.URDF_MERGE_FIXED_LINKS
    body = p.loadURDF(str(prepared.train_urdf), [0, 0, 1], flags=flags, physicsClientId=client)
    count = p.getNumJoints(body, physicsClientId=client)
    info = [p.getJointInfo(body, i, physicsClientId=client) for i in range(count)]
    # loadURDF puts the URDF root frame at identity; the simulation's base frame is the root inertial frame
    p.resetBasePositionAndOrientation(body, [0, 0, 1], [0, 0, 0, 1], physicsClientId=client)
    for joint in info:
        if joint[2] == p.JOINT_REVOLUTE:
            p.resetJointState(body, joint[0], float(np.clip(0.0, joint[8], joint[9])), physicsClientId=client)
    yield robot, prepared, client, body, info
    p.disconnect(client)


def test_mass_is_the_urdf_true_mass(loaded):
    robot, prepared, client, body, info = loaded
    masses = [p.getDynamicsInfo(body, i, physicsClientId=client)[0] for i in range(-1, len(info))]
    assert sum(masses) == pytest.approx(robot.mass, rel=0.01)
    assert robot.mass == pytest.approx(model.urdf_mass(prepared.source_urdf), rel=1e-6)
    assert min(masses) > 0


def test_no_massless_link_is_left(loaded):
    _, prepared, *_ = loaded
    links = ET.parse(prepared.train_urdf).getroot().findall("link")
    assert links and all(float(link.find("inertial/mass").get("value")) > 0 for link in links)


def test_thirty_two_revolute_joints_match_the_table(loaded):
    robot, *_, info = loaded
    revolute = [j for j in info if j[2] == p.JOINT_REVOLUTE]
    assert len(revolute) == len(info) == 32  # merging leaves no fixed joint
    assert sorted(j[1].decode() for j in revolute) == sorted(JOINT_NAMES)
    assert tuple(j.name for j in robot.joints) == JOINT_NAMES
    assert all(j[8] < j[9] for j in revolute)


def test_body_names_after_merging(loaded):
    robot, _, client, body, info = loaded
    names = [p.getBodyInfo(body, physicsClientId=client)[0].decode()] + [j[12].decode() for j in info]
    assert len(robot.body_names) == 33 and sorted(names) == sorted(robot.body_names)


def test_root_frame_axes(loaded):
    """Left, up and front (from the hips and the first neck body) lie along the robot's stated base-frame axes."""
    robot, _, client, body, info = loaded
    index = {j[12].decode(): j[0] for j in info}

    def position(name):
        if name == "root_link":
            return np.array(p.getBasePositionAndOrientation(body, physicsClientId=client)[0])
        return np.array(p.getLinkState(body, index[name], computeForwardKinematics=True, physicsClientId=client)[0])

    neck = next(name for name in robot.body_names if name.startswith("neck"))
    left = position("l_hip_1") - position("r_hip_1")
    up = position(neck) - position("root_link")
    for (axis, sign), direction in zip(robot.root_axes, (left, up, np.cross(left, up)), strict=True):
        assert sign * direction[axis] / np.linalg.norm(direction) > 0.95


def test_registry_raises_naming_the_valid_robots():
    assert robots.get_robot("icub-v3").model == "iCubGazeboV3"
    assert robots.get_robot(robots.DEFAULT_ROBOT).joints is robots.JOINTS
    with pytest.raises(KeyError, match="icub-v2_7, icub-v3"):
        robots.get_robot("icub-v4")


def test_v3_table_is_sourced_and_flagged():
    """The V3 URDF's 50000 / 120 placeholders are replaced by sourced, flagged estimates for all 32 joints."""
    for joint in robots.V3_JOINTS:
        assert joint.estimate and "iCub 3" in joint.source
        assert 0 < joint.stall_torque < 100 and 0 < joint.no_load_speed < 20


def test_hull_cache_is_per_model(tmp_path):
    """A V3 preparation lands in its own folder beside V2_7's, with hulls of at most HULL_VERTICES vertices."""
    v3 = model.prepare(tmp_path, robot="iCubGazeboV3")
    v2 = model.prepare(robot="iCubGazeboV2_7")
    assert v3.train_urdf.parent.name.startswith("iCubGazeboV3-")
    assert v2.train_urdf.parent.name.startswith("iCubGazeboV2_7-")
    hulls = list((v3.train_urdf.parent / "hulls").glob("*.obj"))
    assert hulls
    for hull in hulls:
        assert 4 <= sum(line.startswith("v ") for line in hull.read_text().splitlines()) <= model.HULL_VERTICES


def test_force_torque_sensors_sit_between_links_with_mass():
    """V2_7 has 6 F/T sensors (legs, feet, arms); V3 has 8 (the feet have front and rear sensors)."""
    counts = {}
    for robot in ALL:
        source = model.source_urdf_path(robot.model)
        massive = {link.get("name") for link in ET.parse(source).getroot().findall("link[inertial]")}
        sensors = model.force_torque_sensors(source)
        counts[robot.name] = len(sensors)
        assert all(s.parent in massive and s.child in massive for s in sensors)
    assert counts == {"icub-v2_7": 6, "icub-v3": 8}


def test_unknown_model_names_the_installed_ones():
    with pytest.raises(FileNotFoundError, match="iCubGazeboV3"):
        model.source_urdf_path("iCubGazeboV9")
