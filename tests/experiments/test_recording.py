"""The episode recorder on a scripted stream of skill rewards, through the real reward evaluator (no simulator)."""

import numpy as np
import pytest

from repro.experiments.recording import EpisodeRecorder, gated_rewards
from repro.results import SKILL_ORDER, RunWriter, load_results
from repro.rewards.skills import PASSING_SCORES
from repro.rewards.structures import Edge, RewardEvaluator, RewardStructure, get_structure

META = {"status": "running", "num_robots": 2, "config": None, "git_commit": None, "versions": None,
        "machine": None, "wall_time": None, "steps_per_second": None}  # fmt: skip


def test_passing_scores_are_the_structures_own():
    """The graph keeps every default; a custom edge's score is its parent's; a leaf keeps its default."""
    assert get_structure("graph").passing_scores == PASSING_SCORES
    custom = RewardStructure("squat", ("roll_over",), (Edge("roll_over", "crouch", 0.3), Edge("crouch", "stand", 0.5),
                                                       Edge("crouch", "walk", 0.6)))  # fmt: skip
    scores = custom.passing_scores
    assert scores == {**PASSING_SCORES, "roll_over": 0.3, "crouch": 0.5}


def test_gated_rewards_sum_the_terms_into_each_skill():
    """Root terms count for the root; edge terms for their child, summed over parents; unrewarded skills are 0."""
    terms = {"roll_over": np.array([0.5, 0.2]), "crouch->stand": np.array([0.1, 0.0]),
             "crawl->stand": np.array([0.2, 0.3])}  # fmt: skip
    gated = gated_rewards(terms, SKILL_ORDER, 2)
    np.testing.assert_allclose(gated[:, SKILL_ORDER.index("roll_over")], [0.5, 0.2])
    np.testing.assert_allclose(gated[:, SKILL_ORDER.index("stand")], [0.3, 0.3])
    assert not gated[:, [SKILL_ORDER.index(s) for s in ("kneel", "crouch", "crawl", "walk")]].any()
    with pytest.raises(KeyError, match="fly"):
        gated_rewards({"roll_over->fly": np.zeros(2)}, SKILL_ORDER, 2)


def test_recorder_writes_gated_maxima_and_first_pass_with_the_runs_scores(tmp_path):
    """Scripted rewards through the evaluator of a custom graph: passes use its score (0.5 for roll_over, not
    0.8), the first pass is counted in control steps from 1, and the gated maximum is the evaluator's term."""
    structure = RewardStructure("early", ("roll_over",), (Edge("roll_over", "kneel", 0.5),))
    evaluator = RewardEvaluator(structure)
    writer = RunWriter(tmp_path, "full-early", "smoke", 0)
    writer.write_run(META)
    steps = 6
    recorder = EpisodeRecorder(writer, 2, steps, 3, structure.passing_scores, 1, progress=False)
    roll = np.array([[0.1, 0.3], [0.6, 0.4], [0.55, 0.45], [0.2, 0.49], [0.7, 0.1], [0.1, 0.1]])  # (steps, robots)
    kneel = np.array([[0.9, 0.9], [0.5, 0.9], [0.8, 0.9], [0.4, 0.9], [0.6, 0.9], [0.2, 0.9]])
    terms_seen = []
    for step in range(steps):
        rewards = {s: np.full(2, 0.05) for s in SKILL_ORDER} | {"roll_over": roll[step], "kneel": kneel[step]}
        _, info = evaluator.evaluate(rewards)
        terms_seen.append(info["reward_terms"]["roll_over->kneel"])
        ended = recorder.record(info["skill_rewards"], info["reward_terms"], 0, step + 1)
        assert ended == (0 if step == steps - 1 else None)
    recorder.close()
    rows = load_results(tmp_path).episodes.set_index(["robot", "skill"])
    assert rows.loc[(0, "roll_over"), "passed"] and rows.loc[(0, "roll_over"), "first_pass_step"] == 2
    assert not rows.loc[(1, "roll_over"), "passed"] and rows.loc[(1, "roll_over")].isna()["first_pass_step"]
    assert rows.loc[(0, "roll_over"), "max_gated"] == rows.loc[(0, "roll_over"), "max_reward"] == 0.7
    np.testing.assert_allclose(rows.loc[(0, "kneel"), "max_gated"], max(t[0] for t in terms_seen))
    assert rows.loc[(0, "kneel"), "max_gated"] == pytest.approx(0.2 * 0.6)  # A = 0.7 - 0.5 by step 5, R = 0.6
    assert rows.loc[(1, "kneel"), "max_gated"] == 0.0  # roll_over never reached 0.5: kneel earned nothing
    assert rows.loc[(1, "kneel"), "passed"] and rows.loc[(1, "kneel"), "first_pass_step"] == 1  # 0.9 >= 0.7
    assert rows.loc[(0, "walk"), "max_gated"] == 0.0 and rows.loc[(0, "walk"), "max_reward"] == 0.05


def test_graph_scores_match_the_global_defaults():
    """For the paper's graph the run's own scores are the defaults, so passed flags are unchanged for it."""
    graph = get_structure("graph")
    assert all(graph.passing_scores[e.parent] == e.passing_score for e in graph.edges)


def test_recorder_places_steps_by_the_env_window_counters(tmp_path):
    """Given the vector env's "episode" and "window_step", the recorder ends each episode of a resumed run at its
    last step, writes its epochs (of 3 steps, the last one shorter) and ignores the steps past the last episode."""
    writer = RunWriter(tmp_path, "full", "smoke", 0)
    writer.write_run(META)
    steps, start_episode, episodes = 4, 1, 3
    recorder = EpisodeRecorder(writer, 2, steps, 3, PASSING_SCORES, episodes, start_episode, progress=False)
    rng = np.random.default_rng(3)
    ended = []
    for episode in range(start_episode, episodes + 1):  # one window past the end, as rl_games' last epoch runs on
        for window_step in range(1, steps + 1):
            rewards = {s: rng.uniform(0, 1, 2) for s in SKILL_ORDER}
            ended.append(recorder.record(rewards, {"roll_over": rewards["roll_over"]}, episode, window_step))
    recorder.close()
    read = load_results(tmp_path)
    assert [e for e in ended if e is not None] == [1, 2]
    assert sorted(set(read.epochs["epoch"])) == [0, 1] and sorted(set(read.episodes["episode"])) == [1, 2]
    assert len(read.episodes) == 2 * 2 * len(SKILL_ORDER)


@pytest.mark.parametrize("episode, window_step", [(0, 3), (0, 1), (1, 1)])  # skipped, repeated, other window
def test_recorder_refuses_a_lost_or_repeated_step(tmp_path, episode, window_step):
    """A step whose counters are not those after the last recorded one (skipped, repeated, another window) raises:
    rows would mix windows or miscount epochs."""
    writer = RunWriter(tmp_path, "full", "smoke", 0)
    writer.write_run(META)
    recorder = EpisodeRecorder(writer, 2, 4, 3, PASSING_SCORES, 2, progress=False)
    rewards = {s: np.zeros(2) for s in SKILL_ORDER}
    recorder.record(rewards, {}, episode=0, window_step=1)
    with pytest.raises(ValueError, match="a step was lost or repeated"):
        recorder.record(rewards, {}, episode=episode, window_step=window_step)
