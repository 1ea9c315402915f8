"""Reward structures: the registry, validation, and the paper's achievement rule on hand-computed sequences."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from robot_states import select_robots

from repro.rewards import skills as S
from repro.rewards.structures import (
    STRUCTURES,
    Edge,
    RewardEvaluator,
    RewardStructure,
    get_structure,
    load_structure,
    make_reward,
)

PS = S.PASSING_SCORES


def test_registry_names_and_shapes():
    """The registry holds exactly graph, single, sum, linear, tree, with the documented roots and edges."""
    assert tuple(STRUCTURES) == ("graph", "single", "sum", "linear", "tree")
    pairs = {name: [(e.parent, e.child) for e in s.edges] for name, s in STRUCTURES.items()}
    assert pairs["graph"] == [
        ("roll_over", "kneel"),
        ("kneel", "crouch"),
        ("kneel", "crawl"),
        ("crouch", "stand"),
        ("crawl", "stand"),
        ("stand", "walk"),
    ]
    assert pairs["linear"] == [
        ("roll_over", "kneel"),
        ("kneel", "crouch"),
        ("crouch", "crawl"),
        ("crawl", "stand"),
        ("stand", "walk"),
    ]
    assert pairs["tree"] == [p for p in pairs["graph"] if p != ("crawl", "stand")]
    assert pairs["single"] == pairs["sum"] == []
    assert STRUCTURES["single"].roots == ("walk",)
    assert STRUCTURES["sum"].roots == S.SKILL_NAMES
    for name in ("graph", "linear", "tree"):
        assert STRUCTURES[name].roots == ("roll_over",)
        assert all(e.passing_score == PS[e.parent] for e in STRUCTURES[name].edges)
        assert STRUCTURES[name].skills == S.SKILL_NAMES


def test_tree_has_no_merging_and_two_end_goals():
    """The tree gives every skill at most one parent and ends in two leaves (crawl and walk); the graph merges."""
    for name, merges in (("graph", True), ("tree", False)):
        structure = STRUCTURES[name]
        children = [e.child for e in structure.edges]
        assert (len(set(children)) < len(children)) == merges
    parents = {e.parent for e in STRUCTURES["tree"].edges}
    assert [s for s in STRUCTURES["tree"].skills if s not in parents] == ["crawl", "walk"]


def test_unknown_names_raise():
    """Unknown structure names raise a ValueError listing the valid ones; other types a TypeError."""
    with pytest.raises(ValueError, match="unknown reward structure 'graf'; valid: graph, single, sum, linear, tree"):
        make_reward("graf")
    with pytest.raises(ValueError, match="valid: graph, single"):
        get_structure("")
    with pytest.raises(TypeError, match="expected a structure name or a RewardStructure"):
        make_reward(3)
    custom = RewardStructure("custom", ("kneel",), (Edge("kneel", "walk", 0.5),))
    assert make_reward(custom).structure is custom


@pytest.mark.parametrize(
    "roots, edges, message",
    [
        (("roll_over",), (Edge("roll_over", "kneel", 0.5), Edge("kneel", "roll_over", 0.5)), "leads into root"),
        (
            ("roll_over",),
            (Edge("roll_over", "kneel", 0.5), Edge("kneel", "crouch", 0.5), Edge("crouch", "kneel", 0.5)),
            "has a cycle: kneel -> crouch -> kneel",
        ),
        (("roll_over",), (Edge("kneel", "kneel", 0.5),), "edge kneel->kneel is a cycle"),
        (("roll_over",), (Edge("roll_over", "jump", 0.5),), "unknown skill 'jump'; valid: roll_over, kneel"),
        (("swim",), (), "unknown skill 'swim'"),
        (("roll_over",), (Edge("roll_over", "kneel", 1.5),), "passing score 1.5; it must be in \\[0, 1\\]"),
        (("roll_over",), (Edge("roll_over", "kneel", -0.1),), "passing score -0.1"),
        (("roll_over",), (Edge("roll_over", "kneel", float("nan")),), "passing score nan"),
        (("roll_over",), (Edge("roll_over", "kneel", True),), "passing score True"),
        ((), (), "has no root skill"),
        (("walk", "walk"), (), "duplicate root"),
        (("roll_over",), (Edge("roll_over", "kneel", 0.5), Edge("roll_over", "kneel", 0.6)), "duplicate edge"),
    ],
)
def test_invalid_structures_are_refused(roots, edges, message):
    """Cycles, unknown skills, passing scores outside [0, 1] and other malformed structures raise when built."""
    with pytest.raises(ValueError, match=message):
        RewardStructure("bad", roots, edges)


def test_boundary_passing_scores_are_accepted():
    """Passing scores of exactly 0 and 1 are valid."""
    structure = RewardStructure("ok", ("roll_over",), (Edge("roll_over", "kneel", 0.0), Edge("kneel", "walk", 1)))
    assert [e.passing_score for e in structure.edges] == [0.0, 1]


# Skill rewards for two robots over one episode of three steps; the next episode replays steps 2 then 0.
STEPS = [
    {
        "roll_over": [0.5, 0.9],
        "kneel": [0.2, 0.3],
        "crouch": [0.1, 0.4],
        "crawl": [0.0, 0.2],
        "stand": [0.1, 0.0],
        "walk": [0.0, 0.1],
    },
    {
        "roll_over": [0.9, 1.0],
        "kneel": [0.8, 0.5],
        "crouch": [0.6, 0.9],
        "crawl": [0.7, 0.3],
        "stand": [0.2, 0.75],
        "walk": [0.1, 0.4],
    },
    {
        "roll_over": [0.7, 0.85],
        "kneel": [1.0, 0.6],
        "crouch": [0.5, 0.8],
        "crawl": [0.2, 0.5],
        "stand": [0.9, 0.5],
        "walk": [0.5, 0.9],
    },
]
SEQUENCE = [STEPS[0], STEPS[1], STEPS[2], "reset", STEPS[2], STEPS[0]]

# A_ij after each step, by hand: the running max of R_i - PS_i (PS: roll_over 0.8, kneel 0.7, crouch 0.7,
# crawl 0.6, stand 0.7), floored at 0, restarting at the reset. An edge's achievement depends only on its parent.
ACHIEVEMENTS = {
    "roll_over": [[0, 0.1], [0.1, 0.2], [0.1, 0.2], [0, 0.05], [0, 0.1]],
    "kneel": [[0, 0], [0.1, 0], [0.3, 0], [0.3, 0], [0.3, 0]],
    "crouch": [[0, 0], [0, 0.2], [0, 0.2], [0, 0.1], [0, 0.1]],
    "crawl": [[0, 0], [0.1, 0], [0.1, 0], [0, 0], [0, 0]],
    "stand": [[0, 0], [0, 0.05], [0.2, 0.05], [0.2, 0], [0.2, 0]],
}

# Totals after each step, by hand: root rewards plus A_ij * R_j over the edges.
TOTALS = {
    "graph": [
        [0.5, 0.9 + 0.1 * 0.3],
        [0.9 + 0.1 * 0.8 + 0.1 * 0.6 + 0.1 * 0.7 + 0.1 * 0.2, 1.0 + 0.2 * 0.5 + 0.2 * 0.75 + 0.05 * 0.4],
        [0.7 + 0.1 * 1.0 + 0.3 * 0.5 + 0.3 * 0.2 + 0.1 * 0.9 + 0.2 * 0.5, 0.85 + 0.2 * 0.6 + 0.2 * 0.5 + 0.05 * 0.9],
        [0.7 + 0.3 * 0.5 + 0.3 * 0.2 + 0.2 * 0.5, 0.85 + 0.05 * 0.6 + 0.1 * 0.5],
        [0.5 + 0.3 * 0.1, 0.9 + 0.1 * 0.3],
    ],
    "tree": [  # the graph without crawl -> stand
        [0.5, 0.9 + 0.1 * 0.3],
        [0.9 + 0.1 * 0.8 + 0.1 * 0.6 + 0.1 * 0.7, 1.0 + 0.2 * 0.5 + 0.2 * 0.75 + 0.05 * 0.4],
        [0.7 + 0.1 * 1.0 + 0.3 * 0.5 + 0.3 * 0.2 + 0.2 * 0.5, 0.85 + 0.2 * 0.6 + 0.2 * 0.5 + 0.05 * 0.9],
        [0.7 + 0.3 * 0.5 + 0.3 * 0.2 + 0.2 * 0.5, 0.85 + 0.05 * 0.6 + 0.1 * 0.5],
        [0.5 + 0.3 * 0.1, 0.9 + 0.1 * 0.3],
    ],
    "linear": [  # roll_over -> kneel -> crouch -> crawl -> stand -> walk
        [0.5, 0.9 + 0.1 * 0.3],
        [0.9 + 0.1 * 0.8 + 0.1 * 0.6 + 0.1 * 0.2, 1.0 + 0.2 * 0.5 + 0.2 * 0.3 + 0.05 * 0.4],
        [0.7 + 0.1 * 1.0 + 0.3 * 0.5 + 0.1 * 0.9 + 0.2 * 0.5, 0.85 + 0.2 * 0.6 + 0.2 * 0.5 + 0.05 * 0.9],
        [0.7 + 0.3 * 0.5 + 0.2 * 0.5, 0.85 + 0.05 * 0.6 + 0.1 * 0.5],
        [0.5 + 0.3 * 0.1, 0.9 + 0.1 * 0.3 + 0.1 * 0.2],
    ],
    "single": [[0.0, 0.1], [0.1, 0.4], [0.5, 0.9], [0.5, 0.9], [0.0, 0.1]],
    "sum": [
        [0.5 + 0.2 + 0.1 + 0.0 + 0.1 + 0.0, 0.9 + 0.3 + 0.4 + 0.2 + 0.0 + 0.1],
        [0.9 + 0.8 + 0.6 + 0.7 + 0.2 + 0.1, 1.0 + 0.5 + 0.9 + 0.3 + 0.75 + 0.4],
        [0.7 + 1.0 + 0.5 + 0.2 + 0.9 + 0.5, 0.85 + 0.6 + 0.8 + 0.5 + 0.5 + 0.9],
        [0.7 + 1.0 + 0.5 + 0.2 + 0.9 + 0.5, 0.85 + 0.6 + 0.8 + 0.5 + 0.5 + 0.9],
        [0.5 + 0.2 + 0.1 + 0.0 + 0.1 + 0.0, 0.9 + 0.3 + 0.4 + 0.2 + 0.0 + 0.1],
    ],
}


def run(evaluator: RewardEvaluator, sequence) -> list[tuple[np.ndarray, dict]]:
    outputs = []
    for step in sequence:
        if step == "reset":
            evaluator.reset()
        else:
            outputs.append(evaluator.evaluate({k: np.array(v) for k, v in step.items()}))
    return outputs


@pytest.mark.parametrize("name", list(STRUCTURES))
def test_hand_computed_sequence(name):
    """A hand-worked sequence through each structure gives the expected achievements and totals, reset included."""
    outputs = run(make_reward(name), SEQUENCE)
    assert len(outputs) == len(TOTALS[name])
    for step, (total, info) in enumerate(outputs):
        np.testing.assert_allclose(total, TOTALS[name][step], rtol=0, atol=1e-12, err_msg=f"step {step}")
        assert set(info["achievements"]) == {e.name for e in STRUCTURES[name].edges}
        for edge in STRUCTURES[name].edges:
            expected = ACHIEVEMENTS[edge.parent][step]
            np.testing.assert_allclose(info["achievements"][edge.name], expected, rtol=0, atol=1e-12)
        assert total.tolist() == sum(info["reward_terms"].values()).tolist()


def test_achievement_ignores_whether_the_parent_is_unlocked():
    """Per the paper's rule an edge's A_ij follows its parent's raw reward, whether or not the parent is unlocked."""
    evaluator = make_reward("graph")
    rewards = {skill: np.array([0.0]) for skill in S.SKILL_NAMES} | {"stand": np.array([1.0]), "walk": np.array([0.5])}
    total, info = evaluator.evaluate(rewards)
    assert info["achievements"]["stand->walk"][0] == pytest.approx(1.0 - PS["stand"])
    assert info["achievements"]["roll_over->kneel"][0] == 0.0
    assert total[0] == pytest.approx((1.0 - PS["stand"]) * 0.5)


