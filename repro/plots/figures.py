"""The paper's figures, redrawn from results/ alone (`repro figures`, `make figures`).

Drawing functions take `(data, ax=None)` and return the Axes; figure builders return a matplotlib `Figure`
(made without pyplot, so no GUI backend is touched: PNGs are written by Agg); `main` saves them all under stable
file names. Statistics come from `repro.plots.stats`.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from repro.plots import (
    DEPLOYMENT_EXPERIMENTS,
    EXPERIMENT_COLOURS,
    EXPERIMENT_TITLES,
    REFERENCE_EXPERIMENT,
    SKILL_COLOURS,
    SKILL_LABELS,
    STRUCTURE_ABLATIONS,
    TRAINING_EXPERIMENTS,
    stats,
)
from repro.results import SKILL_ORDER, Results, ResultsError, RunKey, load_results

# Presets in the order figures prefer them when results hold several (the largest-scale one first).
PRESET_PREFERENCE = ("paper", "cpu", "smoke")
FIRST_EPISODES = 10  # panel (c) shows episodes 0-10, as the paper does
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
# Deployment without clamping "reached only 90% of the original reward for walking and 83% for standing".
PAPER_DEPLOY_RATIOS = {"deploy-no-clamp": {"walk": 0.90, "stand": 0.83}}

TRAINING_FILE = "training_{experiment}.png"
ABLATION_FILE = "ablation_structures.png"
DEPLOYMENT_FILE = "deployment.png"
ACQUISITION_FILE = "skill_acquisition.md"


def _axes(ax: Axes | None) -> Axes:
    return ax if ax is not None else Figure(figsize=PANEL_SIZE, layout="constrained").add_subplot()


def _no_data(ax: Axes, message: str) -> Axes:
    ax.text(0.5, 0.5, message, transform=ax.transAxes, ha="center", va="center", color="0.4")
    return ax


def _curve(ax: Axes, x, rows: pd.DataFrame, colour: str, label: str, gid: str) -> None:
    """Median line with the first-to-third quartile band; gid tags both so tests and readers can find them."""
    marker = "o" if len(rows) <= MARKER_MAX_POINTS else None
    ax.fill_between(x, rows["q1"], rows["q3"], color=colour, alpha=BAND_ALPHA, linewidth=0, gid=gid)
    ax.plot(x, rows["median"], color=colour, label=label, gid=gid, marker=marker, markersize=3)


def plot_max_reward(data: pd.DataFrame, ax: Axes | None = None, episodes: tuple[int, int] | None = None) -> Axes:
    """Each skill's maximum reward per episode: median across robots, first-to-third quartile shaded.

    Args:
        data: `stats.episode_quartiles` rows of one experiment.
        ax: Axes to draw on (a new one when None).
        episodes: Inclusive (first, last) episode window; all episodes when None.

    Returns:
        The Axes.
    """
    return _skill_curves(data, ax, "episode", episodes, "max raw skill reward", "no complete episode yet")


def plot_progression(data: pd.DataFrame, ax: Axes | None = None, epochs: tuple[int, int] | None = None) -> Axes:
    """Reward progression within one episode, per epoch: median across robots, quartiles shaded.

    Args:
        data: `stats.epoch_progression` rows (one episode of one run).
        ax: Axes to draw on (a new one when None).
        epochs: Inclusive (first, last) epoch window; all epochs when None.

    Returns:
        The Axes.
    """
    return _skill_curves(data, ax, "epoch", epochs, "epoch-mean raw skill reward", "no epoch rows")


def _skill_curves(data: pd.DataFrame, ax: Axes | None, x: str, window: tuple[int, int] | None, ylabel: str,
                  empty: str) -> Axes:  # fmt: skip
    """One median line with a quartile band per skill against column `x`, optionally within an inclusive window."""
    ax = _axes(ax)
    if window is not None:
        data = data.loc[data[x].between(*window)]
    for skill in SKILL_ORDER:
        rows = data.loc[data["skill"] == skill].sort_values(x)
        if not rows.empty:
            _curve(ax, rows[x].to_numpy(), rows, SKILL_COLOURS[skill], SKILL_LABELS[skill], skill)
    if data.empty:
        _no_data(ax, empty)
    if window is not None:
        ax.set_xlim(*window)
    ax.set_ylim(*REWARD_LIMITS)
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
        _curve(ax, curve["episode"].to_numpy(), curve, colour, experiment, experiment)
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
    ax.set_ylabel("deployed / trained\nmedian max reward")
    ax.legend(fontsize=8, loc="best")
    return ax


def _legend(fig: Figure, ax: Axes) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=len(handles), fontsize=9)


def training_figure(results: Results, experiment: str) -> Figure:
    """The paper's four-panel training figure for one experiment (e.g. Fig. training_all for `full`).

    (a) maximum reward per episode over all episodes; (b) reward progression within the best episode, per
    epoch; (c) (a) for episodes 0-10; (d) (b) magnified around the stand-up.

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
    quartiles = stats.episode_quartiles(data.episodes)
    chosen = stats.best_episode(data.episodes, data.epochs)
    in_progress = chosen is None and not data.epochs.empty
    if in_progress:  # no complete episode has epoch rows yet: show the episode being played
        chosen = stats.last_episode(data.epochs)

    fig = Figure(figsize=(2 * PANEL_SIZE[0], 2 * PANEL_SIZE[1] + 0.8), layout="constrained")
    (ax_a, ax_b), (ax_c, ax_d) = fig.subplots(2, 2)
    plot_max_reward(quartiles, ax_a)
    ax_a.set_title("(a) Maximum reward over all episodes")
    plot_max_reward(quartiles, ax_c, episodes=(0, FIRST_EPISODES))
    ax_c.set_title(f"(c) Maximum reward, episodes 0-{FIRST_EPISODES}")
    if chosen is None:
        for ax, name in ((ax_b, "(b)"), (ax_d, "(d)")):
            _no_data(ax, "no epoch rows")
            ax.set_title(f"{name} Reward progression")
    else:
        seed, episode = chosen
        progression = stats.epoch_progression(data.epochs, seed, episode)
        window = stats.standup_window(progression)
        which = "in progress" if in_progress else "best"
        plot_progression(progression, ax_b)
        ax_b.set_title(f"(b) Reward progression within episode {episode} ({which}, seed {seed})")
        plot_progression(progression, ax_d, epochs=window)
        ax_d.set_title(f"(d) Episode {episode} magnified, epochs {window[0]}-{window[1]}")
    title = EXPERIMENT_TITLES.get(experiment, experiment)
    fig.suptitle(f"Training {experiment}: {title}\n{stats.scale_label(data.runs)}; shaded: first to third quartile")
    _legend(fig, ax_a if not quartiles.empty else ax_b)
    return fig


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
    fig = Figure(figsize=(3 * PANEL_SIZE[0] * 0.8, 2 * PANEL_SIZE[1] + 0.8), layout="constrained")
    axes = fig.subplots(2, 3, sharex=True, sharey=True).ravel()
    for ax, skill in zip(axes, SKILL_ORDER, strict=True):
        plot_skill_comparison(quartiles, ax, skill=skill)
        ax.label_outer()
    runs = {k: v for k, v in results.runs.items() if k.experiment in names}
    robots = {n: _robots(results.runs, n) for n in names}
    detail = "; " + ", ".join(f"{n} {r}" for n, r in robots.items()) if len(set(robots.values())) > 1 else ""
    fig.suptitle(
        f"Reward structures against the full graph reward: maximum reward per episode\n"
        f"{stats.scale_label(runs)}{detail}; shaded: first to third quartile"
    )
    _legend(fig, axes[0])
    return fig


