"""Figures drawn from results/ alone: never imports the simulator, the trainer or the experiment registry.

The experiment groupings below mirror the registry's fixed names (repro.experiments), repeated here so that
drawing figures stays import-light; `repro.plots.figures.main` draws every figure it has data for.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from repro.results import SKILL_ORDER

if TYPE_CHECKING:
    from repro.results import Results

TRAINING_EXPERIMENTS = ("full", "single", "sum", "linear", "tree", "no-ego", "no-cpg", "no-clamp")
STRUCTURE_ABLATIONS = ("single", "sum", "linear", "tree")  # drawn against "full" on shared axes
DEPLOYMENT_EXPERIMENTS = ("deploy-no-cpg", "deploy-no-clamp")  # evaluated from a trained "full" checkpoint
REFERENCE_EXPERIMENT = "full"
PRESET_PREFERENCE = ("paper", "cpu", "smoke")  # the preset drawn when none is named: the first one with results

# What each experiment changes relative to the full method, in the paper's words; used in figure titles.
EXPERIMENT_TITLES = {
    "full": "graph reward, ego-centric representation, CPG signal and action clamping",
    "single": "single reward for the final goal",
    "sum": "sum of all skill rewards",
    "linear": "linear list reward (roll over, kneel, crouch, crawl, stand, walk)",
    "tree": "tree-structured reward",
    "no-ego": "without ego-centric representation (world frame)",
    "no-cpg": "without CPG signal",
    "no-clamp": "without action clamping",
    "deploy-no-cpg": "trained full model, CPG signal removed at deployment",
    "deploy-no-clamp": "trained full model, action clamping removed at deployment",
}

SKILL_LABELS = {skill: skill.replace("_", " ") for skill in SKILL_ORDER}

# One fixed colour per skill and per experiment, the same in every figure (matplotlib's tab10 hues).
SKILL_COLOURS = {
    "roll_over": "#1f77b4",
    "kneel": "#ff7f0e",
    "crouch": "#2ca02c",
    "crawl": "#d62728",
    "stand": "#9467bd",
    "walk": "#8c564b",
}
EXPERIMENT_COLOURS = {
    "full": "#000000",
    "single": "#e377c2",
    "sum": "#bcbd22",
    "linear": "#17becf",
    "tree": "#ff7f0e",
    "no-ego": "#1f77b4",
    "no-cpg": "#2ca02c",
    "no-clamp": "#d62728",
    "deploy-no-cpg": "#2ca02c",
    "deploy-no-clamp": "#d62728",
}

# What `repro figures` draws from results (structure diagrams need none; render's and bench's files are not its own).
DRAWN_FROM_RESULTS = ("training_*.png", "ablation_*.png", "deployment*.png", "*.md")


def drawable_preset(results: Results) -> str | None:
    """The preset to draw when none is named: among presets with a complete episode, the preferred one.

    Presets rank by their base name (`paper`, `cpu`, `smoke`, then others; `cpu-episodes6` ranks as `cpu`), then by
    how many episode rows they hold. A run started and stopped before its first episode ended has nothing to draw,
    so it never hides results beside it. None when no run has a complete episode.
    """
    rows = results.episodes["preset"].value_counts()
    if rows.empty:
        return None

    def rank(preset: str) -> tuple:
        base = preset.split("-")[0]
        order = PRESET_PREFERENCE.index(base) if base in PRESET_PREFERENCE else len(PRESET_PREFERENCE)
        return order, -int(rows[preset]), preset

    return min(rows.index, key=rank)


def stale_figures(out_dir: Path, written: Iterable[Path]) -> list[Path]:
    """Files in `out_dir` that `repro figures` draws from results but did not draw this time."""
    fresh = {Path(p).resolve() for p in written}
    found = {p for pattern in DRAWN_FROM_RESULTS for p in Path(out_dir).glob(pattern)}
    return sorted(p for p in found if p.resolve() not in fresh)


__all__ = [
    "DEPLOYMENT_EXPERIMENTS",
    "DRAWN_FROM_RESULTS",
    "EXPERIMENT_COLOURS",
    "EXPERIMENT_TITLES",
    "PRESET_PREFERENCE",
    "REFERENCE_EXPERIMENT",
    "SKILL_COLOURS",
    "SKILL_LABELS",
    "STRUCTURE_ABLATIONS",
    "TRAINING_EXPERIMENTS",
    "drawable_preset",
    "stale_figures",
]
