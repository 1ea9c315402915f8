"""The six skill rewards: pure functions `RobotState -> (N,)` in [0, 1], built from one `tolerance()` primitive.

The paper defines each skill in one line ("Rolling over: roll from a supine to a prone position", ...) and says
the rewards are built from "torso/limb orientation and root velocity"; the functions themselves are not
published. The design here:

* A state is first reduced to a few named, physically meaningful measurements (`Posture`): where the chest faces,
  how upright it is, pelvis and shoulder heights, how far the thighs point forward and the shins up, knee
  separation, forward root speed and which bodies touch the ground. Rewards read only these.
* Every condition is a `tolerance()` term: 1 inside its bounds, a gaussian fall-off outside. Each margin reaches
  a named reference value, mostly the condition's value in the pose that precedes the skill (supine for facing
  down, the prone heights for kneeling, the crouch height for standing, zero speed for the motions, vertical
  thighs and flat shins as on hands and knees; measured on the model, constants below), otherwise the nearest
  pose that lacks it (a horizontal spine for uprightness, an upright chest for kneel's facing down). An unmet
  condition is worth `VALUE_AT_MARGIN` = 0.1 there and rises smoothly toward the skill: no reward is flat zero
  where the robot is before it learns the skill.
* A pose skill is the geometric mean of its conditions (all must hold: any zero gives zero; but a pose that
  misses two conditions still moves when either improves). A motion skill is its pose skill times a speed term:
  crawl = hands-and-knees pose x forward speed, walk = standing x forward speed, so standing still is worth 0.1
  of walking.

Frames. Body orientations are the URDF link frames (the root's is PyBullet's inertial frame, which this model
rotates away from the anatomical axes, so the root orientation is not used). The chest link frame is anatomical:
+x to the robot's left, +y up the spine, +z out of the chest (measured at q = 0 standing; `tests/rewards`).
"Forward" is the direction the front of the robot faces, projected on the ground: the chest's +z, plus its +y
(the head direction) weighted by how vertical the chest normal is, so that a robot on all fours (chest facing
down) or on its back has its head direction as forward.

Heights depend on the robot model (`BODY_GEOMETRY`, one `BodyGeometry` per model, chosen by its name). They were
measured by putting each model in canonical poses with `Simulation.set_pose` (lying poses settled for 1 s with zero
torque) and are re-measured by `tests/rewards/test_pose_semantics.py`.

Versions (`REWARD_VERSIONS`; a reward structure names the one it pays, `DEFAULT_REWARDS` unless told). `v1` is the
design above, the first campaign's. `v2` keeps every v1 condition and passing score and lets three skills be met by
what lies beyond them on the developmental path (docs/reward-ladder.md, issue 38), each as the larger of its own
conditions' value and the later one's: kneel also by crouch, crouch also by stand (the pose each unlocks in the
paper's graph), and roll_over also by an upright spine (off the back and not on the side: crouching, standing,
kneeling up or sitting), a term of its own rather than kneel's value, so that rising from hands and knees to a squat
keeps it above 0.9 all the way (v1: down to 0.67). Under the paper's rule an achievement is kept for the whole
episode, so a parent keeps its child paid after the robot moves on: in v1 roll_over fell from 1.0 to 0.67 upright
and kneel and crouch fell when the robot stood, which made lying prone or crawling pay more than standing at the
margins robots reach (`repro ladder`). Crawl and walk stay motions of their own pose (v1's kneel pose, standing), so
standing still is neither: crawl also met by stand would flatten crawl's start on V2_7's hands and knees (stand is
0.27 there, crawl 0.10).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np

from repro.robot.state import BODY_NAMES, RobotState, body_axis

SKILL_NAMES = ("roll_over", "kneel", "crouch", "crawl", "stand", "walk")

# The value an unmet condition has at its margin, i.e. in the pose that precedes the skill.
VALUE_AT_MARGIN = 0.1

# Orientation thresholds.
PRONE_MAX_TILT = np.pi / 4  # rad; the chest faces the ground when its normal is within 45 deg of straight down
UPRIGHT_MAX_TILT = np.pi / 6  # rad; the spine is upright when within 30 deg of vertical
SUPINE_FACING_UP = 1.0  # chest normal . up lying on the back (the pose before rolling over)
# Lying on its back V2_7 has its chest raised 23 deg (spine . up = 0.385; V3 4 deg): v2's upright roll-over is 0.1 at
# a chest raised 30 deg, so the pose before rolling over keeps its v1 value
RECLINED_SPINE_UP = np.sin(np.pi / 6)
UPRIGHT_FACING_UP = 0.0  # chest normal . up with the spine vertical
THIGH_FORWARD_MIN = np.sin(np.pi / 4)  # legs are "brought forward" when the thighs are >= 45 deg ahead of vertical
SHIN_UP_MIN = np.cos(np.pi / 4)  # feet under the knees: shins within 45 deg of vertical
STAND_HEIGHT_FRACTION = 0.9  # the pelvis is "up" at >= 90% of its standing height (knees a little bent)
HANDS_KNEES_HEIGHT_TOLERANCE = 0.15  # fraction either side of the hands-and-knees heights
KNEES_CLOSE_HIP_WIDTHS = 1.5  # knees are "close" when no more than this many hip widths apart


@dataclass(frozen=True)
class BodyGeometry:
    """One robot model's measurements in the canonical poses (lengths in m; see module doc)."""

    stand_pelvis_height: float  # standing, q = 0 clipped into the limits, soles on the ground
    crouch_pelvis_height: float  # squatting, torso upright, feet flat (the deepest squat the knees allow)
    hands_knees_pelvis_height: float  # on hands and knees, straight arms
    hands_knees_shoulder_height: float  # same pose (the arms are longer than the thighs: the back slopes)
    prone_pelvis_height: float  # lying face down, settled
    prone_shoulder_height: float  # same pose
    hip_width: float  # distance between the knee joints standing at q = 0 (legs parallel)
    knee_bodies: tuple[tuple[str, ...], tuple[str, ...]]  # (left, right): the bodies whose contact is that knee's

    @property
    def knees_close_max(self) -> float:
        """m; the largest knee separation that counts as knees close."""
        return KNEES_CLOSE_HIP_WIDTHS * self.hip_width

    @property
    def feet_only_margin(self) -> int:
        """Contacts that break "only the feet touch" (each non-foot body, and no foot down) in the hands-and-knees
        pose that precedes crouching and standing: the hands and the knee bodies down, the feet in the air."""
        return len(HAND_BODIES) + sum(len(bodies) for bodies in self.knee_bodies) + 1


