"""Skill rewards (pure functions of a robot state) and reward structures (graph, single, sum, linear, tree).

Imports numpy and the pure-numpy parts of `repro.envs` only (never the simulator), so figures can use it.
"""

from repro.rewards.skills import PASSING_SCORES, SKILL_NAMES, skill_rewards
from repro.rewards.structures import STRUCTURES, Edge, RewardEvaluator, RewardStructure, make_reward

__all__ = [
    "PASSING_SCORES",
    "SKILL_NAMES",
    "STRUCTURES",
    "Edge",
    "RewardEvaluator",
    "RewardStructure",
    "make_reward",
    "skill_rewards",
]
