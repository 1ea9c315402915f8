"""The tolerance primitive and the skill rewards: boundary tables, ranges, vectorization, name errors."""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest
from robot_states import select_robots, stack_states

from repro.envs.robots import ROBOTS
from repro.rewards import skills as S
from repro.rewards.skills import Posture, tolerance

V = S.VALUE_AT_MARGIN
G = S.BODY_GEOMETRY["icub-v2_7"]  # the tables below are written for V2_7's geometry (the functions' default)
C45 = np.cos(np.pi / 4)
C30 = np.cos(np.pi / 6)

TOLERANCE_TABLE = [
    # x, bounds, margin, sigmoid, value_at_margin, expected
    (0.5, (0.0, 1.0), 1.0, "gaussian", 0.1, 1.0),
    (0.0, (0.0, 1.0), 1.0, "gaussian", 0.1, 1.0),
    (1.0, (0.0, 1.0), 1.0, "gaussian", 0.1, 1.0),
    (2.0, (0.0, 1.0), 1.0, "gaussian", 0.1, 0.1),
    (-1.0, (0.0, 1.0), 1.0, "gaussian", 0.1, 0.1),
    (1.5, (0.0, 1.0), 1.0, "gaussian", 0.1, 0.1**0.25),
    (3.0, (0.0, 1.0), 1.0, "gaussian", 0.1, 0.1**4),
    (4.0, (0.0, 1.0), 2.0, "gaussian", 0.5, 0.5**2.25),
    (2.0, (0.0, 1.0), 1.0, "long_tail", 0.1, 0.1),
    (3.0, (0.0, 1.0), 1.0, "long_tail", 0.1, 1 / (1 + 9 * 4)),
    (2.0, (0.0, 1.0), 1.0, "linear", 0.1, 0.1),
    (1.5, (0.0, 1.0), 1.0, "linear", 0.1, 0.55),
    (5.0, (0.0, 1.0), 1.0, "linear", 0.1, 0.0),
    (1.0, (0.0, 1.0), 0.0, "gaussian", 0.1, 1.0),
    (1.0 + 1e-9, (0.0, 1.0), 0.0, "gaussian", 0.1, 0.0),
    (1e9, (0.0, np.inf), 1.0, "gaussian", 0.1, 1.0),
    (-1e9, (-np.inf, 0.0), 1.0, "gaussian", 0.1, 1.0),
    (np.inf, (0.0, np.inf), 1.0, "gaussian", 0.1, 1.0),
    (np.inf, (0.0, 1.0), 1.0, "gaussian", 0.1, 0.0),
    (-np.inf, (-np.inf, np.inf), 0.0, "gaussian", 0.1, 1.0),
]


@pytest.mark.parametrize("x, bounds, margin, sigmoid, value, expected", TOLERANCE_TABLE)
def test_tolerance_table(x, bounds, margin, sigmoid, value, expected):
    """tolerance() is 1 inside the bounds, value_at_margin one margin outside, and follows its sigmoid's shape."""
    assert tolerance(x, bounds, margin, sigmoid, value) == pytest.approx(expected, abs=1e-12)


def test_tolerance_propagates_nan():
    """A NaN input gives NaN (a broken state is not silently rewarded), with or without a margin."""
    for margin in (0.0, 1.0):
        assert np.isnan(tolerance(np.nan, (0.0, 1.0), margin))
        assert np.isnan(tolerance(np.nan, (0.0, np.inf), margin))


