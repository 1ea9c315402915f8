"""What the robot learned: play a checkpoint headless, save a filmstrip of each skill's first pass and a GIF."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from repro.errors import CheckpointError
from repro.experiments.presets import PPOSettings, Preset
from repro.experiments.registry import EXPERIMENTS, Experiment
from repro.results import ResultsError, read_run
from repro.rewards.structures import Edge, RewardStructure, make_reward

GIF_EVERY = 6  # control steps between GIF frames (10 frames per simulated second)
GIF_FPS = 10


def run_of_checkpoint(checkpoint: Path) -> tuple[Experiment, Preset, int] | None:
    """(experiment, preset, seed) of the run folder a checkpoint was saved in (`<run>/checkpoints/*.pth`), if any.

    Read from its run.json, so renamed presets (`cpu-episodes6`) and custom reward graphs come back exactly.
    """
    folder = Path(checkpoint).parent.parent
    if Path(checkpoint).parent.name != "checkpoints" or not (folder / "run.json").is_file():
        return None
    try:
        meta = read_run(folder)
        config = meta["config"]
        return _experiment(meta["experiment"], config["experiment"]), _preset(config["preset"]), int(meta["seed"])
    except (ResultsError, KeyError, TypeError, ValueError):
        return None  # an older or foreign run.json: the caller falls back to named defaults


def _preset(fields: dict[str, Any]) -> Preset:
    known = {f.name for f in dataclasses.fields(Preset)}
    values = {k: v for k, v in fields.items() if k in known}
    values["units"] = tuple(values["units"])
    values["ppo"] = PPOSettings(**values["ppo"])
    return Preset(**values)


def _experiment(name: str, fields: dict[str, Any]) -> Experiment:
    if name in EXPERIMENTS:
        return EXPERIMENTS[name]
    known = {f.name for f in dataclasses.fields(Experiment)}
    values = {k: v for k, v in fields.items() if k in known}
    values["tags"] = tuple(values.get("tags", ()))
    reward = values.get("reward")
    if isinstance(reward, dict):
        values["reward"] = RewardStructure(reward["name"], tuple(reward["roots"]),
                                           tuple(Edge(**edge) for edge in reward["edges"]))  # fmt: skip
    return Experiment(**values)


def check_checkpoint(checkpoint: Path) -> None:
    """Refuse, in one line, a checkpoint that is missing, truncated or not an rl_games checkpoint."""
    if not checkpoint.is_file():
        raise CheckpointError(f"checkpoint {checkpoint} does not exist" if not checkpoint.exists()
                              else f"checkpoint {checkpoint} is a folder, not a .pth file")  # fmt: skip
    try:
        state = torch.load(checkpoint, map_location="cpu", weights_only=False)
    except Exception as error:  # whatever fails to parse in the user's file is that file's problem
        reason = (str(error).strip().splitlines() or [type(error).__name__])[0].split(". ")[0]
        raise CheckpointError(f"{checkpoint} is not a readable checkpoint (truncated, or not a .pth file): {reason}"
                              ) from None  # fmt: skip
    if not isinstance(state, dict) or "model" not in state:
        raise CheckpointError(f"{checkpoint} is not an rl_games checkpoint (it holds no 'model' weights)")


def render_policy(checkpoint: Path, experiment: Experiment, preset: Preset, out_dir: Path,
                  steps: int | None = None, seed: int = 0, stochastic: bool = False) -> list[Path]:  # fmt: skip
    """Play `checkpoint` for one robot in `experiment`'s environment; write `learned_actions.png` and `.gif`.

    The policy's mean action by default; `stochastic` samples actions as during training.
    """
    import imageio.v3 as iio
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from repro.experiments.runs import quiet_output

    check_checkpoint(checkpoint)
    # PyBullet prints its build time when it loads, rl_games the network it builds and the file it reads.
    with quiet_output(Path(os.devnull)):
        from repro.envs.icub_env import ICubDevelopEnv
        from repro.experiments.evaluation import load_policy
        from repro.experiments.plan import RunPlan

        plan = RunPlan(experiment, preset, seed)
        try:
            player = load_policy(plan, checkpoint)
        except RuntimeError as error:  # load_state_dict: the weights do not fit the preset's network
            reason = str(error).strip().splitlines()[0]
            raise CheckpointError(f"{checkpoint} does not fit the network of preset {preset.name!r} (pass the "
                                  f"--preset it was trained at): {reason}") from None  # fmt: skip
    torch.manual_seed(seed)  # sampled actions replay with the same seed
    env = ICubDevelopEnv(plan.env, reward=make_reward(plan.reward), render_mode="rgb_array")
    passing_scores = plan.passing_scores  # the run's own structure's, as `passed` in results
    steps = steps or plan.episode_steps
    obs, _ = env.reset(seed=seed)
    moments = [("start", 0, env.render())]
    passed: set[str] = set()
    frames = [moments[0][2]]
    for step in range(1, steps + 1):
        with torch.no_grad():
            action = player.get_action(torch.from_numpy(obs[None]), is_deterministic=not stochastic)
        obs, _, terminated, truncated, info = env.step(np.clip(action.numpy().reshape(-1), -1, 1))
        newly = [s for s, r in info.get("skill_rewards", {}).items() if s not in passed and r >= passing_scores[s]]
        if newly or step % GIF_EVERY == 0:
            frame = env.render()
            frames.append(frame)
            for skill in newly:
                passed.add(skill)
                moments.append((skill, step, frame))
        if terminated or truncated:
            break
    env.close()

    out_dir.mkdir(parents=True, exist_ok=True)
    strip = out_dir / "learned_actions.png"
    figure, axes = plt.subplots(1, len(moments), figsize=(2.4 * len(moments), 2.4), squeeze=False)
    for ax, (label, step, frame) in zip(axes[0], moments, strict=True):
        ax.imshow(frame)
        ax.set_title(f"{label.replace('_', ' ')}\nstep {step} ({step / 60:.1f} s)", fontsize=8)
        ax.axis("off")
    missing = [s for s in passing_scores if s not in passed]
    note = f"; not reached: {', '.join(missing)}" if missing else ""
    actions = "sampled actions" if stochastic else "mean actions"
    trained = f"{checkpoint.parent.parent.name}/{checkpoint.name}"  # <preset>-seed<S>/episode<K>.pth
    figure.suptitle(f"{experiment.name}, checkpoint {trained}, 1 robot, {actions}: first pass of each skill{note}",
                    fontsize=9)  # fmt: skip
    figure.savefig(strip, dpi=100, bbox_inches="tight")
    plt.close(figure)
    gif = out_dir / "learned_actions.gif"
    iio.imwrite(gif, np.stack(frames), duration=1000 / GIF_FPS, loop=0)
    return [strip, gif]
