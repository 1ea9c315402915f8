"""States of several robots made of states of fewer, for the vectorization tests (the package never needs it)."""

from __future__ import annotations

import numpy as np

from repro.robot.state import ARRAY_FIELDS, RobotState


def stack_states(states: list[RobotState]) -> RobotState:
    """Concatenate states of one robot model along the robot axis."""
    models = {s.robot for s in states}
    if len(models) != 1:
        raise ValueError(f"states of different robot models cannot be stacked: {sorted(models)}")
    return RobotState(**{name: np.concatenate([getattr(s, name) for s in states]) for name in ARRAY_FIELDS},
                      robot=states[0].robot)  # fmt: skip


def select_robots(state: RobotState, index) -> RobotState:
    """The robots at `index` (an int, slice or mask), keeping the robot axis."""
    index = np.atleast_1d(np.arange(state.num_robots)[index])
    return RobotState(**{name: getattr(state, name)[index] for name in ARRAY_FIELDS}, robot=state.robot)