def deployment_figure(results: Results) -> Figure:
    """Deployment tests (paper Fig. all_testing): full vs deploy-no-cpg vs deploy-no-clamp.

    Top row: reward progression within the last episode of each (full's last training episode is the policy
    the deployment tests start from). Bottom: the ratio of the deployed median maximum reward (all deployment
    episodes pooled) to full's in its last episode, per skill, with the paper's reported ratios.

    Args:
        results: Results of one preset.

    Returns:
        The figure.

    Raises:
        ResultsError: `full` has no complete episode or no deployment test has results.
    """
    present = set(results.episodes["experiment"])
    deployed = [n for n in DEPLOYMENT_EXPERIMENTS if n in present]
    if REFERENCE_EXPERIMENT not in present or not deployed:
        raise ResultsError(
            f"{results.root}: the deployment figure needs complete episodes of {REFERENCE_EXPERIMENT} and of at "
            f"least one of {list(DEPLOYMENT_EXPERIMENTS)}"
        )
    fig = Figure(figsize=(3 * PANEL_SIZE[0] * 0.8, 2 * PANEL_SIZE[1] + 0.8), layout="constrained")
    grid = fig.add_gridspec(2, 3)
    top = [fig.add_subplot(grid[0, 0])]
    top += [fig.add_subplot(grid[0, i], sharex=top[0], sharey=top[0]) for i in (1, 2)]
    ratios = {}
    reference = results.select(experiment=REFERENCE_EXPERIMENT)
    ref_rows = _last_episodes(reference.episodes)
    for ax, name in zip(top, (REFERENCE_EXPERIMENT, *DEPLOYMENT_EXPERIMENTS), strict=True):
        data = results.select(experiment=name)
        chosen = stats.last_episode(data.episodes, data.epochs)
        if chosen is None:
            _no_data(ax, "no results")
            ax.set_title(name)
            continue
        seed, episode = chosen
        plot_progression(stats.epoch_progression(data.epochs, seed, episode), ax)
        ax.set_title(f"{name}: episode {episode}, seed {seed}\n{_robots(results.runs, name)}", fontsize=10)
        if ax is not top[0]:
            ax.set_ylabel("")
            ax.tick_params(labelleft=False)
        if name != REFERENCE_EXPERIMENT and not data.episodes.empty:
            ratios[name] = stats.deployment_ratio(ref_rows, data.episodes)
    bottom = fig.add_subplot(grid[1, :])
    plot_deployment_ratio(ratios, bottom)
    bottom.set_title(f"Deployed vs trained ({REFERENCE_EXPERIMENT}, last episode) median maximum reward per skill")
    runs = {k: v for k, v in results.runs.items() if k.experiment in (REFERENCE_EXPERIMENT, *deployed)}
    fig.suptitle(f"Testing the trained full model with a switch removed at deployment\n{stats.scale_label(runs)}")
    _legend(fig, top[0])
    return fig