# Measured per model on the poses of tests/rewards/conftest.py (and re-measured there, within 5 mm).
BODY_GEOMETRY: dict[str, BodyGeometry] = {
    # squat: hip_pitch 1.8, knee -2.1, ankle_pitch -0.3 rad; hands and knees: thighs vertical, knees bent 2.0 rad
    "icub-v2_7": BodyGeometry(
        stand_pelvis_height=0.585,  # elbows at their 0.26 rad limit
        crouch_pelvis_height=0.290,
        hands_knees_pelvis_height=0.351,
        hands_knees_shoulder_height=0.437,
        prone_pelvis_height=0.101,
        prone_shoulder_height=0.071,
        hip_width=0.140,
        knee_bodies=(("l_lower_leg",), ("r_lower_leg",)),  # the shin link carries the knee
    ),
    # V3's knees bend to 1.22 rad only: the squat is a parallel one (thighs level, knees at that limit, feet flat),
    # and on hands and knees the thighs lean back 0.45 rad so the shins lie flat, ankles stretched to lift the toes.
    # Its knee cap is part of the thigh mesh: kneeling touches both the thigh and the shin link.
    "icub-v3": BodyGeometry(
        stand_pelvis_height=0.656,
        crouch_pelvis_height=0.360,
        hands_knees_pelvis_height=0.324,
        hands_knees_shoulder_height=0.522,
        prone_pelvis_height=0.089,
        prone_shoulder_height=0.120,
        hip_width=0.167,
        knee_bodies=(("l_upper_leg", "l_lower_leg"), ("r_upper_leg", "r_lower_leg")),
    ),
}
DEFAULT_GEOMETRY = BODY_GEOMETRY["icub-v2_7"]


