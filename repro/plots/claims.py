"""The paper's claims checked against the results of one preset: one row per claim, with the paper's words, our
number with its spread across seeds and a verdict (`claims.md`, written by `repro figures`).

Every number is read from episodes.csv: pass fractions (robots whose maximum raw reward reached the passing score,
the `passed` column) in each seed's last episode, the episode in which the median robot first passes a skill, and
deployment reward ratios. A claim about learning is only called reproduced where the run beats its untrained floor.
A claim that names a pose (sitting, prone, a gorilla-like motion) is checked on the skills never passed; its "why"
adds where `repro inspect` found the robots of each seed's latest inspected policy (poses.csv), if anyone ran it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from repro.experiments.registry import EXPERIMENTS, campaign_seeds
from repro.plots import DEPLOY_CONTROL, REFERENCE_EXPERIMENT, SKILL_LABELS, stats
from repro.results import SKILL_ORDER, Results

REPRODUCED = "reproduced"
NOT_AT_SCALE = "not reproduced at this scale"
CONTRADICTED = "contradicted"
OPEN = "open"  # the runs it needs are missing or unfinished
CLEARLY_BELOW = 0.2  # "most agents could not": under half pass, this much fewer than full's

# "learn to roll over in only two episodes, kneel in four, crouch and crawl in five, stand in ten, and refine its
# walking skill during episodes 15 to 53"
PAPER_EPISODE = {"roll_over": 2, "kneel": 4, "crouch": 5, "crawl": 5, "stand": 10, "walk": 15}
BEYOND_KNEEL_AND_CROUCH = ("crawl", "stand", "walk")


@dataclass(frozen=True)
class Finding:
    ours: str
    verdict: str
    why: str


@dataclass(frozen=True)
class Claim:
    experiment: str  # whose runs the claim is about
    paper: str  # the paper's words
    check: Callable[[Results], Finding]


def _seed_count(n: int) -> str:
    return f"{n} seed" + ("" if n == 1 else "s")


def _spread(values: Sequence[float], percent: bool = True) -> str:
    """`median (min-max), n seeds` of per-seed values."""
    show = (lambda v: f"{v:.0%}") if percent else (lambda v: f"{v:.2f}")
    n = _seed_count(len(values))
    if min(values) == max(values):
        return f"{show(values[0])} ({'each of ' if len(values) > 1 else ''}{n})"
    return f"{show(float(np.median(values)))} ({show(min(values))}-{show(max(values))}, {n})"


def _seeds(results: Results, experiment: str) -> list[int]:
    return sorted(set(results.select(experiment=experiment).episodes["seed"]))


def _last_pass(results: Results, experiment: str, skill: str) -> list[float]:
    """Per seed, the fraction of robots passing `skill` in that seed's last episode."""
    out = []
    for seed in _seeds(results, experiment):
        rows = results.select(experiment=experiment, seed=seed).episodes
        last = rows.loc[(rows["episode"] == rows["episode"].max()) & (rows["skill"] == skill)]
        out.append(float(last["passed"].mean()) if len(last) else 0.0)
    return out


def _median_passes(results: Results, experiment: str, skill: str) -> list[bool]:
    """Per seed, whether the median robot passes `skill` in the last episode."""
    return [f >= stats.MEDIAN_ROBOT_FRACTION for f in _last_pass(results, experiment, skill)]


def _acquired(results: Results, experiment: str, skill: str) -> dict[int, int | None]:
    """Per seed, the episode (counted from 1) in which the median robot first passes `skill`, or None."""
    out = {}
    for seed in _seeds(results, experiment):
        table = stats.first_passing_episode(results.select(experiment=experiment, seed=seed).episodes)
        first = table.loc[skill, experiment]
        out[seed] = None if pd.isna(first) else int(first) + 1
    return out


