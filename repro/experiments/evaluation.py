"""Deployment tests: play a trained checkpoint with a switch turned off at deployment only (paper, "Testing").

`deploy-full` plays the same checkpoint the same way with nothing removed: the control the other two are divided
by, so a ratio measures the removed switch, not the switch from sampled (training) to mean (deployed) actions.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from repro.experiments.presets import Preset
from repro.experiments.recording import EpisodeRecorder, structure_passing_scores
from repro.experiments.registry import EXPERIMENTS
from repro.experiments.training import RunSpec, env_config, latest_checkpoint, rl_games_params, run_metadata


def load_policy(spec: RunSpec, checkpoint: Path):
    """An rl_games player for the trained network of `spec`, with weights (and input normalization) restored."""
    import gymnasium as gym
    from rl_games.torch_runner import Runner

    import repro.envs.rlgames_adapter  # noqa: F401  (registers the env with rl_games)
    from repro.envs.observation import OBSERVATION_SIZE

    params = rl_games_params(spec)
    params["config"]["env_info"] = {  # the player must not start its own simulation workers
        "observation_space": gym.spaces.Box(-np.inf, np.inf, (OBSERVATION_SIZE,), np.float32),
        "action_space": gym.spaces.Box(-1.0, 1.0, (32,), np.float32),
        "agents": 1,
        "value_size": 1,
    }
    runner = Runner()
    runner.load({"params": params})
    player = runner.create_player()
    player.restore(str(checkpoint))
    player.has_batch_dimension = True
    return player


def trained_checkpoint(spec: RunSpec) -> Path:
    found = latest_checkpoint(spec)
    if found is None or found[0] < spec.preset.episodes:
        raise FileNotFoundError(
            f"no finished checkpoint of {spec.experiment.name!r} at preset {spec.preset.name!r}, seed {spec.seed} "
            f"in {spec.checkpoint_dir}: run `repro run {spec.experiment.name} --preset {spec.preset.name} "
            f"--seed {spec.seed}` first"
        )
    return found[1]


def evaluate(spec: RunSpec, progress: bool = True, checkpoint: Path | None = None) -> dict[str, Any]:
    """Play the checkpoint of the experiment `spec.experiment` evaluates, with this experiment's switches.

    Writes episodes.csv / epochs.csv / run.json in the training format, for `preset.eval_episodes` episodes.
    """
    from repro.envs.vector import VectorEnv

    experiment = spec.experiment
    if not experiment.is_deployment:
        raise ValueError(f"{experiment.name!r} is a training experiment: train it, do not evaluate it")
    trained = dataclasses.replace(spec, experiment=EXPERIMENTS[experiment.evaluates])
    checkpoint = checkpoint or trained_checkpoint(trained)
    writer = spec.writer
    if writer.run_path.exists() and writer.read_run()["status"] == "finished":
        return writer.read_run()
    writer.truncate(0)  # a deployment test is short: an interrupted one starts over
    preset: Preset = dataclasses.replace(spec.preset, episodes=spec.preset.eval_episodes)
    config = env_config(experiment, preset)
    writer.write_run(run_metadata(spec, {"checkpoint": str(checkpoint), "env": config}, "running"))
    player = load_policy(trained, checkpoint)
    recorder = EpisodeRecorder(writer, preset.num_robots, preset.episode_steps, preset.horizon_length,
                               structure_passing_scores(experiment.reward), preset.episodes,
                               progress=progress)  # fmt: skip
    start = time.perf_counter()
    with VectorEnv(preset.num_robots, preset.num_workers, config, experiment.reward, seed=spec.seed + 10_000,
                   backend=spec.backend, ray_address=spec.ray_address) as env:  # fmt: skip
        obs = env.reset()
        while not recorder.done:
            with torch.no_grad():
                action = player.get_action(torch.from_numpy(obs), is_deterministic=True)
            obs, _, _, _, info = env.step(np.clip(action.numpy(), -1.0, 1.0))
            recorder.record(info["skill_rewards"], info["reward_terms"])
    recorder.close()
    meta = writer.read_run()
    meta.update(status="finished", wall_time=time.perf_counter() - start,
                steps_per_second=recorder.progress.steps_per_second)  # fmt: skip
    writer.write_run(meta)
    return meta