def body_geometry(robot: str) -> BodyGeometry:
    """The geometry of the robot model called `robot`; unknown names raise with the valid ones."""
    try:
        return BODY_GEOMETRY[robot]
    except KeyError:
        raise KeyError(f"no body geometry for robot {robot!r}; valid: {', '.join(BODY_GEOMETRY)}") from None


# Speeds. Slow on purpose: a first gait. For V2_7's 0.51 m leg (hip to sole), 0.3 m/s is a Froude number
# v^2 / (g L) of 0.018, deep in the walking range (< 0.5); V3's longer leg is deeper still.
WALK_SPEED = 0.3  # m/s, forward root speed at which walking is fully rewarded
CRAWL_SPEED = 0.15  # m/s, the same for crawling (half the walking target)

# Contacts. Bodies after PyBullet merged the fixed links: the foot and sole are part of *_ankle_2.
FOOT_BODIES = ("l_ankle_1", "l_ankle_2", "r_ankle_1", "r_ankle_2")
HAND_BODIES = {"l": ("l_forearm", "l_wrist_1", "l_hand"), "r": ("r_forearm", "r_wrist_1", "r_hand")}
HANDS_KNEES_SUPPORTS = 4  # two hands and two knees
# The pelvis, trunk and head: any of them on the ground means the robot sits or lies, whatever its legs do.
SEAT_BODIES = ("root_link", "l_hip_1", "l_hip_2", "r_hip_1", "r_hip_2", "torso_1", "torso_2", "chest", "neck_1",
               "neck_2", "head")  # fmt: skip

# Where the skill's passing score sits (used on the edges out of the skill and to mark it `passed` in results).
# Each is above the skill's value in every canonical pose that precedes it (tests/rewards/test_pose_semantics.py;
# the largest is stand in the crouch, 0.46) and well below its value in its own pose (1.0), leaving room for an
# imperfect pose. 1 - PS is the most an achievement can be worth, so a lower score lets the next skill weigh more;
# roll_over's is the highest because lying on the side already scores 0.67. For the motion skills, 0.6 is reached
# in a perfect pose at about half the target speed.
PASSING_SCORES: dict[str, float] = {
    "roll_over": 0.8,
    "kneel": 0.7,
    "crouch": 0.7,
    "crawl": 0.6,
    "stand": 0.7,
    "walk": 0.6,
}

_BODY = {name: i for i, name in enumerate(BODY_NAMES)}
_FOOT_MASK = np.isin(np.array(BODY_NAMES), FOOT_BODIES)
_SEAT_MASK = np.isin(np.array(BODY_NAMES), SEAT_BODIES)


_SIGMOIDS = ("gaussian", "long_tail", "linear")


