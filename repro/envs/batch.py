"""The robots of one process stepped together: physics robot after robot, everything else one numpy pass.

`RobotBatch` is the task's step for k robots: clamp, motor model and physics (`step_robots`), then the state of all k
robots read into one `RobotState`, and observations, rewards, achievements, stagnation and blow-up checks computed
for all of them at once. The gymnasium env is a batch of one; a vector-env worker is a batch of its robots.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from repro.envs.observation import OBSERVATION_SIZE, build_observation
from repro.envs.simulation import Simulation, StepTimer, read_states, step_robots, untimed
from repro.errors import EnvClosedError
from repro.robot.state import ARRAY_FIELDS, RobotState

RewardFunction = Callable[[RobotState], Any]


class RobotBatch:
    """k iCubs, each in its own PyBullet client, stepped as one.

    Args:
        count: k >= 1 robots.
        config: the task (`repro.envs.icub_env.EnvConfig`).
        reward: a callable of the robot state of all k robots returning a total (k,) or `(total, info)` with info
            a dict (nested dicts allowed) of arrays with a leading robot axis. A stateful reward is told of resets
            through `reset_robots(mask)` (or `reset()` when every robot resets).
        render: load visual meshes (for rendering).
        on_robot: called with a robot's index each time its construction or reset is done (a worker's heartbeat:
            building and resetting robots are the slow operations).
        robot_ids: the robots' global indices (default 0..k-1): robot i stands at `grid_offset(i, spacing)`.
    """

    def __init__(self, count: int, config, reward: RewardFunction, render: bool = False,
                 on_robot: Callable[[int], None] | None = None, robot_ids: Sequence[int] | None = None):  # fmt: skip
        sim_config = config.simulation
        if render and not sim_config.render:
            sim_config = dataclasses.replace(sim_config, render=True)
        self.config = config
        self.reward_function = reward
        self.on_robot = on_robot or (lambda i: None)
        self.sims: list[Simulation] = []
        try:
            for i in range(count):
                self.sims.append(Simulation(sim_config))
                self.on_robot(i)
        except BaseException:
            self.close()
            raise
        robot_ids = range(count) if robot_ids is None else robot_ids
        if len(robot_ids) != count:
            raise ValueError(f"{len(robot_ids)} robot ids for {count} robots")
        for sim, i in zip(self.sims, robot_ids, strict=True):
            sim.offset = grid_offset(i, config.robot_spacing)
        model = self.sims[0].model
        self.stall_torque = model.stall_torque  # N m, the action scale
        self.weight = model.weight  # N, the F/T scale
        self.steps = np.zeros(count, np.int64)  # control steps since each robot's reset
        self._stagnant = np.zeros(count, np.int64)
        self.observation = np.zeros((count, OBSERVATION_SIZE), np.float32)
        self.state: RobotState | None = None  # all k robots, after the last step or reset
        self.timer = untimed  # `time_steps()` swaps in a StepTimer

    def time_steps(self) -> StepTimer:
        """Start timing every part of `step` (for `repro bench`); returns the timer that sums them."""
        self.timer = StepTimer()
        return self.timer

    @property
    def count(self) -> int:
        return len(self.sims)

    def reset(self, robots: Sequence[int], generators: Sequence[np.random.Generator]) -> np.ndarray:
        """Lie `robots` down as `config.start` says (start poses and headings drawn from their `generators`).

        Returns their observations.
        """
        self._check_open()
        robots = list(robots)
        config = self.config
        for i, generator in zip(robots, generators, strict=True):
            self.sims[i].reset(generator, float(config.clamp_coefficient(0)), config.start, config.random_heading)
            self.on_robot(i)
        self.steps[robots] = 0
        self._stagnant[robots] = 0
        mask = np.zeros(self.count, bool)
        mask[robots] = True
        self._reset_reward(mask)
        fresh = read_states([self.sims[i] for i in robots])
        if self.state is None or mask.all():
            self.state = fresh if mask.all() else read_states(self.sims)
        else:
            for name in ARRAY_FIELDS:
                getattr(self.state, name)[robots] = getattr(fresh, name)
        self.observation[robots] = self._observe(fresh)
        return self.observation[robots].copy()

    def _reset_reward(self, mask: np.ndarray) -> None:
        reward = self.reward_function
        if hasattr(reward, "reset_robots"):
            reward.reset_robots(mask)
        elif hasattr(reward, "reset"):
            if not mask.all():
                raise TypeError(
                    f"the reward {reward!r} keeps state (it has reset()) but not reset_robots(mask): robots of a "
                    "batch reset at different times; give it reset_robots"
                )
            reward.reset()

    def _observe(self, state: RobotState) -> np.ndarray:
        return build_observation(state, self.config.ego_centric, self.config.cpg, self.weight, self.config.root_height)

    def step(self, actions: np.ndarray):
        """Advance every robot one control step under `actions` (k, 32) in [-1, 1] (checked by the caller).

        Returns:
            (obs (k, OBSERVATION_SIZE) float32, reward (k,), terminated (k,), truncated (k,), info) where info has
            "clamp_coefficient" (k,), "physics_blowup" (k,) bool and the reward's info. A robot whose physics blew
            up is terminated with reward 0, keeps its last good observation and state, and its reward info is that
            of its last good state.
        """
        self._check_open()
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        timer = self.timer
        clamp = self.config.clamp_coefficient(self.steps)
        command = np.clip(actions, -1.0, 1.0) * self.stall_torque * clamp[:, None]
        step_robots(self.sims, command, clamp, timer)
        self.steps += 1
        with timer("state_readout"):
            state = read_states(self.sims)
        with timer("checks"):
            blowup = self._blown_up(state)
            if blowup.any():
                for name in ARRAY_FIELDS:
                    getattr(state, name)[blowup] = getattr(self.state, name)[blowup]
        with timer("reward"):
            reward, info = self._reward(state)
        reward[blowup] = 0.0
        with timer("checks"):
            terminated = self._update_stagnation(state) | blowup
        truncated = self.steps >= self.config.episode_steps
        with timer("observation"):
            observation = self._observe(state)
        observation[blowup] = self.observation[blowup]
        self.state, self.observation = state, observation
        info = {"clamp_coefficient": clamp, "physics_blowup": blowup, **info}
        if timer is not untimed:
            timer.steps += 1
        return observation.copy(), reward, terminated, truncated, info

    def _reward(self, state: RobotState) -> tuple[np.ndarray, dict]:
        result = self.reward_function(state)
        info: dict = {}
        if isinstance(result, tuple):
            result, info = result
        total = np.array(result, dtype=np.float64).reshape(-1)
        if total.shape != (self.count,):
            raise ValueError(f"the reward returned shape {total.shape} for {self.count} robots; expected one each")
        return total, _check_info(info, self.count)

    def _blown_up(self, state: RobotState) -> np.ndarray:
        arrays = (state.body_position, state.body_linear_velocity, state.body_angular_velocity, state.joint_velocity)
        finite = np.all([np.isfinite(a).reshape(self.count, -1).all(axis=1) for a in arrays], axis=0)
        limit = self.config.blowup_speed
        with np.errstate(invalid="ignore"):
            fast = (np.abs(state.body_linear_velocity).reshape(self.count, -1).max(axis=1) > limit) | (
                np.abs(state.joint_velocity).max(axis=1) > limit
            )
        return ~finite | fast

    def _update_stagnation(self, state: RobotState) -> np.ndarray:
        config = self.config
        if config.stagnation_steps is None:
            return np.zeros(self.count, bool)
        still = (np.linalg.norm(state.body_linear_velocity, axis=-1).max(axis=1) < config.stagnation_speed) & (
            np.abs(state.joint_velocity).max(axis=1) < config.stagnation_joint_speed
        )
        self._stagnant = np.where(still, self._stagnant + 1, 0)
        return (self._stagnant >= config.stagnation_steps) & (self.steps >= config.stagnation_min_step)

    def _check_open(self) -> None:
        if not self.sims:
            raise EnvClosedError("the env is closed: make a new one to go on")

    def close(self) -> None:
        for sim in self.sims:
            sim.close()
        self.sims = []


GRID_COLUMNS = 64  # robots per row of the world grid (the number of robots is not known to one worker)


def grid_offset(robot: int, spacing: float) -> np.ndarray:
    """World position (m) of robot `robot`'s cell: rows of GRID_COLUMNS cells `spacing` apart (Isaac Gym's layout)."""
    row, column = divmod(int(robot), GRID_COLUMNS)
    return np.array([column * spacing, row * spacing, 0.0])


def _check_info(info: dict, count: int) -> dict:
    """The reward's info with every leaf an array with a leading robot axis (numbers only)."""
    out = {}
    for key, value in info.items():
        if isinstance(value, dict):
            out[key] = _check_info(value, count)
            continue
        value = np.asarray(value)
        if value.dtype.kind not in "biuf":
            raise TypeError(f"reward info {key!r} is {value.dtype} ({value!r}); only numbers and dicts of them")
        if value.ndim == 0 or value.shape[0] != count:
            raise ValueError(f"reward info {key!r} has shape {value.shape}; expected a leading axis of {count} robots")
        out[key] = value
    return out
