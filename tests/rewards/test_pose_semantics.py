"""Skill rewards on canonical poses of each real model in PyBullet: each is high in its own pose, clearly lower in
the poses before it, has a gradient from them, under every reward version; each model's body geometry in skills.py
and its canonical postures in canonical.py are re-measured."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest
from robot_states import stack_states

from repro.rewards import canonical
from repro.rewards import skills as S
from repro.rewards.canonical import OWN_POSE
from repro.rewards.skills import Posture
from repro.robot.state import BODY_NAMES, body_axis

# The poses a robot passes through before each skill's own pose (`OWN_POSE`; the developmental order).
EARLIER_POSES = {
    "roll_over": ("supine",),
    "kneel": ("supine", "prone"),
    "crouch": ("supine", "prone", "hands_and_knees"),
    "crawl": ("supine", "prone", "hands_and_knees"),
    "stand": ("supine", "prone", "hands_and_knees", "crawling", "crouch"),
    "walk": ("supine", "prone", "hands_and_knees", "crawling", "crouch", "standing"),
}
# The pose of the skill(s) that unlock each skill in the paper's graph (supine for the first skill).
PARENT_POSES = {
    "roll_over": ("supine",),
    "kneel": ("prone",),
    "crouch": ("hands_and_knees",),
    "crawl": ("hands_and_knees",),
    "stand": ("crouch", "crawling"),
    "walk": ("standing",),
}
OWN_MIN = 0.95  # a skill's reward in its own canonical pose
CLEAR_GAP = 0.3  # own-pose reward minus any earlier pose's reward
NOT_FLAT = 0.01  # a skill's reward in a parent's pose is above this (there is something to climb)


@pytest.fixture(scope="module")
def geometry(sim):
    return S.body_geometry(sim.model.name)


@pytest.fixture(scope="module")
def rewards(poses, version):
    return {name: S.skill_rewards(pose.state, version) for name, pose in poses.items()}


def test_canonical_poses_touch_as_intended(poses):
    """The canonical poses rest on the supports they are meant to (contact readout from the real simulation)."""
    touching = {
        name: {body for body, c in zip(BODY_NAMES, pose.state.body_contact[0], strict=True) if c}
        for name, pose in poses.items()
    }
    assert touching["standing"] == touching["walking"] == {"l_ankle_2", "r_ankle_2"}
    assert touching["crouch"] == {"l_ankle_2", "r_ankle_2"}
    robot = poses["standing"].state.robot
    knees = set(sum(S.body_geometry(robot).knee_bodies, ()))  # V3's knee cap is part of its thigh link
    assert touching["hands_and_knees"] == {"l_hand", "r_hand"} | knees
    # V3's hip links, not its root, reach the ground lying down
    pelvis = {"icub-v2_7": {"root_link"}, "icub-v3": {"l_hip_2", "r_hip_2"}}[robot]
    prone = {"icub-v2_7": {"l_upper_leg", "r_upper_leg"}, "icub-v3": pelvis}[robot]
    assert {"chest"} | pelvis <= touching["supine"]
    assert {"chest", "head"} | prone <= touching["prone"]


def test_chest_frame_and_forward_direction(poses):
    """The chest frame is +x left, +y up, +z front; forward is the front upright and the head direction lying."""
    standing = poses["standing"].state  # built facing world +x, the robot's left on world +y
    np.testing.assert_allclose(body_axis(standing, "chest", 0)[0], [0, 1, 0], atol=1e-3)
    np.testing.assert_allclose(body_axis(standing, "chest", 1)[0], [0, 0, 1], atol=1e-3)
    np.testing.assert_allclose(body_axis(standing, "chest", 2)[0], [1, 0, 0], atol=1e-3)
    expected = {"standing": 1, "crouch": 1, "hands_and_knees": 1, "prone": 1, "supine": -1}  # supine: head to -x
    for name, sign in expected.items():
        forward = S.forward_direction(poses[name].state)[0]
        assert np.linalg.norm(forward) == pytest.approx(1.0) and forward[2] == 0.0
        assert forward @ [sign, 0, 0] > 0.99, (name, forward)
    assert S.posture(poses["walking"].state).forward_speed[0] == pytest.approx(1.5 * S.WALK_SPEED)


def test_model_constants_are_measured(poses, geometry):
    """Each model's heights and widths in skills.py match its canonical poses measured on the model (within 5 mm)."""
    measured = {name: S.posture(pose.state) for name, pose in poses.items()}
    checks = {
        "stand_pelvis_height": measured["standing"].pelvis_height,
        "crouch_pelvis_height": measured["crouch"].pelvis_height,
        "hands_knees_pelvis_height": measured["hands_and_knees"].pelvis_height,
        "hands_knees_shoulder_height": measured["hands_and_knees"].shoulder_height,
        "prone_pelvis_height": measured["prone"].pelvis_height,
        "prone_shoulder_height": measured["prone"].shoulder_height,
        "hip_width": measured["standing"].knee_separation,
    }
    for constant, value in checks.items():
        assert getattr(geometry, constant) == pytest.approx(value[0], abs=0.005), constant