def skill_acquisition_markdown(results: Results) -> str:
    """The skill-acquisition table (Markdown): first episode the median robot passes each skill, vs the paper.

    Args:
        results: Results of one preset.

    Returns:
        Markdown text.
    """
    names = [n for n in TRAINING_EXPERIMENTS if n in set(results.episodes["experiment"])]
    episodes = results.episodes.loc[results.episodes["experiment"].isin(names)]
    table = stats.first_passing_episode(episodes)
    header = ["skill", "paper (full)", *names]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for skill in SKILL_ORDER:
        cells = [SKILL_LABELS[skill], PAPER_ACQUISITION[skill]]
        cells += ["never" if pd.isna(table.loc[skill, n]) else str(int(table.loc[skill, n])) for n in names]
        lines.append("| " + " | ".join(cells) + " |")
    recorded = [str(int(episodes.loc[episodes["experiment"] == n, "episode"].max()) + 1) for n in names]
    lines.append("| episodes recorded | " + " | ".join([str(PAPER_EPISODES), *recorded]) + " |")
    lines.append("| robots | not stated | " + " | ".join(_robots(results.runs, n) for n in names) + " |")
    runs = {k: v for k, v in results.runs.items() if k.experiment in names}
    return "\n".join(
        [
            "# Skill acquisition",
            "",
            f"First episode at which the median robot passes each skill. {stats.scale_label(runs)}.",
            "",
            *lines,
            "",
            "A skill is passed in an episode when at least half of the robots (all seeds pooled) reached its passing "
            "score (the `passed` column of episodes.csv). Episodes are numbered from 0 as in episodes.csv; the "
            "paper's column quotes its text (\"learn to roll over in only two episodes, kneel in four, crouch and "
            'crawl in five, stand in ten, and refine its walking skill during episodes 15 to 53"). "never": not '
            "passed in the episodes recorded.",
            "",
        ]
    )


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