def tolerance(
    x,
    bounds: tuple[float, float] = (0.0, 0.0),
    margin: float = 0.0,
    sigmoid: str = "gaussian",
    value_at_margin: float = VALUE_AT_MARGIN,
) -> np.ndarray:
    """1 where `bounds[0] <= x <= bounds[1]`, decaying with the distance outside them (dm_control's `tolerance`).

    Args:
        x: Values, any shape.
        bounds: (lower, upper), either may be infinite; lower <= upper.
        margin: Distance outside the bounds at which the value is `value_at_margin`; 0 gives a step.
        sigmoid: The fall-off shape: "gaussian", "long_tail" (1 / (1 + d^2)) or "linear" (reaches 0).
        value_at_margin: Value at distance `margin` from the bounds, in (0, 1).

    Returns:
        Array of x's shape with values in [0, 1].

    Raises:
        ValueError: Bounds out of order, a negative margin, an unknown sigmoid or value_at_margin outside (0, 1).
    """
    lower, upper = bounds
    if not lower <= upper:
        raise ValueError(f"bounds must satisfy lower <= upper, got {bounds}")
    if not margin >= 0:
        raise ValueError(f"margin must be >= 0, got {margin}")
    if sigmoid not in _SIGMOIDS:
        raise ValueError(f"unknown sigmoid {sigmoid!r}; valid: {', '.join(_SIGMOIDS)}")
    if not 0 < value_at_margin < 1:
        raise ValueError(f"value_at_margin must be in (0, 1), got {value_at_margin}")
    x = np.asarray(x, dtype=np.float64)
    # Distance outside the bounds, 0 inside; np.maximum keeps NaN. An infinite bound is skipped (inf - inf is NaN).
    if lower > -np.inf and upper < np.inf:
        outside = np.maximum(np.maximum(lower - x, x - upper), 0.0)
    elif lower > -np.inf:
        outside = np.maximum(lower - x, 0.0)
    elif upper < np.inf:
        outside = np.maximum(x - upper, 0.0)
    else:
        outside = np.where(np.isnan(x), np.nan, 0.0)
    if margin == 0:
        return np.where(outside > 0, 0.0, np.where(np.isnan(outside), np.nan, 1.0))
    distance = outside / margin
    if sigmoid == "gaussian":
        return np.exp(math.log(value_at_margin) * (distance * distance))
    if sigmoid == "long_tail":
        return 1.0 / (1.0 + (1.0 / value_at_margin - 1.0) * (distance * distance))
    return np.clip(1.0 - (1.0 - value_at_margin) * distance, 0.0, 1.0)


@dataclass(frozen=True)
class Posture:
    """The measurements the skill rewards read, each (N,). Lengths in m, speeds in m/s."""

    facing_up: np.ndarray  # chest normal . world up: +1 on the back, -1 face down, 0 upright
    spine_up: np.ndarray  # chest spine axis . world up: 1 upright, 0 lying
    pelvis_height: np.ndarray  # root centre of mass above the ground
    shoulder_height: np.ndarray  # mean height of the two shoulder joints
    thigh_forward: np.ndarray  # mean over legs of the hip->knee direction . forward: 1 thighs forward, 0 vertical
    shin_up: np.ndarray  # mean over legs of the ankle->knee direction . up: 1 shins vertical, 0 lying flat
    knee_separation: np.ndarray  # distance between the knee joints
    forward_speed: np.ndarray  # root velocity . forward (horizontal)
    hands_knees_contacts: np.ndarray  # how many of {left hand, right hand, left knee, right knee} touch (0..4)
    foot_contact: np.ndarray  # bool, either foot touches
    non_foot_contacts: np.ndarray  # how many bodies other than the feet touch
    seat_contact: np.ndarray  # bool, any of `SEAT_BODIES` touches (sitting or lying)

    @property
    def num_robots(self) -> int:
        return self.facing_up.shape[0]

    @staticmethod
    def of(**values) -> Posture:
        """A posture from scalars or arrays, broadcast to a common (N,) (for tables and tests)."""
        missing = {f.name for f in fields(Posture)} - set(values)
        if missing:
            raise ValueError(f"missing posture fields: {sorted(missing)}")
        arrays = np.broadcast_arrays(*(np.atleast_1d(np.asarray(values[f.name])) for f in fields(Posture)))
        return Posture(**{f.name: a.copy() for f, a in zip(fields(Posture), arrays, strict=True)})