def test_tolerance_keeps_shape_and_range():
    """tolerance() returns the input's shape with values in [0, 1], decreasing with distance from the bounds."""
    x = np.linspace(-5, 5, 121).reshape(11, 11)
    for sigmoid in ("gaussian", "long_tail", "linear"):
        value = tolerance(x, (-1.0, 1.0), 1.5, sigmoid)
        assert value.shape == x.shape
        assert np.all((value >= 0) & (value <= 1))
        outside = np.linspace(1.0, 5.0, 50)
        assert np.all(np.diff(tolerance(outside, (-1.0, 1.0), 1.5, sigmoid)) <= 0)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"bounds": (1.0, 0.0)}, "lower <= upper"),
        ({"margin": -1.0}, "margin must be >= 0"),
        ({"sigmoid": "cubic"}, "unknown sigmoid 'cubic'; valid: gaussian, long_tail, linear"),
        ({"value_at_margin": 0.0}, "value_at_margin must be in (0, 1)"),
        ({"value_at_margin": 1.0}, "value_at_margin must be in (0, 1)"),
    ],
)
def test_tolerance_rejects_bad_arguments(kwargs, message):
    """Bad tolerance() arguments raise a ValueError naming the problem."""
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        tolerance(0.0, **{"bounds": (0.0, 1.0), "margin": 1.0, **kwargs})


# Postures in which each skill is fully met (all conditions inside their bounds).
HANDS_KNEES = Posture.of(
    facing_up=-0.85,
    spine_up=0.5,
    pelvis_height=G.hands_knees_pelvis_height,
    shoulder_height=G.hands_knees_shoulder_height,
    thigh_forward=0.0,
    shin_up=0.0,
    knee_separation=G.hip_width,
    forward_speed=0.0,
    hands_knees_contacts=4,
    foot_contact=False,
    non_foot_contacts=4,
    seat_contact=False,
)
CROUCH = Posture.of(
    facing_up=0.0,
    spine_up=1.0,
    pelvis_height=G.crouch_pelvis_height,
    shoulder_height=0.5,
    thigh_forward=0.96,
    shin_up=0.95,
    knee_separation=G.hip_width,
    forward_speed=0.0,
    hands_knees_contacts=0,
    foot_contact=True,
    non_foot_contacts=0,
    seat_contact=False,
)
STANDING = replace(
    CROUCH, pelvis_height=np.array([G.stand_pelvis_height]), thigh_forward=np.array([0.0]), shin_up=np.array([1.0])
)
HK_LOW = G.hands_knees_pelvis_height * (1 - S.HANDS_KNEES_HEIGHT_TOLERANCE)
HK_HIGH = G.hands_knees_pelvis_height * (1 + S.HANDS_KNEES_HEIGHT_TOLERANCE)
STAND_LOW = S.STAND_HEIGHT_FRACTION * G.stand_pelvis_height