def main(
    results_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    preset: str | None = None,
    log: Callable[[str], None] | None = None,
) -> list[Path]:
    """Draw every figure there is data for, from `results_dir` into `out_dir`.

    Figures are drawn from one preset (see `choose_preset`), so no figure mixes scales. An experiment without
    results is skipped with a message; a run still in progress contributes the episodes it has.

    Args:
        results_dir: The results root.
        out_dir: Where figures go (created if needed).
        preset: Preset to draw; the largest-scale one present when None.
        log: Receives one line per skipped figure or notice (default: standard error).

    Returns:
        The files written.

    Raises:
        ResultsError: The results folder is missing or does not follow the schema (naming the file and problem).
    """
    log = log or (lambda message: print(message, file=sys.stderr))
    everything = load_results(results_dir)
    chosen = choose_preset(everything, preset)
    others = sorted(set(everything.presets()) - {chosen})
    if others:
        log(f"drawing preset {chosen!r}; not drawn: runs at preset(s) {others} (pass preset= to draw those)")
    results = everything.select(preset=chosen)
    known = set(TRAINING_EXPERIMENTS) | set(DEPLOYMENT_EXPERIMENTS)
    own = sorted(set(results.experiments) - known)  # a user's own experiments (e.g. a custom reward graph)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def save(figure: Figure, name: str) -> None:
        path = out / name
        figure.savefig(path, dpi=DPI)
        written.append(path)

    has_rows = set(results.episodes["experiment"]) | set(results.epochs["experiment"])
    for name in [*TRAINING_EXPERIMENTS, *own]:
        if name in has_rows:
            save(training_figure(results, name), TRAINING_FILE.format(experiment=name))
        else:
            log(f"skipped {TRAINING_FILE.format(experiment=name)}: no results for {name!r} at preset {chosen!r}")
    _try(lambda: save(ablation_figure(results), ABLATION_FILE), ABLATION_FILE, log)
    _try(lambda: save(deployment_figure(results), DEPLOYMENT_FILE), DEPLOYMENT_FILE, log)
    if set(TRAINING_EXPERIMENTS) & set(results.episodes["experiment"]):
        path = out / ACQUISITION_FILE
        path.write_text(skill_acquisition_markdown(results), encoding="utf-8")
        written.append(path)
    else:
        log(f"skipped {ACQUISITION_FILE}: no complete training episode at preset {chosen!r}")
    written += _diagrams(out, log)
    return written


def _try(draw: Callable[[], None], name: str, log: Callable[[str], None]) -> None:
    """Draw a comparison figure, or say why it is skipped when the data it compares are not there yet."""
    try:
        draw()
    except ResultsError as error:
        log(f"skipped {name}: {error}")


def _diagrams(out: Path, log: Callable[[str], None]) -> list[Path]:
    try:
        from repro.plots.diagrams import draw_all_structures
    except ImportError as error:
        log(f"skipped reward-structure diagrams: {error}")
        return []
    return [Path(p) for p in draw_all_structures(out)]


def _robots(runs: Mapping[RunKey, Mapping], experiment: str) -> str:
    counts = [int(meta["num_robots"]) for key, meta in runs.items() if key.experiment == experiment]
    if not counts:
        return "no runs"
    if len(counts) == 1:
        return f"{counts[0]} robots"
    return f"{sum(counts)} robots ({len(counts)} seeds)"


def _experiment_order(names: pd.Series) -> list[str]:
    """Experiments in the registry's order (unknown names last, alphabetically), so legends read the same."""
    known = [*TRAINING_EXPERIMENTS, *DEPLOYMENT_EXPERIMENTS]
    return sorted(set(names), key=lambda n: (known.index(n) if n in known else len(known), n))


def _last_episodes(episodes: pd.DataFrame) -> pd.DataFrame:
    """Each seed's last complete episode: the trained policy a deployment test starts from."""
    last = episodes.groupby("seed")["episode"].transform("max")
    return episodes.loc[episodes["episode"] == last]


__all__: Sequence[str] = [
    "ablation_figure",
    "choose_preset",
    "deployment_figure",
    "main",
    "plot_deployment_ratio",
    "plot_max_reward",
    "plot_progression",
    "plot_skill_comparison",
    "skill_acquisition_markdown",
    "training_figure",
]
