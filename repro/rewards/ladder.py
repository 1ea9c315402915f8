"""The ladder: a reward structure's total at each stage of the developmental path, at the margins robots reach.

Under the paper's rule a parent skill's achievement is kept for the whole episode, so a step up the path can gain
little more than the achievement times the child's rise, and every earlier term keeps being paid: if one falls when
the robot moves on, an earlier pose pays more than a later one (DESIGN.md, "The ladder"). This module evaluates a
structure on the canonical poses (`repro.rewards.canonical`) with the structure's own evaluation (`reward_terms`), and
with achievements set as if each parent had settled at a given reward:

* `margin=None`, the best case: each parent reached 1.0 (A_ij = 1 - PS_ij with the paper's gate);
* `margin=m`: each parent settled at its passing score + m (A_ij = m), as parents do in runs (+ 0.03 for kneel);
* `margin={skill: None or m}`: each parent skill settled at its own (`worst_mixed_step` tries every mix).

An edge holds its achievement from the first pose on the route whose parent reward reaches the edge's passing score;
before, it is 0. Routes (`ROUTES`): `path`, every stage in the order of `canonical.STAGES` (crouch after crawling;
issue 38's table), and the two ways up that the check walks, `via crouch` and `via crawling`. The check
(`failures`): on both, every step rises by at least half the smallest achievement of the structure's edges at that
margin (m / 2 with the paper's gate; 0.1 in the best case, half of roll_over's 1 - 0.8), and each look-alike totals
less than the stage it imitates, taken with the achievements of the stage before that one plus those of the
skills the look-alike passes itself (the robot went there instead).
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from repro.rewards import canonical
from repro.rewards.skills import REWARD_VERSIONS, body_geometry, skill_rewards_of
from repro.rewards.structures import RewardStructure, get_structure, reward_terms

MARGINS: tuple[float | None, ...] = (None, 0.1, 0.03)  # None: the best case (each parent reached 1.0)
LADDER_STRUCTURES = ("graph", "linear", "tree", "sum")
ROUTES = {
    "path": canonical.STAGES,
    "via crouch": ("supine", "prone", "hands_and_knees", "crouch", "standing", "walking"),
    "via crawling": ("supine", "prone", "hands_and_knees", "crawling", "standing", "walking"),
}
CHECKED_ROUTES = ("via crouch", "via crawling")
RISE_FRACTION = 0.5  # of the smallest achievement: the least a step up must gain
LABELS = {name: name.replace("_", " ") for name in canonical.CANONICAL_POSES}
LABELS["sitting_knees_up"] = "sitting, knees up"


def margin_label(margin: float | None) -> str:
    return "best case" if margin is None else f"PS + {margin:g}"


@dataclass(frozen=True)
class Stage:
    """One pose on a route: its total and the edges that hold an achievement there."""

    pose: str
    total: float
    active: frozenset[str]


@dataclass(frozen=True)
class Step:
    """One step up a route and what it gains; `ok` when the gain is at least `required`."""

    route: str
    lower: str
    upper: str
    rise: float
    required: float

    @property
    def ok(self) -> bool:
        return self.rise >= self.required


class Ladder:
    """The canonical poses of one robot model under one structure (and the reward version it names)."""

    def __init__(self, structure: RewardStructure, robot: str):
        self.structure, self.robot = structure, robot
        body = body_geometry(robot)
        self.rewards = {pose: skill_rewards_of(posture, body, structure.rewards)
                        for pose, posture in canonical.canonical_postures(robot).items()}  # fmt: skip

    def passes(self, pose: str) -> frozenset[str]:
        """The edges whose parent reward reaches the edge's passing score in `pose`."""
        rewards = self.rewards[pose]
        return frozenset(e.name for e in self.structure.edges if rewards[e.parent][0] >= e.passing_score)

    def achievements(self, active: frozenset[str], margin) -> np.ndarray:
        """(E, 1): each active edge's achievement with its parent settled at 1.0 (`None`) or its passing score +
        `margin` (at most 1.0), or at the parent's own entry of a {skill: margin} mapping; 0 for the others."""
        values = []
        for edge in self.structure.edges:
            own = margin[edge.parent] if isinstance(margin, Mapping) else margin
            settled = 1.0 if own is None else min(1.0, edge.passing_score + own)
            values.append(max(0.0, self.structure.achievement(edge, settled)) if edge.name in active else 0.0)
        return np.array(values, dtype=np.float64).reshape(-1, 1)

    def total(self, pose: str, active: frozenset[str], margin: float | None) -> float:
        """The structure's total in `pose` with `active` edges holding their achievements at `margin`."""
        terms = reward_terms(self.structure, self.rewards[pose], self.achievements(active, margin))
        return float(sum(terms.values())[0])

    def route(self, stages: tuple[str, ...], margin: float | None) -> list[Stage]:
        """The stages of a route in order, achievements accumulating as the robot passes each."""
        out, active = [], frozenset()
        for pose in stages:
            active = active | self.passes(pose)
            out.append(Stage(pose, self.total(pose, active, margin), active))
        return out

    def required_rise(self, margin) -> float:
        """Half the smallest achievement one of the structure's edges holds at `margin` (0: no edges)."""
        every = frozenset(e.name for e in self.structure.edges)
        return RISE_FRACTION * float(self.achievements(every, margin).min()) if every else 0.0

    def steps(self, margin: float | None) -> list[Step]:
        """Every step of the checked routes with its rise."""
        required = self.required_rise(margin)
        out = []
        for name in CHECKED_ROUTES:
            stages = self.route(ROUTES[name], margin)
            pairs = zip(stages, stages[1:], strict=False)
            out += [Step(name, a.pose, b.pose, b.total - a.total, required) for a, b in pairs]
        return out

    def worst_mixed_step(self) -> tuple[Step, dict[str, float | None]]:
        """The step that rises least when each parent skill settles at its own margin of `MARGINS` (every mix), and
        that mix: parents do not all settle alike (roll_over reaches 1.0 in runs, kneel + 0.03)."""
        parents = tuple(dict.fromkeys(edge.parent for edge in self.structure.edges))
        worst = None
        for mix in itertools.product(MARGINS, repeat=len(parents)):
            margins = dict(zip(parents, mix, strict=True))
            step = min(self.steps(margins), key=lambda s: s.rise)
            if worst is None or step.rise < worst[0].rise:
                worst = (step, margins)
        return worst

    def look_alikes(self, margin: float | None) -> dict[str, tuple[float, float]]:
        """Each look-alike -> (its total, the total of the stage it imitates), on a checked route through that stage,
        with the achievements of the stage before it plus the look-alike's own passes."""
        out = {}
        for pose, imitated in canonical.LOOK_ALIKES.items():
            name = next(r for r in CHECKED_ROUTES if imitated in ROUTES[r])
            stages = self.route(ROUTES[name], margin)
            k = [s.pose for s in stages].index(imitated)
            before = stages[k - 1].active if k else frozenset()
            out[pose] = (self.total(pose, before | self.passes(pose), margin), stages[k].total)
        return out

    def table_row(self, margin: float | None) -> dict[str, float]:
        """The totals along `path`, then each look-alike's (as `look_alikes` takes it)."""
        row = {stage.pose: stage.total for stage in self.route(ROUTES["path"], margin)}
        row.update({pose: totals[0] for pose, totals in self.look_alikes(margin).items()})
        return row

    def failures(self, margin: float | None) -> list[str]:
        """What breaks the ladder at `margin`: steps that gain too little, look-alikes paying as much as their stage."""
        out = [f"{s.route}: {LABELS[s.lower]} -> {LABELS[s.upper]} rises {s.rise:+.3f} < {s.required:.3f}"
               for s in self.steps(margin) if not s.ok]  # fmt: skip
        for pose, (total, imitated) in self.look_alikes(margin).items():
            if not total < imitated:
                stage = canonical.LOOK_ALIKES[pose]
                out.append(f"{LABELS[pose]} totals {total:.3f}, not less than {LABELS[stage]}'s {imitated:.3f}")
        return out


