"""The named experiments: the paper's method, each ablation, the controls and the deployment tests.

Import-light: the reward structures' names (numpy, no simulator, no torch), so the CLI and the figures read it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from repro.rewards.skills import DEFAULT_REWARDS, reward_version
from repro.rewards.structures import DEFAULT_STRUCTURE, RewardStructure, as_structure

FLOOR_EPISODES = 2  # without updates every episode plays the same policy: more episodes only repeat the floor


@dataclass(frozen=True)
class Experiment:
    """One experiment. Training experiments train; deployment experiments evaluate another's checkpoint.

    The switches describe the environment the policy runs in: for a training experiment while it trains, for a
    deployment experiment at deployment (its policy was trained by `evaluates`, with that experiment's switches).
    """

    name: str
    summary: str  # one line: what it changes
    tags: tuple[str, ...]
    reward: str | RewardStructure = DEFAULT_STRUCTURE  # a structure name from repro.rewards.structures, or one
    ego_centric: bool = True
    cpg: bool = True
    clamp: bool = True
    evaluates: str | None = None  # deployment: the training experiment whose checkpoint is played
    # False: the initial policy is played by the training loop with the learning rate at 0 and the normalizers
    # frozen, so rollouts, action sampling and recording are exactly training's (the untrained floor).
    updates: bool = True

    @property
    def is_deployment(self) -> bool:
        return self.evaluates is not None

    def episodes_at(self, preset) -> int:
        """Episode windows a run at `preset` (a `Preset`; presets sit above the registry, so it is not imported)
        records: a deployment test plays `eval_episodes`, an experiment without updates (an untrained floor) at
        most `FLOOR_EPISODES`, training trains `episodes`."""
        if self.is_deployment:
            return preset.eval_episodes
        if not self.updates:
            return min(preset.episodes, FLOOR_EPISODES)
        return preset.episodes


def with_rewards(experiment: Experiment, version: str | None = None) -> Experiment:
    """`experiment` paying the skill rewards of `version` (None: the version its structure names), named
    `<experiment>-rewards_<version>` unless that is the default (v1), so that runs on other rewards never share a
    run folder, a results table or a figure with the first campaign's. Unknown versions raise, listing the valid."""
    structure = as_structure(experiment.reward)
    version = structure.rewards if version is None else reward_version(version).name
    if version == structure.rewards == DEFAULT_REWARDS:
        return experiment  # the registered experiment as it is (its reward a name, its run.json unchanged)
    changed = dataclasses.replace(experiment, reward=dataclasses.replace(structure, rewards=version))
    if version == DEFAULT_REWARDS:
        return changed
    return dataclasses.replace(changed, name=f"{experiment.name}-rewards_{version}",
                               summary=f"{experiment.summary}; skill rewards {version}")  # fmt: skip


class Registry(dict):
    """Experiments by name; duplicates refused, unknown names answered with the valid ones."""

    def add(self, experiment: Experiment) -> None:
        if experiment.name in self:
            raise ValueError(f"duplicate experiment name {experiment.name!r}")
        if experiment.evaluates is not None and experiment.evaluates not in self:
            raise ValueError(f"{experiment.name!r} evaluates unknown experiment {experiment.evaluates!r}")
        self[experiment.name] = experiment

    def get_experiment(self, name: str) -> Experiment:
        if name not in self:
            raise KeyError(f"unknown experiment {name!r}; valid experiments: {', '.join(self)}")
        return self[name]

    def tagged(self, tag: str) -> list[Experiment]:
        return [e for e in self.values() if tag in e.tags]

    @property
    def training(self) -> list[Experiment]:
        return [e for e in self.values() if not e.is_deployment]

    @property
    def deployment(self) -> list[Experiment]:
        return [e for e in self.values() if e.is_deployment]


EXPERIMENTS = Registry()
for _experiment in (
    Experiment("full", "the paper's method: graph reward, ego-centric observation, CPG, action clamping", ("method",)),
    Experiment("single", "one reward for the final goal (walk) alone", ("ablation", "reward-structure"), "single"),
    Experiment("sum", "all six skill rewards added, no structure", ("ablation", "reward-structure"), "sum"),
    Experiment("linear", "a linear chain roll->kneel->crouch->crawl->stand->walk", ("ablation", "reward-structure"),
               "linear"),  # fmt: skip
    Experiment("tree", "a tree of paths to separate end goals, no merging", ("ablation", "reward-structure"), "tree"),
    Experiment("no-ego", "world-frame observation instead of ego-centric", ("ablation",), ego_centric=False),
    Experiment("no-cpg", "no CPG signals while training (observation slot zeroed)", ("ablation",), cpg=False),
    Experiment("no-clamp", "full torque from the first step (no action clamping)", ("ablation",), clamp=False),
    Experiment("untrained", "the initial policy played with training's action sampling and no updates (the floor)",
               ("control",), updates=False),  # fmt: skip
    Experiment("untrained-no-clamp", "untrained, with full torque from the first step (the no-clamp ablation's floor)",
               ("control",), clamp=False, updates=False),  # fmt: skip
    Experiment("deploy-full", "the trained full policy deployed with nothing removed (the deployment control)",
               ("deploy", "control"), evaluates="full"),  # fmt: skip
    Experiment("deploy-no-cpg", "the trained full policy deployed with the CPG signals removed", ("deploy",),
               cpg=False, evaluates="full"),  # fmt: skip
    Experiment("deploy-no-clamp", "the trained full policy deployed without action clamping", ("deploy",),
               clamp=False, evaluates="full"),  # fmt: skip
):
    EXPERIMENTS.add(_experiment)

# The campaign (`repro reproduce`): how many seeds each experiment trains (full 3, every other 2; a deployment test
# plays full's policy of each seed full has), and in what order.
CAMPAIGN_SEEDS = {"full": 3}
DEFAULT_CAMPAIGN_SEEDS = 2


def campaign_seeds(experiment: Experiment, seeds: int | None = None) -> int:
    """How many seeds the campaign trains `experiment` with (a deployment test: as many as the policy it plays)."""
    if seeds is not None:
        return seeds
    return CAMPAIGN_SEEDS.get(experiment.evaluates or experiment.name, DEFAULT_CAMPAIGN_SEEDS)


def campaign(first_seed: int = 0, seeds: int | None = None) -> list[tuple[Experiment, int]]:
    """(experiment, seed) pairs in the order `repro reproduce` runs them: in rounds of one seed each, so a stopped
    campaign has whole rounds; within a round the method first, then the untrained floors, the ablations and the
    deployment tests of that round's full policy. `seeds` gives every experiment that many seeds instead."""
    method = EXPERIMENTS.tagged("method")
    floors = [e for e in EXPERIMENTS.training if not e.updates]
    ablations = [e for e in EXPERIMENTS.training if e.updates and e not in method]
    order = [*method, *floors, *ablations, *EXPERIMENTS.deployment]
    rounds = max(campaign_seeds(e, seeds) for e in order)
    return [(e, first_seed + r) for r in range(rounds) for e in order if r < campaign_seeds(e, seeds)]