def _episodes_of(results: Results, experiment: str) -> str:
    """`9 of 20 episodes, running` per seed, for the claims whose runs are unfinished."""
    parts = []
    for key, meta in sorted(results.runs.items(), key=lambda item: item[0].seed):
        if key.experiment == experiment:
            done = results.select(experiment=experiment, seed=key.seed).episodes["episode"].nunique()
            planned = meta.get("episodes", "?")
            parts.append(f"seed {key.seed}: {done} of {planned} episodes, {meta['status']}")
    return "; ".join(parts)


def _finished(results: Results, experiment: str) -> bool:
    runs = [meta for key, meta in results.runs.items() if key.experiment == experiment]
    return bool(runs) and all(meta["status"] == "finished" for meta in runs)


def _floor_pass(results: Results, experiment: str, skill: str) -> float | None:
    """The untrained floor's pass fraction of `skill` (all its robots, episodes and seeds), or None without one."""
    passed = (stats.untrained_floor(results, experiment) or {}).get("passed", pd.Series(dtype=float))
    return float(passed[skill]) if skill in passed.index else None


def _where(results: Results, experiment: str, pose: str | None) -> str:
    """Where `repro inspect` found `experiment`'s robots, per seed (`stats.newest_poses`): the share of the second
    half in `pose` (and full's, for contrast) and in the most common pose; or that nobody inspected them."""
    found = stats.newest_poses(results.select(experiment=experiment).poses)
    if found.empty:
        return "where its robots are is not recorded yet (`repro inspect` of its final policies records it)"

    def name(p: str) -> str:
        return p.replace("_", " ")

    def shares(rows: pd.DataFrame) -> pd.DataFrame:  # seeds x every pose
        return stats.pose_table(rows).droplevel("experiment")

    share = shares(found)
    top = share.idxmax(axis=1)
    parts = [f"{name(pose)} {'/'.join(f'{v:.0%}' for v in share[pose])}"] if pose else []
    if (top != pose).any():
        parts.append("most often " + "/".join(f"{name(top[s])} {share.loc[s, top[s]]:.0%}" for s in share.index))
    def seeds(table: pd.DataFrame) -> str:
        return f"{'seed' if len(table) == 1 else 'seeds'} {'/'.join(map(str, table.index))}"

    context = [seeds(share)]
    full = stats.newest_poses(results.select(experiment=REFERENCE_EXPERIMENT).poses) if pose else pd.DataFrame()
    if not full.empty:
        full_share = shares(full)
        context.append(f"full's {seeds(full_share)}: {name(pose)} {'/'.join(f'{v:.0%}' for v in full_share[pose])}")
    episodes = "/".join(map(str, sorted(set(found["episode"]))))
    context.append(f"`repro inspect` of the episode-{episodes} policies, {found['robots'].min()} robots each")
    return f"{', '.join(parts)} of the episode's second half ({'; '.join(context)})"


def _missing(results: Results, *experiments: str) -> Finding | None:
    absent = [e for e in experiments if not _seeds(results, e)]
    if absent:
        return Finding("-", OPEN, f"no {' or '.join(absent)} run at this preset")
    return None


def _so_far(found: Finding, waiting_for: str) -> Finding:
    """`found` as an open verdict: what the runs show so far, and what it waits for."""
    return Finding(found.ours, OPEN, f"so far {found.verdict}: {found.why}; {waiting_for}")


def _unless_unfinished(experiment: str, check: Callable[[Results], Finding]) -> Callable[[Results], Finding]:
    """An ablation's verdict stays open while its runs or full's (the contrast) are unfinished, unless the runs so far
    contradict it: a skill passed is passed, but "never" and "most fail" need the whole runs."""

    def settled(results: Results) -> Finding:
        found = check(results)
        unfinished = [e for e in (experiment, REFERENCE_EXPERIMENT) if not _finished(results, e)]
        if found.verdict in (CONTRADICTED, OPEN) or not unfinished:
            return found
        return _so_far(found, "; ".join(f"{e}: {_episodes_of(results, e)}" for e in unfinished))

    return settled