def forward_direction(state: RobotState) -> np.ndarray:
    """Unit horizontal direction (N, 3) the robot's front faces; the head direction for a robot lying down.

    The chest normal's horizontal part, plus the spine's weighted by how vertical the chest normal is: upright it
    is the chest normal, face down or on the back it is the head direction. Zero where undefined (the two cancel,
    a robot reclined about 52 deg from vertical).
    """
    spine, front = body_axis(state, "chest", 1), body_axis(state, "chest", 2)
    return _forward_of_axes(spine, front)


def _forward_of_axes(spine: np.ndarray, front: np.ndarray) -> np.ndarray:
    direction = front + np.abs(front[:, 2:3]) * spine
    direction[:, 2] = 0.0
    norm = np.linalg.norm(direction, axis=1, keepdims=True)
    return np.where(norm > 1e-6, direction / np.maximum(norm, 1e-6), 0.0)


def _any_contact(state: RobotState, bodies: tuple[str, ...]) -> np.ndarray:
    return state.body_contact[:, [_BODY[b] for b in bodies]].any(axis=1)


def _length(vectors: np.ndarray) -> np.ndarray:
    return np.maximum(np.sqrt(np.einsum("ij,ij->i", vectors, vectors)), 1e-9)


def posture(state: RobotState, body: BodyGeometry | None = None) -> Posture:
    """Reduce a robot state to the measurements the skills are defined on (`body`, by default the state's robot
    model's geometry, names the knee bodies)."""
    body = body_geometry(state.robot) if body is None else body
    position = state.body_position
    spine, front = body_axis(state, "chest", 1), body_axis(state, "chest", 2)
    forward = _forward_of_axes(spine, front)
    thigh, shin = [], []
    for side in ("l", "r"):
        knee = position[:, _BODY[f"{side}_lower_leg"]]  # link frames sit on their joints: hip, knee, ankle
        hip_to_knee = knee - position[:, _BODY[f"{side}_hip_1"]]
        ankle_to_knee = knee - position[:, _BODY[f"{side}_ankle_1"]]
        thigh.append(np.einsum("ij,ij->i", hip_to_knee, forward) / _length(hip_to_knee))
        shin.append(ankle_to_knee[:, 2] / _length(ankle_to_knee))
    groups = (*HAND_BODIES.values(), *body.knee_bodies)
    supports = sum(_any_contact(state, group).astype(int) for group in groups)
    return Posture(
        facing_up=front[:, 2].copy(),
        spine_up=spine[:, 2].copy(),
        pelvis_height=state.base_position[:, 2].copy(),
        shoulder_height=(position[:, _BODY["l_shoulder_1"], 2] + position[:, _BODY["r_shoulder_1"], 2]) / 2,
        thigh_forward=(thigh[0] + thigh[1]) / 2,
        shin_up=(shin[0] + shin[1]) / 2,
        knee_separation=_length(position[:, _BODY["l_lower_leg"]] - position[:, _BODY["r_lower_leg"]]),
        forward_speed=np.einsum("ij,ij->i", state.base_linear_velocity, forward),
        hands_knees_contacts=supports.astype(np.float64),
        foot_contact=state.body_contact[:, _FOOT_MASK].any(axis=1),
        non_foot_contacts=state.body_contact[:, ~_FOOT_MASK].sum(axis=1).astype(np.float64),
        seat_contact=state.body_contact[:, _SEAT_MASK].any(axis=1),
    )


def _geometric_mean(*terms: np.ndarray) -> np.ndarray:
    product = terms[0]
    for term in terms[1:]:
        product = product * term
    return product ** (1.0 / len(terms))


def _band(x: np.ndarray, centre: float, floor: float) -> np.ndarray:
    """Within `HANDS_KNEES_HEIGHT_TOLERANCE` of `centre`; `VALUE_AT_MARGIN` at `floor` (the preceding pose's)."""
    lower = centre * (1 - HANDS_KNEES_HEIGHT_TOLERANCE)
    return tolerance(x, (lower, centre * (1 + HANDS_KNEES_HEIGHT_TOLERANCE)), margin=lower - floor)


