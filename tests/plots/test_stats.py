"""Statistics behind the figures, on small seeded frames checked against independent numpy computations."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from repro.plots import stats
from repro.results import SKILL_ORDER, RunKey


def episodes_frame(rng: np.random.Generator, experiments=("full",), seeds=(0,), episodes=4, robots=5) -> pd.DataFrame:
    """Seeded random episodes.csv-like rows."""
    rows = []
    for experiment in experiments:
        for seed in seeds:
            for episode in range(episodes):
                for robot in range(robots):
                    for skill in SKILL_ORDER:
                        reward = rng.uniform(0, 1)
                        rows.append(
                            {
                                "experiment": experiment,
                                "preset": "smoke",
                                "seed": seed,
                                "episode": episode,
                                "robot": robot,
                                "skill": skill,
                                "max_reward": reward,
                                "passed": bool(rng.uniform() < reward),
                                "global_step": episode,
                            }
                        )
    return pd.DataFrame(rows)


def progression_frame(curves: dict[str, list[float]]) -> pd.DataFrame:
    """epoch_progression-like rows whose medians follow the given curves (quartiles around them)."""
    rows = []
    for skill, medians in curves.items():
        for epoch, median in enumerate(medians):
            rows.append(
                {"epoch": epoch, "skill": skill, "q1": median * 0.9, "median": median, "q3": median, "max": median}
            )
    return pd.DataFrame(rows)


def test_episode_quartiles_pool_robots_and_seeds():
    """Quartiles per (episode, skill) equal numpy's over every robot of every seed."""
    frame = episodes_frame(np.random.default_rng(0), seeds=(0, 1), robots=4)
    got = stats.episode_quartiles(frame)
    assert len(got) == 4 * len(SKILL_ORDER)
    for _, row in got.iterrows():
        values = frame.loc[(frame["episode"] == row["episode"]) & (frame["skill"] == row["skill"]), "max_reward"]
        np.testing.assert_allclose([row["q1"], row["median"], row["q3"]], np.quantile(values, [0.25, 0.5, 0.75]))
        assert row["robots"] == 8
    assert list(dict.fromkeys(got["skill"])) == list(SKILL_ORDER)


def test_best_episode_is_highest_sum_of_skill_medians():
    """The best (seed, episode) maximises the sum over skills of the median robot's reward."""
    frame = episodes_frame(np.random.default_rng(1), seeds=(0, 3), episodes=6)
    scores = {
        (seed, episode): sum(np.median(g[g["skill"] == s]["max_reward"]) for s in SKILL_ORDER)
        for (seed, episode), g in frame.groupby(["seed", "episode"])
    }
    assert stats.best_episode(frame) == max(scores, key=scores.get)


def test_best_episode_needs_epoch_rows_and_prefers_earliest_tie():
    """Only episodes with epoch rows are candidates; equal scores go to the earliest episode."""
    frame = episodes_frame(np.random.default_rng(2), episodes=3)
    frame["max_reward"] = 0.5  # every episode ties
    epochs = pd.DataFrame({"seed": [0, 0], "episode": [1, 2]})
    assert stats.best_episode(frame) == (0, 0)
    assert stats.best_episode(frame, epochs) == (0, 1)
    assert stats.best_episode(frame, epochs.iloc[:0]) is None


def test_last_episode_prefers_latest_then_lowest_seed():
    """The last episode is the highest episode number present (in both frames), lowest seed on ties."""
    frame = episodes_frame(np.random.default_rng(3), seeds=(2, 5), episodes=3)
    assert stats.last_episode(frame) == (2, 2)
    assert stats.last_episode(frame, pd.DataFrame({"seed": [5, 2], "episode": [1, 0]})) == (5, 1)


def test_standup_window_centres_on_stand_onset():
    """The window is centred where the stand median first reaches half its maximum, clipped to the episode."""
    stand = [0.0] * 40 + [0.3] * 5 + [0.8] * 49  # onset (>= 0.4) at epoch 45, 94 epochs
    progression = progression_frame({"roll_over": [1.0] * 94, "stand": stand})
    assert stats.standup_window(progression) == (37, 53)
    early = progression_frame({"stand": [0.9] + [0.1] * 93})
    assert stats.standup_window(early) == (0, 8)


def test_standup_window_falls_back_to_most_advanced_skill():
    """Without standing, the most advanced skill that rises sets the window; with nothing, the whole episode."""
    progression = progression_frame({"roll_over": [0.0] * 10 + [1.0] * 20, "kneel": [0.0] * 20 + [0.6] * 10})
    assert stats.standup_window(progression) == (17, 23)
    flat = progression_frame({"roll_over": [0.0] * 12, "stand": [0.0] * 12})
    assert stats.standup_window(flat) == (0, 11)


def test_first_passing_episode_uses_half_the_robots():
    """A skill is acquired at the first episode where at least half the robots' passed flags are true."""
    frame = episodes_frame(np.random.default_rng(4), experiments=("full", "no-cpg"), episodes=6, robots=4)
    got = stats.first_passing_episode(frame)
    for experiment in ("full", "no-cpg"):
        for skill in SKILL_ORDER:
            rows = frame[(frame["experiment"] == experiment) & (frame["skill"] == skill)]
            share = rows.groupby("episode")["passed"].mean()
            passing = share.index[share.to_numpy() >= 0.5]
            want = int(passing.min()) if len(passing) else None
            value = got.loc[skill, experiment]
            assert (None if pd.isna(value) else int(value)) == want