def test_states_name_their_model_and_get_its_geometry(poses, sim):
    """The simulation's states carry the robot model's name, and the skills read that model's geometry."""
    state = poses["standing"].state
    assert state.robot == sim.model.name
    height = state.base_position[0, 2]  # the standing pelvis passes stand only against its own model's height
    assert S.stand_of(S.posture(state), S.body_geometry(state.robot))[0] == S.skill_rewards(state)["stand"][0]
    assert height >= S.STAND_HEIGHT_FRACTION * S.body_geometry(state.robot).stand_pelvis_height


@pytest.mark.parametrize("skill", S.SKILL_NAMES)
def test_high_in_own_pose_lower_before(skill, rewards):
    """A skill's reward is high in its own pose and clearly lower (below its passing score) in every earlier pose
    (standing still is not walking)."""
    own = rewards[OWN_POSE[skill]][skill][0]
    assert own >= OWN_MIN and own > S.PASSING_SCORES[skill]
    for earlier in EARLIER_POSES[skill]:
        value = rewards[earlier][skill][0]
        assert value < S.PASSING_SCORES[skill], (earlier, value)
        assert value <= own - CLEAR_GAP, (earlier, value)


# Poses that share some features with a skill but are not it (`canonical.LOOK_ALIKES`): none may pass that skill.
NOT_PASSED = {
    "sitting": ("crouch", "kneel", "stand"),  # upright torso, thighs forward and together, but no squat
    "sitting_knees_up": ("crouch", "kneel", "stand"),  # a squat's legs and feet, but on the seat
    "kneeling_upright": ("kneel", "crouch", "stand"),  # on the knees, but no hands down and no feet under
    "on_the_side": ("roll_over",),  # half way through rolling over
}


@pytest.mark.parametrize("pose_name", list(NOT_PASSED))
def test_look_alike_poses_do_not_pass(pose_name, look_alike_poses, version):
    """Sitting, kneeling upright and lying on the side stay below the passing scores of the skills they resemble."""
    rewards = S.skill_rewards(look_alike_poses[pose_name].state, version)
    for skill in NOT_PASSED[pose_name]:
        assert rewards[skill][0] < S.PASSING_SCORES[skill], (skill, rewards[skill][0])


def test_canonical_postures_are_measured(poses, look_alike_poses, sim):
    """canonical.py's postures are those of the poses built here (within 5 mm or 0.005 of a direction cosine;
    contacts exactly), so `repro ladder`'s skill rewards are the simulator's within 0.01, under every version."""
    built = {**poses, **look_alike_poses}
    assert tuple(built) == canonical.CANONICAL_POSES
    robot = sim.model.name
    measured = {name: S.posture(pose.state) for name, pose in built.items()}
    stored = canonical.canonical_postures(robot)
    fresh = canonical.measured_source({robot: measured})
    for name in canonical.CANONICAL_POSES:
        for field in canonical.POSTURE_FIELDS:
            new, old = getattr(measured[name], field)[0], getattr(stored[name], field)[0]
            exact = getattr(measured[name], field).dtype == bool or field.endswith("contacts")
            assert new == old if exact else abs(new - old) <= 0.005, (
                f"{robot} {name}.{field}: measured {new}, canonical.py has {old}; the new rows:\n{fresh}")
        body = S.body_geometry(robot)
        for version in S.REWARD_VERSIONS:
            ours = S.skill_rewards_of(stored[name], body, version)
            theirs = S.skill_rewards(built[name].state, version)
            for skill in S.SKILL_NAMES:
                assert ours[skill][0] == pytest.approx(theirs[skill][0], abs=0.01), (robot, name, version, skill)