# skill, base posture, changed fields, expected value (worked out by hand from the definitions in skills.py)
SKILL_TABLE = [
    ("roll_over", HANDS_KNEES, {"facing_up": -1.0}, 1.0),
    ("roll_over", HANDS_KNEES, {"facing_up": -C45}, 1.0),
    ("roll_over", HANDS_KNEES, {"facing_up": 1.0}, V),  # supine
    ("roll_over", HANDS_KNEES, {"facing_up": 0.0}, V ** ((C45 / (1 + C45)) ** 2)),  # on the side, or upright
    ("kneel", HANDS_KNEES, {}, 1.0),
    ("kneel", HANDS_KNEES, {"pelvis_height": HK_LOW}, 1.0),
    ("kneel", HANDS_KNEES, {"pelvis_height": HK_HIGH}, 1.0),
    ("kneel", HANDS_KNEES, {"pelvis_height": G.prone_pelvis_height}, V**0.25),
    (
        "kneel",
        HANDS_KNEES,
        {"pelvis_height": G.prone_pelvis_height, "shoulder_height": G.prone_shoulder_height},
        V**0.5,
    ),
    ("kneel", HANDS_KNEES, {"hands_knees_contacts": 0}, V**0.25),
    ("kneel", HANDS_KNEES, {"hands_knees_contacts": 2}, V ** (0.25**2)),
    ("kneel", HANDS_KNEES, {"facing_up": 0.0}, V**0.25),  # chest upright: kneeling up, or sitting
    ("kneel", HANDS_KNEES, {"facing_up": 1.0}, V ** (((1 + C45) / C45) ** 2 / 4)),  # on the back
    ("crawl", HANDS_KNEES, {}, V),  # not moving
    ("crawl", HANDS_KNEES, {"forward_speed": S.CRAWL_SPEED}, 1.0),
    ("crawl", HANDS_KNEES, {"forward_speed": 3 * S.CRAWL_SPEED}, 1.0),
    ("crawl", HANDS_KNEES, {"forward_speed": S.CRAWL_SPEED / 2}, V**0.25),
    ("crawl", HANDS_KNEES, {"forward_speed": -S.CRAWL_SPEED}, V**4),  # backward
    ("crawl", HANDS_KNEES, {"forward_speed": S.CRAWL_SPEED, "hands_knees_contacts": 0}, V**0.25),
    ("crouch", CROUCH, {}, 1.0),
    ("crouch", CROUCH, {"spine_up": C30}, 1.0),
    ("crouch", CROUCH, {"spine_up": 0.0}, V**0.2),  # lying
    ("crouch", CROUCH, {"thigh_forward": S.THIGH_FORWARD_MIN}, 1.0),
    ("crouch", CROUCH, {"thigh_forward": 0.0}, V**0.2),  # thighs vertical
    ("crouch", CROUCH, {"shin_up": S.SHIN_UP_MIN}, 1.0),
    ("crouch", CROUCH, {"shin_up": 0.0}, V**0.2),  # shins flat: sitting with the legs stretched out
    ("crouch", CROUCH, {"shin_up": 0.0, "thigh_forward": 0.0, "spine_up": 0.0}, V**0.6),
    ("crouch", CROUCH, {"knee_separation": G.knees_close_max}, 1.0),
    ("crouch", CROUCH, {"knee_separation": G.knees_close_max + G.hip_width}, V**0.2),
    ("crouch", CROUCH, {"non_foot_contacts": 4, "foot_contact": False}, V**0.2),  # on hands and knees
    ("crouch", CROUCH, {"non_foot_contacts": 0, "foot_contact": False}, V ** (0.2**2 / 5)),  # airborne
    ("crouch", CROUCH, {"seat_contact": True}, V**0.2),  # on the seat: the whole margin
    ("stand", STANDING, {}, 1.0),
    ("stand", STANDING, {"pelvis_height": STAND_LOW}, 1.0),
    ("stand", STANDING, {"pelvis_height": 1.0}, 1.0),
    ("stand", STANDING, {"pelvis_height": G.crouch_pelvis_height}, V ** (1 / 3)),
    ("stand", STANDING, {"spine_up": 0.0}, V ** (1 / 3)),
    ("stand", STANDING, {"non_foot_contacts": 5}, V ** (1 / 3)),
    ("stand", STANDING, {"non_foot_contacts": 1}, V ** (0.2**2 / 3)),
    ("stand", STANDING, {"seat_contact": True}, V ** (1 / 3)),
    ("walk", STANDING, {}, V),  # standing still
    ("walk", STANDING, {"forward_speed": S.WALK_SPEED}, 1.0),
    ("walk", STANDING, {"forward_speed": S.WALK_SPEED / 2}, V**0.25),
    ("walk", STANDING, {"forward_speed": S.WALK_SPEED, "pelvis_height": G.crouch_pelvis_height}, V ** (1 / 3)),
]


@pytest.mark.parametrize("skill, base, changes, expected", SKILL_TABLE)
def test_skill_table(skill, base, changes, expected):
    """Each skill reward takes its hand-computed value at its bounds and at the preceding pose's values."""
    posture = replace(base, **{name: np.atleast_1d(value) for name, value in changes.items()})
    assert S.SKILLS_OF_POSTURE[skill](posture)[0] == pytest.approx(expected, abs=1e-12)