def test_reset_robots_resets_only_the_masked_robots(random_state):
    """reset_robots(mask) zeroes the achievements of the masked robots and keeps the others'."""
    evaluator = make_reward("linear")
    run(evaluator, [STEPS[1]])  # roll_over->kneel is now (0.1, 0.2)
    evaluator.reset_robots(np.array([False, True]))
    _, info = run(evaluator, [STEPS[0]])[0]
    np.testing.assert_allclose(info["achievements"]["roll_over->kneel"], [0.1, 0.1], atol=1e-12)  # robot 1: 0.9-0.8
    np.testing.assert_allclose(info["achievements"]["kneel->crouch"], [0.1, 0.0], atol=1e-12)
    with pytest.raises(ValueError, match="mask has 3 entries; the evaluator holds 2 robots"):
        evaluator.reset_robots(np.array([True, False, True]))
    with pytest.raises(ValueError, match="1-D boolean"):
        evaluator.reset_robots(np.array([1, 0]))
    evaluator.reset()
    evaluator.reset_robots(np.array([True, True, True]))  # before sizing: nothing to reset, no error
    total, _ = evaluator(random_state(3))
    assert total.shape == (3,)


def test_robot_count_change_needs_reset(random_state):
    """A state with a different number of robots raises until reset() is called."""
    evaluator = make_reward("graph")
    evaluator(random_state(2))
    with pytest.raises(ValueError, match="state has 3 robots but the evaluator holds 2; call reset"):
        evaluator(random_state(3))
    evaluator.reset()
    assert evaluator(random_state(3))[0].shape == (3,)


