"""The vector env as an rl_games `IVecEnv`, registered as env name `repro_icub` (vecenv type `REPRO_ICUB`).

Importing this module registers both. rl_games builds the env from `params.config.env_config`:

    env_config = {
        "num_workers": 2,            # W (default: cores available, at most N); N is rl_games' `num_actors`
        "env_config": EnvConfig(),   # or a dict of EnvConfig fields ("simulation" may be a dict of its fields)
        "reward": "graph",           # reward structure name (or a picklable callable of the robot state)
        "seed": 0,                   # robot i is seeded with seed + i (rl_games fills it from params.seed)
        "backend": "process",        # or "ray"; "ray_address" joins a cluster
        "start_episode": 0,          # first episode window (a resumed run restarts at its checkpoint's)
        "episode_steps": 3000,       # any EnvConfig field may also be given at the top level
    }

`step` returns torch tensors: obs (N, OBSERVATION_SIZE) float32, rewards (N,) float32, dones (N,) uint8 (terminated or
truncated). `infos` holds torch tensors with a leading robot axis: "time_outs" (bool: truncated by the episode
window, so rl_games bootstraps the value), "terminated", "physics_blowup", "skill_rewards" {skill: (N,)},
"achievements" {edge: (N,)} and every other numeric key of the vector env's info, plus the ints "episode_window"
(the synchronized window index k; not "episode", which rl_games' IsaacAlgoObserver reads as a dict of episode
sums) and "window_step". An `AlgoObserver.process_infos(infos, done_indices)` reads them from there.

rl_games 1.6.5 defaults assume CUDA and torch.compile: merge `RLGAMES_CPU_CONFIG` into `params.config`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch
from rl_games.common import env_configurations, vecenv
from rl_games.common.ivecenv import IVecEnv

from repro.envs.icub_env import EnvConfig
from repro.envs.simulation import SimulationConfig
from repro.envs.vector import HANG_TIMEOUT, VectorEnv

ENV_NAME = "repro_icub"
VECENV_TYPE = "REPRO_ICUB"
RLGAMES_CPU_CONFIG = {"device": "cpu", "device_name": "cpu", "torch_compile": False}
VECTOR_OPTIONS = ("num_workers", "env_config", "reward", "seed", "backend", "transport", "hang_timeout", "ray_address",
                  "start_episode")  # fmt: skip
ENV_CONFIG_FIELDS = tuple(f.name for f in dataclasses.fields(EnvConfig))


def env_config_from(value: EnvConfig | dict | None, overrides: dict[str, Any] | None = None) -> EnvConfig:
    """An `EnvConfig` from an instance or a dict of its fields ("simulation" an instance or a dict), plus overrides.

    Raises:
        ValueError: an unknown field, naming the valid ones.
    """
    if value is None:
        config = EnvConfig()
    elif isinstance(value, EnvConfig):
        config = value
    elif isinstance(value, dict):
        config = dataclasses.replace(EnvConfig(), **_env_fields(value))
    else:
        raise TypeError(f"env_config must be an EnvConfig or a dict of its fields, got {type(value).__name__}")
    return dataclasses.replace(config, **_env_fields(overrides or {}))


def _env_fields(fields: dict[str, Any]) -> dict[str, Any]:
    unknown = sorted(set(fields) - set(ENV_CONFIG_FIELDS))
    if unknown:
        raise ValueError(f"unknown EnvConfig fields {unknown}; valid: {', '.join(ENV_CONFIG_FIELDS)}")
    fields = dict(fields)
    simulation = fields.get("simulation")
    if isinstance(simulation, dict):
        valid = [f.name for f in dataclasses.fields(SimulationConfig)]
        bad = sorted(set(simulation) - set(valid))
        if bad:
            raise ValueError(f"unknown SimulationConfig fields {bad}; valid: {', '.join(valid)}")
        fields["simulation"] = SimulationConfig(**simulation)
    return fields


def make_vector_env(num_robots: int, **options) -> VectorEnv:
    """A `VectorEnv` from an rl_games `env_config` dict (see the module docstring).

    Raises:
        ValueError: an option that is neither a vector env option nor an EnvConfig field, naming the valid ones.
    """
    unknown = sorted(set(options) - set(VECTOR_OPTIONS) - set(ENV_CONFIG_FIELDS))
    if unknown:
        raise ValueError(
            f"unknown env_config keys {unknown} for {ENV_NAME}; valid: {', '.join(VECTOR_OPTIONS)} "
            f"and the EnvConfig fields {', '.join(ENV_CONFIG_FIELDS)}"
        )
    overrides = {k: v for k, v in options.items() if k in ENV_CONFIG_FIELDS}
    return VectorEnv(
        num_robots,
        num_workers=options.get("num_workers"),
        env_config=env_config_from(options.get("env_config"), overrides),
        reward=options.get("reward", "graph"),
        seed=int(options.get("seed", 0)),
        backend=options.get("backend", "process"),
        transport=options.get("transport", "shm"),
        hang_timeout=options.get("hang_timeout", HANG_TIMEOUT),
        ray_address=options.get("ray_address"),
        start_episode=int(options.get("start_episode", 0)),
    )


def to_torch(value):
    """numpy arrays (and dicts of them) -> torch tensors; ints and floats stay as they are."""
    if isinstance(value, dict):
        return {k: to_torch(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return torch.from_numpy(value.astype(np.float32) if value.dtype == np.float64 else value)
    return value


class RlGamesVecEnv(IVecEnv):
    """rl_games' view of a `VectorEnv`: torch tensors out, torch or numpy actions in."""

    def __init__(self, config_name: str, num_actors: int, **kwargs):
        self.env = make_vector_env(num_actors, **kwargs)
        self.observation_space = self.env.single_observation_space
        self.action_space = self.env.single_action_space

    def reset(self) -> torch.Tensor:
        return torch.from_numpy(self.env.reset())

    def step(self, actions):
        if isinstance(actions, torch.Tensor):
            actions = actions.detach().cpu().numpy()
        obs, reward, terminated, truncated, info = self.env.step(actions)
        infos = to_torch({k: v for k, v in info.items() if k not in ("episode", "window_step")})
        infos["terminated"] = torch.from_numpy(terminated)
        infos["episode_window"] = info["episode"]
        infos["window_step"] = info["window_step"]
        dones = torch.from_numpy((terminated | truncated).astype(np.uint8))
        return torch.from_numpy(obs), torch.from_numpy(reward.astype(np.float32)), dones, infos

    def get_number_of_agents(self) -> int:
        return 1

    def get_env_info(self) -> dict:
        return {
            "observation_space": self.observation_space,
            "action_space": self.action_space,
            "state_space": None,
            "use_global_observations": False,
            "agents": 1,
            "value_size": 1,
        }

    def close(self) -> None:
        self.env.close()


def _create_vecenv(config_name: str, num_actors: int, **kwargs) -> RlGamesVecEnv:
    return RlGamesVecEnv(config_name, num_actors, **kwargs)


def _create_env(**kwargs) -> RlGamesVecEnv:
    """rl_games' `env_creator` (players, space queries): the same env, `num_robots` of them (default 1)."""
    return RlGamesVecEnv(ENV_NAME, int(kwargs.pop("num_robots", 1)), **kwargs)


def register() -> None:
    """Register `repro_icub` with rl_games' env configurations and its vecenv type (idempotent)."""
    vecenv.register(VECENV_TYPE, _create_vecenv)
    env_configurations.register(ENV_NAME, {"vecenv_type": VECENV_TYPE, "env_creator": _create_env})


register()
