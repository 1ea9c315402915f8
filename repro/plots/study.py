"""The learning study (issue 13): variants of one base preset side by side, each against its untrained floor.

A variant is the base preset renamed by `repro run --set` or `--robot` (`cpu-episodes2-sigma_init-1.0` is a
variant of `cpu-episodes2`). Its floor is the `untrained` run of the same preset when there is one, else that of
the longest shorter name it was renamed from (down to the base): a setting that changes neither the initial
policy nor how its actions are sampled (the learning rate, its schedule) leaves the untrained run as it is, so
such variants share the floor of the preset they vary; the table says which floor each row uses. Robots of every
seed are pooled, as everywhere in the figures. Variants are compared at equal robot-steps (episodes x robots), so a
variant with more robots (`--set num_robots=64`) sits beside the base's later episodes.
"""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

from repro.plots import REFERENCE_EXPERIMENT, SKILL_LABELS, floor_experiment, stats
from repro.results import Results, ResultsError, load_results

TRAINED = REFERENCE_EXPERIMENT  # the study varies how full learns
UNTRAINED = floor_experiment(TRAINED)  # its untrained floor
STUDY_SKILLS = ("roll_over", "kneel")  # the early skills a short run can show
STUDY_FILE = "study_{base}.png"
STUDY_TABLE_FILE = "study_{base}.md"
BAND_ALPHA = 0.15
FLOOR_STYLE = {"linestyle": (0, (4, 2)), "linewidth": 1.0}


def study_variants(results: Results, base: str) -> list[str]:
    """The presets `full` was trained at that are `base` or one of its variants, the base first."""
    presets = [p for p in results.presets(TRAINED) if p == base or p.startswith(f"{base}-")]
    if not presets:
        raise ResultsError(f"{results.root}: no {TRAINED!r} runs at preset {base!r} or a variant of it")
    return sorted(presets, key=lambda p: (p != base, p))


def floor_preset(results: Results, preset: str, base: str) -> str | None:
    """The preset whose untrained run is `preset`'s floor (module doc): `preset` itself, else the longest of its
    prefixes down to `base` that has one (the floor of `cpu-x-icub-v2_7-learning_rate0.001` is that of
    `cpu-x-icub-v2_7`, same robot); None if none has."""
    have = set(results.presets(UNTRAINED))
    parts = preset.removeprefix(base).split("-")
    for end in range(len(parts), 0, -1):
        candidate = base + "-".join(parts[:end])
        if candidate in have:
            return candidate
    return None


def _median_best(results: Results, experiment: str, preset: str) -> pd.DataFrame:
    """Per (episode, skill): quartiles of the robots' best raw reward and the fraction passing, seeds pooled, and
    one seed's robot-steps by the episode's end."""
    rows = results.select(experiment=experiment, preset=preset).episodes
    out = stats.episode_summary(rows)[["episode", "skill", "q1", "median", "q3", "robots", "passing"]]
    per_episode = rows.groupby(["episode", "skill"])
    seeds = per_episode["seed"].agg(lambda s: ",".join(map(str, sorted(set(s)))))
    steps = per_episode["global_step"].max()  # one seed's robot-steps at the episode's end (seeds run alike)
    return out.merge(seeds.rename("seeds").reset_index(), on=["episode", "skill"]).merge(
        steps.rename("robot_steps").reset_index(), on=["episode", "skill"])


def study_rows(results: Results, base: str) -> pd.DataFrame:
    """One row per (variant, episode, skill): the trained quartiles and pass fraction beside the floor's median and
    pass fraction (the floor's own episode where it has it, else its last), with the seeds that have the episode."""
    frames = []
    for preset in study_variants(results, base):
        trained = _median_best(results, TRAINED, preset)
        if trained.empty:  # a run still in its first episode
            continue
        trained.insert(0, "variant", preset)
        floor = floor_preset(results, preset, base)
        trained["floor_preset"] = floor
        trained["floor_median"] = trained["floor_passing"] = float("nan")
        trained["floor_seeds"] = ""
        if floor is not None:
            untrained = _median_best(results, UNTRAINED, floor).set_index(["skill", "episode"]).sort_index()
            for i, row in trained.iterrows():
                if row["skill"] not in untrained.index.get_level_values(0):
                    continue
                levels = untrained.loc[row["skill"]]
                level = levels.loc[row["episode"]] if row["episode"] in levels.index else levels.iloc[-1]
                trained.loc[i, ["floor_median", "floor_passing", "floor_seeds"]] = (
                    level["median"],
                    level["passing"],
                    level["seeds"],
                )
        frames.append(trained)
    return pd.concat(frames, ignore_index=True)


def _diagnostics(results: Results, preset: str) -> tuple[float, float]:
    """(median first-update KL across seeds, median action std at the last update across seeds)."""
    rows = results.select(experiment=TRAINED, preset=preset).diagnostics
    if rows.empty:
        return float("nan"), float("nan")
    ordered = rows.sort_values("update")
    first = ordered.groupby("seed").head(1)["kl"].median()
    last = ordered.groupby("seed").tail(1)["action_std"].median()
    return float(first), float(last)


