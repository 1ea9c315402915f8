"""Fixture runs written through RunWriter from seeded random rows (not numbers pretending to be a run)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from repro.results import SKILL_ORDER, RunWriter

FIXTURE_ROBOTS = 5
FIXTURE_EPISODES = 12
FIXTURE_EPOCHS = 9
FIXTURE_PASSING_SCORE = 0.5  # the fixture's own threshold for its `passed` flags
FIXTURE_EXPERIMENTS = ("full", "single", "linear", "no-cpg", "untrained", "deploy-full", "deploy-no-cpg",
                       "deploy-no-clamp")  # fmt: skip
FIXTURE_DEPLOY_EPISODES = 2
HUMP_FLOOR = 0.2  # fraction of the peak reward level at the first and last episodes


FIXTURE_EPISODE_STEPS = 64  # the window the fixture's first pass steps fall in


def fake_run(writer: RunWriter, rng: np.random.Generator, episodes: int, robots: int, epochs: int,
             diagnostics: bool = True) -> None:  # fmt: skip
    """Write one run: per-robot epoch means are random, episode maxima and epoch quartiles derive from them."""
    writer.write_run(
        {
            "status": "running",
            "num_robots": robots,
            "config": {"fixture": True},
            "git_commit": None,
            "versions": {},
            "machine": "test",
            "wall_time": None,
            "steps_per_second": None,
        }
    )
    # Skills later in the order rise later and lower, like a curriculum, so windows and orders are non-trivial.
    ceiling = np.linspace(1.0, 0.4, len(SKILL_ORDER))
    step = 0
    for episode in range(episodes):
        # Rewards rise then fall again, so the best episode is not simply the last one.
        progress = HUMP_FLOOR + (1 - HUMP_FLOOR) * np.sin(np.pi * (episode + 0.5) / episodes)
        means = rng.uniform(0, 1, size=(epochs, robots, len(SKILL_ORDER))) * ceiling * progress
        epoch_rows = []
        for epoch in range(epochs):
            for k, skill in enumerate(SKILL_ORDER):
                values = means[epoch, :, k]
                q1, median, q3 = np.quantile(values, [0.25, 0.5, 0.75])
                epoch_rows.append(
                    {
                        "episode": episode,
                        "epoch": epoch,
                        "skill": skill,
                        "q1": q1,
                        "median": median,
                        "q3": q3,
                        "max": values.max(),
                    }
                )
        writer.append_epochs(epoch_rows)
        step += epochs * robots
        maxima = means.max(axis=0) * rng.uniform(1.0, 1.2, size=(robots, len(SKILL_ORDER)))
        maxima = np.minimum(maxima, 1.0)
        passed = maxima.ravel() >= FIXTURE_PASSING_SCORE
        # Gated maxima below the raw ones (a child earns only after its parent passed); pass steps in the window.
        gated = maxima.ravel() * rng.uniform(0.0, 1.0, size=maxima.size)
        first = pd.Series(rng.integers(1, FIXTURE_EPISODE_STEPS + 1, size=maxima.size), dtype="Int64")
        writer.append_episodes(
            pd.DataFrame(
                {
                    "episode": episode,
                    "robot": np.repeat(np.arange(robots), len(SKILL_ORDER)),
                    "skill": np.tile(SKILL_ORDER, robots),
                    "max_reward": maxima.ravel(),
                    "passed": passed,
                    "global_step": step,
                    "max_gated": gated,
                    "first_pass_step": first.where(passed, pd.NA),
                }
            )
        )
        if diagnostics:
            writer.append_diagnostics(
                [
                    {"update": episode * epochs + epoch + 1, "episode": episode, "epoch": epoch,
                     "global_step": (episode * epochs + epoch + 1) * robots, "lr_start": 5e-3 / (1 + episode),
                     "lr_end": 5e-3 / (1.5 + episode), "kl": rng.uniform(0, 0.02), "action_std": 1 - 0.01 * episode,
                     "entropy": 45.0 - 0.1 * episode, "actor_loss": rng.normal(0, 0.05),
                     "value_loss": rng.uniform(0.01, 1.0), "clip_fraction": rng.uniform(0, 0.5),
                     "explained_variance": rng.uniform(-1, 1)}
                    for epoch in range(epochs)
                ]
            )  # fmt: skip
    writer.update_run(status="finished", wall_time=1.0, steps_per_second=float(step))


def write_level_run(root, experiment: str, preset: str, episodes, reward, seed: int = 0, robots: int = 4,
                    spread: float = 0.0, passing_robots: int = 0, forked_from=None, config=None) -> None:  # fmt: skip
    """A run whose robot r reaches `reward(episode) + spread * r` in every skill; the first `passing_robots` pass
    roll-over (at step 10), no other skill. `config`: run.json's (default empty)."""
    writer = RunWriter(root, experiment, preset, seed)
    meta = {"status": "running", "num_robots": robots, "episodes": len(episodes), "config": config or {},
            "git_commit": None,
            "versions": {}, "machine": "test", "wall_time": None, "steps_per_second": None}  # fmt: skip
    if forked_from:
        meta["forked_from"] = forked_from
    writer.write_run(meta)
    rows = []
    for e in episodes:
        for r in range(robots):
            for skill in SKILL_ORDER:
                passed = skill == "roll_over" and r < passing_robots
                rows.append({"episode": e, "robot": r, "skill": skill, "max_reward": reward(e) + spread * r,
                             "passed": passed, "global_step": 100 * (e + 1), "max_gated": 0.0,
                             "first_pass_step": 10 if passed else None})  # fmt: skip
    writer.append_episodes(rows)
