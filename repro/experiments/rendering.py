"""What the robot learned: play a checkpoint headless, save a filmstrip of each skill's first pass and a GIF."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from repro.experiments.presets import Preset
from repro.experiments.registry import Experiment

GIF_EVERY = 6  # control steps between GIF frames (10 frames per simulated second)
GIF_FPS = 10


def render_policy(checkpoint: Path, experiment: Experiment, preset: Preset, out_dir: Path,
                  steps: int | None = None, seed: int = 0, stochastic: bool = False) -> list[Path]:  # fmt: skip
    """Play `checkpoint` for one robot in `experiment`'s environment; write `learned_actions.png` and `.gif`.

    The policy's mean action by default; `stochastic` samples actions as during training.
    """
    import imageio.v3 as iio
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from repro.envs.icub_env import ICubDevelopEnv
    from repro.experiments.evaluation import load_policy
    from repro.experiments.training import RunSpec, env_config
    from repro.rewards.skills import PASSING_SCORES
    from repro.rewards.structures import make_reward

    if not checkpoint.exists():
        raise FileNotFoundError(f"checkpoint {checkpoint} does not exist")
    player = load_policy(RunSpec(experiment, preset, seed), checkpoint)
    torch.manual_seed(seed)  # sampled actions replay with the same seed
    env = ICubDevelopEnv(env_config(experiment, preset), reward=make_reward(experiment.reward), render_mode="rgb_array")
    steps = steps or preset.episode_steps
    obs, _ = env.reset(seed=seed)
    moments = [("start", 0, env.render())]
    passed: set[str] = set()
    frames = [moments[0][2]]
    for step in range(1, steps + 1):
        with torch.no_grad():
            action = player.get_action(torch.from_numpy(obs[None]), is_deterministic=not stochastic)
        obs, _, terminated, truncated, info = env.step(np.clip(action.numpy().reshape(-1), -1, 1))
        newly = [s for s, r in info.get("skill_rewards", {}).items() if s not in passed and r >= PASSING_SCORES[s]]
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
    missing = [s for s in PASSING_SCORES if s not in passed]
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
