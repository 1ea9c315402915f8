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

from repro.envs.icub_env import action_space, observation_space
from repro.experiments.plan import RunPlan
from repro.experiments.recording import EpisodeRecorder
from repro.experiments.registry import EXPERIMENTS
from repro.experiments.rlgames_adapter import env_info
from repro.experiments.rlgames_lib import Runner
from repro.experiments.training import latest_checkpoint, rl_games_params, rollout_threads, run_metadata
from repro.results import RUN_FILE, read_run


def load_policy(plan: RunPlan, checkpoint: Path):
    """An rl_games player for the trained network of `plan`, with weights (and input normalization) restored."""
    params = rl_games_params(plan)
    params["config"]["env_info"] = env_info(observation_space(), action_space())  # the player starts no workers
    runner = Runner()
    runner.load({"params": params})
    player = runner.create_player()
    player.restore(str(checkpoint))
    player.has_batch_dimension = True
    return player


def trained_checkpoint(plan: RunPlan) -> tuple[int, Path]:
    """(episodes trained, checkpoint) of the final policy of the finished run of `plan`.

    A run that finished short of its plan (its last episode lost to an interrupted resume) deploys the policy it ended
    with; the deployment's run.json records how many episodes that policy had.
    """
    found = latest_checkpoint(plan)
    finished = (plan.path / RUN_FILE).exists() and read_run(plan.path)["status"] == "finished"
    if found is None or not (finished or found[0] >= plan.episodes):
        raise FileNotFoundError(
            f"no finished checkpoint of {plan.experiment.name!r} at preset {plan.preset.name!r}, seed {plan.seed} "
            f"in {plan.checkpoint_dir}: run `repro run {plan.experiment.name} --preset {plan.preset.name} "
            f"--seed {plan.seed}` first"
        )
    return found


def evaluate(plan: RunPlan, progress: bool = True, checkpoint: tuple[int, Path] | None = None) -> dict[str, Any]:
    """Play the checkpoint of the experiment `plan.experiment` evaluates, with this experiment's switches.

    Writes episodes.csv / epochs.csv / run.json in the training format, for `preset.eval_episodes` episodes.
    """
    experiment = plan.experiment
    if not experiment.is_deployment:
        raise ValueError(f"{experiment.name!r} is a training experiment: train it, do not evaluate it")
    trained = dataclasses.replace(plan, experiment=EXPERIMENTS[experiment.evaluates])
    policy_episodes, checkpoint = checkpoint or trained_checkpoint(trained)
    writer = plan.writer
    if writer.run_path.exists() and writer.read_run()["status"] == "finished":
        return writer.read_run()
    writer.truncate(0)  # a deployment test is short: an interrupted one starts over
    played = {"checkpoint": str(checkpoint), "policy_episodes": policy_episodes, "env": plan.env}
    writer.write_run(run_metadata(plan, played, "running"))
    player = load_policy(trained, checkpoint)
    recorder = EpisodeRecorder.for_plan(plan, progress=progress)
    start = time.perf_counter()
    with rollout_threads(), plan.vector_env() as env:
        obs = env.reset()
        while not recorder.done:
            with torch.no_grad():
                action = player.get_action(torch.from_numpy(obs), is_deterministic=True)
            obs, _, _, _, info = env.step(np.clip(action.numpy(), -1.0, 1.0))
            recorder.record(info["skill_rewards"], info["reward_terms"], info["episode"], info["window_step"])
    recorder.close()
    meta = writer.read_run()
    meta.update(status="finished", wall_time=time.perf_counter() - start,
                steps_per_second=recorder.progress.steps_per_second)  # fmt: skip
    writer.write_run(meta)
    return meta
