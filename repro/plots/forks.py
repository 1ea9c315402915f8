"""Forks beside their parent (`repro run --fork-from`): an A/B of changes tried from one trained policy.

For each run at the drawn preset that has forks, one figure (`forks_<experiment>_seed<S>.png`): each early skill's
median best raw reward per episode (first to third quartile shaded) for the parent over all its episodes and for
every fork from the episode it left the parent, with the untrained floor dashed; and a table
(`forks_<experiment>_seed<S>.md`) of the same medians and pass fractions over the episodes after the fork. A fork
is found by its run.json's `forked_from`, whose folder ends in the parent's `<experiment>/<preset>-seed<S>`.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

from repro.plots import SKILL_LABELS, floor_experiment, stats
from repro.plots.drawing import Job, Margins
from repro.results import Results, RunKey

FORK_SKILLS = ("roll_over", "kneel", "crouch", "crawl")  # the skills a stalled cpu-preset run is between
FORK_FILE = "forks_{experiment}_seed{seed}.png"
FORK_TABLE_FILE = "forks_{experiment}_seed{seed}.md"
PARENT_COLOUR = "0.15"
FORK_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")
BAND_ALPHA = 0.15
FLOOR_STYLE = {"linestyle": (0, (4, 2)), "linewidth": 1.0, "color": "0.5"}
FORK_MARGINS = Margins(top=0.51, bottom=0.60, hgap=0.0)  # inches, see drawing.Margins: constrained layout's


def forks_of(results: Results, parent: RunKey) -> dict[RunKey, int]:
    """The runs forked from `parent`, each with the episode it continued from, in name order."""
    found = {}
    for key, meta in results.runs.items():
        origin = meta.get("forked_from") or {}
        if Path(str(origin.get("run", ""))).as_posix().endswith(parent.folder()):
            found[key] = int(origin["episode"])
    return dict(sorted(found.items(), key=lambda item: item[0].folder()))


def parents_with_forks(results: Results, preset: str) -> list[RunKey]:
    """The runs at `preset` that have at least one fork."""
    return [key for key in sorted(results.runs, key=RunKey.folder) if key.preset == preset and forks_of(results, key)]


def fork_label(parent: RunKey, fork: RunKey) -> str:
    """What a fork changed, read from its name: the reward graph it added, the settings it appended."""
    changes = []
    if fork.experiment != parent.experiment:
        changes.append(f"reward {fork.experiment.removeprefix(parent.experiment + '-')}")
    settings = fork.preset.removeprefix(parent.preset)
    if settings.strip("-"):
        changes.append(settings.strip("-"))
    return ", ".join(changes) or fork.folder()


def _quartiles(results: Results, key: RunKey, first_episode: int = 0) -> pd.DataFrame:
    rows = results.select(experiment=key.experiment, preset=key.preset, seed=key.seed).episodes
    return stats.episode_summary(rows.loc[rows["episode"] >= first_episode])


def _floor(results: Results, parent: RunKey) -> pd.Series:
    """The parent's floor at the parent's own preset (results hold the forks' presets too)."""
    floor = stats.untrained_floor(results.select(preset=parent.preset), parent.experiment)
    return floor["max_reward"] if floor else pd.Series(dtype=float)


def fork_figure(results: Results, parent: RunKey) -> Figure:
    """The parent's and its forks' median best reward per episode, one panel per skill in `FORK_SKILLS`."""
    forks = forks_of(results, parent)
    floor = _floor(results, parent)
    figure = Figure(figsize=(3.2 * len(FORK_SKILLS), 3.4))
    axes = figure.subplots(1, len(FORK_SKILLS), sharey=True)
    curves = [(parent, 0, PARENT_COLOUR, f"parent {parent.folder()}")]
    curves += [(key, start, FORK_COLOURS[i % len(FORK_COLOURS)], f"fork at episode {start + 1}: "
                + fork_label(parent, key)) for i, (key, start) in enumerate(forks.items())]  # fmt: skip
    for ax, skill in zip(axes, FORK_SKILLS, strict=True):
        for key, start, colour, label in curves:
            rows = _quartiles(results, key, start)
            rows = rows.loc[rows["skill"] == skill]
            if rows.empty:  # a fork with no episode of its own yet
                continue
            x = rows["episode"] + 1  # episodes counted from 1, as the paper counts
            ax.fill_between(x, rows["q1"], rows["q3"], color=colour, alpha=BAND_ALPHA, linewidth=0)
            ax.plot(x, rows["median"], color=colour, label=label, marker="o", markersize=3)
        if skill in floor.index:
            ax.axhline(floor[skill], label=f"{floor_experiment(parent.experiment)} median (floor)", **FLOOR_STYLE)
        ax.set_title(SKILL_LABELS[skill])
        ax.set_xlabel("episode")
        ax.set_ylim(0, 1.02)
    axes[0].set_ylabel("best raw reward (median robot)")
    handles, labels = axes[0].get_legend_handles_labels()
    columns = min(len(labels), 3)
    figure.legend(handles, labels, loc="outside lower center", ncols=columns, fontsize="small")
    figure.suptitle(f"forks of {parent.folder()}: {stats.scale_label({parent: results.runs[parent]})}")
    return FORK_MARGINS.apply(figure, legend_rows=-(-len(labels) // columns))


def fork_markdown(results: Results, parent: RunKey) -> str:
    """Per run (the parent, then each fork) and skill: median best reward and pass fraction over the episodes after
    the earliest fork, side by side."""
    forks = forks_of(results, parent)
    start = min(forks.values())
    runs = [(f"parent `{parent.folder()}`", parent), *((f"`{fork_label(parent, k)}`", k) for k in forks)]
    lines = [f"Forks of `{parent.folder()}` from episode {start + 1} (episodes counted from 1): the median robot's "
             "best raw reward per episode, and the robots passing, over the episodes after the fork.", "",
             "| run | episodes | " + " | ".join(SKILL_LABELS[s] for s in FORK_SKILLS) + " |",
             "|---|---|" + "---|" * len(FORK_SKILLS)]  # fmt: skip
    for name, key in runs:
        rows = _quartiles(results, key, start)
        episodes = sorted(rows["episode"].unique())
        if not episodes:
            lines.append(f"| {name} | none yet |" + " |" * len(FORK_SKILLS))
            continue
        cells = []
        for skill in FORK_SKILLS:
            own = rows.loc[rows["skill"] == skill].sort_values("episode")
            medians = " ".join(f"{v:.2f}" for v in own["median"])
            cells.append(f"{medians} ({own['passing'].iloc[-1]:.0%} pass at the last)")
        lines.append(f"| {name} | {episodes[0] + 1}-{episodes[-1] + 1} | " + " | ".join(cells) + " |")
    floor = _floor(results, parent)
    if not floor.empty:
        levels = ", ".join(f"{SKILL_LABELS[s]} {floor[s]:.2f}" for s in FORK_SKILLS if s in floor.index)
        lines += ["", f"Untrained floor at `{parent.preset}` (median best reward): {levels}."]
    return "\n".join(lines) + "\n"


def fork_jobs(results: Results, preset: str) -> list[Job]:
    """The figure and the table of every run at `preset` with forks, each drawn from the parent, its forks and the
    parent's floor alone."""
    jobs = []
    for parent in parents_with_forks(results, preset):
        floor = floor_experiment(parent.experiment)
        runs = frozenset({parent, *forks_of(results, parent)}) | frozenset(
            k for k in results.runs if k.experiment == floor and k.preset == parent.preset)
        names = {"experiment": parent.experiment, "seed": parent.seed}
        what = f"`{parent.folder()}` and the runs forked from it, the median robot's best reward per episode"
        jobs.append(Job(FORK_FILE.format(**names), what, runs, partial(fork_figure, parent=parent)))
        jobs.append(Job(FORK_TABLE_FILE.format(**names), what, runs, partial(fork_markdown, parent=parent)))
    return jobs