def _faces_ground(p: Posture, margin_to: float) -> np.ndarray:
    """The chest faces the ground; `VALUE_AT_MARGIN` where `facing_up` is `margin_to`."""
    bound = -np.cos(PRONE_MAX_TILT)
    return tolerance(p.facing_up, (-1.0, bound), margin=margin_to - bound)


def _upright(p: Posture) -> np.ndarray:
    bound = np.cos(UPRIGHT_MAX_TILT)
    return tolerance(p.spine_up, (bound, 1.0), margin=bound)  # margin reaches a horizontal spine (0)


def _upright_off_the_back(p: Posture) -> np.ndarray:
    """v2's other way to have rolled over: the spine upright; `VALUE_AT_MARGIN` with the chest raised 30 deg from
    lying (`RECLINED_SPINE_UP`), less on the side or the back."""
    bound = np.cos(UPRIGHT_MAX_TILT)
    return tolerance(p.spine_up, (bound, 1.0), margin=bound - RECLINED_SPINE_UP)


def _feet_only(p: Posture, body: BodyGeometry) -> np.ndarray:
    """Only the feet touch: 1 on the feet alone, 0.1 on hands and knees with the feet up (`feet_only_margin`).

    A seat contact costs the whole margin: one contact otherwise costs only 5% (V3), so sitting with the knees up
    and the feet down would pass crouch (0.92 on V3, tests/rewards)."""
    seated = np.where(p.seat_contact, body.feet_only_margin, 0.0)
    wrong = p.non_foot_contacts + np.where(p.foot_contact, 0.0, 1.0) + seated
    return tolerance(wrong, (0.0, 0.0), margin=body.feet_only_margin)


def _forward(p: Posture, speed: float) -> np.ndarray:
    return tolerance(p.forward_speed, (speed, np.inf), margin=speed)  # 0.1 standing still


def roll_over_terms(p: Posture, body: BodyGeometry = DEFAULT_GEOMETRY) -> dict[str, np.ndarray]:
    """Supine -> prone: the chest faces the ground (0.1 on the back, about 0.67 on the side or upright)."""
    return {"faces_ground": _faces_ground(p, margin_to=SUPINE_FACING_UP)}


def kneel_terms(p: Posture, body: BodyGeometry = DEFAULT_GEOMETRY) -> dict[str, np.ndarray]:
    """Prone -> hands and knees: facing down, pelvis and shoulders lifted to their hands-and-knees heights.

    Prone already faces down, so the facing term's margin is free; it reaches an upright chest (0.1 there), so that
    sitting or kneeling upright with the hands or knees down does not pass as being on hands and knees.
    """
    return {
        "faces_ground": _faces_ground(p, margin_to=UPRIGHT_FACING_UP),
        "pelvis_height": _band(p.pelvis_height, body.hands_knees_pelvis_height, body.prone_pelvis_height),
        "shoulder_height": _band(p.shoulder_height, body.hands_knees_shoulder_height, body.prone_shoulder_height),
        "hands_and_knees_down": tolerance(p.hands_knees_contacts, (HANDS_KNEES_SUPPORTS, HANDS_KNEES_SUPPORTS),
                                          margin=HANDS_KNEES_SUPPORTS),  # fmt: skip
    }


def crouch_terms(p: Posture, body: BodyGeometry = DEFAULT_GEOMETRY) -> dict[str, np.ndarray]:
    """Upright torso with the legs brought forward and close, on the feet (a squat).

    The shins must stand up (feet under the knees): without it, sitting with straight legs stretched forward
    (upright torso, thighs forward and together) would pass as a crouch.
    """
    return {
        "upright": _upright(p),
        # 0.1 at vertical thighs; shins 0.1 when flat, as on hands and knees
        "thighs_forward": tolerance(p.thigh_forward, (THIGH_FORWARD_MIN, 1.0), margin=THIGH_FORWARD_MIN),
        "shins_up": tolerance(p.shin_up, (SHIN_UP_MIN, 1.0), margin=SHIN_UP_MIN),
        "knees_close": tolerance(p.knee_separation, (0.0, body.knees_close_max), margin=body.hip_width),
        "feet_only": _feet_only(p, body),
    }


