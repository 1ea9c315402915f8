"""The gymnasium environment `repro/ICubDevelop-v0`: one iCub that starts on its back and develops motor skills."""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from repro.envs.batch import RewardFunction, RobotBatch
from repro.envs.observation import OBSERVATION_SIZE, OBSERVATION_STRUCTURE
from repro.envs.render import render_frame
from repro.envs.simulation import STARTS, SimulationConfig
from repro.rewards.structures import make_reward
from repro.robot.clamp import clamp_coefficient
from repro.robot.joints import JOINT_NAMES
from repro.robot.state import RobotState

ACTION_SIZE = len(JOINT_NAMES)  # one torque command per joint


def action_space() -> gym.spaces.Box:
    """The action space of one robot: `Box(-1, 1, (ACTION_SIZE,), float32)` (a fresh one: a Box carries an RNG)."""
    return gym.spaces.Box(-1.0, 1.0, (ACTION_SIZE,), np.float32)


def observation_space() -> gym.spaces.Box:
    """The observation space of one robot: `Box(-inf, inf, (OBSERVATION_SIZE,), float32)`."""
    return gym.spaces.Box(-np.inf, np.inf, (OBSERVATION_SIZE,), np.float32)


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines the task. The switches are the paper's ablations."""

    episode_steps: int = 3000  # control steps (1/60 s) before truncation (paper)
    ego_centric: bool = True  # observation relative to the root (paper); False: world frame (no-ego ablation)
    # The ego-centric observation also carries the root's height above the floor. The paper's "center all raw
    # poses at the robot's origin" may mean its cell's origin, which keeps heights; the default reads it as the root.
    root_height: bool = False
    cpg: bool = True  # CPG signals in the observation; False zeroes them (same shape)
    clamp: bool = True  # action clamping: torque limit ramps from 0 to full over the first half of the episode
    clamp_ramp_fraction: float = 0.5  # fraction of the episode over which the clamp coefficient grows to 1
    stagnation_speed: float = 0.05  # m/s; a body slower than this is stagnant
    stagnation_joint_speed: float = 0.1  # rad/s
    stagnation_steps: int | None = 120  # control steps of total stagnation that end the episode; None: never
    stagnation_min_fraction: float = 0.2  # no stagnation ending before this fraction of the clamp ramp
    blowup_speed: float = 50.0  # m/s or rad/s; beyond it the physics is declared broken
    start: str = "supine"  # "supine", "prone" or "random" (supine or prone, even odds, random heading)
    random_heading: bool = True  # each episode starts at a uniform random heading drawn from the robot's generator
    robot_spacing: float = 5.0  # m between neighbouring robots' cells on the world grid (Isaac Gym's env spacing)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)  # its `robot` chooses the model

    def __post_init__(self) -> None:
        if self.start not in STARTS:
            raise ValueError(f"unknown start {self.start!r}; valid: {', '.join(STARTS)}")
        if not self.robot_spacing >= 0:
            raise ValueError(f"robot_spacing must be >= 0 m, got {self.robot_spacing}")

    @property
    def robot(self) -> str:
        """The robot model's name (`simulation.robot`)."""
        return self.simulation.robot

    def clamp_coefficient(self, step):
        """Clamp coefficient for the action of control step `step` (0-based; an int or an array of them)."""
        return clamp_coefficient(step, self.episode_steps, self.clamp_ramp_fraction, self.clamp)

    @property
    def stagnation_min_step(self) -> int:
        return int(self.stagnation_min_fraction * self.clamp_ramp_fraction * self.episode_steps)


class ICubDevelopEnv(gym.Env):
    """The 32-DoF iCub (V2_7 or V3) lying on its back, learning to roll over, kneel, crouch, crawl, stand and walk.

    ## Action Space
    `Box(-1, 1, (32,))` in `JOINT_NAMES` order. Torque command = action x the robot's stall torque x clamp
    coefficient; the applied torque is that command through a DC motor's torque-speed law
    (`repro.robot.joints.motor_torque`).

    ## Observation
    `Box(-inf, inf, (OBSERVATION_SIZE,), float32)` (548), laid out as `OBSERVATION_STRUCTURE` (name -> slice), the
    same for both robots: link poses and velocities (ego-centric: relative to the root's pose and rigid motion, in
    the root frame; no-ego: world frame), the root's pose (world only) and velocities, gravity, joint positions and
    velocities, six F/T sensor wrenches scaled by the robot's weight, 16 CPG signals (`repro.envs.observation`).

    ## Start
    Supine (or prone, or either: `start`), at a random heading when `random_heading`, with random joint angles,
    settled; every robot on its own cell of a world grid `robot_spacing` apart.

    ## Rewards
    `reward(state)` for a callable of `RobotState` (default: the paper's `graph` structure). It may return a number,
    an array of one, or `(total, info)`; its info is merged into the step's info (`skill_rewards`, ...). A reward
    with a `reset()` method is reset at every episode start.

    ## Episode End
    Truncated after `episode_steps`. Terminated when every body and joint has been stagnant for
    `stagnation_steps` (not before `stagnation_min_step`), or when the physics blows up (`info["physics_blowup"]`).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 60}

    def __init__(self, config: EnvConfig | None = None, reward: RewardFunction | None = None, render_mode=None):
        self.config = config or EnvConfig()
        self.reward_function = reward if reward is not None else make_reward()
        self.render_mode = render_mode
        self.batch = RobotBatch(1, self.config, self.reward_function, render=render_mode == "rgb_array")  # robot 0
        self.sim = self.batch.sims[0]
        self.action_space = action_space()
        self.observation_space = observation_space()
        self.observation_structure = OBSERVATION_STRUCTURE

    @property
    def state(self) -> RobotState | None:
        """The robot state after the last reset or step (one robot: leading axis of length 1)."""
        return self.batch.state

    @property
    def steps(self) -> int:
        return int(self.batch.steps[0])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        return self.batch.reset([0], [self.np_random])[0], {}

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action has shape {action.shape}; expected {self.action_space.shape} (one per joint)")
        if not np.all(np.isfinite(action)):
            bad = [JOINT_NAMES[i] for i in np.flatnonzero(~np.isfinite(action))]
            raise ValueError(f"action contains NaN or inf at joints {bad}")
        if self.batch.state is None:
            raise RuntimeError("call reset() before step()")
        obs, reward, terminated, truncated, info = self.batch.step(action[None])
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), _first_robot(info)

    def render(self):
        return render_frame(self.sim)

    def close(self):
        self.batch.close()


def _first_robot(info: dict) -> dict:
    """Reduce arrays with a leading robot axis of one to plain floats (nested dicts too)."""
    out = {}
    for key, value in info.items():
        if isinstance(value, dict):
            out[key] = _first_robot(value)
        elif isinstance(value, np.ndarray) and value.ndim >= 1 and value.shape[0] == 1:
            out[key] = value[0].item() if value.ndim == 1 else value[0]
        elif isinstance(value, np.ndarray) and value.ndim == 0:
            out[key] = value.item()
        else:
            out[key] = value
    return out
