"""Reward structures: skills connected by passing-score edges, as data, and the one function that evaluates them.

The paper's rule ("Achievement-triggered multi-path reward function"), exactly: for every edge i -> j with passing
score PS_ij, per robot,

    A_ij = 0 at the start of each episode,    A_ij <- max(A_ij, R_i - PS_ij) every step,

updated with this step's R_i before the total is taken, and

    R_t = sum over edges of A_ij * R_j  +  sum over root skills of w * R_root.

The root skills (the first stage, with nothing to unlock them) are active from the first step. The paper's total has
no root term (with every A_ij at 0 it would pay nothing), so how the root is paid is ours: at weight w, the structure's
`root_weight`, 1 unless told. `A_ij` can grow
only after R_i has passed PS_ij, and never exceeds 1 - PS_ij; it keeps the best margin by which the parent passed
within the episode, so the child's reward stays available while the robot practises it, and a better parent
performance makes the child worth more. As the formula is written, an edge follows its parent's raw reward whether
or not the parent is itself unlocked yet (every skill reward is computed every step): a robot that somehow stands
before rolling over already earns from stand -> walk.

The five structures (`STRUCTURES`):

* `graph` (the paper's method): roll_over -> kneel; kneel -> crouch and kneel -> crawl; crouch -> stand and
  crawl -> stand (both paths merge into standing); stand -> walk. The paper's figure is missing from our copy;
  the merge into stand follows a third-party reading of it.
* `linear`: roll_over -> kneel -> crouch -> crawl -> stand -> walk (the paper's chain, "Linear List Reward").
* `tree`: "multiple paths to different end goals", no merging: the graph without crawl -> stand, so crawling is
  one end goal (roll_over -> kneel -> crawl) and walking the other (roll_over -> kneel -> crouch -> stand ->
  walk). The infant-like route to standing through a squat keeps the standing branch.
* `single`: the final goal alone, walk as the only root ("Single Reward").
* `sum`: all six skill rewards added, every skill a root, no edges.

Every edge's passing score defaults to the parent skill's `PASSING_SCORES` entry (chosen in `skills`), the same
convention in every structure.

A structure also names the version of the skill rewards it pays (`rewards`, `skills.REWARD_VERSIONS`; `v1` unless
told) and its gate (`gate`). The paper's gate is the rule above; `normalized`, an experiment beyond the paper,
scales each achievement to [0, 1]: `A_ij <- max(A_ij, (R_i - PS_ij) / (1 - PS_ij))`, so a parent at 1.0 unlocks its
child at full weight whatever the passing score.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from numbers import Real
from pathlib import Path

import numpy as np

from repro.rewards.skills import DEFAULT_REWARDS, PASSING_SCORES, SKILL_NAMES, reward_version, skill_rewards
from repro.robot.state import RobotState

GATES = ("paper", "normalized")  # how a parent's reward above its passing score becomes the edge's achievement


@dataclass(frozen=True)
class Edge:
    """Skill `child` is unlocked by skill `parent` passing `passing_score` (in [0, 1])."""

    parent: str
    child: str
    passing_score: float

    @property
    def name(self) -> str:
        return f"{self.parent}->{self.child}"


@dataclass(frozen=True)
class RewardStructure:
    """A DAG of skills: root skills, always active, and passing-score edges, paying the skill rewards of version
    `rewards` through gate `gate` (module doc). Validated when built.

    Raises:
        ValueError: No roots, an unknown skill, a duplicate root or edge, a self-loop, an edge into a root, a
            passing score outside [0, 1] (below 1 for the normalized gate), a cycle, an unknown reward version or
            gate; the message names the problem.
    """

    name: str
    roots: tuple[str, ...]
    edges: tuple[Edge, ...] = ()
    rewards: str = DEFAULT_REWARDS  # the skill rewards' version (`repro.rewards.skills.REWARD_VERSIONS`)
    gate: str = "paper"  # `GATES`
    root_weight: float = 1.0  # w, each root skill's weight in the total

    def __post_init__(self):
        object.__setattr__(self, "roots", tuple(self.roots))
        object.__setattr__(self, "edges", tuple(self.edges))
        where = f"reward structure {self.name!r}"
        try:
            reward_version(self.rewards)
        except ValueError as error:
            raise ValueError(f"{where}: {error}") from None
        if self.gate not in GATES:
            raise ValueError(f"{where}: unknown gate {self.gate!r}; valid: {', '.join(GATES)}")
        weight = self.root_weight
        if isinstance(weight, bool) or not isinstance(weight, Real) or not 0.0 < weight <= 1.0:
            raise ValueError(f"{where}: root_weight {weight!r} must be in (0, 1]")
        if not self.roots:
            raise ValueError(f"{where} has no root skill; at least one skill must be active from the first step")
        for skill in self.roots + tuple(s for e in self.edges for s in (e.parent, e.child)):
            if skill not in SKILL_NAMES:
                raise ValueError(f"{where}: unknown skill {skill!r}; valid: {', '.join(SKILL_NAMES)}")
        if len(set(self.roots)) != len(self.roots):
            raise ValueError(f"{where}: duplicate root in {self.roots}")
        seen = set()
        for edge in self.edges:
            if edge.name in seen:
                raise ValueError(f"{where}: duplicate edge {edge.name}")
            seen.add(edge.name)
            if edge.parent == edge.child:
                raise ValueError(f"{where}: edge {edge.name} is a cycle (a skill unlocking itself)")
            if edge.child in self.roots:
                raise ValueError(f"{where}: edge {edge.name} leads into root {edge.child!r}, which is always active")
            score = edge.passing_score
            if isinstance(score, bool) or not isinstance(score, Real) or not 0.0 <= score <= 1.0:
                raise ValueError(f"{where}: edge {edge.name} has passing score {score!r}; it must be in [0, 1]")
            if self.gate == "normalized" and score >= 1.0:
                raise ValueError(f"{where}: edge {edge.name} has passing score {score!r}; the normalized gate "
                                 "divides by 1 - passing score, so it must be below 1")  # fmt: skip
        cycle = _find_cycle(self.edges)
        if cycle:
            raise ValueError(f"{where} has a cycle: {' -> '.join(cycle)}")

    @property
    def skills(self) -> tuple[str, ...]:
        """Every skill in the structure, in `SKILL_NAMES` order."""
        used = set(self.roots) | {s for e in self.edges for s in (e.parent, e.child)}
        return tuple(s for s in SKILL_NAMES if s in used)

    @property
    def term_names(self) -> tuple[str, ...]:
        """Names of the reward terms: the root skills, then one `parent->child` per edge."""
        return self.roots + tuple(e.name for e in self.edges)

    def achievement(self, edge: Edge, parent_reward):
        """What the parent's reward `parent_reward` (a number or an array) is worth on `edge` through the gate, before
        the running maximum and its floor at 0: `R_i - PS_ij` (the paper's), or that over `1 - PS_ij`."""
        margin = parent_reward - edge.passing_score
        return margin if self.gate == "paper" else margin / (1.0 - edge.passing_score)

    @property
    def passing_scores(self) -> dict[str, float]:
        """Passing score of every skill in this structure, the one `passed` in results.py is measured against.

        A skill passes at the lowest passing score of the edges leaving it (where it first unlocks a child); a skill
        with no edge out (a leaf, or a skill the structure does not use) keeps its default from `PASSING_SCORES`.
        """
        scores = dict(PASSING_SCORES)
        for skill in scores:
            out = [edge.passing_score for edge in self.edges if edge.parent == skill]
            if out:
                scores[skill] = float(min(out))
        return scores


def _find_cycle(edges: tuple[Edge, ...]) -> list[str]:
    """A cycle as a list of skills (first repeated last), or [] for a DAG."""
    children: dict[str, list[str]] = {}
    for edge in edges:
        children.setdefault(edge.parent, []).append(edge.child)
    state: dict[str, int] = {}  # 1 on the current path, 2 finished
    path: list[str] = []

    def visit(skill: str) -> list[str]:
        state[skill] = 1
        path.append(skill)
        for child in children.get(skill, []):
            if state.get(child) == 1:
                return path[path.index(child) :] + [child]
            if child not in state:
                found = visit(child)
                if found:
                    return found
        path.pop()
        state[skill] = 2
        return []

    for skill in list(children):
        if skill not in state:
            found = visit(skill)
            if found:
                return found
    return []


def chain(name: str, skills: tuple[str, ...], passing_scores: dict[str, float] | None = None) -> RewardStructure:
    """A linear list: the first skill is the root, each next one unlocked by the previous."""
    scores = PASSING_SCORES if passing_scores is None else passing_scores
    edges = tuple(Edge(a, b, scores[a]) for a, b in zip(skills[:-1], skills[1:], strict=True))
    return RewardStructure(name, (skills[0],), edges)


def from_pairs(
    name: str,
    roots: tuple[str, ...],
    pairs: tuple[tuple[str, str], ...],
    passing_scores: dict[str, float] | None = None,
) -> RewardStructure:
    """A structure whose edges take the parent skill's passing score."""
    scores = PASSING_SCORES if passing_scores is None else passing_scores
    return RewardStructure(name, roots, tuple(Edge(a, b, scores[a]) for a, b in pairs))


GRAPH_PAIRS = (
    ("roll_over", "kneel"),
    ("kneel", "crouch"),
    ("kneel", "crawl"),
    ("crouch", "stand"),
    ("crawl", "stand"),
    ("stand", "walk"),
)


def graph() -> RewardStructure:
    """The paper's multi-path graph: crouch and crawl both lead into stand."""
    return from_pairs("graph", ("roll_over",), GRAPH_PAIRS)


def linear() -> RewardStructure:
    """The paper's linear list: roll over, kneel, crouch, crawl, stand, walk."""
    return chain("linear", ("roll_over", "kneel", "crouch", "crawl", "stand", "walk"))


def tree() -> RewardStructure:
    """Two end goals, no merging: crawl ends one branch; crouch -> stand -> walk the other."""
    return from_pairs("tree", ("roll_over",), tuple(pair for pair in GRAPH_PAIRS if pair != ("crawl", "stand")))


def single() -> RewardStructure:
    """The final goal alone: walking is the only reward, from the first step."""
    return RewardStructure("single", ("walk",), ())


def summed() -> RewardStructure:
    """Every skill reward added, all active from the first step."""
    return RewardStructure("sum", SKILL_NAMES, ())


STRUCTURES: dict[str, RewardStructure] = {s.name: s for s in (graph(), single(), summed(), linear(), tree())}
DEFAULT_STRUCTURE = "graph"  # the paper's method; every default reward in the package is this name


def get_structure(name: str) -> RewardStructure:
    """The registered structure `name`; unknown names raise a ValueError listing the valid ones."""
    try:
        return STRUCTURES[name]
    except KeyError:
        raise ValueError(f"unknown reward structure {name!r}; valid: {', '.join(STRUCTURES)}") from None


def load_structure(path) -> RewardStructure:
    """A structure from a JSON file: {"name": ..., "roots": [...], "edges": [[parent, child, passing_score], ...]},
    optionally with "rewards" (the skill rewards' version, default v1), "gate" ("paper" or "normalized") and
    "root_weight" (the root skills' weight in the total, in (0, 1], default 1).

    An edge may leave out its passing score (the parent's `PASSING_SCORES` entry is used) or be an object with
    "parent", "child" and "passing_score". Raises ValueError naming the file and the problem.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as error:
        raise ValueError(f"{path}: cannot read the reward graph: {error}") from None
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: not valid JSON: {error}") from None
    expected = {"name", "roots", "edges", "rewards", "gate", "root_weight"}
    if not isinstance(data, dict) or not {"name", "roots"} <= set(data) or set(data) - expected:
        found = sorted(data) if isinstance(data, dict) else type(data).__name__
        raise ValueError(f"{path}: a reward graph is an object with keys name, roots, edges (and optionally rewards, "
                         f"gate, root_weight); found {found}")  # fmt: skip
    edges = []
    for k, item in enumerate(data.get("edges", [])):
        if isinstance(item, dict):
            item = [item.get("parent"), item.get("child"), item.get("passing_score")]
        if not isinstance(item, list) or len(item) not in (2, 3) or not all(isinstance(s, str) for s in item[:2]):
            raise ValueError(f"{path}: edge {k} is {item!r}; write [parent, child] or [parent, child, passing_score]")
        parent, child = item[0], item[1]
        score = item[2] if len(item) == 3 and item[2] is not None else PASSING_SCORES.get(parent, float("nan"))
        edges.append(Edge(parent, child, score))
    try:
        options = {key: data[key] for key in ("rewards", "gate", "root_weight") if key in data}
        return RewardStructure(str(data["name"]), tuple(data["roots"]), tuple(edges), **options)
    except (ValueError, TypeError) as error:
        raise ValueError(f"{path}: {error}") from None


class RewardEvaluator:
    """Evaluates a structure on a stream of states of N robots, keeping each robot's achievement scores.

    `reset()` starts a new episode for every robot (all achievements back to 0; the evaluator takes its N from the
    next state); `reset_robots(mask)` does so only where `mask` is True. Calling it with a state returns
    `(total, info)`: total (N,) and info = {"skill_rewards": {skill: (N,)} for all six skills,
    "achievements": {"parent->child": (N,)} after this step's update, "reward_terms": {term: (N,)}}, where the
    terms are the root skills' rewards and each edge's A_ij * R_j, and `total == sum(reward_terms.values())`
    (added in that order) exactly.
    """

    def __init__(self, structure: RewardStructure):
        self.structure = structure
        self._achievement: np.ndarray | None = None  # (E, N)

    @property
    def num_robots(self) -> int | None:
        return None if self._achievement is None else self._achievement.shape[1]

    def reset(self) -> None:
        self._achievement = None

    def reset_robots(self, mask) -> None:
        """Start a new episode for the robots where the boolean `mask` (N,) is True."""
        mask = np.asarray(mask)
        if mask.dtype != bool or mask.ndim != 1:
            raise ValueError(f"mask must be a 1-D boolean array, got dtype {mask.dtype} and shape {mask.shape}")
        if self._achievement is None:
            return  # every robot starts at zero on the next call anyway
        if mask.shape[0] != self.num_robots:
            raise ValueError(f"mask has {mask.shape[0]} entries; the evaluator holds {self.num_robots} robots")
        self._achievement[:, mask] = 0.0

    def __call__(self, state: RobotState) -> tuple[np.ndarray, dict]:
        rewards = skill_rewards(state, self.structure.rewards)
        return self.evaluate(rewards)

    def evaluate(self, rewards: dict[str, np.ndarray]) -> tuple[np.ndarray, dict]:
        """The same as calling with a state, from precomputed skill rewards {skill: (N,)} (for tests and replays)."""
        missing = set(self.structure.skills) - set(rewards)
        if missing:
            raise ValueError(f"skill rewards missing for {sorted(missing)}")
        rewards = {skill: np.array(value, dtype=np.float64, ndmin=1) for skill, value in rewards.items()}
        n = rewards[self.structure.skills[0]].shape[0]
        shapes = {skill: value.shape for skill, value in rewards.items() if value.shape != (n,)}
        if shapes:
            raise ValueError(f"skill rewards must all have shape ({n},); got {shapes}")
        edges = self.structure.edges
        if self._achievement is None:
            self._achievement = np.zeros((len(edges), n))
        elif self._achievement.shape[1] != n:
            raise ValueError(f"state has {n} robots but the evaluator holds {self.num_robots}; call reset() first")
        for k, edge in enumerate(edges):
            gained = self.structure.achievement(edge, rewards[edge.parent])
            self._achievement[k] = np.maximum(self._achievement[k], gained)
        terms = reward_terms(self.structure, rewards, self._achievement)
        total = sum(terms.values())
        info = {
            "skill_rewards": rewards,
            "achievements": {edge.name: self._achievement[k].copy() for k, edge in enumerate(edges)},
            "reward_terms": terms,
        }
        return total, info


def reward_terms(structure: RewardStructure, rewards: dict[str, np.ndarray], achievement: np.ndarray
                 ) -> dict[str, np.ndarray]:  # fmt: skip
    """The terms of the total: each root skill's reward times the root weight, then each edge's A_ij * R_j
    (`achievement` (E, N) in the order of `structure.edges`); the total is their sum, added in this order."""
    terms = {root: structure.root_weight * rewards[root] for root in structure.roots}  # x * 1.0 is x, bit for bit
    for k, edge in enumerate(structure.edges):
        terms[edge.name] = achievement[k] * rewards[edge.child]
    return terms


def as_structure(name_or_structure: str | RewardStructure) -> RewardStructure:
    """The structure itself, or the registered one of that name (unknown names raise, listing the valid ones)."""
    if isinstance(name_or_structure, RewardStructure):
        return name_or_structure
    if isinstance(name_or_structure, str):
        return get_structure(name_or_structure)
    raise TypeError(f"expected a structure name or a RewardStructure, got {type(name_or_structure).__name__}")


def make_reward(name_or_structure: str | RewardStructure = DEFAULT_STRUCTURE) -> RewardEvaluator:
    """An evaluator for a registered structure name or a `RewardStructure` (default: the paper's graph)."""
    return RewardEvaluator(as_structure(name_or_structure))