def random_postures(n: int, seed: int = 0) -> Posture:
    rng = np.random.default_rng(seed)
    return Posture.of(
        facing_up=rng.uniform(-1, 1, n),
        spine_up=rng.uniform(-1, 1, n),
        pelvis_height=rng.uniform(0, 1, n),
        shoulder_height=rng.uniform(0, 1.2, n),
        thigh_forward=rng.uniform(-1, 1, n),
        shin_up=rng.uniform(-1, 1, n),
        knee_separation=rng.uniform(0, 0.5, n),
        forward_speed=rng.uniform(-1, 1, n),
        hands_knees_contacts=rng.integers(0, 5, n).astype(float),
        foot_contact=rng.random(n) < 0.5,
        non_foot_contacts=rng.integers(0, 20, n).astype(float),
        seat_contact=rng.random(n) < 0.5,
    )


def test_skill_rewards_are_in_unit_interval():
    """Every skill reward is finite and in [0, 1] over random postures, with shape (N,)."""
    rewards = S.skill_rewards_of(random_postures(2000))
    assert tuple(rewards) == S.SKILL_NAMES
    for value in rewards.values():
        assert value.shape == (2000,)
        assert np.all(np.isfinite(value)) and np.all((value >= 0) & (value <= 1))


def test_vectorized_equals_single_robots(random_state):
    """Skill rewards and postures of N robots at once equal those of each robot alone (stack / select)."""
    singles = [random_state(1, seed) for seed in range(7)]
    stacked = stack_states(singles)
    together = S.skill_rewards(stacked)
    for i, single in enumerate(singles):
        alone = S.skill_rewards(single)
        selected = S.skill_rewards(select_robots(stacked, i))
        for skill in S.SKILL_NAMES:
            assert together[skill][i] == alone[skill][0] == selected[skill][0]
    posture = S.posture(stacked)
    for f in fields(Posture):
        assert getattr(posture, f.name).shape == (7,)


def test_forward_direction_is_horizontal_and_unit(random_state):
    """The forward direction has no vertical part and unit length (random states, none of them degenerate)."""
    forward = S.forward_direction(random_state(50))
    assert np.all(forward[:, 2] == 0) and np.allclose(np.linalg.norm(forward, axis=1), 1.0)


def test_skill_names_and_functions(random_state):
    """Six skills in the developmental order, each with a passing score and a posture function; `skill_rewards`
    of a state equals each skill function of its posture."""
    assert S.SKILL_NAMES == ("roll_over", "kneel", "crouch", "crawl", "stand", "walk")
    assert tuple(S.SKILLS_OF_POSTURE) == S.SKILL_NAMES == tuple(S.PASSING_SCORES)
    assert all(0.0 <= score <= 1.0 for score in S.PASSING_SCORES.values())
    state = random_state(3)
    posture, body = S.posture(state), S.body_geometry(state.robot)
    for name, function in S.SKILLS_OF_POSTURE.items():
        np.testing.assert_array_equal(function(posture, body), S.skill_rewards(state)[name])


def test_posture_of_requires_every_field():
    """Posture.of refuses a posture with missing fields, naming them."""
    with pytest.raises(ValueError, match=r"missing posture fields: \['spine_up'\]"):
        Posture.of(**{f.name: 0.0 for f in fields(Posture) if f.name != "spine_up"})


def test_geometry_is_the_robot_models():
    """Stand's height term follows the model: a pelvis at 0.53 m is fully up for V2_7 (standing 0.585 m) but not
    for the taller V3 (0.656 m), and V3's crouch height is stand's margin under V3's geometry only; unknown models
    raise with the valid ones."""
    v2, v3 = S.body_geometry("icub-v2_7"), S.body_geometry("icub-v3")
    high = replace(STANDING, pelvis_height=np.array([0.53]))
    assert S.stand_of(high, v2)[0] == 1.0 > S.stand_of(high, v3)[0]
    low = replace(STANDING, pelvis_height=np.array([v3.crouch_pelvis_height]))
    assert S.stand_of(low, v3)[0] == pytest.approx(V ** (1 / 3))
    assert S.stand_of(low, v2)[0] > S.stand_of(low, v3)[0] + 0.1
    with pytest.raises(KeyError, match="no body geometry for robot 'icub-v9'; valid: icub-v2_7, icub-v3"):
        S.body_geometry("icub-v9")
    assert set(S.BODY_GEOMETRY) == set(ROBOTS)  # every model a run can choose has its geometry