def acquisition(skill: str) -> Claim:
    label = SKILL_LABELS[skill]

    def check(results: Results) -> Finding:
        missing = _missing(results, REFERENCE_EXPERIMENT)
        if missing:
            return missing
        acquired = _acquired(results, REFERENCE_EXPERIMENT, skill)
        ours = ", ".join(f"{'never' if e is None else f'episode {e}'} (seed {s})" for s, e in acquired.items())
        ours += f"; last episode {_spread(_last_pass(results, REFERENCE_EXPERIMENT, skill))} pass"
        floor = _floor_pass(results, REFERENCE_EXPERIMENT, skill)
        reached = [e for e in acquired.values() if e is not None]
        if floor is None:
            return Finding(ours, OPEN, "no untrained run at this preset: chance passes are not ruled out")
        floor_text = f"untrained: {floor:.0%} pass"
        if floor >= stats.MEDIAN_ROBOT_FRACTION:
            return Finding(ours, NOT_AT_SCALE, f"the untrained policy passes it too ({floor_text})")
        if len(reached) == len(acquired):
            return Finding(ours, REPRODUCED, f"the median robot passes {label} in every seed, by episode "
                           f"{max(reached)} (paper: {PAPER_EPISODE[skill]}); {floor_text}")  # fmt: skip
        if not _finished(results, REFERENCE_EXPERIMENT):
            return Finding(ours, OPEN, f"not passed yet in {len(acquired) - len(reached)} seed(s); "
                           f"{_episodes_of(results, REFERENCE_EXPERIMENT)}")  # fmt: skip
        return Finding(ours, NOT_AT_SCALE, f"passed in {len(reached)} of {len(acquired)} seeds; {floor_text}")

    return Claim(REFERENCE_EXPERIMENT, f"{label} by episode {PAPER_EPISODE[skill]}"
                 + (" (walking refined over episodes 15-53)" if skill == "walk" else ""), check)  # fmt: skip


def never_stands(experiment: str, paper: str, pose: str | None) -> Claim:
    """The claim that `experiment` gets stuck (in `repro.rewards.poses`' `pose`, if it names one) instead of
    standing: its median robot never stands while full's does."""

    def check(results: Results) -> Finding:
        missing = _missing(results, experiment, REFERENCE_EXPERIMENT)
        if missing:
            return missing
        stands = _median_passes(results, experiment, "stand")
        ours = f"stand {_spread(_last_pass(results, experiment, 'stand'))} pass in the last episode"
        note = "; " + _where(results, experiment, pose)
        if any(stands):
            return Finding(ours, CONTRADICTED, f"its median robot stands in {sum(stands)} seed(s)")
        if not any(_median_passes(results, REFERENCE_EXPERIMENT, "stand")):
            return Finding(ours, NOT_AT_SCALE, "full does not stand either, so the contrast is not shown" + note)
        return Finding(ours, REPRODUCED, "it never stands while full does" + note)

    return Claim(experiment, paper, _unless_unfinished(experiment, check))


def stuck_prone(results: Results) -> Finding:
    """tree: the median robot rolls over (prone) but does not kneel, while full's kneels."""
    missing = _missing(results, "tree", REFERENCE_EXPERIMENT)
    if missing:
        return missing
    rolls, kneels = _median_passes(results, "tree", "roll_over"), _median_passes(results, "tree", "kneel")
    ours = (f"roll over {_spread(_last_pass(results, 'tree', 'roll_over'))}, "
            f"kneel {_spread(_last_pass(results, 'tree', 'kneel'))} pass")  # fmt: skip
    where = "; " + _where(results, "tree", "prone")
    if any(kneels):
        return Finding(ours, CONTRADICTED, f"its median robot kneels in {sum(kneels)} seed(s)" + where)
    if not all(rolls):
        return Finding(ours, NOT_AT_SCALE, "its median robot does not even reach prone in every seed")
    if not any(_median_passes(results, REFERENCE_EXPERIMENT, "kneel")):
        return Finding(ours, NOT_AT_SCALE, "full stops at prone too, so the contrast is not shown" + where)
    return Finding(ours, REPRODUCED, "prone and no further, while full kneels" + where)