def study_figure(results: Results, base: str) -> Figure:
    """One panel per early skill: each variant's median best reward at the end of each episode, against its robot-steps
    (quartile band, the episode numbered on the point), its floor dashed."""
    rows = study_rows(results, base)
    variants = list(dict.fromkeys(rows["variant"]))
    fig = Figure(figsize=(5.5 * len(STUDY_SKILLS), 4.2), layout="constrained")
    axes = fig.subplots(1, len(STUDY_SKILLS), squeeze=False)[0]
    colours = {v: f"C{i % 10}" for i, v in enumerate(variants)}
    for ax, skill in zip(axes, STUDY_SKILLS, strict=True):
        for variant in variants:
            part = rows.loc[(rows["variant"] == variant) & (rows["skill"] == skill)].sort_values("episode")
            if part.empty:
                continue
            x = part["robot_steps"] / 1e3
            seeds = ",".join(sorted(set(",".join(part["seeds"]).split(",")), key=int))
            label = f"{variant.removeprefix(base).lstrip('-') or 'base'} (seeds {seeds})"
            ax.fill_between(x, part["q1"], part["q3"], color=colours[variant], alpha=BAND_ALPHA, linewidth=0)
            ax.plot(x, part["median"], color=colours[variant], marker="o", label=label, gid=f"study:{variant}")
            for x_at, y_at, episode in zip(x, part["median"], part["episode"], strict=True):  # counted from 1
                ax.annotate(str(episode + 1), (x_at, y_at), textcoords="offset points", xytext=(4, 4), fontsize=7,
                            color=colours[variant])  # fmt: skip
            if part["floor_median"].notna().any():
                ax.plot(x, part["floor_median"], color=colours[variant], gid=f"floor:{variant}", **FLOOR_STYLE)
        ax.set_title(f"{SKILL_LABELS[skill]}: median robot's best reward", fontsize=10)
        ax.set_xlabel("robot-steps per seed (thousands; numbers: the episode)")
        ax.set_ylim(0.0, 1.02)
    axes[0].set_ylabel("best reward in the episode (band: quartiles)")
    axes[-1].legend(fontsize=8, title="variant (dashed: its untrained floor)", title_fontsize=8)
    fig.suptitle(f"Learning study: variants of preset {base}, full vs the untrained floor; robots of all seeds pooled",
                 fontsize=11)  # fmt: skip
    return fig


def study_markdown(results: Results, base: str) -> str:
    """The study table: per variant and episode, the early skills' median best reward and pass fraction beside the
    floor, with the first update's KL and the final action std."""
    rows = study_rows(results, base)
    lines = [
        f"# Learning study: variants of preset `{base}`",
        "",
        "Each cell: `full`'s median robot's best reward in the episode (the share of robots passing) / the untrained "
        "floor's. Robots of every seed pooled. KL: the first update's (median over seeds); std: the action standard "
        "deviation at the last update. Robot-steps: one seed's, by the episode's end (compare variants at equal ones).",
        "",
        "| variant | seeds (floor: preset, seeds) | episode | robot-steps | "
        + " | ".join(f"{SKILL_LABELS[s]}: full / floor" for s in STUDY_SKILLS)
        + " | first KL | final std |",
        "|---|---|---:|---:|" + "---:|" * len(STUDY_SKILLS) + "---:|---:|",
    ]
    for variant, part in rows.groupby("variant", sort=False):
        kl, std = _diagnostics(results, variant)
        floor = part["floor_preset"].iloc[0]
        for episode, at in part.groupby("episode"):
            first = at.iloc[0]
            who = f"{first['seeds']} ({floor}, {first['floor_seeds']})" if floor else first["seeds"]
            cells = []
            for skill in STUDY_SKILLS:
                r = at.loc[at["skill"] == skill].iloc[0]
                floor_cell = (
                    "-" if pd.isna(r["floor_median"]) else f"{r['floor_median']:.2f} ({r['floor_passing']:.0%})"
                )
                cells.append(f"{r['median']:.2f} ({r['passing']:.0%}) / {floor_cell}")
            head = f"| {variant} | {who} | {episode + 1} | {first['robot_steps']:,} | "
            lines.append(head + " | ".join(cells) + f" | {kl:.2f} | {std:.2f} |")
    return "\n".join(lines) + "\n"


def write_study(results_dir: str | os.PathLike, out_dir: str | os.PathLike, base: str) -> list[Path]:
    """Draw the study of `base`'s variants into `out_dir` (`STUDY_FILE`, `STUDY_TABLE_FILE`); returns the files."""
    results = load_results(results_dir)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figure, table = out / STUDY_FILE.format(base=base), out / STUDY_TABLE_FILE.format(base=base)
    study_figure(results, base).savefig(figure, dpi=120)
    table.write_text(study_markdown(results, base), encoding="utf-8")
    return [figure, table]