def structure_of(name: str | RewardStructure, version: str) -> RewardStructure:
    """The registered structure `name` (or the structure itself, say a reward-graph file's) paying reward version
    `version`."""
    return dataclasses.replace(name if isinstance(name, RewardStructure) else get_structure(name), rewards=version)


def failures(structure: RewardStructure, robot: str, margins=MARGINS) -> list[str]:
    """Every way the structure's ladder breaks on `robot` at `margins`, each line naming its margin."""
    ladder = Ladder(structure, robot)
    return [f"{margin_label(m)}: {line}" for m in margins for line in ladder.failures(m)]


def _cells(values, digits: int) -> str:
    return " | ".join(f"{v:.{digits}f}" for v in values)


def report(versions=tuple(REWARD_VERSIONS), robots=canonical.ROBOTS, structures=LADDER_STRUCTURES,
           checked: str | RewardStructure = "graph") -> str:  # fmt: skip
    """`repro ladder`'s Markdown: per robot model and reward version, every structure's totals along the path and
    at the look-alikes at each margin; then the `checked` structure's steps and look-alikes with the check's verdict.
    A structure is a registered name or a `RewardStructure` (a reward-graph file's)."""
    label = checked.name if isinstance(checked, RewardStructure) else checked
    poses = [*canonical.STAGES, *canonical.LOOK_ALIKES]
    out = []
    for robot in robots:
        for version in versions:
            out += [f"### {robot}, rewards {version}", "",
                    f"Total reward along the path ({', '.join(LABELS[p] for p in canonical.STAGES)}: achievements "
                    "accumulate in this order), then at each look-alike (with the achievements of the stage before "
                    "the one it imitates, and its own).", "",
                    "| structure | achieved margins | " + " | ".join(LABELS[p] for p in poses) + " |",
                    "|---|---|" + "---|" * len(poses)]  # fmt: skip
            for name in structures:
                ladder = Ladder(structure_of(name, version), robot)
                for margin in MARGINS:
                    row = ladder.table_row(margin)
                    cells = _cells((row[p] for p in poses), 2)
                    out.append(f"| {ladder.structure.name} | {margin_label(margin)} | {cells} |")
            ladder = Ladder(structure_of(checked, version), robot)
            required = ", ".join(f"{ladder.required_rise(m):.3f} at {margin_label(m)}" for m in MARGINS)
            out += ["", f"`{label}`: the rise of each step (required: {required}; a failing step is in bold)", "",
                    "| route | step | " + " | ".join(margin_label(m) for m in MARGINS) + " |",
                    "|---|---|" + "---|" * len(MARGINS)]  # fmt: skip
            steps = [ladder.steps(m) for m in MARGINS]
            for k, first in enumerate(steps[0]):
                cells = [f"{s[k].rise:+.3f}" if s[k].ok else f"**{s[k].rise:+.3f}**" for s in steps]
                out.append(f"| {first.route} | {LABELS[first.lower]} -> {LABELS[first.upper]} | {' | '.join(cells)} |")
            out += ["", f"`{label}`: each look-alike's total minus the stage it imitates (must be below 0; a failing "
                    "one is in bold)", "", "| look-alike | " + " | ".join(margin_label(m) for m in MARGINS) + " |",
                    "|---|" + "---|" * len(MARGINS)]  # fmt: skip
            gaps = [ladder.look_alikes(m) for m in MARGINS]
            for pose, stage in canonical.LOOK_ALIKES.items():
                cells = [f"{g[pose][0] - g[pose][1]:+.3f}" if g[pose][0] < g[pose][1]
                         else f"**{g[pose][0] - g[pose][1]:+.3f}**" for g in gaps]  # fmt: skip
                out.append(f"| {LABELS[pose]} < {LABELS[stage]} | {' | '.join(cells)} |")
            step, mix = ladder.worst_mixed_step()
            settled = ", ".join(f"{skill} {margin_label(m)}" for skill, m in mix.items())
            out += ["", f"Beyond the check, each parent skill at its own margin (every mix of the three): the least "
                    f"rise is {step.route}: {LABELS[step.lower]} -> {LABELS[step.upper]}, {step.rise:+.3f}, "
                    f"with {settled}."]  # fmt: skip
            broken = failures(structure_of(checked, version), robot)
            verdict = "rises at every step at every margin, and no look-alike pays as much as its stage" if not broken \
                else f"breaks in {len(broken)} place(s)"  # fmt: skip
            out += ["", f"**{label} under rewards {version} on {robot}: {verdict}.**", ""]
    return "\n".join(out).rstrip() + "\n"