@pytest.mark.parametrize("name", list(STRUCTURES))
def test_info_layout_and_exact_sum(name, random_state):
    """Every structure reports all six raw skill rewards, its achievements and its terms, which sum to the total."""
    structure = STRUCTURES[name]
    evaluator = make_reward(name)
    for seed in range(5):
        state = random_state(4, seed)
        total, info = evaluator(state)
        assert set(info) == {"skill_rewards", "achievements", "reward_terms"}
        assert tuple(info["skill_rewards"]) == S.SKILL_NAMES
        for skill, value in S.skill_rewards(state).items():
            np.testing.assert_array_equal(info["skill_rewards"][skill], value)
        assert tuple(info["reward_terms"]) == structure.term_names
        assert total.shape == (4,) and total.dtype == np.float64
        assert np.array_equal(total, sum(info["reward_terms"].values()))
        for root in structure.roots:
            np.testing.assert_array_equal(info["reward_terms"][root], info["skill_rewards"][root])


def test_roots_are_active_from_the_first_step(random_state):
    """On the first step of an episode the total is exactly the root skills' rewards (all achievements are 0)."""
    state = random_state(5, seed=3)
    rewards = S.skill_rewards(state)
    low = {skill: np.minimum(value, 0.5) for skill, value in rewards.items()}  # below every passing score
    for name, structure in STRUCTURES.items():
        total, info = make_reward(name).evaluate(low)
        assert all(np.all(a == 0) for a in info["achievements"].values())
        np.testing.assert_array_equal(total, sum(low[root] for root in structure.roots))


