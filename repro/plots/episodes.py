"""One table per training run (`episodes_<experiment>_seed<S>.md`): each episode's median best raw reward per skill
and the robots passing, with the untrained floor as the last row; the per-run tables the README quotes."""

from __future__ import annotations

from repro.plots import SKILL_LABELS, stats
from repro.results import SKILL_ORDER, Results, RunKey

EPISODE_TABLE_FILE = "episodes_{experiment}_seed{seed}.md"


def _cell(median: float, passing: float, always: bool = False) -> str:
    """`0.42`, or `0.42 (9%)` when some robot passed (or `always`, for the floor)."""
    return f"{median:.2f} ({passing:.0%})" if passing > 0 or always else f"{median:.2f}"


def _floor_row(results: Results, key: RunKey) -> str | None:
    floor = stats.untrained_floor(results.select(preset=key.preset), key.experiment)
    if floor is None or floor["max_reward"].empty:
        return None
    medians, passing = floor["max_reward"], floor["passed"]
    seeds = sorted({k.seed for k in results.runs if k.experiment == medians.name and k.preset == key.preset})
    label = f"{medians.name} ({'seed' if len(seeds) == 1 else 'seeds'} {', '.join(map(str, seeds))})"
    cells = [_cell(medians[s], passing[s], always=True) if s in medians.index else "-" for s in SKILL_ORDER]
    return f"| {label} | " + " | ".join(cells) + " |"


def episode_table_markdown(results: Results, key: RunKey) -> str:
    """The run's table: one row per complete episode (counted from 1), one column per skill, then the floor."""
    summary = stats.episode_summary(results.select(experiment=key.experiment, preset=key.preset,
                                                   seed=key.seed).episodes)  # fmt: skip
    by_episode = summary.set_index(["episode", "skill"])
    lines = ["| episode | " + " | ".join(SKILL_LABELS[s] for s in SKILL_ORDER) + " |",
             "|---:|" + "---:|" * len(SKILL_ORDER)]  # fmt: skip
    for episode in sorted(summary["episode"].unique()):
        cells = []
        for skill in SKILL_ORDER:
            row = by_episode.loc[(episode, skill)] if (episode, skill) in by_episode.index else None
            cells.append("-" if row is None else _cell(row["median"], row["passing"]))
        lines.append(f"| {int(episode) + 1} | " + " | ".join(cells) + " |")
    floor = _floor_row(results, key)
    if floor:
        lines.append(floor)
    scale = stats.scale_label({key: results.runs[key]})
    return "\n".join([
        f"# `{key.experiment}` seed {key.seed}: the median robot's best raw reward per episode",
        "",
        f"{scale}. Episodes counted from 1. In brackets, the robots passing the skill's passing score (the run's own "
        "reward structure), shown where any robot passes; the last row is the untrained floor at the same preset "
        "(robots, episodes and seeds pooled).",
        "",
        *lines,
        "",
    ])  # fmt: skip


def episode_table_runs(results: Results, experiments: list[str]) -> list[RunKey]:
    """The runs of `experiments` in `results` that have a complete episode, in `experiments`' order then by seed."""
    found = results.episodes[["experiment", "preset", "seed"]].drop_duplicates().itertuples(index=False)
    keys = [RunKey(str(k.experiment), str(k.preset), int(k.seed)) for k in found if k.experiment in experiments]
    return sorted(keys, key=lambda k: (experiments.index(k.experiment), k.seed))


__all__ = ["EPISODE_TABLE_FILE", "episode_table_markdown", "episode_table_runs"]