def crawl_terms(p: Posture, body: BodyGeometry = DEFAULT_GEOMETRY, kneel: np.ndarray | None = None
                ) -> dict[str, np.ndarray]:  # fmt: skip
    """Forward on arms and legs: the hands-and-knees pose (kneel; `kneel` may pass it if already computed), moving
    forward at `CRAWL_SPEED` or faster."""
    return {"kneel": kneel_of(p, body) if kneel is None else kneel, "forward_speed": _forward(p, CRAWL_SPEED)}


def stand_terms(p: Posture, body: BodyGeometry = DEFAULT_GEOMETRY) -> dict[str, np.ndarray]:
    """Up on the feet: pelvis near its standing height, spine upright, only the feet touching."""
    lower = STAND_HEIGHT_FRACTION * body.stand_pelvis_height
    return {
        "pelvis_up": tolerance(p.pelvis_height, (lower, np.inf), margin=lower - body.crouch_pelvis_height),
        "upright": _upright(p),
        "feet_only": _feet_only(p, body),
    }


def walk_terms(p: Posture, body: BodyGeometry = DEFAULT_GEOMETRY, stand: np.ndarray | None = None
               ) -> dict[str, np.ndarray]:  # fmt: skip
    """Forward on two legs: standing (`stand` may pass it if already computed), moving forward at `WALK_SPEED` or
    faster."""
    return {"stand": stand_of(p, body) if stand is None else stand, "forward_speed": _forward(p, WALK_SPEED)}


# Each skill's conditions: a pose skill is their geometric mean, a motion skill (its pose x its speed) their product.
SKILL_TERMS_OF: dict[str, Callable[[Posture, BodyGeometry], dict[str, np.ndarray]]] = {
    "roll_over": roll_over_terms,
    "kneel": kneel_terms,
    "crouch": crouch_terms,
    "crawl": crawl_terms,
    "stand": stand_terms,
    "walk": walk_terms,
}
MOTION_SKILLS = ("crawl", "walk")


@dataclass(frozen=True)
class RewardVersion:
    """One named version of the six skill rewards (module doc). Every version keeps `PASSING_SCORES`."""

    name: str
    summary: str
    # skill -> the terms that meet it instead of its own conditions: the skill is the larger of the two
    alternatives: dict[str, tuple[str, ...]]


REWARD_VERSIONS: dict[str, RewardVersion] = {
    "v1": RewardVersion("v1", "the first campaign's skill rewards", {}),
    "v2": RewardVersion("v2", "v1, with roll_over also met upright, kneel also by crouch and crouch also by stand",
                        {"roll_over": ("upright",), "kneel": ("crouch",), "crouch": ("stand",)}),  # fmt: skip
}
DEFAULT_REWARDS = "v1"  # the first campaign's results and the golden test CSVs were made on it


def reward_version(name: str) -> RewardVersion:
    """The reward version called `name`; unknown names raise a ValueError listing the valid ones."""
    try:
        return REWARD_VERSIONS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown reward version {name!r}; valid: {', '.join(REWARD_VERSIONS)}") from None


def combine(skill: str, terms: dict[str, np.ndarray], version: str = DEFAULT_REWARDS) -> np.ndarray:
    """A skill's reward from its terms (`skill_terms_of`) under reward version `version`: its own conditions
    combined, then the larger of that and each of the version's alternatives for the skill."""
    alternatives = reward_version(version).alternatives.get(skill, ())
    values = [value for name, value in terms.items() if name not in alternatives]
    value = values[0] * values[1] if skill in MOTION_SKILLS else _geometric_mean(*values)
    for name in alternatives:
        value = np.maximum(value, terms[name])
    return value


