"""The paper's figures, redrawn from results/ alone (`repro figures`, `make figures`).

Drawing functions take `(data, ax=None)` and return the Axes; figure builders return a matplotlib `Figure`
(made without pyplot, so no GUI backend is touched: PNGs are written by Agg), laid out by `drawing.Margins`;
`figure_jobs` lists every figure and table of a pass, and `main` draws those whose inputs changed, under stable file
names (`repro.plots.drawing`). Statistics come from `repro.plots.stats`.
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from repro.plots import (
    DEPLOY_CONTROL,
    DEPLOYMENT_EXPERIMENTS,
    EXPERIMENT_COLOURS,
    EXPERIMENT_TITLES,
    PRESET_PREFERENCE,
    REFERENCE_EXPERIMENT,
    SKILL_COLOURS,
    SKILL_LABELS,
    STRUCTURE_ABLATIONS,
    TRAINING_EXPERIMENTS,
    UNTRAINED_EXPERIMENTS,
    drawable_preset,
    floor_experiment,
    rewards_of,
    stats,
)
from repro.plots.claims import claims_markdown
from repro.plots.drawing import (
    Job,
    Margins,
    categorical,
    code_digest,
    draw_jobs,
    job_digest,
    pass_digest,
    read_manifest,
    run_digests,
    write_gallery,
    write_manifest,
)
from repro.plots.episodes import EPISODE_TABLE_FILE, episode_table_markdown, episode_table_runs
from repro.plots.forks import fork_jobs
from repro.results import (
    POSE_ORDER,
    SKILL_ORDER,
    UNLABELLED_PHYSICS,
    Results,
    ResultsError,
    RunKey,
    load_results,
    preset_base,
    split_physics,
)
from repro.robot.clamp import clamp_coefficient

# Presets in the order figures prefer them when results hold several (the largest-scale one first).
FIRST_EPISODES = 10  # panel (c) shows the first 10 episodes, as the paper does
FIRST_SHOWN = 1  # episodes are shown counted from 1, as the paper and the tables count (episodes.csv: from 0)
BAND_ALPHA = 0.25
REWARD_LIMITS = (0.0, 1.02)  # raw skill rewards are in [0, 1]
DPI = 120
PANEL_SIZE = (5.0, 3.6)  # inches per panel
MARKER_MAX_POINTS = 30  # mark the points of short curves so a one-episode run is still visible

# The paper's numbers. Skill acquisition: "roll over in only two episodes, kneel in four, crouch and crawl in
# five, stand in ten, and refine its walking skill during episodes 15 to 53".
PAPER_ACQUISITION = {
    "roll_over": "2",
    "kneel": "4",
    "crouch": "5",
    "crawl": "5",
    "stand": "10",
    "walk": "15-53 (refined)",
}
PAPER_EPISODES = 53
PAPER_ROBOT_STEPS_PER_EPISODE = "about 37,500,000 (2e9 over 53.3)"  # the paper's 2e9 steps, 5000 epochs of 32
# A scale point's label (`repro run --robots N`), last in a campaign's name
ROBOTS_LABEL = re.compile(r"-robots(?P<robots>\d+)$")
# Deployment without clamping "reached only 90% of the original reward for walking and 83% for standing".
PAPER_DEPLOY_RATIOS = {"deploy-no-clamp": {"walk": 0.90, "stand": 0.83}}

TRAINING_FILE = "training_{experiment}.png"
ABLATION_FILE = "ablation_structures.png"
AGAINST_FULL_FILE = "against_full_{experiment}.png"
BEFORE_AFTER_FILE = "before_after_{experiment}_{preset}.png"
BEFORE_AFTER_TABLE = "before_after_{experiment}_{preset}.md"
CAMPAIGNS_TABLE = "campaigns.md"
DEPLOYMENT_FILE = "deployment.png"
ACQUISITION_FILE = "skill_acquisition.md"
SUCCESS_FILE = "success_rates.md"
PASS_TIMES_FILE = "pass_times.md"
CLAIMS_FILE = "claims.md"
POSES_FILE = "poses.md"
DIAGNOSTICS_FILE = "diagnostics_{experiment}_seed{seed}.png"
RENDER_FILE = "learned_actions.png"  # `repro render`'s filmstrip (repro.experiments.rendering), shown in the gallery

UNTRAINED = floor_experiment(REFERENCE_EXPERIMENT)  # the method's floor: the initial policy played with no updates
TRAINING = (*TRAINING_EXPERIMENTS, *UNTRAINED_EXPERIMENTS)  # the registry's order: legends and tables read the same
DEPLOYMENTS = (DEPLOY_CONTROL, *DEPLOYMENT_EXPERIMENTS)
FLOOR_STYLE = {"linestyle": (0, (4, 2)), "linewidth": 1.1, "alpha": 0.9}
FLOOR_LABEL = "{floor} median (floor)"  # the floor's experiment, e.g. untrained
BEFORE_AFTER_COLOURS = ("#000000", "#d62728")  # before, after
TITLE_LINE_INCHES = 0.29  # a suptitle line at the default font, with its share of the padding
MEDIAN_ROBOT = 0.5  # above this fraction passing, the median robot passes


# Each kind of figure's layout (inches; see drawing.Margins): what constrained layout gave them.
TRAINING_MARGINS = Margins(top=0.95, bottom=0.80, hgap=0.73)
COMPARISON_MARGINS = Margins(top=0.75, bottom=0.80, hgap=0.38)
DEPLOYMENT_MARGINS = Margins(top=0.91, bottom=0.61, hgap=0.73)
DIAGNOSTICS_MARGINS = Margins(top=0.73, bottom=0.48, hgap=0.36)


def _axes(ax: Axes | None) -> Axes:
    return ax if ax is not None else Figure(figsize=PANEL_SIZE, layout="constrained").add_subplot()


def _no_data(ax: Axes, message: str) -> Axes:
    ax.text(0.5, 0.5, message, transform=ax.transAxes, ha="center", va="center", color="0.4")
    return ax


def _floor(ax: Axes, levels: pd.Series | None) -> None:
    """The untrained floor: one dashed horizontal line per skill (gid `floor:<skill>`) and one legend entry naming
    the floor's experiment (the Series' name, as `stats.untrained_floor` sets it; else `untrained`)."""
    if levels is None or levels.empty:
        return
    for skill, level in levels.items():
        ax.axhline(level, color=SKILL_COLOURS[skill], gid=f"floor:{skill}", label="_nolegend_", **FLOOR_STYLE)
    name = levels.name if levels.name in UNTRAINED_EXPERIMENTS else UNTRAINED
    ax.plot([], [], color="0.3", label=FLOOR_LABEL.format(floor=name), gid="floor", **FLOOR_STYLE)


def _curve(ax: Axes, x, rows: pd.DataFrame, colour: str, label: str, gid: str) -> None:
    """Median line with the first-to-third quartile band; gid tags both so tests and readers can find them."""
    marker = "o" if len(rows) <= MARKER_MAX_POINTS else None
    ax.fill_between(x, rows["q1"], rows["q3"], color=colour, alpha=BAND_ALPHA, linewidth=0, gid=gid)
    ax.plot(x, rows["median"], color=colour, label=label, gid=gid, marker=marker, markersize=3)


def plot_max_reward(data: pd.DataFrame, ax: Axes | None = None, episodes: tuple[int, int] | None = None,
                    floor: pd.Series | None = None, ylabel: str = "max raw skill reward",
                    empty: str = "no complete episode yet") -> Axes:  # fmt: skip
    """Each skill's maximum reward per episode: median across robots, first-to-third quartile shaded.

    Args:
        data: `stats.episode_quartiles` rows of one experiment (raw or gated).
        ax: Axes to draw on (a new one when None).
        episodes: Inclusive (first, last) episode window; all episodes when None.
        floor: The floor's level per skill (`stats.untrained_floor`; its name, the floor's experiment, is in the
            legend), drawn dashed; none when None.
        ylabel: The y-axis label (says raw or gated).
        empty: What the panel says without rows.

    Returns:
        The Axes.
    """
    return _skill_curves(data, ax, "episode", episodes, ylabel, empty, floor)


def plot_progression(data: pd.DataFrame, ax: Axes | None = None, epochs: tuple[int, int] | None = None,
                     floor: pd.Series | None = None) -> Axes:  # fmt: skip
    """Reward progression within one episode, per epoch: median across robots, quartiles shaded.

    Args:
        data: `stats.epoch_progression` rows (one episode of one run).
        ax: Axes to draw on (a new one when None).
        epochs: Inclusive (first, last) epoch window; all epochs when None.
        floor: The floor's typical epoch median per skill (`stats.untrained_floor`), drawn dashed; none when None.

    Returns:
        The Axes.
    """
    return _skill_curves(data, ax, "epoch", epochs, "epoch-mean raw skill reward", "no epoch rows", floor)


def plot_pass_fraction(data: pd.DataFrame, ax: Axes | None = None, floor: pd.Series | None = None) -> Axes:
    """Fraction of robots passing each skill per episode (the run's own passing scores), with the untrained floor.

    Args:
        data: `stats.pass_fractions` rows of one experiment.
        ax: Axes to draw on (a new one when None).
        floor: The floor's pass fraction per skill (`stats.untrained_floor`); none when None.

    Returns:
        The Axes.
    """
    ax = _axes(ax)
    for skill in SKILL_ORDER:
        rows = data.loc[data["skill"] == skill].sort_values("episode")
        if not rows.empty:
            marker = "o" if len(rows) <= MARKER_MAX_POINTS else None
            ax.plot(rows["episode"] + FIRST_SHOWN, rows["fraction"], color=SKILL_COLOURS[skill],
                    label=SKILL_LABELS[skill], gid=skill, marker=marker, markersize=3)  # fmt: skip
    if data.empty:
        _no_data(ax, "no complete episode yet")
    _floor(ax, floor)
    ax.set_ylim(-0.02, 1.02)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("episode")
    ax.set_ylabel("fraction of robots passing")
    return ax


def _skill_curves(data: pd.DataFrame, ax: Axes | None, x: str, window: tuple[int, int] | None, ylabel: str,
                  empty: str, floor: pd.Series | None = None) -> Axes:  # fmt: skip
    """One median line with a quartile band per skill against column `x`, optionally within an inclusive window."""
    ax = _axes(ax)
    if window is not None:
        data = data.loc[data[x].between(*window)]
    shift = FIRST_SHOWN if x == "episode" else 0
    for skill in SKILL_ORDER:
        rows = data.loc[data["skill"] == skill].sort_values(x)
        if not rows.empty:
            _curve(ax, rows[x].to_numpy() + shift, rows, SKILL_COLOURS[skill], SKILL_LABELS[skill], skill)
    if data.empty:
        _no_data(ax, empty)
    _floor(ax, floor)
    if window is not None:
        ax.set_xlim(window[0] + shift, window[1] + shift)
    top = float(data["q3"].max()) * 1.02 if not data.empty else 0.0  # gated sums over several edges may pass 1
    ax.set_ylim(REWARD_LIMITS[0], max(REWARD_LIMITS[1], top))
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel(x)
    ax.set_ylabel(ylabel)
    return ax


def plot_skill_comparison(data: pd.DataFrame, ax: Axes | None = None, skill: str = "walk") -> Axes:
    """One skill's maximum reward per episode for several experiments (median, quartiles shaded).

    Args:
        data: `stats.episode_quartiles` rows of several experiments.
        ax: Axes to draw on (a new one when None).
        skill: The skill to show.

    Returns:
        The Axes.
    """
    if skill not in SKILL_ORDER:
        raise ValueError(f"unknown skill {skill!r}; the skills are {list(SKILL_ORDER)}")
    ax = _axes(ax)
    rows = data.loc[data["skill"] == skill]
    for experiment in _experiment_order(rows["experiment"]):
        curve = rows.loc[rows["experiment"] == experiment].sort_values("episode")
        colour = EXPERIMENT_COLOURS.get(experiment, "0.5")
        _curve(ax, curve["episode"].to_numpy() + FIRST_SHOWN, curve, colour, experiment, experiment)
    if rows.empty:
        _no_data(ax, "no complete episode yet")
    ax.set_title(SKILL_LABELS[skill])
    ax.set_ylim(*REWARD_LIMITS)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("episode")
    ax.set_ylabel("max raw skill reward")
    return ax


def plot_deployment_ratio(data: Mapping[str, pd.DataFrame], ax: Axes | None = None) -> Axes:
    """Bars of the deployed-to-trained ratio of median maximum reward, per skill and deployment test.

    Args:
        data: `stats.deployment_ratio` frames by deployment experiment name.
        ax: Axes to draw on (a new one when None).

    Returns:
        The Axes. The paper's reported ratios are drawn as stars.
    """
    ax = _axes(ax)
    names = list(data)
    positions = np.arange(len(SKILL_ORDER), dtype=float)
    width = 0.8 / max(1, len(names))
    for i, name in enumerate(names):
        ratio = data[name]["ratio"].reindex(SKILL_ORDER).to_numpy(dtype=float)
        offset = positions + (i - (len(names) - 1) / 2) * width
        ax.bar(offset, ratio, width, color=EXPERIMENT_COLOURS.get(name, "0.5"), label=name, gid=name)
        for x, value in zip(offset, ratio, strict=True):
            if not np.isfinite(value):
                ax.text(x, 0.02, "n/a", ha="center", va="bottom", fontsize=7, rotation=90, color="0.4")
        for skill, paper in PAPER_DEPLOY_RATIOS.get(name, {}).items():
            x = offset[SKILL_ORDER.index(skill)]
            ax.plot([x], [paper], marker="*", color="k", linestyle="none", markersize=9, gid=f"paper:{name}")
    if any(PAPER_DEPLOY_RATIOS.get(n) for n in names):
        ax.plot([], [], marker="*", color="k", linestyle="none", label="paper (no clamping)")
    ax.axhline(1.0, color="0.5", linewidth=0.8, linestyle="--")
    ax.set_xticks(positions, [SKILL_LABELS[s] for s in SKILL_ORDER])
    ax.set_ylabel("deployed / control\nmedian max reward")
    ax.legend(fontsize=8, loc="best")
    return ax


def _legend(fig: Figure, ax: Axes) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=len(handles), fontsize=9)


def training_figure(results: Results, experiment: str) -> Figure:
    """The paper's four-panel training figure for one experiment (e.g. Fig. training_all for `full`), and two more.

    (a) maximum raw reward per episode over all episodes; (b) reward progression within the best episode, per
    epoch; (c) (a) for the first 10 episodes; (d) (b) magnified around the stand-up; (e) maximum gated reward per
    episode (what each skill earned under the reward structure: advanced skills only once a preceding one passed, as the
    paper's curves show); (f) fraction of robots passing each skill per episode. Where the experiment's floor (an
    untrained control, `repro.plots.floor_experiment`: `untrained-no-clamp` for `no-clamp`, else `untrained`) has a
    run at the same preset, its median is drawn dashed in every panel: a skill is learned only above that floor.

    Args:
        results: Results of one preset (see `main`); other experiments are ignored.
        experiment: The experiment to draw.

    Returns:
        The figure.

    Raises:
        ResultsError: `results` has no rows for `experiment`.
    """
    data = results.select(experiment=experiment)
    if data.episodes.empty and data.epochs.empty:
        raise ResultsError(f"{results.root}: no rows for experiment {experiment!r} yet")
    floor = stats.untrained_floor(results, experiment) or {}
    quartiles = stats.episode_quartiles(data.episodes)
    gated = stats.episode_quartiles(data.episodes, "max_gated")
    chosen = stats.best_episode(data.episodes, data.epochs)
    in_progress = chosen is None and not data.epochs.empty
    if in_progress:  # no complete episode has epoch rows yet: show the episode being played
        chosen = stats.last_episode(data.epochs)

    fig = Figure(figsize=(2 * PANEL_SIZE[0], 3 * PANEL_SIZE[1] + 0.9))
    (ax_a, ax_b), (ax_c, ax_d), (ax_e, ax_f) = fig.subplots(3, 2)
    plot_max_reward(quartiles, ax_a, floor=floor.get("max_reward"))
    ax_a.set_title("(a) Maximum reward over all episodes")
    plot_max_reward(quartiles, ax_c, episodes=(0, FIRST_EPISODES - 1), floor=floor.get("max_reward"))
    ax_c.set_title(f"(c) Maximum reward, episodes {FIRST_SHOWN}-{FIRST_EPISODES - 1 + FIRST_SHOWN}")
    if chosen is None:
        for ax, name in ((ax_b, "(b)"), (ax_d, "(d)")):
            _no_data(ax, "no epoch rows")
            ax.set_title(f"{name} Reward progression")
    else:
        seed, episode = chosen
        progression = stats.epoch_progression(data.epochs, seed, episode)
        window = stats.standup_window(progression)
        which = "in progress" if in_progress else "best"
        plot_progression(progression, ax_b, floor=floor.get("median"))
        ax_b.set_title(f"(b) Within episode {episode + FIRST_SHOWN} ({which}, seed {seed}), per epoch")
        plot_progression(progression, ax_d, epochs=window, floor=floor.get("median"))
        ax_d.set_title(f"(d) Episode {episode + FIRST_SHOWN} magnified, epochs {window[0]}-{window[1]}")
    stale = sorted(k.seed for k in data.legacy_runs)
    missing = "not recorded: episodes.csv predates gated rewards" if stale else "no complete episode yet"
    plot_max_reward(gated, ax_e, floor=floor.get("max_gated"), ylabel="max gated skill reward", empty=missing)
    ax_e.set_title("(e) Maximum gated reward over all episodes")
    plot_pass_fraction(stats.pass_fractions(data.episodes), ax_f, floor=floor.get("passed"))
    ax_f.set_title("(f) Fraction of robots passing each skill")
    title = EXPERIMENT_TITLES.get(experiment, experiment)
    notes = ["shaded: first to third quartile"]
    if floor:
        notes.append(f"dashed: {FLOOR_LABEL.format(floor=floor_experiment(experiment))}")
    elif floor_experiment(experiment) is not None:
        notes.append(f"no {floor_experiment(experiment)} floor at this preset")
    if stale:
        notes.append(f"seed(s) {','.join(map(str, stale))}: old episodes.csv (no gated rewards, no pass steps)")
    shown = stats.with_episodes(data) or data.runs  # every run while none has a complete episode (in progress)
    notes += [f"seed {seed}: no complete episode yet" for seed in sorted(k.seed for k in set(data.runs) - set(shown))]
    fig.suptitle(f"Training {experiment}: {title}\n{stats.scale_label(shown)}\n{'; '.join(notes)}")
    _legend(fig, ax_a if not quartiles.empty else ax_b)
    return TRAINING_MARGINS.apply(fig)


def _skill_comparisons(quartiles: pd.DataFrame) -> tuple[Figure, list[Axes]]:
    """One `plot_skill_comparison` panel per skill, on shared axes."""
    fig = Figure(figsize=(3 * PANEL_SIZE[0] * 0.8, 2 * PANEL_SIZE[1] + 0.8))
    axes = list(fig.subplots(2, 3, sharex=True, sharey=True).ravel())
    for ax, skill in zip(axes, SKILL_ORDER, strict=True):
        plot_skill_comparison(quartiles, ax, skill=skill)
        ax.label_outer()
    return fig, axes


def ablation_figure(results: Results) -> Figure:
    """Reward-structure ablations (single, sum, linear, tree) against full, one panel per skill, shared axes.

    Args:
        results: Results of one preset.

    Returns:
        The figure.

    Raises:
        ResultsError: No structure ablation has complete episodes (`full` is drawn when present).
    """
    names = [n for n in (REFERENCE_EXPERIMENT, *STRUCTURE_ABLATIONS) if n in set(results.episodes["experiment"])]
    if not set(names) & set(STRUCTURE_ABLATIONS):
        raise ResultsError(f"{results.root}: no complete episodes for any of {list(STRUCTURE_ABLATIONS)}")
    quartiles = stats.episode_quartiles(results.episodes.loc[results.episodes["experiment"].isin(names)])
    fig, axes = _skill_comparisons(quartiles)
    runs = {k: v for k, v in stats.with_episodes(results).items() if k.experiment in names}
    robots = {n: _robots(results, n) for n in names}
    detail = "; " + ", ".join(f"{n} {r}" for n, r in robots.items()) if len(set(robots.values())) > 1 else ""
    fig.suptitle(
        f"Reward structures against the full graph reward: maximum reward per episode\n"
        f"{stats.scale_label(runs)}{detail}; shaded: first to third quartile"
    )
    _legend(fig, axes[0])
    return COMPARISON_MARGINS.apply(fig)


def against_full_figure(results: Results, name: str) -> Figure:
    """A user's own experiment (say, a custom reward graph) against full at the seeds both have: the before and
    after of a change, one panel per skill, shared axes.

    Raises:
        ResultsError: `name` and full have no seed in common with complete episodes.
    """
    episodes = results.episodes
    have = [set(episodes.loc[episodes["experiment"] == n, "seed"]) for n in (REFERENCE_EXPERIMENT, name)]
    common = sorted(have[0] & have[1])
    if not common:
        raise ResultsError(f"{results.root}: {name!r} and {REFERENCE_EXPERIMENT!r} have no seed in common with "
                           "complete episodes")  # fmt: skip
    rows = episodes.loc[episodes["experiment"].isin([REFERENCE_EXPERIMENT, name]) & episodes["seed"].isin(common)]
    quartiles = stats.episode_quartiles(rows)
    fig, axes = _skill_comparisons(quartiles)
    runs = {k: v for k, v in stats.with_episodes(results).items()
            if k.experiment in (REFERENCE_EXPERIMENT, name) and k.seed in common}  # fmt: skip
    seeds = ", ".join(map(str, common))
    fig.suptitle(f"{name} against {REFERENCE_EXPERIMENT}: maximum reward per episode, seed(s) {seeds} of both\n"
                 f"{stats.scale_label(runs)}; shaded: first to third quartile")  # fmt: skip
    _legend(fig, axes[0])
    return COMPARISON_MARGINS.apply(fig)


def before_after_figure(results: Results, before: tuple[str, str], after: tuple[str, str]) -> Figure:
    """A change that needs its own preset or rewards (say, `full-rewards_v2` at `cpu-physicsv2`) against the runs
    it replaces (`full` at `cpu`): per skill, the fraction of robots passing per episode, seeds pooled (thick) and
    each seed (thin), each side beside its own untrained floor (dashed). Fractions rather than rewards, because
    each side is judged by its own skill rewards, whose values do not compare across reward versions.

    Args:
        results: Runs of both sides and of their floors.
        before, after: (experiment, preset) of each side.

    Raises:
        ResultsError: A side has no complete episode.
    """
    fig = Figure(figsize=(3 * PANEL_SIZE[0] * 0.8, 2 * PANEL_SIZE[1] + 1.1))
    axes = list(fig.subplots(2, 3, sharex=True, sharey=True).ravel())
    labels = []
    for (experiment, preset), colour in zip((before, after), BEFORE_AFTER_COLOURS, strict=True):
        side = results.select(experiment=experiment, preset=preset)
        if side.episodes.empty:
            raise ResultsError(f"{results.root}: no complete episode of {experiment!r} at preset {preset!r}")
        label = f"{experiment} ({preset})"
        labels.append(f"{label}: {stats.scale_label(stats.with_episodes(side))}")
        pooled = stats.pass_fractions(side.episodes)
        seeds = {seed: stats.pass_fractions(rows) for seed, rows in side.episodes.groupby("seed")}
        floor_name = floor_experiment(experiment)
        floor = results.select(experiment=floor_name, preset=preset).episodes if floor_name else pd.DataFrame()
        levels = stats.floor_levels(floor, "passed") if not floor.empty else pd.Series(dtype=float)
        for ax, skill in zip(axes, SKILL_ORDER, strict=True):
            for frame in seeds.values():
                rows = frame.loc[frame["skill"] == skill]
                ax.plot(rows["episode"] + FIRST_SHOWN, rows["fraction"], color=colour, alpha=0.35, linewidth=0.8,
                        label="_nolegend_", gid=f"seed:{label}")  # fmt: skip
            rows = pooled.loc[pooled["skill"] == skill]
            ax.plot(rows["episode"] + FIRST_SHOWN, rows["fraction"], color=colour, linewidth=2, label=label,
                    gid=label, marker="o" if len(rows) <= MARKER_MAX_POINTS else None, markersize=3)  # fmt: skip
            if skill in levels.index:
                ax.axhline(levels[skill], color=colour, gid=f"floor:{label}", label=f"{floor_name} ({preset}), "
                           "floor", **FLOOR_STYLE)  # fmt: skip
    for ax, skill in zip(axes, SKILL_ORDER, strict=True):
        ax.axhline(MEDIAN_ROBOT, color="0.6", linewidth=0.7, linestyle=":", gid="median robot",
                   label="above: the median robot passes")  # fmt: skip
        ax.set_title(SKILL_LABELS[skill])
        ax.set_ylim(-0.02, 1.02)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("episode")
        ax.set_ylabel("fraction of robots passing")
        ax.label_outer()
    title = [f"Before and after: {after[0]} at {after[1]} against {before[0]} at {before[1]}, robots passing each "
             "skill per episode", "(thick: seeds pooled; thin: each seed; each run judged by its own rewards, "
             "docs/reward-ladder.md)", *labels]  # fmt: skip
    fig.suptitle("\n".join(title))
    handles, names = axes[0].get_legend_handles_labels()
    unique = dict(zip(names, handles, strict=True))
    fig.legend(list(unique.values()), list(unique), loc="outside lower center", ncol=3, fontsize=9)
    return Margins(top=TITLE_LINE_INCHES * len(title), bottom=1.0, hgap=0.38).apply(fig)


def before_after_markdown(results: Results, before: tuple[str, str], after: tuple[str, str]) -> str:
    """The skill-acquisition table of `before_after_figure`'s two sides, each beside its own floor: the episode in
    which the median robot first passes each skill, seeds pooled, and in brackets each seed where they differ.

    Raises:
        ResultsError: A side has no complete episode.
    """
    return "\n".join([
        f"# Before and after: {after[0]} at {after[1]} against {before[0]} at {before[1]}",
        "",
        "Episode (counted from 1) in which the median robot first passes each skill, seeds pooled; in brackets each "
        "seed alone where they differ. Each run is judged by its own skill rewards' passing scores: under other "
        "rewards a pass can be another pose (docs/reward-ladder.md). Beside each side, its untrained floor.",
        "",
        *_sides_table(results, [(*before, before[1]), (*after, after[1])]),
        "",
    ])  # fmt: skip


def campaign_presets(results: Results, base: str) -> list[str]:
    """The presets `full` has a complete episode at that are one campaign of preset `base` or its robot-count scale
    point: `base` itself, then `base-physicsP`, each then with `-robotsN` (`cpu`, `cpu-physicsv2`,
    `cpu-physicsv2-robots128`); any other label (`--set`, `--episodes`) is a study, not a campaign."""
    found = {}  # preset -> its sort key: the unlabelled physics first, then by physics and robots
    for preset in results.presets(REFERENCE_EXPERIMENT):
        rest, physics = split_physics(preset)
        robots = ROBOTS_LABEL.search(rest)
        if is_campaign_preset(preset, base) and not results.select(REFERENCE_EXPERIMENT, preset).episodes.empty:
            found[preset] = (physics != UNLABELLED_PHYSICS, physics, int(robots["robots"]) if robots else 0)
    return sorted(found, key=found.get)


def is_campaign_preset(preset: str, base: str | None = None) -> bool:
    """Whether `preset` is a campaign (or its scale point) of `base` (default: the preset it starts from), labelled
    with nothing but physics and robots: `cpu-physicsv2-robots128` is; `cpu-episodes2` is a study."""
    return campaign_of(split_physics(preset)[0]) == (base or preset_base(preset))


def campaign_of(preset: str) -> str:
    """The campaign a scale point belongs to (`cpu-physicsv2-robots128`: `cpu-physicsv2`), whose floor is its own."""
    return ROBOTS_LABEL.sub("", preset)


def campaigns_markdown(results: Results, presets: Sequence[str]) -> str:
    """`full` in each campaign (`campaign_presets`) side by side, each beside its untrained floor (a scale point's is
    its campaign's: the robot count changes neither the initial policy nor its sampling): the episode in which the
    median robot first passes each skill, and the robot-steps an episode is at each.

    Raises:
        ResultsError: A preset has no complete episode of `full`.
    """
    sides = [(REFERENCE_EXPERIMENT, p, campaign_of(p)) for p in presets]
    return "\n".join([
        "# `full` in each campaign",
        "",
        "Episode (counted from 1) in which the median robot first passes each skill, seeds pooled; in brackets each "
        "seed alone where they differ. A scale point (`-robotsN`) plays more robot-steps per episode, so it is read "
        "against the others at equal robot-steps (the last row) as well as at equal episodes. Beside each, its "
        "untrained floor.",
        "",
        *_sides_table(results, sides, robot_steps=True),
        "",
    ])  # fmt: skip


def _sides_table(results: Results, sides: Sequence[tuple[str, str, str]], robot_steps: bool = False) -> list[str]:
    """The table lines of `before_after_markdown` and `campaigns_markdown`: one column per (experiment, preset) and
    one for its floor, the floor's runs taken at the third element's preset."""
    header, columns, robots, recorded, steps = ["skill", "paper (full)"], {}, [], [], []
    for experiment, preset, floor_preset in sides:
        for name, at in ((experiment, preset), (floor_experiment(experiment), floor_preset)):
            rows = results.select(experiment=name, preset=at).episodes if name else pd.DataFrame()
            if name == experiment and rows.empty:
                raise ResultsError(f"{results.root}: no complete episode of {experiment!r} at preset {at!r}")
            if rows.empty or f"{name} ({at})" in columns:
                continue
            rows = rows.assign(experiment=str(name))
            pooled = stats.first_passing_episode(rows)[str(name)]
            seeds = [stats.first_passing_episode(seed_rows)[str(name)] for _, seed_rows in rows.groupby("seed")]
            columns[f"{name} ({at})"] = (pooled, seeds)
            robots.append(_robots(results.select(preset=at), name))
            recorded.append(str(int(rows["episode"].max()) + 1))
            steps.append(f"{int(rows.loc[rows['episode'] == rows['episode'].min(), 'global_step'].max()):,}")

    def cell(first) -> str:
        return "never" if pd.isna(first) else str(int(first) + 1)

    header += list(columns)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for skill in SKILL_ORDER:
        cells = [SKILL_LABELS[skill], PAPER_ACQUISITION[skill]]
        for pooled, seeds in columns.values():
            alone = [cell(seed[skill]) for seed in seeds]
            cells.append(cell(pooled[skill]) if set(alone) == {cell(pooled[skill])}
                         else f"{cell(pooled[skill])} [{', '.join(alone)}]")  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("| episodes recorded | " + " | ".join([str(PAPER_EPISODES), *recorded]) + " |")
    lines.append("| robots | not stated | " + " | ".join(robots) + " |")
    if robot_steps:
        lines.append(f"| robot-steps per episode, one seed | {PAPER_ROBOT_STEPS_PER_EPISODE} | " + " | ".join(steps)
                     + " |")  # fmt: skip
    return lines


def deployment_figure(results: Results) -> Figure:
    """Deployment tests (paper Fig. all_testing): full vs deploy-full vs deploy-no-cpg vs deploy-no-clamp.

    Top row: reward progression within the last episode of each (full's last training episode is the policy the
    deployment tests start from). Bottom: the ratio of each deployment test's median maximum reward (all its
    episodes pooled) to the control's, per skill, with the paper's reported ratios. The control is `deploy-full`
    (the same checkpoint played the same way with nothing removed); without it, full's last training episode is
    used and the title says so (that ratio also contains the change from sampled to mean actions).

    Args:
        results: Results of one preset.

    Returns:
        The figure.

    Raises:
        ResultsError: Neither `full` nor `deploy-full` has complete episodes, or no deployment test has results.
    """
    present = set(results.episodes["experiment"])
    tests = [n for n in DEPLOYMENTS if n != DEPLOY_CONTROL and n in present]
    control = DEPLOY_CONTROL in present
    if not tests or not (control or REFERENCE_EXPERIMENT in present):
        raise ResultsError(
            f"{results.root}: the deployment figure needs complete episodes of {DEPLOY_CONTROL} (or, failing that, "
            f"{REFERENCE_EXPERIMENT}) and of at least one of {[n for n in DEPLOYMENTS if n != DEPLOY_CONTROL]}"
        )
    shown = (REFERENCE_EXPERIMENT, *DEPLOYMENTS)
    fig = Figure(figsize=(len(shown) * PANEL_SIZE[0] * 0.75, 2 * PANEL_SIZE[1] + 0.8))
    grid = fig.add_gridspec(2, len(shown))
    top = [fig.add_subplot(grid[0, 0])]
    top += [fig.add_subplot(grid[0, i], sharex=top[0], sharey=top[0]) for i in range(1, len(shown))]
    if control:
        reference, described = results.select(experiment=DEPLOY_CONTROL).episodes, f"{DEPLOY_CONTROL} (control)"
    else:
        reference = _last_episodes(results.select(experiment=REFERENCE_EXPERIMENT).episodes)
        described = f"{REFERENCE_EXPERIMENT}'s last training episode (no {DEPLOY_CONTROL} run: sampled actions)"
    ratios = {}
    for ax, name in zip(top, shown, strict=True):
        data = results.select(experiment=name)
        chosen = stats.last_episode(data.episodes, data.epochs)
        if chosen is None:
            _no_data(ax, "no results")
            ax.set_title(name)
            continue
        seed, episode = chosen
        plot_progression(stats.epoch_progression(data.epochs, seed, episode), ax)
        title = f"{name}: episode {episode + FIRST_SHOWN}, seed {seed}\n{_robots(results, name)}"
        ax.set_title(title, fontsize=10)
        if ax is not top[0]:
            ax.set_ylabel("")
            ax.tick_params(labelleft=False)
        if name in tests and not data.episodes.empty:
            ratios[name] = stats.deployment_ratio(reference, data.episodes)
    bottom = fig.add_subplot(grid[1, :])
    plot_deployment_ratio(ratios, bottom)
    bottom.set_title(f"Deployed median maximum reward per skill, relative to {described}")
    runs = {k: v for k, v in stats.with_episodes(results).items() if k.experiment in shown}
    fig.suptitle(f"Testing the trained full model with a switch removed at deployment\n{stats.scale_label(runs)}")
    _legend(fig, top[0])
    return DEPLOYMENT_MARGINS.apply(fig)


def skill_acquisition_markdown(results: Results) -> str:
    """The skill-acquisition table (Markdown): the episode the median robot first passes each skill, vs the paper.

    Episodes are counted from 1, as the paper counts ("roll over in only two episodes" = by the second episode).
    A user's own experiments (a custom reward graph) follow the registry's training experiments.

    Args:
        results: Results of one preset.

    Returns:
        Markdown text.
    """
    names = [n for n in _experiment_order(results.episodes["experiment"]) if n not in DEPLOYMENTS]
    episodes = results.episodes.loc[results.episodes["experiment"].isin(names)]
    table = stats.first_passing_episode(episodes)
    # Pooling can hide a seed that learns alone (or one that never does): seeds that differ are shown beside it.
    per_seed = {n: [stats.first_passing_episode(rows) for _, rows in
                    episodes.loc[episodes["experiment"] == n].groupby("seed")] for n in names}  # fmt: skip

    def cell(frame: pd.DataFrame, skill: str, name: str) -> str:
        return "never" if pd.isna(frame.loc[skill, name]) else str(int(frame.loc[skill, name]) + 1)

    header = ["skill", "paper (full)", *names]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for skill in SKILL_ORDER:
        cells = [SKILL_LABELS[skill], PAPER_ACQUISITION[skill]]
        for n in names:
            pooled, alone = cell(table, skill, n), [cell(t, skill, n) for t in per_seed[n]]
            cells.append(pooled if set(alone) == {pooled} else f"{pooled} [{', '.join(alone)}]")
        lines.append("| " + " | ".join(cells) + " |")
    recorded = [str(int(episodes.loc[episodes["experiment"] == n, "episode"].max()) + 1) for n in names]
    lines.append("| episodes recorded | " + " | ".join([str(PAPER_EPISODES), *recorded]) + " |")
    lines.append("| robots | not stated | " + " | ".join(_robots(results, n) for n in names) + " |")
    runs = {k: v for k, v in stats.with_episodes(results).items() if k.experiment in names}
    floor = (
        f"The `{UNTRAINED}` column is the initial policy played with no updates: a pass there is chance (flailing), "
        "so a skill counts as learned only where an experiment passes clearly earlier or more often than it."
        if UNTRAINED in names
        else f"No `{UNTRAINED}` run at this preset: nothing here separates learning from chance passes yet."
    )
    return "\n".join(
        [
            "# Skill acquisition",
            "",
            f"Episode in which the median robot first passes each skill. {stats.scale_label(runs)}.",
            "",
            *lines,
            "",
            "A skill is passed in an episode when at least half of the robots (all seeds pooled) reached its passing "
            "score (the `passed` column of episodes.csv, with the run's own reward structure's scores); in brackets, "
            "where the seeds differ, each seed alone in increasing seed order. Episodes are "
            "counted from 1 as the paper counts them (\"2\" = the second episode; episodes.csv numbers them from 0); "
            "the paper's column quotes its text (\"learn to roll over in only two episodes, kneel in four, crouch "
            'and crawl in five, stand in ten, and refine its walking skill during episodes 15 to 53"). "never": not '
            "passed in the episodes recorded. " + floor,
            "",
        ]
    )


def success_markdown(results: Results) -> str:
    """The success table (Markdown): per experiment and skill, the fraction of robots passing in the last episode
    and their median time to the first pass.

    Args:
        results: Results of one preset.

    Returns:
        Markdown text.
    """
    names = _experiment_order(results.episodes["experiment"])
    table = stats.success_table(results.episodes.loc[results.episodes["experiment"].isin(names)])
    rates = {n: {stats.control_dt(m) for k, m in results.runs.items() if k.experiment == n} for n in names}
    dts = {n: next(iter(r)) if len(r) == 1 else None for n, r in rates.items()}  # one control rate, or none shown
    legacy = {k.experiment for k in results.legacy_runs}

    def cell(name: str, skill: str) -> str:
        if (name, skill) not in table.index:
            return "-"
        row = table.loc[(name, skill)]
        text = f"{row['fraction']:.0%} ({int(row['passed'])}/{int(row['robots'])})"
        if row["passed"] == 0:
            return text
        if row["known_steps"] == 0:
            return text + (", time n/a (old file)" if name in legacy else ", time n/a")
        steps, dt = float(row["median_step"]), dts[name]
        return text + f", {steps:.0f} steps" + (f" ({steps * dt:.1f} s)" if dt else "")

    header = ["skill", *names]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for skill in SKILL_ORDER:
        lines.append("| " + " | ".join([SKILL_LABELS[skill], *(cell(n, skill) for n in names)]) + " |")
    lines.append("| robots | " + " | ".join(_robots(results, n) for n in names) + " |")
    runs = {k: v for k, v in stats.with_episodes(results).items() if k.experiment in names}
    return "\n".join(
        [
            "# Success rates",
            "",
            f"Robots passing each skill in each run's last episode, and their median time to pass. "
            f"{stats.scale_label(runs)}.",
            "",
            *lines,
            "",
            "Each cell: the share of robots (seeds pooled) whose maximum raw reward reached the skill's passing score "
            "(the run's own reward structure) in the last complete episode of each seed: the final policy, played "
            "with sampled actions for training runs and mean actions for deployment tests; then the median, over "
            "those robots, of the control steps from the episode's start to the first pass (seconds at the run's "
            "control rate). \"time n/a (old file)\": the run's episodes.csv predates pass steps.",
            "",
        ]
    )


def pass_times_markdown(results: Results) -> str:
    """When in its episode each skill is first passed, and the share of torque the clamp gave the robot then.

    Every robot-episode of a training run that passed a skill counts (all episodes and seeds pooled): the step of
    its first pass, in seconds, and the clamp coefficient at that step (`repro.robot.clamp`, with the run's
    fingerprint; "n/a" for a run.json without one).

    Args:
        results: Results of one preset.

    Returns:
        Markdown text.
    """
    episodes = results.episodes
    passed = episodes.loc[episodes["passed"] & episodes["first_pass_step"].notna()]
    frames = []
    for key, meta in results.runs.items():
        if key.experiment not in TRAINING:
            continue
        own = (passed["experiment"] == key.experiment) & (passed["preset"] == key.preset) & (passed["seed"] == key.seed)
        rows = passed.loc[own]
        steps = rows["first_pass_step"].to_numpy(dtype=float)
        found = meta.get("fingerprint", {})
        try:
            ramp = (int(found["env.episode_steps"]), float(found["env.clamp_ramp_fraction"]), bool(found["env.clamp"]))
            coefficient = clamp_coefficient(steps, *ramp)
        except KeyError:
            coefficient = np.full(len(steps), np.nan)
        dt = stats.control_dt(meta)
        frames.append(rows.assign(seconds=steps * dt if dt else np.nan, coefficient=coefficient))
    lines = ["| experiment | skill | robot-episodes passing | first pass: quartiles (s) | clamp coefficient at "
             "the first pass: lowest, median | at full torque |", "|---|---|---|---|---|---|"]  # fmt: skip
    table = pd.concat(frames) if frames else pd.DataFrame(columns=["experiment", "skill", "seconds", "coefficient"])
    for name in _experiment_order(table["experiment"]):
        for skill in SKILL_ORDER:
            rows = table.loc[(table["experiment"] == name) & (table["skill"] == skill)]
            if rows.empty:
                continue
            q1, median, q3 = rows["seconds"].quantile([0.25, 0.5, 0.75])
            times = "n/a" if np.isnan(median) else f"{q1:.1f} / {median:.1f} / {q3:.1f}"
            c = rows["coefficient"]
            clamp = ("n/a", "n/a") if c.isna().all() else (f"{c.min():.2f}, {c.median():.2f}", f"{(c >= 1).mean():.0%}")
            lines.append(f"| {name} | {SKILL_LABELS[skill]} | {len(rows)} | {times} | {clamp[0]} | {clamp[1]} |")
    runs = {k: v for k, v in stats.with_episodes(results).items() if k.experiment in set(table["experiment"])}
    return "\n".join(
        [
            "# When in the episode skills are first passed",
            "",
            f"Every robot-episode that passed a skill, all episodes and seeds pooled. {stats.scale_label(runs)}.",
            "",
            *lines,
            "",
            "Quartiles of the first pass's time from the episode's start; the clamp coefficient is the share of its "
            "stall torque the robot had at that step (0 to 1 over the first half of the episode with the clamp, 1 "
            "throughout without it). A pass is the raw reward reaching the skill's passing score (the `passed` "
            "column of episodes.csv), so a skill still locked in the reward structure counts too.",
            "",
        ]
    )


def diagnostics_figure(results: Results, experiment: str, seed: int) -> Figure:
    """Training diagnostics of one run, per learner update: learning rate, KL, action noise, entropy, value loss
    and clip fraction (diagnostics.csv; rl_games' own TensorBoard files hold the same and more).

    Args:
        results: Results of one preset.
        experiment: The experiment.
        seed: The run's seed.

    Returns:
        The figure.

    Raises:
        ResultsError: The run has no diagnostics rows.
    """
    data = results.select(experiment=experiment, seed=seed)
    rows = data.diagnostics
    if rows.empty:
        raise ResultsError(f"{results.root}: no diagnostics rows for {experiment!r} seed {seed}")
    config = next(iter(data.runs.values()), {}).get("config") or {}
    rl = ((config.get("rl_games") or {}).get("config") or {}) if isinstance(config, Mapping) else {}
    fig = Figure(figsize=(3 * PANEL_SIZE[0] * 0.8, 2 * PANEL_SIZE[1] + 0.6))
    axes = fig.subplots(2, 3, sharex=True).ravel()
    x = rows["update"].to_numpy()
    starts = rows.groupby("episode")["update"].min().to_numpy()[1:]  # first update of each later episode
    panels = (
        ("learning rate", [("lr_start", "at the update's start"), ("lr_end", "after the schedule")], True),
        ("KL (mean over minibatches)", [("kl", "kl")], True),
        ("action std (mean over joints)", [("action_std", "std")], False),
        ("entropy", [("entropy", "entropy")], False),
        ("value loss", [("value_loss", "value loss")], True),
        ("clip fraction", [("clip_fraction", "clip fraction")], False),
    )
    for ax, (title, series, log) in zip(axes, panels, strict=True):
        for column, label in series:
            values = rows[column].to_numpy(dtype=float)
            shown = values > 0 if log and (rows[[c for c, _ in series]] > 0).any().any() else np.isfinite(values)
            ax.plot(x[shown], values[shown], marker="o" if len(x) <= MARKER_MAX_POINTS else None, markersize=3,
                    label=label, gid=column)  # fmt: skip
        if log and any((rows[c] > 0).any() for c, _ in series):
            ax.set_yscale("log")
        if len(starts):  # one collection of full-height lines, not a line each (the same picture, drawn faster)
            ax.vlines(starts, 0, 1, transform=ax.get_xaxis_transform(), colors="0.8", linewidth=0.8, zorder=0,
                      gid="episode_starts")  # fmt: skip
        if len(series) > 1:
            ax.legend(fontsize=7)
        ax.set_title(title, fontsize=10)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    threshold = rl.get("kl_threshold")
    if rl.get("lr_schedule") == "adaptive" and isinstance(threshold, int | float):
        for factor, word in ((2.0, "lr / 1.5 above"), (0.5, "lr x 1.5 below")):
            axes[1].axhline(factor * threshold, color="0.4", linestyle="--", linewidth=0.8, gid=f"kl:{factor}")
            axes[1].text(x[0], factor * threshold, f" {word}", fontsize=7, color="0.4", va="bottom")
    for ax in axes[3:]:
        ax.set_xlabel("update (rl_games epoch)")
    schedule = rl.get("lr_schedule")
    fig.suptitle(
        f"Training diagnostics: {experiment}, seed {seed}; lr schedule {schedule}\n{stats.scale_label(data.runs)}; "
        "grey lines: episode starts"
    )
    return DIAGNOSTICS_MARGINS.apply(fig)


def choose_preset(results: Results, preset: str | None = None) -> str:
    """The preset figures are drawn from: `preset` if given, else the first of `PRESET_PREFERENCE` present.

    Raises:
        ResultsError: `preset` has no runs (the message lists the presets that do), or there are no runs.
    """
    present = results.presets()
    if not present:
        raise ResultsError(f"{results.root}: no runs found (expected <experiment>/<preset>-seed<S>/ folders)")
    if preset is not None:
        if preset not in present:
            raise ResultsError(f"{results.root}: no runs at preset {preset!r}; presets with runs: {list(present)}")
        return preset
    ranked = sorted(present, key=lambda p: (PRESET_PREFERENCE.index(p) if p in PRESET_PREFERENCE else 99, p))
    return ranked[0]


def figure_jobs(everything: Results, chosen: str, seeds: int | None = None,
                log: Callable[[str], None] | None = None) -> list[Job]:  # fmt: skip
    """Every figure and table a pass draws from preset `chosen`, in the order a reader should see them.

    Each job reads the runs it names alone (see `repro.plots.drawing`): a training figure its experiment's runs and
    its floor's, a comparison the experiments it compares, a table every run at the preset.

    Args:
        everything: All runs (forks sit at other presets than their parent's).
        chosen: The preset drawn.
        seeds: Seeds per experiment the claims table waits for (default: the campaign's).
        log: Receives one line per figure there are no results for.

    Returns:
        The jobs.
    """
    log = log or (lambda message: None)
    results = everything.select(preset=chosen)
    known = set(TRAINING) | set(DEPLOYMENTS)
    own = sorted(set(results.experiments) - known)  # a user's own experiments (e.g. a custom reward graph)

    def runs(*names: str | None) -> frozenset[RunKey]:
        return frozenset(k for k in results.runs if k.experiment in names)

    every = frozenset(results.runs)
    has_rows = set(results.episodes["experiment"]) | set(results.epochs["experiment"])
    training, comparisons, figures, tables = [], [], [], []
    for name in [*TRAINING, *own]:
        file = TRAINING_FILE.format(experiment=name)
        if name not in has_rows:
            log(f"skipped {file}: no results for {name!r} at preset {chosen!r}")
            continue
        what = EXPERIMENT_TITLES.get(name, f"{name}, your own experiment")
        training.append(Job(file, f"training `{name}` ({what}): each skill's best reward per episode, within the "
                            "best episode, gated, and the robots passing, beside its untrained floor",
                            runs(name, floor_experiment(name)), partial(training_figure, experiment=name)))  # fmt: skip
    comparisons.append(Job(ABLATION_FILE, "the reward structures (`single`, `sum`, `linear`, `tree`) against "
                           "`full`: each skill's best reward per episode", runs(REFERENCE_EXPERIMENT,
                           *STRUCTURE_ABLATIONS), ablation_figure))  # fmt: skip
    comparisons.append(Job(DEPLOYMENT_FILE, "the trained `full` policy played with the CPG or the clamp removed, "
                           "against the same policy played with nothing removed", runs(REFERENCE_EXPERIMENT,
                           *DEPLOYMENTS), deployment_figure))  # fmt: skip
    for name in own:
        comparisons.append(Job(AGAINST_FULL_FILE.format(experiment=name), f"`{name}` against `full` at the seeds "
                               "both have: the before and after of a change", runs(REFERENCE_EXPERIMENT, name),
                               partial(against_full_figure, name=name)))  # fmt: skip
    before, chosen_base = (REFERENCE_EXPERIMENT, chosen), preset_base(chosen)
    campaign_pass = is_campaign_preset(chosen)  # before/after and the campaigns table: not in a study's pass
    for key in sorted({(k.experiment, k.preset) for k in everything.runs} if campaign_pass else ()):
        base, version = rewards_of(key[0])
        same_base_preset = preset_base(key[1]) == chosen_base
        trains_full = base == REFERENCE_EXPERIMENT or base.startswith(f"{REFERENCE_EXPERIMENT}-")  # own graph too
        if trains_full and version != rewards_of(REFERENCE_EXPERIMENT)[1] and same_base_preset:
            floors = {(floor_experiment(name), preset) for name, preset in (before, key)}
            sides = frozenset(k for k in everything.runs if (k.experiment, k.preset) in {before, key, *floors})
            comparisons.append(Job(BEFORE_AFTER_FILE.format(experiment=key[0], preset=key[1]), f"`{key[0]}` at "
                                   f"`{key[1]}` against `full` at `{chosen}`: robots passing each skill per episode, "
                                   "each beside its own floor", sides, partial(before_after_figure, before=before,
                                   after=key)))  # fmt: skip
            tables.append(Job(BEFORE_AFTER_TABLE.format(experiment=key[0], preset=key[1]), f"`{key[0]}` at `{key[1]}` "
                              f"against `full` at `{chosen}`: the episode the median robot first passes each skill",
                              sides, partial(before_after_markdown, before=before, after=key)))  # fmt: skip
    campaigns = campaign_presets(everything, chosen_base)
    if len(campaigns) > 1 and campaign_pass:
        sides = frozenset(k for k in everything.runs if k.experiment in (REFERENCE_EXPERIMENT, UNTRAINED) and
                          k.preset in {*campaigns, *map(campaign_of, campaigns)})  # fmt: skip
        tables.append(Job(CAMPAIGNS_TABLE, f"`full` in each campaign at `{chosen_base}` side by side: the "
                          "episode the median robot first passes each skill", sides,
                          partial(campaigns_markdown, presets=campaigns)))  # fmt: skip
    episodes = set(results.episodes["experiment"])
    if set(TRAINING) & episodes:
        tables.append(Job(ACQUISITION_FILE, "the episode in which the median robot first passes each skill, every "
                          "training experiment beside the paper", every, skill_acquisition_markdown))  # fmt: skip
    else:
        log(f"skipped {ACQUISITION_FILE}: no complete training episode at preset {chosen!r}")
    if episodes:
        tables.append(Job(CLAIMS_FILE, "each claim of the paper, our number, its spread across seeds and a verdict",
                          every, partial(claims_markdown, seeds=seeds), f"seeds={seeds}"))  # fmt: skip
        tables.append(Job(SUCCESS_FILE, "robots passing each skill in each run's last episode, and their median "
                          "time to pass", every, success_markdown))  # fmt: skip
        tables.append(Job(PASS_TIMES_FILE, "when in its episode each skill was first passed, and the share of its "
                          "torque the clamp gave the robot then", every, pass_times_markdown))  # fmt: skip
        if not results.poses.empty:
            tables.append(Job(POSES_FILE, "where the inspected policies' robots spend the second half of an "
                              "episode: supine, prone, on hands and knees, sitting...", every, poses_markdown))
        else:
            log(f"skipped {POSES_FILE}: no policy inspected at preset {chosen!r} (`repro inspect` records where its "
                "robots are)")  # fmt: skip
    diagnostics = sorted({RunKey(*k) for k in results.diagnostics[["experiment", "preset", "seed"]].astype(
        {"experiment": str, "preset": str}).itertuples(index=False)},
        key=lambda k: (_experiment_order(pd.Series([k.experiment]))[0], k.seed))  # fmt: skip
    for key in diagnostics:
        figures.append(Job(DIAGNOSTICS_FILE.format(experiment=key.experiment, seed=key.seed),
                           f"training diagnostics of `{key.experiment}` seed {key.seed}, per learner update: learning "
                           "rate, KL, action noise, entropy, value loss, clip fraction", frozenset({key}),
                           partial(diagnostics_figure, experiment=key.experiment, seed=key.seed)))  # fmt: skip
    for key in episode_table_runs(results, [*TRAINING_EXPERIMENTS, *own]):
        tables.append(Job(EPISODE_TABLE_FILE.format(experiment=key.experiment, seed=key.seed),
                          f"`{key.experiment}` seed {key.seed}: the median robot's best raw reward per episode and "
                          "the robots passing, beside the floor", frozenset({key}) | runs(floor_experiment(
                          key.experiment)), partial(episode_table_markdown, key=key)))  # fmt: skip
    forks = fork_jobs(everything, chosen)
    against = [j for j in comparisons if j.name.startswith(("against_full_", "before_after_"))]
    comparisons = [j for j in comparisons if j not in against]
    return [*training[:1], *comparisons, *training[1:], *against, *[j for j in forks if j.is_figure], *figures,
            *structure_jobs(), *tables, *[j for j in forks if not j.is_figure]]


def on_rewards(results: Results, digests: Mapping[RunKey, str], version: str) -> tuple[Results, dict[RunKey, str]]:
    """The runs on skill rewards `version` alone, under their experiments' registry names (`full-rewards_v2` as
    `full`), and their digests under the same keys: a campaign on other rewards drawn as the first campaign is, its
    floors, ablations and claims found by name. Figure titles name the version (`stats.scale_label`)."""
    names = {key.experiment: rewards_of(key.experiment)[0] for key in results.runs
             if rewards_of(key.experiment)[1] == version}  # fmt: skip
    if not names:
        found = sorted({rewards_of(k.experiment)[1] for k in results.runs})
        raise ResultsError(f"{results.root}: no runs on rewards {version!r}; versions with runs: {found}")

    def renamed(frame: pd.DataFrame) -> pd.DataFrame:
        experiments = frame["experiment"].astype(str)
        kept = frame.loc[experiments.isin(list(names))].copy()
        kept["experiment"] = experiments[experiments.isin(list(names))].map(names)
        return kept.reset_index(drop=True)

    def key(old: RunKey) -> RunKey:
        return RunKey(names[old.experiment], old.preset, old.seed)

    runs = {key(k): v for k, v in results.runs.items() if k.experiment in names}
    legacy = frozenset(key(k) for k in results.legacy_runs if k.experiment in names)
    view = Results(renamed(results.episodes), renamed(results.epochs), runs, results.root,
                   renamed(results.diagnostics), legacy, renamed(results.poses))  # fmt: skip
    return categorical(view), {key(k): d for k, d in digests.items() if k.experiment in names}


def main(
    results_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    preset: str | None = None,
    log: Callable[[str], None] | None = None,
    seeds: int | None = None,
    *,
    results: Results | None = None,
    force: bool = False,
    workers: int = 1,
    rewards: str | None = None,
) -> list[Path]:
    """Draw every figure there is data for, from `results_dir` into `out_dir`, skipping those already drawn from
    the same inputs.

    Figures are drawn from one preset (see `choose_preset`), so no figure mixes scales. An experiment without
    results is skipped with a message; a run still in progress contributes the episodes it has. A figure or table
    whose runs' files, drawing code and parameters are those it was last drawn from (`drawing.MANIFEST_FILE`) is
    not drawn again; when nothing at all changed, the results are not even loaded. `out_dir/README.md` is the
    gallery of the figures.

    Args:
        results_dir: The results root.
        out_dir: Where figures go (created if needed).
        preset: Preset to draw; when None, the largest-scale one with a complete episode (`drawable_preset`), else
            the largest-scale one present.
        log: Receives one line per skipped figure or notice (default: standard error).
        seeds: Seeds per experiment the claims table waits for (default: the campaign's, full 3, every other 2).
        results: `results_dir` already loaded (so a caller that loaded it does not load it twice).
        force: Draw everything, whatever was drawn before.
        workers: Processes to draw in (figures are independent; forked, they share the loaded rows).
        rewards: Draw only the runs on these skill rewards, under their registry names (`on_rewards`); None: the
            runs on the default rewards, and those on others as experiments of their own.

    Returns:
        The files of the pass, drawn or already up to date, and the gallery.

    Raises:
        ResultsError: The results folder is missing or does not follow the schema (naming the file and problem).
    """
    log = log or (lambda message: print(message, file=sys.stderr))
    out = Path(out_dir)
    digests, code = run_digests(results_dir), code_digest()
    whole = pass_digest(digests, code, f"preset={preset} seeds={seeds}" + (f" rewards={rewards}" if rewards else ""))
    manifest = read_manifest(out)
    before = manifest["files"]
    if not force and manifest.get("pass") == whole and before and all((out / name).exists() for name in before):
        log(f"nothing changed since the last pass (results, drawing code, arguments): all {len(before)} files are up "
            "to date, none redrawn (--force redraws them)")  # fmt: skip
        gallery = write_gallery(out, _shown(out, [(n, e["caption"]) for n, e in before.items()]),
                                manifest.get("title", ""))  # fmt: skip
        return [*(out / name for name in before), gallery]
    everything = categorical(results if results is not None else load_results(results_dir))
    if rewards is not None:
        everything, digests = on_rewards(everything, digests, rewards)
    chosen = choose_preset(everything, preset or drawable_preset(everything))
    others = sorted(set(everything.presets()) - {chosen})
    if others:
        log(f"drawing preset {chosen!r}; not drawn: runs at preset(s) {others} (pass preset= to draw those)")
    jobs = figure_jobs(everything, chosen, seeds, log)
    wanted = {job.name: job_digest(job, digests, code) for job in jobs}
    unchanged = [j for j in jobs if not force and before.get(j.name, {}).get("digest") == wanted[j.name]
                 and (out / j.name).exists()]  # fmt: skip
    todo = [j for j in jobs if j not in unchanged]
    out.mkdir(parents=True, exist_ok=True)
    skipped = dict(zip((j.name for j in todo), draw_jobs(todo, everything, out, workers), strict=True))
    for message in filter(None, skipped.values()):
        log(message)
    if unchanged:
        log(f"not redrawn, their inputs unchanged (--force redraws them): {', '.join(j.name for j in unchanged)}")
    done = [j for j in jobs if not skipped.get(j.name)]
    title = f"preset {chosen}" + (f", rewards {rewards}" if rewards else "")
    write_manifest(out, whole, [(j, wanted[j.name]) for j in done], title)
    legacy = everything.select(preset=chosen).legacy_runs
    if legacy:
        stale = ", ".join(sorted(k.folder() for k in legacy))
        log(f"old episodes.csv (no gated rewards or pass steps; re-run to get them): {stale}")
    gallery = write_gallery(out, _shown(out, [(j.name, j.caption) for j in done]), title)
    return [*(out / j.name for j in done), gallery]


def _shown(out: Path, entries: list[tuple[str, str]]) -> list[tuple[str, str]]:
    """The gallery's entries: the pass's outputs with, after the first (`full`'s training), the filmstrips `repro
    render` left in `out` or a folder of it (not drawn from results: shown, never redrawn)."""
    found = [out / RENDER_FILE] + sorted(out.glob(f"*/{RENDER_FILE}"))
    caption = ("`repro render`'s filmstrip of a trained policy ({}): the furthest of a few robots, a frame at each "
               "quarter of the episode and at each skill's first pass")  # fmt: skip
    rendered = [(p.relative_to(out).as_posix(), caption.format(f"`{p.parent.name}`" if p.parent != out else "`full`"))
                for p in found if p.exists()]  # fmt: skip
    return [*entries[:1], *rendered, *entries[1:]]


def poses_markdown(results: Results) -> str:
    """Where the robots of each inspected run are (Markdown, `stats.newest_poses`): per experiment and seed, the
    share of the second half of an episode in each pose and the robots ending in it, for the run's newest policy
    `repro inspect` played with sampled actions."""
    found = stats.newest_poses(results.poses)
    share, ending = stats.pose_table(found), stats.pose_table(found, "ending")
    played = found.groupby(["experiment", "seed"])[["episode", "robots"]].first()
    header = ["experiment", "seed", "policy", "robots", *(p.replace("_", " ") for p in POSE_ORDER)]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for name in _experiment_order(found["experiment"]):
        for seed in sorted(found.loc[found["experiment"] == name, "seed"].unique()):
            key = (name, seed)
            shares, ends = share.loc[key], ending.loc[key]
            cells = [f"{shares[p]:.0%} ({int(ends[p])})" if shares[p] or ends[p] else "-" for p in POSE_ORDER]
            lines.append(f"| {name} | {seed} | episode {played.loc[key, 'episode']} | {played.loc[key, 'robots']} | "
                         + " | ".join(cells) + " |")  # fmt: skip
    return "\n".join([
        "# Where the robots are",
        "",
        "Each inspected run's newest policy, played by `repro inspect` (sampled actions, as in training). Runs: "
        f"{stats.scale_label({k: m for k, m in results.runs.items() if (k.experiment, k.seed) in share.index})}.",
        "",
        *lines,
        "",
        "Each cell: the share of the robots' steps in the pose over the second half of an episode (after the clamp "
        "ramp), then (in brackets) the robots whose last step is in it; \"-\": neither. Robot N starts from the "
        "pose of training's robot N in its first episode (`repro.rewards.poses` names the poses; \"hands and knees\" "
        "is the spine off upright with kneel at or above its default passing score in `repro.rewards.skills`, the "
        "same for every run, whatever passing score the run's own reward structure gives kneel).",
        "",
    ])  # fmt: skip


def structure_jobs() -> list[Job]:
    """The reward structures' diagrams (drawn from the structures' data: the job's parameters, no results)."""
    from repro.plots.diagrams import STRUCTURE_FILE
    from repro.rewards.structures import STRUCTURES

    return [Job(STRUCTURE_FILE.format(name=name), f"the `{name}` reward structure: skills, and edges with their "
                "passing scores", frozenset(), partial(_diagram, structure=structure), repr(structure),
                {"bbox_inches": "tight"}) for name, structure in STRUCTURES.items()]  # fmt: skip


def _diagram(results: Results, structure) -> Figure:
    from repro.plots.diagrams import draw_structure

    return draw_structure(structure).figure


def _robots(results: Results, experiment: str) -> str:
    """The robots behind an experiment's rows: a seed still in its first episode has none, so it does not count."""
    runs = stats.with_episodes(results)
    counts = [int(meta["num_robots"]) for key, meta in runs.items() if key.experiment == experiment]
    if not counts:
        return "no runs"
    if len(counts) == 1:
        return f"{counts[0]} robots"
    return f"{sum(counts)} robots ({len(counts)} seeds)"


def _experiment_order(names: pd.Series) -> list[str]:
    """Experiments in the registry's order (unknown names last, alphabetically), so legends read the same."""
    known = [*TRAINING, *DEPLOYMENTS]
    return sorted(set(names), key=lambda n: (known.index(n) if n in known else len(known), n))


def _last_episodes(episodes: pd.DataFrame) -> pd.DataFrame:
    """Each seed's last complete episode: the trained policy a deployment test starts from."""
    last = episodes.groupby("seed")["episode"].transform("max")
    return episodes.loc[episodes["episode"] == last]


__all__: Sequence[str] = [
    "ablation_figure",
    "against_full_figure",
    "before_after_figure",
    "before_after_markdown",
    "on_rewards",
    "choose_preset",
    "deployment_figure",
    "diagnostics_figure",
    "figure_jobs",
    "main",
    "pass_times_markdown",
    "plot_deployment_ratio",
    "plot_max_reward",
    "plot_pass_fraction",
    "plot_progression",
    "plot_skill_comparison",
    "poses_markdown",
    "skill_acquisition_markdown",
    "structure_jobs",
    "success_markdown",
    "training_figure",
]
