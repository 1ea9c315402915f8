"""The vector env as an rl_games `IVecEnv`, registered as env name `repro_icub` (vecenv type `REPRO_ICUB`).

Importing this module registers both. rl_games builds the env from `params.config.env_config`, which holds the run
plan itself (`repro.experiments.plan.RunPlan`: the robots, their environment, reward structure, workers and backend)
and the first episode window:

    env_config = {"plan": plan, "start_episode": 0, "device": "cpu"}  # a resumed run restarts at its episode

rl_games adds `seed` (its own `params.seed`) when the plan's seed is not 0; it must be the plan's. rl_games names the
robot count `num_actors` in its config; it must be the plan's `num_robots`.

`step` returns torch tensors: obs (N, OBSERVATION_SIZE) float32, rewards (N,) float32, dones (N,) uint8 (terminated or
truncated). `infos` holds torch tensors with a leading robot axis: "time_outs" (bool: truncated by the episode
window, so rl_games bootstraps the value), "terminated", "physics_blowup", "skill_rewards" {skill: (N,)},
"achievements" {edge: (N,)} and every other numeric key of the vector env's info, plus the ints "episode_window"
(the synchronized window index k; not "episode", which rl_games' IsaacAlgoObserver reads as a dict of episode
sums) and "window_step". An `AlgoObserver.process_infos(infos, done_indices)` reads them from there.

rl_games 1.6.5 defaults assume CUDA and torch.compile: merge `RLGAMES_CPU_CONFIG` into `params.config` (or, for
another learner device, `repro.experiments.device.rl_games_config`). The robots stay on CPU workers whatever the
learner's device; `device` is where rl_games' learner runs: it takes observations and "time_outs" as they come (an
IsaacGym env's are on the GPU already), so those two are moved there, and actions from any device are brought back.
Every other info stays on the CPU, where the observer reads it.
"""

from __future__ import annotations

import numpy as np
import torch

from repro.experiments.device import CPU, DEFAULT_DEVICE, rl_games_config
from repro.experiments.plan import RunPlan
from repro.experiments.rlgames_lib import IVecEnv, env_configurations, vecenv

ENV_NAME = "repro_icub"
VECENV_TYPE = "REPRO_ICUB"
RLGAMES_CPU_CONFIG = rl_games_config(CPU)


def to_torch(value):
    """numpy arrays (and dicts of them) -> torch tensors; ints and floats stay as they are."""
    if isinstance(value, dict):
        return {k: to_torch(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return torch.from_numpy(value.astype(np.float32) if value.dtype == np.float64 else value)
    return value


class RlGamesVecEnv(IVecEnv):
    """rl_games' view of a run plan's `VectorEnv`: torch tensors out, torch or numpy actions in.

    Raises:
        TypeError: `plan` is not a `RunPlan`.
        ValueError: rl_games' robot count or seed is not the plan's.
    """

    def __init__(self, config_name: str, num_robots: int, plan: RunPlan, start_episode: int = 0,
                 seed: int | None = None, device: str = DEFAULT_DEVICE):  # fmt: skip
        if not isinstance(plan, RunPlan):
            raise TypeError(f"env_config['plan'] must be a RunPlan, got {type(plan).__name__}")
        if num_robots != plan.num_robots:
            raise ValueError(f"rl_games asks for {num_robots} robots (num_actors); the plan has {plan.num_robots}")
        if seed is not None and seed != plan.seed:
            raise ValueError(f"rl_games' seed {seed} is not the plan's {plan.seed}: one seed feeds everything")
        self.device = torch.device(device)
        self.env = plan.vector_env(start_episode)
        self.observation_space = self.env.single_observation_space
        self.action_space = self.env.single_action_space

    def reset(self) -> torch.Tensor:
        return torch.from_numpy(self.env.reset()).to(self.device)

    def step(self, actions):
        if isinstance(actions, torch.Tensor):
            actions = actions.detach().cpu().numpy()
        obs, reward, terminated, truncated, info = self.env.step(actions)
        infos = to_torch({k: v for k, v in info.items() if k not in ("episode", "window_step")})
        infos["time_outs"] = infos["time_outs"].to(self.device)  # rl_games bootstraps values with it on its device
        infos["terminated"] = torch.from_numpy(terminated)
        infos["episode_window"] = info["episode"]
        infos["window_step"] = info["window_step"]
        dones = torch.from_numpy((terminated | truncated).astype(np.uint8))
        return torch.from_numpy(obs).to(self.device), torch.from_numpy(reward.astype(np.float32)), dones, infos

    def get_number_of_agents(self) -> int:
        return 1

    def get_env_info(self) -> dict:
        return env_info(self.observation_space, self.action_space)

    def close(self) -> None:
        self.env.close()


def env_info(observation_space, action_space) -> dict:
    """What rl_games asks of an env before it builds the network (a player given this starts no workers)."""
    return {
        "observation_space": observation_space,
        "action_space": action_space,
        "state_space": None,
        "use_global_observations": False,
        "agents": 1,
        "value_size": 1,
    }


def _create_env(**kwargs) -> RlGamesVecEnv:
    """rl_games' `env_creator` (players, space queries): the plan's env with all its robots."""
    return RlGamesVecEnv(ENV_NAME, kwargs["plan"].num_robots, **kwargs)


def register() -> None:
    """Register `repro_icub` with rl_games' env configurations and its vecenv type (idempotent)."""
    vecenv.register(VECENV_TYPE, RlGamesVecEnv)
    env_configurations.register(ENV_NAME, {"vecenv_type": VECENV_TYPE, "env_creator": _create_env})


register()
