"""The run plan: one frozen object built once from experiment, preset, seed, robot model, reward structure and backend.

Training, evaluation, rendering, `repro bench` and the recorders read it; the rl_games adapter receives it as it is
(no dict to parse back). What the plan derives is derived here and nowhere else:

* `env`, the environment: the default `EnvConfig` with what the experiment switches and the preset scales replaced
  (`dataclasses.replace`), the preset's physics setting and robot model in its `SimulationConfig`;
* `reward`, the reward structure (a registered name resolved, or the user's own graph) and its `passing_scores`,
  which decide `passed` and `first_pass_step` in results; the structure names the skill rewards' version it pays
  (`rewards`: v1 unless the experiment is `registry.with_rewards`'s, named `<experiment>-rewards_<version>`);
* the vector env's options: `num_robots` (one name from `repro run --robots` to the `num_robots` of run.json),
  `num_workers`, `backend`, `ray_address` and the robots' seed `env_seed`;
* the recording settings: `episodes` (a deployment plays `eval_episodes`), `episode_steps`, `horizon_length`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from repro.envs.icub_env import EnvConfig
from repro.envs.physics import PHYSICS
from repro.envs.vector import VectorEnv
from repro.experiments.presets import Preset
from repro.experiments.registry import Experiment
from repro.results import RunWriter, run_dir
from repro.rewards.structures import RewardStructure, as_structure

CHECKPOINTS = "checkpoints"
DEPLOYMENT_SEED_OFFSET = 10_000  # a deployment test's robots start from other poses than its policy trained on


def env_config(experiment: Experiment, preset: Preset) -> EnvConfig:
    """The environment of an experiment at a preset: the experiment's switches, the preset's episode length."""
    simulation = dataclasses.replace(PHYSICS[preset.physics], robot=preset.robot)  # the preset checked the name
    if preset.settle_steps is not None:
        simulation = dataclasses.replace(simulation, settle_steps=preset.settle_steps)
    return dataclasses.replace(EnvConfig(), episode_steps=preset.episode_steps, ego_centric=experiment.ego_centric,
                               root_height=preset.root_height, cpg=experiment.cpg, clamp=experiment.clamp,
                               simulation=simulation)  # fmt: skip


@dataclass(frozen=True)
class RunPlan:
    """One run, assembled once. `seed` feeds rl_games, numpy, torch, Python's random and the robots.

    The first six fields are what a run is made of; `env`, `reward` and `passing_scores` are built from them when
    the plan is made (`dataclasses.replace` of a plan builds them again).
    """

    experiment: Experiment
    preset: Preset
    seed: int = 0
    results_dir: Path = Path("results")
    backend: str = "process"  # simulation workers: "process" or "ray"
    ray_address: str | None = None
    env: EnvConfig = field(init=False)
    reward: RewardStructure = field(init=False)
    passing_scores: dict[str, float] = field(init=False)

    def __post_init__(self) -> None:
        reward = as_structure(self.experiment.reward)
        object.__setattr__(self, "env", env_config(self.experiment, self.preset))
        object.__setattr__(self, "reward", reward)
        object.__setattr__(self, "passing_scores", reward.passing_scores)

    @property
    def name(self) -> str:
        """`<experiment>-<preset>-seed<S>`: rl_games' experiment name."""
        return f"{self.experiment.name}-{self.preset.name}-seed{self.seed}"

    @property
    def rewards(self) -> str:
        """The version of the skill rewards the run pays (`repro.rewards.skills.REWARD_VERSIONS`), its structure's."""
        return self.reward.rewards

    @property
    def num_robots(self) -> int:
        return self.preset.num_robots

    @property
    def num_workers(self) -> int | None:
        return self.preset.num_workers

    @property
    def robot(self) -> str:
        """The robot model's name (`repro.envs.robots.ROBOTS`)."""
        return self.env.robot

    @property
    def episodes(self) -> int:
        return self.experiment.episodes_at(self.preset)

    @property
    def max_epochs(self) -> int:
        """rl_games epochs of the run's `episodes`."""
        return self.epochs_of(self.episodes)

    def epochs_of(self, episodes: int) -> int:
        """rl_games epochs that hold `episodes` episodes begun at an epoch's start (the last may end mid-epoch)."""
        return -(-episodes * self.episode_steps // self.horizon_length)  # ceil

    @property
    def episode_steps(self) -> int:
        return self.env.episode_steps

    @property
    def horizon_length(self) -> int:
        return self.preset.horizon_length

    @property
    def env_seed(self) -> int:
        """The seed of robot 0 (robot i: env_seed + i)."""
        return self.seed + DEPLOYMENT_SEED_OFFSET if self.experiment.is_deployment else self.seed

    @property
    def path(self) -> Path:
        """The run's results folder (not created here)."""
        return run_dir(self.results_dir, self.experiment.name, self.preset.name, self.seed)

    @property
    def writer(self) -> RunWriter:
        return RunWriter(self.results_dir, self.experiment.name, self.preset.name, self.seed)

    @property
    def checkpoint_dir(self) -> Path:
        return self.path / CHECKPOINTS

    def vector_env(self, start_episode: int = 0) -> VectorEnv:
        """The run's robots: `num_robots` of them in `env`, rewarded by `reward`, from episode `start_episode`."""
        return VectorEnv(self.num_robots, self.num_workers, self.env, self.reward, seed=self.env_seed,
                         backend=self.backend, ray_address=self.ray_address, start_episode=start_episode)  # fmt: skip