def below_full(experiment: str, skills: tuple[str, ...], paper: str) -> Claim:
    """The claim that most of `experiment`'s robots fail `skills` (any of them): fewer than half pass, at least
    `CLEARLY_BELOW` fewer than full's."""

    def check(results: Results) -> Finding:
        missing = _missing(results, experiment, REFERENCE_EXPERIMENT)
        if missing:
            return missing
        parts, most_fail, below, above = [], [], [], []
        for skill in skills:
            own_pass, full_pass = (_last_pass(results, e, skill) for e in (experiment, REFERENCE_EXPERIMENT))
            parts.append(f"{SKILL_LABELS[skill]} {_spread(own_pass)} (full {_spread(full_pass)})")
            own, full = float(np.median(own_pass)), float(np.median(full_pass))
            most_fail.append(own < stats.MEDIAN_ROBOT_FRACTION)
            below.append(most_fail[-1] and own <= full - CLEARLY_BELOW)
            if own >= full + CLEARLY_BELOW:
                above.append(SKILL_LABELS[skill])
        ours = "; ".join(parts) + " pass in the last episode"
        if not any(most_fail):
            return Finding(ours, CONTRADICTED, "most of its robots pass")
        if any(below):
            return Finding(ours, REPRODUCED, f"most fail, at least {CLEARLY_BELOW:.0%} more than full's")
        why = f"full's robots do not pass at least {CLEARLY_BELOW:.0%} more often"
        if above:  # the other way round from the claim: say so
            why += f"; {experiment}'s pass {' and '.join(above)} at least {CLEARLY_BELOW:.0%} more often than full's"
        return Finding(ours, NOT_AT_SCALE, why)

    return Claim(experiment, paper, _unless_unfinished(experiment, check))


def no_cpg_ceiling(results: Results) -> Finding:
    """no-cpg: its median robot passes nothing beyond kneel and crouch, while full's does."""
    missing = _missing(results, "no-cpg", REFERENCE_EXPERIMENT)
    if missing:
        return missing
    beyond = [s for s in BEYOND_KNEEL_AND_CROUCH if any(_median_passes(results, "no-cpg", s))]
    full_beyond = [s for s in BEYOND_KNEEL_AND_CROUCH if any(_median_passes(results, REFERENCE_EXPERIMENT, s))]
    passed = [SKILL_LABELS[s] for s in SKILL_ORDER if any(_median_passes(results, "no-cpg", s))]
    seeds = _seed_count(len(_seeds(results, "no-cpg")))
    ours = "median robot passes: " + (", ".join(passed) or "nothing") + f" ({seeds})"
    if beyond:
        return Finding(ours, CONTRADICTED, f"it passes {', '.join(SKILL_LABELS[s] for s in beyond)}")
    if not full_beyond:
        return Finding(ours, NOT_AT_SCALE, "full gets no further than kneel and crouch either")
    return Finding(ours, REPRODUCED, f"full passes {', '.join(SKILL_LABELS[s] for s in full_beyond)}; no-cpg does not")


def deployment_keeps(experiment: str, paper_ratios: dict[str, float | None], paper: str) -> Claim:
    """A deployment test keeps less of the control's reward on the skills of `paper_ratios` (the paper's ratio
    each, None where it gives none)."""

    def check(results: Results) -> Finding:
        missing = _missing(results, experiment, DEPLOY_CONTROL)
        if missing:
            return missing
        control = results.select(experiment=DEPLOY_CONTROL).episodes
        ratios = stats.deployment_ratio(control, results.select(experiment=experiment).episodes)["ratio"]

        def kept(skill: str, paper_ratio: float | None = None) -> str:
            return f"{SKILL_LABELS[skill]} {ratios.get(skill, np.nan):.0%}" + (
                "" if paper_ratio is None else f" (paper {paper_ratio:.0%})")  # fmt: skip

        of_control = " of the control's median maximum reward"
        if not any(_median_passes(results, DEPLOY_CONTROL, "stand")):  # what it keeps of the skills it has
            reached = [s for s in SKILL_ORDER if any(_median_passes(results, DEPLOY_CONTROL, s))]
            return Finding(", ".join(map(kept, reached)) + of_control if reached else "-", NOT_AT_SCALE,
                           "the trained policy does not stand, so there is no standing or walking to lose")  # fmt: skip
        ours = ", ".join(kept(s, r) for s, r in paper_ratios.items()) + of_control
        if all(ratios.get(s, np.nan) >= 1.0 for s in paper_ratios):
            return Finding(ours, CONTRADICTED, "it keeps all of the control's reward")
        return Finding(ours, REPRODUCED, "it keeps less than the control")

    return Claim(experiment, paper, check)


