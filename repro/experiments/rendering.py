"""What the robot learned: play a checkpoint headless, save a filmstrip of each skill's first pass and a GIF, or
tabulate which condition of each skill holds in the states its robots reach (`inspect_policy`)."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from repro.errors import CheckpointError
from repro.experiments.presets import PPOSettings, Preset
from repro.experiments.registry import EXPERIMENTS, Experiment
from repro.experiments.runs import ADDED_FIELDS
from repro.results import ResultsError, parse_run_folder, read_run, record_poses
from repro.rewards.structures import Edge, RewardStructure, make_reward

GIF_EVERY = 6  # control steps between GIF frames (10 frames per simulated second)
GIF_FPS = 10
GIF_SHRINK = 2  # GIF frames are the filmstrip's at half the width and height
STRIP_COLUMNS = 4  # filmstrip frames per row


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
    values.setdefault("physics", ADDED_FIELDS["preset.physics"])  # a run recorded before physics had names
    return Preset(**values)


def _experiment(name: str, fields: dict[str, Any]) -> Experiment:
    if name in EXPERIMENTS:
        return EXPERIMENTS[name]
    known = {f.name for f in dataclasses.fields(Experiment)}
    values = {k: v for k, v in fields.items() if k in known}
    values["tags"] = tuple(values.get("tags", ()))
    reward = values.get("reward")
    if isinstance(reward, dict):
        options = {key: reward.get(key, ADDED_FIELDS[f"reward.{key}"]) for key in ("rewards", "gate", "root_weight")}
        values["reward"] = RewardStructure(reward["name"], tuple(reward["roots"]),
                                           tuple(Edge(**edge) for edge in reward["edges"]), **options)  # fmt: skip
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


@dataclasses.dataclass
class Played:
    """One robot's episode: the seed, the skills it passed (in order) and the step of each first pass, its best
    reward per skill, (when rendered) the filmstrip moments and the GIF frames, and (when asked) each skill's terms
    at its best step, the steps spent in each named pose (`repro.rewards.poses`) in the episode's second half (after
    the clamp ramp), the last step's pose and the steps at which it stood still long enough to be restarted."""

    seed: int
    passes: dict[str, int]
    best: dict[str, float]
    moments: list[tuple[str, int, np.ndarray]]
    frames: list[np.ndarray]
    terms: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)
    poses: dict[str, int] = dataclasses.field(default_factory=dict)
    final_pose: str | None = None
    restarts: list[int] = dataclasses.field(default_factory=list)
    locked: set[str] = dataclasses.field(default_factory=set)  # skills whose first pass came before a parent's

    @property
    def score(self) -> tuple[int, float]:
        """Skills passed once unlocked, then the sum of the best rewards: how far this robot got."""
        return len(set(self.passes) - self.locked), sum(self.best.values())


def locked_skills(structure: RewardStructure, achievements: dict[str, Any]) -> dict[str, list[str]]:
    """The skills `structure` does not pay yet, each with its parents (none of which has passed yet; roots are never
    locked). A locked skill's raw score can pass first: crawl's is kneel's pose times a moment's speed.
    `achievements` is the reward info's {edge name: achievement}."""
    incoming: dict[str, list[Edge]] = {}
    for edge in structure.edges:
        incoming.setdefault(edge.child, []).append(edge)
    return {child: [e.parent for e in edges] for child, edges in incoming.items()
            if not any(np.max(achievements.get(e.name, 0.0)) > 0 for e in edges)}  # fmt: skip