def test_evaluator_vectorizes_over_robots(random_state):
    """N robots in one evaluator over several steps equal N one-robot evaluators fed the same steps."""
    states = [random_state(6, seed) for seed in range(4)]
    together = make_reward("graph")
    singles = [make_reward("graph") for _ in range(6)]
    for state in states:
        total, info = together(state)
        for i, evaluator in enumerate(singles):
            alone_total, alone_info = evaluator(select_robots(state, i))
            assert total[i] == alone_total[0]
            for edge, value in info["achievements"].items():
                assert value[i] == alone_info["achievements"][edge][0]


def test_evaluator_inputs_must_share_one_shape():
    """Skill rewards of different lengths are refused with the shapes named."""
    rewards = {skill: np.zeros(3) for skill in S.SKILL_NAMES} | {"walk": np.zeros(2)}
    with pytest.raises(ValueError, match=r"must all have shape \(3,\); got \{'walk': \(2,\)\}"):
        make_reward("graph").evaluate(rewards)


def test_a_structure_names_its_reward_version_and_gate():
    """A structure pays v1 through the paper's gate unless told; unknown versions and gates raise naming the valid
    ones, and the normalized gate refuses a passing score of 1 (it divides by 1 - score)."""
    graph = get_structure("graph")
    assert (graph.rewards, graph.gate) == ("v1", "paper")
    assert dataclasses.replace(graph, rewards="v2", gate="normalized").rewards == "v2"
    with pytest.raises(ValueError, match="reward structure 'graph': unknown reward version 'v9'; valid: v1, v2"):
        dataclasses.replace(graph, rewards="v9")
    with pytest.raises(ValueError, match="unknown gate 'soft'; valid: paper, normalized"):
        dataclasses.replace(graph, gate="soft")
    with pytest.raises(ValueError, match="normalized gate divides by 1 - passing score"):
        RewardStructure("bad", ("roll_over",), (Edge("roll_over", "kneel", 1.0),), gate="normalized")


