"""Statistics the figures show, computed from results rows with pandas only (no drawing here).

Every function takes frames with the columns of `repro.results.EPISODE_COLUMNS` / `EPOCH_COLUMNS`, already
narrowed to what one figure shows (an experiment, a preset), and returns a small tidy frame; `untrained_floor`, which
every figure and table with a floor shares, picks its floor's rows from `Results` itself.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd

from repro.plots import floor_experiment
from repro.results import POSE_ORDER, QUARTILES, SKILL_ORDER, Results, RunKey, checkpoint_episode
from repro.rewards.skills import DEFAULT_REWARDS

# A skill counts as acquired in an episode when at least this fraction of robots passed it (the median robot).
MEDIAN_ROBOT_FRACTION = 0.5
# The stand-up is centred where the stand median first reaches this fraction of its maximum in the episode.
STANDUP_ONSET_FRACTION = 0.5
# Half-width of the magnified window as a fraction of the episode's epochs: the paper shows epochs 22-38 of the
# ~94 in an episode (3000 steps / 32 per epoch), i.e. 8 epochs either side.
STANDUP_HALF_WIDTH_FRACTION = 8 / 94
STANDUP_MIN_HALF_WIDTH = 2  # epochs
STANDUP_SKILL = "stand"


def _skill_sorted(frame: pd.DataFrame, by: list[str]) -> pd.DataFrame:
    rank = frame["skill"].map(SKILL_ORDER.index)
    order = ["_rank" if column == "skill" else column for column in by]
    return frame.assign(_rank=rank).sort_values(order, kind="stable").drop(columns="_rank")


def episode_quartiles(episodes: pd.DataFrame, value: str = "max_reward") -> pd.DataFrame:
    """Quartiles across robots of each skill's maximum reward per episode.

    Robots of every seed in `episodes` are pooled (they are independent samples of the same experiment).

    Args:
        episodes: episodes.csv rows.
        value: The column: `max_reward` (raw) or `max_gated` (rows where it is unknown, from old files, are left
            out).

    Returns:
        One row per (experiment, episode, skill): q1, median, q3 of `value` across robots and `robots`, the
        number of rows pooled; sorted by experiment, skill (in `SKILL_ORDER`) and episode.
    """
    keys = ["experiment", "episode", "skill"]
    episodes = episodes.loc[episodes[value].notna()]
    if episodes.empty:
        return pd.DataFrame(columns=[*keys, "q1", "median", "q3", "robots"])
    grouped = episodes.groupby(keys, sort=False)[value]
    out = grouped.quantile(list(QUARTILES)).unstack()
    out.columns = ["q1", "median", "q3"]
    out["robots"] = grouped.size()
    out = out.reset_index()
    return _skill_sorted(out, ["experiment", "skill", "episode"]).reset_index(drop=True)


def episode_summary(episodes: pd.DataFrame) -> pd.DataFrame:
    """`episode_quartiles` of the raw reward with `passing`: the fraction of robots passing, per (experiment, episode,
    skill)."""
    keys = ["experiment", "episode", "skill"]
    passing = episodes.groupby(keys)["passed"].mean().rename("passing").reset_index()
    return episode_quartiles(episodes).merge(passing, on=keys)


def episode_scores(episodes: pd.DataFrame) -> pd.Series:
    """Overall reward of each (seed, episode): the sum over skills of the median robot's maximum raw reward.

    The shaped total reward is not recorded (it depends on the reward structure); this sum of raw skill
    rewards is what "the episode with the highest overall reward" is chosen by.

    Returns:
        A Series indexed by (seed, episode).
    """
    if episodes.empty:
        return pd.Series(dtype=float, index=pd.MultiIndex.from_tuples([], names=["seed", "episode"]))
    medians = episodes.groupby(["seed", "episode", "skill"])["max_reward"].median()
    return medians.groupby(level=["seed", "episode"]).sum()


def best_episode(episodes: pd.DataFrame, epochs: pd.DataFrame | None = None) -> tuple[int, int] | None:
    """The (seed, episode) with the highest overall reward (`episode_scores`); ties go to the earliest.

    Args:
        episodes: episodes.csv rows of one experiment.
        epochs: If given, only episodes that also have epoch rows are candidates (a figure needs both).

    Returns:
        (seed, episode), or None when there is no candidate.
    """
    scores = episode_scores(episodes)
    if epochs is not None:
        have = pd.MultiIndex.from_frame(epochs[["seed", "episode"]].drop_duplicates())
        scores = scores[scores.index.isin(have)]
    if scores.empty:
        return None
    best = scores[scores == scores.max()].sort_index(level=["episode", "seed"], sort_remaining=False).index[0]
    return int(best[0]), int(best[1])


def last_episode(episodes: pd.DataFrame, epochs: pd.DataFrame | None = None) -> tuple[int, int] | None:
    """The latest complete episode (lowest seed on ties): the one played by the run's final policy.

    Args:
        episodes: episodes.csv rows of one experiment.
        epochs: If given, only episodes that also have epoch rows are candidates.

    Returns:
        (seed, episode), or None when there is no candidate.
    """
    pairs = episodes[["seed", "episode"]].drop_duplicates()
    if epochs is not None:
        pairs = pairs.merge(epochs[["seed", "episode"]].drop_duplicates(), on=["seed", "episode"])
    if pairs.empty:
        return None
    row = pairs.sort_values(["episode", "seed"], ascending=[False, True]).iloc[0]
    return int(row["seed"]), int(row["episode"])


def epoch_progression(epochs: pd.DataFrame, seed: int, episode: int) -> pd.DataFrame:
    """Per-epoch quartiles across robots within one episode of one run.

    Returns:
        Rows (epoch, skill, q1, median, q3, max) sorted by skill (in `SKILL_ORDER`) and epoch.
    """
    rows = epochs.loc[(epochs["seed"] == seed) & (epochs["episode"] == episode)]
    rows = rows[["epoch", "skill", "q1", "median", "q3", "max"]]
    return _skill_sorted(rows, ["skill", "epoch"]).reset_index(drop=True)


def standup_window(progression: pd.DataFrame) -> tuple[int, int]:
    """Epoch window (inclusive) of the magnified stand-up view, like the paper's epochs 22-38 of episode 53.

    Centred on the first epoch where the stand median reaches `STANDUP_ONSET_FRACTION` of its maximum in the
    episode. If the robots never stand, the most advanced skill whose median rises above zero is used instead;
    if none does, the whole episode is returned.

    Args:
        progression: Output of `epoch_progression`.

    Returns:
        (first_epoch, last_epoch), clipped to the epochs present.
    """
    if progression.empty:
        raise ValueError("standup_window needs at least one epoch row")
    first, last = int(progression["epoch"].min()), int(progression["epoch"].max())
    medians = progression.pivot(index="epoch", columns="skill", values="median").sort_index()
    candidates = [STANDUP_SKILL] + [s for s in reversed(SKILL_ORDER) if s != STANDUP_SKILL]
    for skill in candidates:
        if skill in medians and medians[skill].max() > 0:
            curve = medians[skill]
            centre = int(curve.index[np.argmax(curve.to_numpy() >= STANDUP_ONSET_FRACTION * curve.max())])
            break
    else:
        return first, last
    half = max(STANDUP_MIN_HALF_WIDTH, round(STANDUP_HALF_WIDTH_FRACTION * (last - first + 1)))
    return max(first, centre - half), min(last, centre + half)


def first_passing_episode(episodes: pd.DataFrame) -> pd.DataFrame:
    """First episode at which the median robot passes each skill, per experiment.

    A skill is passed in an episode when at least `MEDIAN_ROBOT_FRACTION` of the robots (all seeds pooled) have
    `passed` true; the passing scores themselves are the reward structure's and are read from `passed`, never
    recomputed here.

    Returns:
        A frame indexed by skill (in `SKILL_ORDER`), one column per experiment, nullable integers (NA: never).
    """
    experiments = list(dict.fromkeys(episodes["experiment"]))
    table = pd.DataFrame(index=pd.Index(SKILL_ORDER, name="skill"), columns=experiments, dtype="Int64")
    if episodes.empty:
        return table
    fraction = episodes.groupby(["experiment", "skill", "episode"])["passed"].mean()
    reached = fraction[fraction >= MEDIAN_ROBOT_FRACTION].reset_index()
    for (experiment, skill), rows in reached.groupby(["experiment", "skill"]):
        table.loc[skill, experiment] = int(rows["episode"].min())
    return table


def floor_levels(rows: pd.DataFrame, value: str) -> pd.Series:
    """The untrained floor of each skill: the median of `value` over every row (robots, episodes, seeds pooled).

    Args:
        rows: episodes.csv rows (`value` = `max_reward`, `max_gated` or `passed`, whose median is then a
            mean: the pass fraction) or epochs.csv rows (`value` = `median`) of the untrained experiment.

    Returns:
        A Series indexed by skill (in `SKILL_ORDER`, skills with a known value only).
    """
    if value == "passed":
        levels = rows.groupby("skill")["passed"].mean()
    else:
        levels = rows.loc[rows[value].notna()].groupby("skill")[value].median()
    return levels.reindex([s for s in SKILL_ORDER if s in levels.index])


def untrained_floor(results: Results, experiment: str) -> dict[str, pd.Series] | None:
    """The levels of `experiment`'s floor (`repro.plots.floor_experiment`: `untrained`, or `untrained-no-clamp` for
    `no-clamp`) at the presets `experiment` has runs at, or None (no such run, or `experiment` is a floor itself).

    Returns:
        Series by skill, named after the floor's experiment, for `max_reward`, `max_gated` and `passed` (episode
        rows) and `median` (epoch rows).
    """
    presets = {k.preset for k in results.runs if k.experiment == experiment}
    name = floor_experiment(experiment)
    if name is None or not presets:
        return None
    floor = results.select(experiment=name)
    episodes = floor.episodes.loc[floor.episodes["preset"].isin(presets)]
    epochs = floor.epochs.loc[floor.epochs["preset"].isin(presets)]
    if episodes.empty and epochs.empty:
        return None
    levels = {v: floor_levels(episodes, v) for v in ("max_reward", "max_gated", "passed")}
    levels["median"] = floor_levels(epochs, "median")
    return {v: series.rename(name) for v, series in levels.items()}


def pass_fractions(episodes: pd.DataFrame) -> pd.DataFrame:
    """Fraction of robots (seeds pooled) whose `passed` is true, per experiment, episode and skill.

    Returns:
        Rows (experiment, episode, skill, fraction, robots), sorted by experiment, skill and episode.
    """
    keys = ["experiment", "episode", "skill"]
    if episodes.empty:
        return pd.DataFrame(columns=[*keys, "fraction", "robots"])
    grouped = episodes.groupby(keys, sort=False)["passed"]
    out = pd.DataFrame({"fraction": grouped.mean(), "robots": grouped.size()}).reset_index()
    return _skill_sorted(out, ["experiment", "skill", "episode"]).reset_index(drop=True)


def success_table(episodes: pd.DataFrame) -> pd.DataFrame:
    """Success rate and time to pass of each skill in each run's last complete episode (its final policy).

    Args:
        episodes: episodes.csv rows of one preset; each seed's last episode is used, robots of all seeds pooled.

    Returns:
        Rows indexed by (experiment, skill): `robots`, `passed` (robots that passed), `fraction`, and
        `median_step`, the median first pass step (control steps into the episode) of the robots that passed
        (NaN when none did, or when the files predate `first_pass_step`), and `known_steps`, how many passing
        robots have a recorded step.
    """
    columns = ["robots", "passed", "fraction", "median_step", "known_steps"]
    if episodes.empty:
        return pd.DataFrame(columns=columns, index=pd.MultiIndex.from_tuples([], names=["experiment", "skill"]))
    last = episodes.groupby(["experiment", "seed"])["episode"].transform("max")
    rows = episodes.loc[episodes["episode"] == last]
    grouped = rows.groupby(["experiment", "skill"], sort=False)
    steps = rows.loc[rows["passed"] & rows["first_pass_step"].notna()]
    steps = steps.assign(first_pass_step=steps["first_pass_step"].astype(float))
    by_steps = steps.groupby(["experiment", "skill"])["first_pass_step"]
    out = pd.DataFrame({"robots": grouped.size(), "passed": grouped["passed"].sum().astype(int)})
    out["fraction"] = out["passed"] / out["robots"]
    out["median_step"] = by_steps.median().reindex(out.index)
    out["known_steps"] = by_steps.size().reindex(out.index).fillna(0).astype(int)
    order = sorted(out.index, key=lambda key: (key[0], SKILL_ORDER.index(key[1])))
    return out.loc[order, columns]


def control_dt(meta: Mapping[str, Any]) -> float | None:
    """Seconds per control step recorded in a run.json (its simulation settings), or None when not found."""

    def find(value):
        if isinstance(value, Mapping):
            if "physics_dt" in value and "substeps" in value:
                return float(value["physics_dt"]) * int(value["substeps"])
            for item in value.values():
                found = find(item)
                if found is not None:
                    return found
        return None

    return find(meta.get("config"))


def deployment_ratio(reference: pd.DataFrame, deployed: pd.DataFrame) -> pd.DataFrame:
    """Ratio of the deployed median maximum reward to the reference (trained) one, per skill.

    Args:
        reference: episodes.csv rows of the trained policy the deployment started from.
        deployed: episodes.csv rows of the deployment test (every episode and robot pooled).

    Returns:
        Rows indexed by skill (in `SKILL_ORDER`, skills of either frame) with `reference` and `deployed` medians
        of `max_reward` and their `ratio` (NaN where the reference median is 0).
    """
    ref = reference.groupby("skill")["max_reward"].median()
    dep = deployed.groupby("skill")["max_reward"].median()
    skills = [s for s in SKILL_ORDER if s in ref.index or s in dep.index]
    out = pd.DataFrame({"reference": ref.reindex(skills), "deployed": dep.reindex(skills)})
    out.index.name = "skill"
    out["ratio"] = out["deployed"] / out["reference"].where(out["reference"] > 0)
    return out


def newest_poses(poses: pd.DataFrame) -> pd.DataFrame:
    """Where each run's robots are, from poses.csv rows (`repro.results.POSE_COLUMNS`): per (experiment, seed) its
    newest checkpoint inspected with sampled actions (as in training), one row per pose with `share` (of the robots'
    steps in the episode's second half), `ending` (robots whose last step is in it), `robots` and `episode` (the
    checkpoint's)."""
    rows = poses.loc[poses["actions"] == "sampled"]
    rows = rows.loc[rows["checkpoint"] == rows.groupby(["experiment", "seed"])["checkpoint"].transform("max")]
    out = rows.groupby(["experiment", "seed", "checkpoint", "pose"], as_index=False).agg(
        steps=("pose_steps", "sum"), ending=("final", "sum"), robots=("robot_seed", "nunique"))
    out["share"] = out["steps"] / out.groupby(["experiment", "seed"])["steps"].transform("sum").clip(lower=1)
    out["episode"] = checkpoint_episode(out["checkpoint"]).fillna(0).astype(int)
    return out


def pose_table(found: pd.DataFrame, value: str = "share") -> pd.DataFrame:
    """`newest_poses` rows as (experiment, seed) x every pose of `POSE_ORDER` (0 where a pose has no row)."""
    table = found.pivot_table(index=["experiment", "seed"], columns="pose", values=value, fill_value=0)
    return table.reindex(columns=list(POSE_ORDER), fill_value=0)


LEGACY_ROBOT = "icub-v2_7"  # runs whose run.json predates the robot choice used V2_7


def with_episodes(results: Results) -> dict[RunKey, dict[str, Any]]:
    """The runs of `results` with at least one complete episode: a seed still in its first episode shows no rows,
    so a figure's title does not count it."""
    recorded = set(results.episodes[["experiment", "preset", "seed"]].drop_duplicates().itertuples(index=False))
    return {key: meta for key, meta in results.runs.items() if (key.experiment, key.preset, key.seed) in recorded}


def skill_rewards(meta: Mapping[str, Any]) -> str:
    """The skill rewards' version a run trained on, from its run.json (a run recorded before versions: the default)."""
    reward = meta.get("config", {}).get("experiment", {}).get("reward")
    return reward.get("rewards", DEFAULT_REWARDS) if isinstance(reward, Mapping) else DEFAULT_REWARDS


def scale_label(runs: Mapping[RunKey, Mapping[str, Any]]) -> str:
    """One line stating preset, robots and seeds of some runs, e.g. `preset cpu, 64 robots, seed 0`.

    Presets other than `paper` are marked as such, so no figure passes for a paper-scale result; unfinished
    runs are marked too, and skill rewards other than the default are named.
    """
    if not runs:
        return "no runs"
    presets = sorted({k.preset for k in runs})
    robots = sorted({int(m["num_robots"]) for m in runs.values()})
    seeds = sorted({k.seed for k in runs})
    models = sorted({m.get("robot", LEGACY_ROBOT) for m in runs.values()})
    rewards = sorted({skill_rewards(m) for m in runs.values()})
    parts = [
        "preset " + "/".join(presets),
        "/".join(str(r) for r in robots) + (" robot" if robots == [1] else " robots") + " " + "/".join(models),
        ("seed " if len(seeds) == 1 else "seeds ") + ",".join(str(s) for s in seeds),
        *(["rewards " + "/".join(rewards)] if rewards != [DEFAULT_REWARDS] else []),
    ]
    label = ", ".join(parts)
    if presets != ["paper"]:
        label += " (not paper scale)"
    unfinished = sorted({m["status"] for m in runs.values()} - {"finished"})
    if unfinished:
        label += " [" + "/".join(unfinished) + "]"
    return label