def roll_over_of(p: Posture, body: BodyGeometry = DEFAULT_GEOMETRY) -> np.ndarray:
    return combine("roll_over", roll_over_terms(p, body))


def kneel_of(p: Posture, body: BodyGeometry = DEFAULT_GEOMETRY) -> np.ndarray:
    return combine("kneel", kneel_terms(p, body))


def crouch_of(p: Posture, body: BodyGeometry = DEFAULT_GEOMETRY) -> np.ndarray:
    return combine("crouch", crouch_terms(p, body))


def crawl_of(p: Posture, body: BodyGeometry = DEFAULT_GEOMETRY, kneel: np.ndarray | None = None) -> np.ndarray:
    return combine("crawl", crawl_terms(p, body, kneel))


def stand_of(p: Posture, body: BodyGeometry = DEFAULT_GEOMETRY) -> np.ndarray:
    return combine("stand", stand_terms(p, body))


def walk_of(p: Posture, body: BodyGeometry = DEFAULT_GEOMETRY, stand: np.ndarray | None = None) -> np.ndarray:
    return combine("walk", walk_terms(p, body, stand))


SKILLS_OF_POSTURE: dict[str, Callable[[Posture, BodyGeometry], np.ndarray]] = {
    "roll_over": roll_over_of,
    "kneel": kneel_of,
    "crouch": crouch_of,
    "crawl": crawl_of,
    "stand": stand_of,
    "walk": walk_of,
}


def skill_terms_of(p: Posture, body: BodyGeometry = DEFAULT_GEOMETRY, version: str = DEFAULT_REWARDS
                   ) -> dict[str, dict[str, np.ndarray]]:  # fmt: skip
    """Every skill's terms of a posture under reward version `version`, in `SKILL_NAMES` order: v1's conditions
    (`SKILL_TERMS_OF`), and under v2 the alternatives that may meet a skill instead (roll_over's "upright"; kneel's
    "crouch" and crouch's "stand": that later skill's reward)."""
    reward_version(version)
    terms = {skill: function(p, body) for skill, function in SKILL_TERMS_OF.items()}
    if version == "v2":
        terms["roll_over"]["upright"] = _upright_off_the_back(p)
        terms["crouch"]["stand"] = combine("stand", terms["stand"])
        terms["kneel"]["crouch"] = combine("crouch", terms["crouch"], version)
    return terms


def skill_rewards_of(p: Posture, body: BodyGeometry = DEFAULT_GEOMETRY, version: str = DEFAULT_REWARDS
                     ) -> dict[str, np.ndarray]:  # fmt: skip
    """All six skill rewards of a posture, in `SKILL_NAMES` order, under reward version `version` (v1: crawl and
    walk reuse kneel and stand)."""
    if version != "v1":
        return {skill: combine(skill, terms, version) for skill, terms in skill_terms_of(p, body, version).items()}
    kneel, stand = kneel_of(p, body), stand_of(p, body)
    return {
        "roll_over": roll_over_of(p, body),
        "kneel": kneel,
        "crouch": crouch_of(p, body),
        "crawl": crawl_of(p, body, kneel),
        "stand": stand,
        "walk": walk_of(p, body, stand),
    }


def skill_rewards(state: RobotState, version: str = DEFAULT_REWARDS) -> dict[str, np.ndarray]:
    """All six skill rewards (N,) of a state, in `SKILL_NAMES` order, for its robot model's geometry (the posture is
    measured once), under reward version `version`."""
    body = body_geometry(state.robot)
    return skill_rewards_of(posture(state, body), body, version)


def skill_terms(state: RobotState, version: str = DEFAULT_REWARDS) -> dict[str, dict[str, np.ndarray]]:
    """Every skill's terms (N,) of a state (`skill_terms_of`), for its robot model's geometry: which condition of a
    skill holds and which does not, in the states robots reach."""
    body = body_geometry(state.robot)
    return skill_terms_of(posture(state, body), body, version)