def _blend(a: Posture, b: Posture, t: float) -> Posture:
    """Posture a moved a fraction t toward b (continuous fields linearly; foot contact switches half way)."""
    values = {}
    for f in fields(Posture):
        x, y = getattr(a, f.name), getattr(b, f.name)
        values[f.name] = (y if t >= 0.5 else x) if x.dtype == bool else (1 - t) * x + t * y
    return Posture(**values)


@pytest.mark.parametrize("skill", S.SKILL_NAMES)
def test_gradient_from_parent_poses(skill, poses, geometry, version):
    """From each pose that unlocks a skill, its reward is not flat: above 0.01 and rising toward the skill's pose."""
    target = S.posture(poses[OWN_POSE[skill]].state)
    for parent in PARENT_POSES[skill]:
        start = S.posture(poses[parent].state)
        path = [S.skill_rewards_of(_blend(start, target, t), geometry, version)[skill][0]
                for t in np.linspace(0, 1, 11)]  # fmt: skip
        path = np.array(path)
        assert path[0] > NOT_FLAT, parent
        assert path[1] > path[0], parent
        assert np.all(np.diff(path) >= -1e-12), (parent, path)
        assert path[-1] >= OWN_MIN


def test_real_states_vectorize(poses, version):
    """Skill rewards of the canonical poses stacked into one state equal those of each pose alone."""
    states = [pose.state for pose in poses.values()]
    together = S.skill_rewards(stack_states(states), version)
    for i, state in enumerate(states):
        alone = S.skill_rewards(state, version)
        for skill in S.SKILL_NAMES:
            assert together[skill][i] == alone[skill][0]


def test_skill_terms_say_which_condition_is_missing(poses, version):
    """Each skill's terms combine to its reward; lying prone, kneel misses exactly its two heights (0.1 each, the
    margin's value) and faces the ground; on hands and knees every kneel term holds."""
    for pose in poses.values():
        terms, rewards = S.skill_terms(pose.state, version), S.skill_rewards(pose.state, version)
        assert tuple(terms) == S.SKILL_NAMES
        for skill in S.SKILL_NAMES:
            assert all(0.0 <= t[0] <= 1.0 for t in terms[skill].values())
            assert S.combine(skill, terms[skill], version)[0] == pytest.approx(rewards[skill][0], abs=1e-12)
    prone = S.skill_terms(poses["prone"].state, version)["kneel"]
    assert prone["faces_ground"][0] == pytest.approx(1.0)
    assert prone["pelvis_height"][0] == pytest.approx(S.VALUE_AT_MARGIN, abs=0.03)
    assert prone["shoulder_height"][0] == pytest.approx(S.VALUE_AT_MARGIN, abs=0.03)
    assert min(t[0] for name, t in S.skill_terms(poses["hands_and_knees"].state, version)["kneel"].items()
               if name not in S.reward_version(version).alternatives.get("kneel", ())) >= 0.9  # fmt: skip


def test_canonical_poses_get_their_own_names(poses, look_alike_poses):
    """Every canonical pose and look-alike is named as what it is (moving poses by their pose)."""
    from repro.rewards.poses import pose_names

    expected = {"supine": "supine", "prone": "prone", "hands_and_knees": "hands_and_knees",
                "crawling": "hands_and_knees", "crouch": "squatting", "standing": "standing", "walking": "standing"}
    named = {name: pose_names(pose.state)[0] for name, pose in poses.items()}
    assert named == expected
    for look_alike in ("sitting", "kneeling_upright", "on_the_side"):
        assert pose_names(look_alike_poses[look_alike].state) == [look_alike]
    assert pose_names(look_alike_poses["sitting_knees_up"].state) == ["sitting"]