def _play(player, plan, seed: int, steps: int, stochastic: bool, render: bool, terms: bool = False) -> Played:
    """Play one episode of one robot from the start pose of `seed`; frames only if `render`, skill terms if `terms`.

    A robot that stagnates is reset in place and plays on to the episode's end, as training's vector env does, so
    its best rewards are over the same window as episodes.csv's.
    """
    from repro.envs.icub_env import ICubDevelopEnv
    from repro.rewards.poses import pose_names
    from repro.rewards.skills import skill_terms

    torch.manual_seed(seed)  # sampled actions replay with the same seed, rendered or not
    env = ICubDevelopEnv(plan.env, reward=make_reward(plan.reward), render_mode="rgb_array" if render else None)
    passing_scores = plan.passing_scores  # the run's own structure's, as `passed` in results
    obs, _ = env.reset(seed=seed)
    played = Played(seed, {}, {s: 0.0 for s in passing_scores}, [], [])
    if render:
        frame = env.render()
        played.frames.append(frame[::GIF_SHRINK, ::GIF_SHRINK])
        played.moments.append(("start", 0, frame))
    quarters = {steps * k // 4: f"{25 * k}% of the episode" for k in range(1, 5)} if render else {}
    for step in range(1, steps + 1):
        with torch.no_grad():
            action = player.get_action(torch.from_numpy(obs[None]), is_deterministic=not stochastic)
        obs, _, terminated, truncated, info = env.step(np.clip(action.numpy().reshape(-1), -1, 1))
        rewards = info.get("skill_rewards", {})
        improved = [s for s, value in rewards.items() if float(value) > played.best.get(s, -1.0)]
        for skill in improved:
            played.best[skill] = float(rewards[skill])
        if terms and improved:
            of_state = skill_terms(env.state, plan.reward.rewards)
            played.terms.update({s: {t: float(v[0]) for t, v in of_state[s].items()} for s in improved})
        if terms:
            played.final_pose = pose_names(env.state)[0]
            if step > steps // 2:
                played.poses[played.final_pose] = played.poses.get(played.final_pose, 0) + 1
        newly = [s for s, r in rewards.items() if s not in played.passes and r >= passing_scores[s]]
        waiting = locked_skills(plan.reward, info.get("achievements", {})) if newly else {}
        for skill in newly:
            played.passes[skill] = step
        played.locked.update(skill for skill in newly if skill in waiting)
        if render and (newly or step % GIF_EVERY == 0 or step in quarters):
            frame = env.render()
            played.frames.append(frame[::GIF_SHRINK, ::GIF_SHRINK])  # the GIF at a size a README can carry
            for skill in newly:
                label = f"{skill}'s score, before {' or '.join(waiting[skill])} passed" if skill in waiting else skill
                played.moments.append((label, step, frame))
            if step in quarters:  # the motion between passes, and all there is when nothing passes
                played.moments.append((quarters[step], step, frame))
        if truncated:
            break
        if terminated:  # stagnant (or blown up): a fresh start pose from the robot's own generator, as in training
            played.restarts.append(step)
            obs, _ = env.reset()
            if render and len(played.restarts) == 1:  # one frame: a robot may stall every few seconds
                played.moments.append(("restarted after standing still", step, env.render()))
    env.close()
    return played


def _load(checkpoint: Path, experiment: Experiment, preset: Preset, seed: int):
    """(player, plan) of a checkpoint played in `experiment`'s environment at `preset`."""
    from repro.experiments.runs import quiet_output

    check_checkpoint(checkpoint)
    # PyBullet prints its build time when it loads, rl_games the network it builds and the file it reads.
    with quiet_output(Path(os.devnull)):
        from repro.experiments.evaluation import load_policy
        from repro.experiments.plan import RunPlan

        plan = RunPlan(experiment, preset, seed)
        try:
            return load_policy(plan, checkpoint), plan
        except RuntimeError as error:  # load_state_dict: the weights do not fit the preset's network
            reason = str(error).strip().splitlines()[0]
            raise CheckpointError(f"{checkpoint} does not fit the network of preset {preset.name!r} (pass the "
                                  f"--preset it was trained at): {reason}") from None  # fmt: skip


def render_policy(checkpoint: Path, experiment: Experiment, preset: Preset, out_dir: Path,
                  steps: int | None = None, seed: int = 0, stochastic: bool = False,
                  best_of: int = 1) -> list[Path]:  # fmt: skip
    """Play `checkpoint` for one robot in `experiment`'s environment; write `learned_actions.png` (the start, the
    first pass of each skill and every quarter of the episode) and `.gif`.

    The policy's mean action by default; `stochastic` samples actions as during training. With `best_of` N, the
    robots of seeds `seed` .. `seed + N - 1` are played first without rendering, and the one that got furthest
    (most skills passed once unlocked, then the largest sum of best rewards) is replayed and drawn: the same
    episode, since a seed fixes its start pose and its action noise. A skill whose raw score passes before any of
    its parents has is drawn under that name ("crawl's score, before kneel passed"), not as the skill.
    """
    import imageio.v3 as iio
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    player, plan = _load(checkpoint, experiment, preset, seed)
    steps = steps or plan.episode_steps
    seeds = range(seed, seed + best_of)
    chosen = seed
    if best_of > 1:
        chosen = max((_play(player, plan, s, steps, stochastic, render=False) for s in seeds),
                     key=lambda played: played.score).seed  # fmt: skip
    played = _play(player, plan, chosen, steps, stochastic, render=True)

    out_dir.mkdir(parents=True, exist_ok=True)
    strip = out_dir / "learned_actions.png"
    moments = sorted(played.moments, key=lambda moment: moment[1])
    columns = min(STRIP_COLUMNS, len(moments))
    rows = -(-len(moments) // columns)
    figure, axes = plt.subplots(rows, columns, figsize=(4.0 * columns, 3.3 * rows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, (label, step, frame) in zip(axes.flat, moments, strict=False):
        ax.imshow(frame)
        ax.set_title(f"{label.replace('_', ' ')}\nstep {step} ({step / 60:.1f} s)", fontsize=10)
    missing = [s for s in plan.passing_scores if s not in played.passes]
    note = f"; not reached: {', '.join(missing)}" if missing else ""
    actions = "sampled actions" if stochastic else "mean actions"
    trained = f"{checkpoint.parent.parent.name}/{checkpoint.name}"  # <preset>-seed<S>/episode<K>.pth
    robot = f"the robot of seed {chosen}" + (f", the furthest of {best_of} (seeds {seeds[0]}-{seeds[-1]})"
                                             if best_of > 1 else "")  # fmt: skip
    figure.suptitle(f"{experiment.name}, checkpoint {trained}, {robot}, {actions}: each quarter of the "
                    f"episode and the first pass of each skill{note}", fontsize=10)  # fmt: skip
    figure.savefig(strip, dpi=100, bbox_inches="tight")
    plt.close(figure)
    gif = out_dir / "learned_actions.gif"
    iio.imwrite(gif, np.stack(played.frames), duration=1000 / GIF_FPS, loop=0)
    return [strip, gif]


def inspect_policy(checkpoint: Path, experiment: Experiment, preset: Preset, robots: int = 8, seed: int = 0,
                   steps: int | None = None, stochastic: bool = True, log: Callable[[str], None] | None = None,
                   record_in: Path | None = None) -> str:  # fmt: skip
    """Which condition of each skill holds in the states a checkpoint's robots reach (Markdown).

    The robots of seeds `seed` .. `seed + robots - 1` each play one episode (sampled actions, as in training, by
    default); at each robot's best step for a skill, that skill's terms (`repro.rewards.skills.SKILL_TERMS_OF`) are
    read. The table gives, per skill, the median best reward, how many robots pass, and the median of each term
    there: the lowest term is what keeps the skill from passing. A second table says where the robots are: the
    share of robot-steps in each named pose in the episode's second half, and how many robots end in each. A last
    line counts the restarts of robots that stood still (reset in place, as in training). With `record_in` (the
    checkpoint's own run folder) the poses of a whole episode are also written to its poses.csv
    (`repro.results.record_poses`), where the claims table reads them.
    """
    from repro.rewards.poses import POSE_NAMES

    player, plan = _load(checkpoint, experiment, preset, seed)
    steps = steps or plan.episode_steps
    played = []
    for s in range(seed, seed + robots):
        played.append(_play(player, plan, s, steps, stochastic, render=False, terms=True))
        if log:
            passed = ", ".join(played[-1].passes) or "nothing"
            restarted = f", restarted {len(played[-1].restarts)} times" if played[-1].restarts else ""
            log(f"robot {len(played)}/{robots} (seed {s}): passed {passed}{restarted}")
    lines = ["| skill | median best | robots passing | terms at each robot's best step (median; lowest first) |",
             "|---|---|---|---|"]  # fmt: skip
    for skill, score in plan.passing_scores.items():
        best = float(np.median([p.best.get(skill, 0.0) for p in played]))
        passing = sum(skill in p.passes for p in played)
        names = played[0].terms.get(skill, {})
        medians = {t: float(np.median([p.terms[skill][t] for p in played if skill in p.terms])) for t in names}
        terms = ", ".join(f"{t} {v:.2f}" for t, v in sorted(medians.items(), key=lambda item: item[1]))
        lines.append(f"| {skill.replace('_', ' ')} | {best:.2f} (passes at {score:g}) | {passing}/{robots} | {terms} |")
    total = sum(sum(p.poses.values()) for p in played)
    lines += ["", "| pose | share of robot-steps in the episode's second half | robots ending in it |", "|---|---|---|"]
    for pose in POSE_NAMES:
        share = sum(p.poses.get(pose, 0) for p in played) / max(total, 1)
        ending = sum(p.final_pose == pose for p in played)
        if share or ending:
            lines.append(f"| {pose.replace('_', ' ')} | {share:.0%} | {ending}/{robots} |")
    if plan.env.stagnation_steps is not None:
        restarted, restarts = sum(bool(p.restarts) for p in played), sum(len(p.restarts) for p in played)
        lines += ["", f"Restarted after standing still for {plan.env.stagnation_steps} steps (reset in place, as in "
                      f"training): {restarted}/{robots} robots, {restarts} restarts in all."]  # fmt: skip
    mode = "sampled" if stochastic else "mean"
    if record_in is not None and steps != plan.episode_steps:  # the claims read the second half of an episode
        lines += ["", f"Poses not recorded: {steps} steps is not the run's episode of {plan.episode_steps}."]
    elif record_in is not None:
        key = parse_run_folder(record_in)
        rows = [{"experiment": key.experiment, "preset": key.preset, "seed": key.seed, "checkpoint": checkpoint.name,
                 "actions": mode, "robot_seed": p.seed, "pose": pose, "pose_steps": p.poses.get(pose, 0),
                 "final": p.final_pose == pose} for p in played for pose in POSE_NAMES]  # fmt: skip
        lines += ["", f"Poses recorded in {record_poses(record_in, rows)}."]
    title = f"{experiment.name}, checkpoint {checkpoint}, {robots} robots (seeds {seed}-{seed + robots - 1})"
    return "\n".join([f"{title}, {mode} actions, {steps} steps:", "", *lines, ""])
