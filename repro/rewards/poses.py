"""Named poses of a robot state, to say what robots do (the paper's "ends up in a seated position", "stuck at the
prone pose"); no reward reads them.

A state is one of `POSE_NAMES`, decided on its `Posture` (`repro.rewards.skills`): with the spine upright, by which
bodies touch and how high the pelvis is (standing, squatting, kneeling upright, sitting); otherwise by where the
chest faces (supine, on the side, prone), unless it kneels well enough to pass kneel (on hands and knees). The
canonical poses of both models get their own names (`tests/rewards/test_pose_semantics.py`).
"""

from __future__ import annotations

import numpy as np

from repro.rewards import skills as S
from repro.robot.state import RobotState

POSE_NAMES = ("supine", "on_the_side", "prone", "hands_and_knees", "sitting", "kneeling_upright", "squatting",
              "standing")  # fmt: skip
SPINE_UPRIGHT = np.cos(np.pi / 4)  # spine within 45 deg of vertical
CHEST_FACING = np.cos(np.pi / 4)  # chest normal within 45 deg of straight up (supine) or down (prone)
STANDING_HEIGHT_FRACTION = 0.8  # of the model's standing pelvis height; lower on the feet alone is squatting


def pose_index(p: S.Posture, body: S.BodyGeometry) -> np.ndarray:
    """Index into `POSE_NAMES` of each robot (N,)."""
    on_feet_only = p.foot_contact & (p.non_foot_contacts == 0)
    # Kneeling upright holds the pelvis above the thighs' length; sitting lowers it to the floor.
    kneeling_height = (body.prone_pelvis_height + body.hands_knees_pelvis_height) / 2
    upright = np.select(
        [on_feet_only & (p.pelvis_height >= STANDING_HEIGHT_FRACTION * body.stand_pelvis_height), on_feet_only,
         p.pelvis_height >= kneeling_height],
        [POSE_NAMES.index("standing"), POSE_NAMES.index("squatting"), POSE_NAMES.index("kneeling_upright")],
        POSE_NAMES.index("sitting"),
    )  # fmt: skip
    lying = np.select(
        [S.kneel_of(p, body) >= S.PASSING_SCORES["kneel"], p.facing_up <= -CHEST_FACING, p.facing_up >= CHEST_FACING],
        [POSE_NAMES.index("hands_and_knees"), POSE_NAMES.index("prone"), POSE_NAMES.index("supine")],
        POSE_NAMES.index("on_the_side"),
    )  # fmt: skip
    return np.where(p.spine_up >= SPINE_UPRIGHT, upright, lying)


def pose_names(state: RobotState) -> list[str]:
    """The pose name of each robot of a state, for its robot model's geometry."""
    body = S.body_geometry(state.robot)
    return [POSE_NAMES[i] for i in pose_index(S.posture(state, body), body)]