def test_the_evaluator_pays_its_structures_reward_version(random_state):
    """Evaluated on a state, a structure's skill rewards are those of its version (v2 differs from v1 somewhere)."""
    state = random_state(64)
    paid = {}
    for version in S.REWARD_VERSIONS:
        _, info = make_reward(dataclasses.replace(get_structure("graph"), rewards=version))(state)
        expected = S.skill_rewards(state, version)
        assert all(np.array_equal(info["skill_rewards"][k], expected[k]) for k in S.SKILL_NAMES)
        paid[version] = info["skill_rewards"]
    assert any(not np.array_equal(paid["v1"][k], paid["v2"][k]) for k in S.SKILL_NAMES)


def test_the_normalized_gate_scales_achievements_to_one():
    """With the normalized gate, A_ij = max(A_ij, (R_i - PS_ij) / (1 - PS_ij)): roll_over at 0.9 over its 0.8 is
    worth 0.5, at 1.0 the whole 1; the total is still the roots plus A_ij * R_j."""
    structure = RewardStructure("n", ("roll_over",), (Edge("roll_over", "kneel", 0.8),), gate="normalized")
    evaluator = make_reward(structure)
    low = {"roll_over": np.array([0.9, 0.5]), "kneel": np.array([0.4, 0.4])}
    total, info = evaluator.evaluate(low)
    np.testing.assert_allclose(info["achievements"]["roll_over->kneel"], [0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(total, [0.9 + 0.5 * 0.4, 0.5], atol=1e-12)
    _, info = evaluator.evaluate({"roll_over": np.array([1.0, 0.7]), "kneel": np.array([0.4, 0.4])})
    np.testing.assert_allclose(info["achievements"]["roll_over->kneel"], [1.0, 0.0], atol=1e-12)


def test_a_reward_graph_file_may_name_its_version_and_gate(tmp_path):
    """A reward-graph JSON may set "rewards" and "gate"; without them it pays v1 through the paper's gate."""
    path = tmp_path / "g.json"
    path.write_text(json.dumps({"name": "g", "roots": ["roll_over"], "edges": [["roll_over", "kneel"]],
                                "rewards": "v2", "gate": "normalized"}))  # fmt: skip
    loaded = load_structure(path)
    assert (loaded.rewards, loaded.gate, loaded.edges[0].passing_score) == ("v2", "normalized", PS["roll_over"])
    path.write_text(json.dumps({"name": "g", "roots": ["roll_over"], "rewards": "v7"}))
    with pytest.raises(ValueError, match="unknown reward version 'v7'") as error:
        load_structure(path)
    assert str(path) in str(error.value)


def test_the_committed_normalized_gate_graph_is_the_paper_graph_but_for_its_gate():
    """reward_graphs/graph_normalized_gate.json (an experiment beyond the paper) is the paper's graph, edges and
    passing scores included, with the normalized gate."""
    path = Path(__file__).resolve().parents[2] / "reward_graphs" / "graph_normalized_gate.json"
    loaded, paper = load_structure(path), get_structure("graph")
    assert loaded.gate == "normalized" and loaded.rewards == paper.rewards
    assert (loaded.roots, loaded.edges) == (paper.roots, paper.edges)
    assert loaded.name not in STRUCTURES


def test_the_root_is_paid_at_the_structures_root_weight():
    """total = w * R_root + sum A_ij R_j; w is 1 unless told, and outside (0, 1] it is refused naming it."""
    edge = Edge("roll_over", "kneel", 0.8)
    rewards = {"roll_over": np.array([1.0, 0.5]), "kneel": np.array([0.6, 0.6])}
    full, _ = make_reward(RewardStructure("w1", ("roll_over",), (edge,))).evaluate(rewards)
    light, info = make_reward(RewardStructure("w", ("roll_over",), (edge,), root_weight=0.2)).evaluate(rewards)
    np.testing.assert_allclose(full, [1.0 + 0.2 * 0.6, 0.5], atol=1e-12)
    np.testing.assert_allclose(light, [0.2 * 1.0 + 0.2 * 0.6, 0.2 * 0.5], atol=1e-12)
    np.testing.assert_allclose(info["reward_terms"]["roll_over"], [0.2, 0.1], atol=1e-12)
    assert get_structure("graph").root_weight == 1.0
    for bad in (0.0, 1.5, True, "0.2"):
        with pytest.raises(ValueError, match=f"root_weight {bad!r} must be in"):
            RewardStructure("bad", ("roll_over",), (edge,), root_weight=bad)


@pytest.mark.parametrize("name, root_weight",
                         [("graph_root_weight02", 1 - PS["roll_over"]), ("graph_root_weight05", 0.5)])
def test_the_committed_root_weight_graphs_are_the_paper_graph_on_v2_with_a_lighter_root(name, root_weight):
    """reward_graphs/graph_root_weight02.json and graph_root_weight05.json (the second and third candidates of
    docs/reward-ladder.md) are the paper's graph, edges and passing scores included, paying v2 with the root at 0.2 (the
    weight a perfect parent gives its child, 1 - 0.8) or 0.5; each ladder rises at every step on both robot models."""
    from repro.rewards.ladder import failures

    path = Path(__file__).resolve().parents[2] / "reward_graphs" / f"{name}.json"
    loaded, paper = load_structure(path), get_structure("graph")
    assert loaded.name == name
    assert (loaded.roots, loaded.edges, loaded.gate) == (paper.roots, paper.edges, paper.gate)
    assert (loaded.rewards, loaded.root_weight) == ("v2", pytest.approx(root_weight))
    assert failures(loaded, "icub-v3") == [] and failures(loaded, "icub-v2_7") == []