def test_first_passing_episode_never():
    """A skill nobody passes is NA, and exactly half of the robots counts as passing."""
    frame = episodes_frame(np.random.default_rng(5), episodes=2, robots=2)
    frame["passed"] = False
    frame.loc[(frame["skill"] == "kneel") & (frame["episode"] == 1) & (frame["robot"] == 0), "passed"] = True
    got = stats.first_passing_episode(frame)
    assert got.loc["kneel", "full"] == 1
    assert pd.isna(got.loc["walk", "full"])


def test_deployment_ratio_of_medians():
    """The ratio is the deployed median over the reference median per skill, NaN where the reference is 0."""
    rng = np.random.default_rng(6)
    reference, deployed = episodes_frame(rng, episodes=1), episodes_frame(rng, episodes=3)
    reference.loc[reference["skill"] == "walk", "max_reward"] = 0.0
    got = stats.deployment_ratio(reference, deployed)
    for skill in SKILL_ORDER[:-1]:
        want = np.median(deployed[deployed["skill"] == skill]["max_reward"]) / np.median(
            reference[reference["skill"] == skill]["max_reward"]
        )
        assert got.loc[skill, "ratio"] == pytest.approx(want)
    assert np.isnan(got.loc["walk", "ratio"])


def test_scale_label_states_preset_robots_and_scale():
    """The label names preset, robots, robot model and seeds, and flags non-paper presets and unfinished runs (a run
    that does not name its model predates the choice: V2_7)."""
    cpu = {RunKey("full", "cpu", 0): {"num_robots": 64, "status": "running"}}
    assert stats.scale_label(cpu) == "preset cpu, 64 robots icub-v2_7, seed 0 (not paper scale) [running]"
    finished_v3 = {"num_robots": 12288, "status": "finished", "robot": "icub-v3"}
    paper = {RunKey("full", "paper", s): finished_v3 for s in (0, 1)}
    assert stats.scale_label(paper) == "preset paper, 12288 robots icub-v3, seeds 0,1"


def with_pass_steps(frame: pd.DataFrame, rng: np.random.Generator) -> pd.DataFrame:
    """Add the gated and first-pass columns (steps only where passed)."""
    steps = pd.Series(rng.integers(1, 100, len(frame)), index=frame.index, dtype="Int64")
    return frame.assign(max_gated=frame["max_reward"] * 0.5, first_pass_step=steps.where(frame["passed"], pd.NA))


def test_floor_levels_pool_every_row():
    """The floor is the median over all robots and episodes; for `passed` it is the pass fraction."""
    frame = with_pass_steps(episodes_frame(np.random.default_rng(7), episodes=3), np.random.default_rng(8))
    frame.loc[frame.index[:3], "max_gated"] = np.nan  # unknown values are left out, not counted as zero
    for value in ("max_reward", "max_gated"):
        got = stats.floor_levels(frame, value)
        assert list(got.index) == list(SKILL_ORDER)
        for skill in SKILL_ORDER:
            assert got[skill] == pytest.approx(np.nanmedian(frame.loc[frame["skill"] == skill, value]))
    passed = stats.floor_levels(frame, "passed")
    assert passed["kneel"] == pytest.approx(frame.loc[frame["skill"] == "kneel", "passed"].mean())


def test_pass_fractions_per_episode():
    """The pass fraction of an episode is the share of robots (seeds pooled) with passed true."""
    frame = episodes_frame(np.random.default_rng(9), seeds=(0, 1), episodes=3, robots=4)
    got = stats.pass_fractions(frame).set_index(["experiment", "episode", "skill"])
    for (episode, skill), rows in frame.groupby(["episode", "skill"]):
        assert got.loc[("full", episode, skill), "fraction"] == pytest.approx(rows["passed"].mean())
        assert got.loc[("full", episode, skill), "robots"] == 8


def test_success_table_uses_each_seeds_last_episode():
    """Success is counted in each seed's last episode; the time is the median first pass step of the passers."""
    rng = np.random.default_rng(10)
    frame = with_pass_steps(episodes_frame(rng, seeds=(0, 1), episodes=4, robots=5), rng)
    frame = frame.loc[~((frame["seed"] == 1) & (frame["episode"] == 3))]  # seed 1 stopped an episode earlier
    got = stats.success_table(frame)
    for skill in SKILL_ORDER:
        last = frame.loc[(frame["skill"] == skill) & (frame["episode"] == frame["seed"].map({0: 3, 1: 2}))]
        row = got.loc[("full", skill)]
        assert (row["robots"], row["passed"]) == (10, int(last["passed"].sum()))
        assert row["fraction"] == pytest.approx(last["passed"].mean())
        steps = last.loc[last["passed"], "first_pass_step"].astype(float)
        assert (np.isnan(row["median_step"]) and steps.empty) or row["median_step"] == steps.median()


def test_control_dt_from_run_json():
    """The control step is found wherever run.json's config holds the simulation settings."""
    meta = {"config": {"rl_games": {"config": {"env_config": {"env_config": {"simulation": {
        "physics_dt": 1 / 120, "substeps": 2}}}}}}}  # fmt: skip
    assert stats.control_dt(meta) == pytest.approx(1 / 60)
    assert stats.control_dt({"config": {"fixture": True}}) is None
