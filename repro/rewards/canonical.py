"""The canonical poses of each robot model as the skill rewards see them (their `Posture`), and what each is for:
the stages of the developmental path and the look-alikes beside it. `repro ladder` and the pose tests read them.

The values are measured, not computed here (the rewards never import the simulator): tests/rewards/conftest.py
builds each pose in PyBullet (its `Poser` sets the joint angles and the root frame; lying poses settle for 1 s with
zero torque, the others are placed with their supports touching the ground; the moving ones get `MOVING_SPEED_FACTOR`
times the skill's target speed), and tests/rewards/test_pose_semantics.py measures them again and compares them with
the table below (`test_canonical_postures_are_measured`, whose failure prints the new table). A forward-kinematics
copy of the robot here could drift from the simulator, and the lying poses and the contacts come from its physics
and its collision meshes anyway.
"""

from __future__ import annotations

from dataclasses import fields

from repro.rewards.skills import Posture

# The developmental path, in the order the issue that introduced the ladder measured it (crouch after crawling).
STAGES = ("supine", "prone", "hands_and_knees", "crawling", "crouch", "standing", "walking")
# The pose each skill is about (the stage that passes it); supine, the start, passes none.
OWN_POSE = {
    "roll_over": "prone",
    "kneel": "hands_and_knees",
    "crouch": "crouch",
    "crawl": "crawling",
    "stand": "standing",
    "walk": "walking",
}
# Poses that share features with a stage but are not it -> the stage each imitates.
LOOK_ALIKES = {
    "on_the_side": "prone",  # half way through rolling over
    "sitting": "crouch",  # upright torso, thighs forward and together, legs stretched out on the ground
    "sitting_knees_up": "crouch",  # a squat's legs and feet, but on the seat
    "kneeling_upright": "hands_and_knees",  # on the knees, but no hands down
}
CANONICAL_POSES = STAGES + tuple(LOOK_ALIKES)
MOVING_SPEED_FACTOR = 1.5  # crawling and walking go 1.5x the skill's target speed (skills.CRAWL_SPEED, WALK_SPEED)
POSTURE_FIELDS = tuple(f.name for f in fields(Posture))

# Measured on tests/rewards/conftest.py's poses, one row per pose in `POSTURE_FIELDS` order: facing_up, spine_up,
# pelvis_height (m), shoulder_height (m), thigh_forward, shin_up, knee_separation (m), forward_speed (m/s),
# hands_knees_contacts, foot_contact, non_foot_contacts, seat_contact.
MEASURED: dict[str, dict[str, tuple]] = {
    "icub-v3": {
        "supine": (0.9968, 0.0772, 0.0937, 0.0955, -0.9881, -0.0104, 0.1649, 0.0, 2, True, 7, True),
        "prone": (-1.0, 0.003, 0.0888, 0.1198, -0.9842, -0.1746, 0.1667, 0.0, 2, True, 8, True),
        "hands_and_knees": (-0.7631, 0.6463, 0.3238, 0.5222, -0.4154, -0.099, 0.167, 0.0, 4, False, 6, False),
        "crawling": (-0.7631, 0.6463, 0.3238, 0.5222, -0.4154, -0.099, 0.167, 0.225, 4, False, 6, False),
        "crouch": (0.0, 1.0, 0.3603, 0.6385, 0.9879, 0.9391, 0.167, 0.0, 0, True, 0, False),
        "standing": (0.0, 1.0, 0.6561, 0.9343, 0.0159, 1.0, 0.167, 0.0, 0, True, 0, False),
        "walking": (0.0, 1.0, 0.6561, 0.9343, 0.0159, 1.0, 0.167, 0.45, 0, True, 0, False),
        "on_the_side": (0.0, 0.0, 0.2753, 0.2754, 0.0159, 0.0, 0.167, 0.0, 1, False, 1, False),
        "sitting": (0.0, 1.0, 0.1285, 0.4067, 0.9879, 0.0, 0.167, 0.0, 0, False, 2, True),
        "sitting_knees_up": (0.3195, 0.9476, 0.1084, 0.3641, 0.7742, 0.5374, 0.167, 0.0, 0, True, 2, True),
        "kneeling_upright": (0.0, 1.0, 0.2979, 0.5761, -0.5448, -0.2466, 0.167, 0.0, 2, False, 3, False),
    },
    "icub-v2_7": {
        "supine": (0.923, 0.3847, 0.0867, 0.2061, -0.9794, 0.0085, 0.1404, 0.0, 0, True, 2, True),
        "prone": (-0.9962, 0.0201, 0.1002, 0.0715, -0.978, -0.1599, 0.1405, -0.0001, 4, True, 9, True),
        "hands_and_knees": (-0.8427, 0.5384, 0.3511, 0.4366, -0.0037, -0.4161, 0.1403, 0.0, 4, False, 4, False),
        "crawling": (-0.8427, 0.5384, 0.3511, 0.4366, -0.0037, -0.4161, 0.1403, 0.225, 4, False, 4, False),
        "crouch": (0.0, 1.0, 0.289, 0.5079, 0.9579, 0.9553, 0.1403, 0.0, 0, True, 0, False),
        "standing": (0.0, 1.0, 0.5854, 0.8042, -0.0037, 1.0, 0.1403, 0.0, 0, True, 0, False),
        "walking": (0.0, 1.0, 0.5854, 0.8042, -0.0037, 1.0, 0.1403, 0.45, 0, True, 0, False),
        "on_the_side": (0.0, 0.0, 0.1493, 0.1494, -0.0037, 0.0, 0.1403, 0.0, 0, False, 1, False),
        "sitting": (0.0, 1.0, 0.1314, 0.3502, 0.9827, 0.0, 0.1403, 0.0, 0, False, 2, False),
        "sitting_knees_up": (0.64, 0.7684, 0.1036, 0.2963, 0.5144, 0.8284, 0.1403, 0.0, 0, True, 1, True),
        "kneeling_upright": (0.0, 1.0, 0.373, 0.5919, -0.0037, 0.0, 0.1403, 0.0, 2, False, 2, False),
    },
}
ROBOTS = tuple(MEASURED)  # the paper's V3 first


def canonical_postures(robot: str) -> dict[str, Posture]:
    """Every canonical pose of robot model `robot` by name (`CANONICAL_POSES` order), each a posture of one robot;
    unknown models raise a KeyError listing the valid ones."""
    try:
        rows = MEASURED[robot]
    except KeyError:
        raise KeyError(f"no canonical poses for robot {robot!r}; valid: {', '.join(MEASURED)}") from None
    return {name: Posture.of(**dict(zip(POSTURE_FIELDS, rows[name], strict=True))) for name in CANONICAL_POSES}


def measured_source(postures: dict[str, dict[str, Posture]]) -> str:
    """`MEASURED`'s entries as Python source for postures measured anew ({robot: {pose: Posture}}), to paste above."""

    def value(name: str, x) -> str:
        x = float(x)
        if name in ("foot_contact", "seat_contact"):
            return str(bool(x))
        if name in ("hands_knees_contacts", "non_foot_contacts"):
            return str(int(x))
        return repr(round(x, 4) + 0.0)  # + 0.0: no "-0.0"

    lines = []
    for robot, poses in postures.items():
        lines.append(f'    "{robot}": {{')
        for pose in CANONICAL_POSES:
            row = ", ".join(value(name, getattr(poses[pose], name)[0]) for name in POSTURE_FIELDS)
            lines.append(f'        "{pose}": ({row}),')
        lines.append("    },")
    return "\n".join(lines)