CLAIMS: tuple[Claim, ...] = (
    *(acquisition(skill) for skill in SKILL_ORDER),
    never_stands("single", "a single reward gets stuck at a local maximum, \"ending up in a seated position\"",
                 "sitting"),
    never_stands("sum", "summed rewards are exploited: \"learning to sit and swing its legs to slide forward\"",
                 "sitting"),
    never_stands("linear", "a linear chain: \"the robot only learned a gorilla-like motion\"", None),  # no pose name
    Claim("tree", "a tree: \"the robot remained stuck at the prone pose\"", _unless_unfinished("tree", stuck_prone)),
    below_full("no-ego", ("roll_over", "kneel"),
               "world frame: \"most agents had difficulty rolling over and subsequently transitioned into a "
               "kneeling position\""),
    Claim("no-cpg", "without CPG: no \"motor skills beyond kneeling and crouching\"",
          _unless_unfinished("no-cpg", no_cpg_ceiling)),
    below_full("no-clamp", ("roll_over",), "without clamping \"most learning agents were unable to complete the "
               "task of rolling over\""),
    deployment_keeps("deploy-no-cpg", {"walk": None}, "CPG removed at deployment: \"disorientation and "
                     "instability when transitioning from standing to walking, along with a reduced step size\""),
    deployment_keeps("deploy-no-clamp", {"walk": 0.90, "stand": 0.83}, "clamping removed at deployment: \"only "
                     "90% of the original reward for walking and 83% for standing\""),
)


def _awaiting_seeds(claim: Claim, found: Finding, results: Results, seeds: int | None) -> Finding:
    """A verdict short of the campaign's seeds (of the claim's experiment, or of full, its contrast) is so far only,
    unless it is contradicted already."""
    if found.verdict in (CONTRADICTED, OPEN):
        return found
    short = []
    for name in dict.fromkeys((claim.experiment, REFERENCE_EXPERIMENT)):
        have, planned = len(_seeds(results, name)), campaign_seeds(EXPERIMENTS[name], seeds)
        if have < planned:
            short.append(f"{name} has {have} of the campaign's {planned} seeds")
    return _so_far(found, "; ".join(short)) if short else found


def claims_markdown(results: Results, seeds: int | None = None) -> str:
    """The claims table (Markdown) of one preset's results. A verdict waits for the campaign's seeds of each
    experiment (`registry.campaign_seeds`; `seeds` for every experiment if given)."""
    lines = ["| experiment | the paper | ours | verdict | why |", "|---|---|---|---|---|"]
    for claim in CLAIMS:
        found = _awaiting_seeds(claim, claim.check(results), results, seeds)
        lines.append(f"| {claim.experiment} | {claim.paper} | {found.ours} | **{found.verdict}** | {found.why} |")
    return "\n".join([
        "# What the paper claims and what we see",
        "",
        f"{stats.scale_label(stats.with_episodes(results))}.",
        "",
        *lines,
        "",
        "Pass fractions are robots whose maximum raw reward reached the skill's passing score in each seed's last "
        "episode (for a seed still training, its latest), given as the median over seeds (range, seeds). A skill is "
        f"acquired in the first episode in which the median robot passes it. \"{REPRODUCED}\" needs the contrast "
        f"the claim draws (with full, or with the untrained floor); \"{NOT_AT_SCALE}\": the runs exist but do not "
        f"show it; \"{OPEN}\": the runs it needs (the campaign's seeds of it and of full) are missing or unfinished.",
        "",
    ])  # fmt: skip