ON_THE_SIDE = replace(STANDING, spine_up=np.array([0.0]), foot_contact=np.array([False]))
# skill, base posture, changed fields, expected value under v2 (by hand; v2 is v1 plus its alternatives, module doc)
V2_TABLE = [
    ("roll_over", STANDING, {}, 1.0),  # upright: off the back and not on the side (v1: the side's value)
    ("roll_over", ON_THE_SIDE, {}, V ** ((C45 / (1 + C45)) ** 2)),  # on the side: v1's value, below the pass
    ("roll_over", HANDS_KNEES, {"facing_up": 1.0, "spine_up": S.RECLINED_SPINE_UP}, V),  # back, chest raised 30 deg
    ("roll_over", HANDS_KNEES, {"facing_up": 1.0, "spine_up": C30}, 1.0),  # sitting up, reclined 30 deg
    ("roll_over", HANDS_KNEES, {}, 1.0),
    ("kneel", HANDS_KNEES, {}, 1.0),
    ("kneel", CROUCH, {}, 1.0),  # met by crouch
    ("kneel", STANDING, {}, 1.0),  # met by crouch, met by stand
    ("kneel", HANDS_KNEES, {"pelvis_height": G.prone_pelvis_height}, V**0.25),  # v1's value: crouch is lower
    ("crouch", CROUCH, {}, 1.0),
    ("crouch", STANDING, {}, 1.0),  # met by stand (v1: V ** 0.2, thighs vertical)
    ("crouch", CROUCH, {"seat_contact": True}, V**0.2),  # on the seat: neither crouch nor stand
    ("crawl", STANDING, {"forward_speed": S.CRAWL_SPEED}, None),  # v1's: standing is not crawling
    ("stand", CROUCH, {}, None),
    ("walk", STANDING, {}, V),  # standing still is not walking
]


@pytest.mark.parametrize("skill, base, changes, expected", V2_TABLE)
def test_v2_skill_table(skill, base, changes, expected):
    """Under v2 roll_over is also met upright, kneel by crouch and crouch by stand; the rest is v1 (None: v1's)."""
    posture = replace(base, **{name: np.atleast_1d(value) for name, value in changes.items()})
    value = S.skill_rewards_of(posture, G, "v2")[skill][0]
    assert value == pytest.approx(S.skill_rewards_of(posture, G)[skill][0] if expected is None else expected, abs=1e-12)


def test_v2_only_adds_alternatives_to_v1():
    """Over random postures v2 is v1 where a skill has no alternative, and at least v1 where it has (a maximum),
    in [0, 1]; its terms combine to its rewards."""
    postures = random_postures(2000, seed=1)
    v1, v2 = S.skill_rewards_of(postures), S.skill_rewards_of(postures, G, "v2")
    alternatives = S.reward_version("v2").alternatives
    assert set(alternatives) == {"roll_over", "kneel", "crouch"}
    for skill in S.SKILL_NAMES:
        assert np.all((v2[skill] >= 0) & (v2[skill] <= 1))
        if skill in alternatives:
            assert np.all(v2[skill] >= v1[skill]) and np.any(v2[skill] > v1[skill])
        else:
            np.testing.assert_array_equal(v2[skill], v1[skill])
    terms = S.skill_terms_of(postures, G, "v2")
    for skill in S.SKILL_NAMES:
        np.testing.assert_array_equal(S.combine(skill, terms[skill], "v2"), v2[skill])


def test_v1_is_the_default_and_unknown_versions_raise(random_state):
    """Without a version the skills are v1's (byte for byte); an unknown version raises listing the valid ones."""
    state = random_state(5)
    default, v1 = S.skill_rewards(state), S.skill_rewards(state, "v1")
    assert S.DEFAULT_REWARDS == "v1" and all(np.array_equal(default[k], v1[k]) for k in S.SKILL_NAMES)
    with pytest.raises(ValueError, match="unknown reward version 'v3'; valid: v1, v2"):
        S.skill_rewards(state, "v3")
