"""Figures drawn from results/ alone: never imports the simulator, the env, torch or the trainer.

Which experiments a figure groups (the structure ablations, the deployment tests, the untrained controls and which
floor each training figure draws) and their titles come from the experiment registry, the one home of that idea:
`repro.experiments.registry` is import-light (the reward structures' names and numpy, nothing that simulates or
trains), unlike `repro.experiments` as a whole. Colours are the figures' own. `repro.plots.figures.main` draws
every figure it has data for.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from repro.experiments.registry import EXPERIMENTS, Experiment
from repro.results import SKILL_ORDER, preset_base
from repro.rewards.skills import DEFAULT_REWARDS

if TYPE_CHECKING:
    from repro.results import Results

REFERENCE_EXPERIMENT = EXPERIMENTS.tagged("method")[0].name  # full: what the ablations and deployments compare to
TRAINING_EXPERIMENTS = tuple(e.name for e in EXPERIMENTS.training if e.updates)  # the method and its ablations
UNTRAINED_EXPERIMENTS = tuple(e.name for e in EXPERIMENTS.training if not e.updates)  # the floors (tag control)
STRUCTURE_ABLATIONS = tuple(e.name for e in EXPERIMENTS.tagged("reward-structure"))  # drawn against full
DEPLOY_CONTROL = next(e.name for e in EXPERIMENTS.deployment if "control" in e.tags)  # the ratios' denominator
DEPLOYMENT_EXPERIMENTS = tuple(e.name for e in EXPERIMENTS.deployment if e.name != DEPLOY_CONTROL)
PRESET_PREFERENCE = ("paper", "cpu", "smoke")  # the preset drawn when none is named: the first one with results

# What each experiment changes relative to the full method: the registry's summary; used in figure titles.
EXPERIMENT_TITLES = {e.name: e.summary for e in EXPERIMENTS.values()}


def _switches(experiment: Experiment) -> tuple[bool, bool, bool]:
    return experiment.ego_centric, experiment.cpg, experiment.clamp


def rewards_of(experiment: str) -> tuple[str, str]:
    """(the experiment's registry name, its skill rewards' version), from the name `registry.with_rewards` gives:
    `full-rewards_v2` -> (`full`, `v2`), `full` -> (`full`, the default version)."""
    base, on_other_rewards, version = experiment.partition("-rewards_")
    return (base, version) if on_other_rewards else (experiment, DEFAULT_REWARDS)


def floor_experiment(experiment: str) -> str | None:
    """The untrained control a training figure draws as its floor: the one played in the experiment's environment
    (its ego-centric, CPG and clamp switches: `untrained-no-clamp` for `no-clamp`), else the one in the method's
    environment (`untrained`; also for a user's own experiment). None for an untrained control itself. A run on
    other skill rewards (`full-rewards_v2`, `registry.with_rewards`) is drawn over the control on the same rewards."""
    base, version = rewards_of(experiment)
    if version != DEFAULT_REWARDS:
        floor = floor_experiment(base)
        return None if floor is None else f"{floor}-rewards_{version}"
    if experiment in UNTRAINED_EXPERIMENTS:
        return None
    controls = [EXPERIMENTS[n] for n in UNTRAINED_EXPERIMENTS]
    own = EXPERIMENTS.get(experiment, EXPERIMENTS[REFERENCE_EXPERIMENT])
    same = [c.name for c in controls if _switches(c) == _switches(own)]
    method = [c.name for c in controls if _switches(c) == _switches(EXPERIMENTS[REFERENCE_EXPERIMENT])]
    return (same or method or [None])[0]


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
    "untrained": "#7f7f7f",
    "untrained-no-clamp": "#ff9896",
    "deploy-full": "#000000",
    "deploy-no-cpg": "#2ca02c",
    "deploy-no-clamp": "#d62728",
}

# What `repro figures` draws from results (structure diagrams need none; render's and bench's files are not its own).
DRAWN_FROM_RESULTS = ("training_*.png", "ablation_*.png", "against_full_*.png", "before_after_*.png", "deployment*.png",
                      "diagnostics_*.png", "forks_*.png", "*.md")
DRAWN_ON_REQUEST = ("study_*",)  # `repro figures --study` draws these; the default pass leaves them alone


def drawable_preset(results: Results) -> str | None:
    """The preset to draw when none is named: among presets with a complete episode, the preferred one.

    Presets rank by their base name (`paper`, `cpu`, `smoke`, then others; `cpu-episodes6` ranks as `cpu`), then
    the preset itself before its renamed variants (the campaign's `cpu` before a study's `cpu-episodes2`), then by
    how many episode rows they hold. A run started and stopped before its first episode ended has nothing to draw,
    so it never hides results beside it. None when no run has a complete episode.
    """
    rows = results.episodes["preset"].value_counts()
    if rows.empty:
        return None

    def rank(preset: str) -> tuple:
        base = preset_base(preset)
        order = PRESET_PREFERENCE.index(base) if base in PRESET_PREFERENCE else len(PRESET_PREFERENCE)
        return order, preset != base, -int(rows[preset]), preset

    return min(rows.index, key=rank)


def stale_figures(out_dir: Path, written: Iterable[Path]) -> list[Path]:
    """Files in `out_dir` that `repro figures` draws from results but did not draw this time."""
    fresh = {Path(p).resolve() for p in written}
    found = {p for pattern in DRAWN_FROM_RESULTS for p in Path(out_dir).glob(pattern)}
    found -= {p for pattern in DRAWN_ON_REQUEST for p in Path(out_dir).glob(pattern)}
    return sorted(p for p in found if p.resolve() not in fresh)


__all__ = [
    "DEPLOYMENT_EXPERIMENTS",
    "DEPLOY_CONTROL",
    "DRAWN_FROM_RESULTS",
    "EXPERIMENT_COLOURS",
    "EXPERIMENT_TITLES",
    "PRESET_PREFERENCE",
    "REFERENCE_EXPERIMENT",
    "SKILL_COLOURS",
    "SKILL_LABELS",
    "STRUCTURE_ABLATIONS",
    "TRAINING_EXPERIMENTS",
    "UNTRAINED_EXPERIMENTS",
    "drawable_preset",
    "floor_experiment",
    "rewards_of",
    "stale_figures",
]
