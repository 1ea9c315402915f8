"""The claims table: each verdict follows from the pass fractions and rewards in the results, and needs the contrast
the claim draws (full, the untrained floor, the deployment control)."""

from __future__ import annotations

import pytest

from repro.cli import main
from repro.plots import claims
from repro.results import POSE_ORDER, SKILL_ORDER, RunWriter, load_results, record_poses

ROBOTS = 4
PASSING = 0.9  # the max reward of a robot that passed; one that did not gets FAILING
FAILING = 0.3


def write_run(root, experiment, seed, passing, episodes=3, status="finished", rewards=None):
    """A run whose robots pass `passing[skill]` (robots passing per episode: an int, or a list per episode)."""
    writer = RunWriter(root, experiment, "cpu", seed)
    writer.write_run({"status": "running", "num_robots": ROBOTS, "episodes": episodes, "config": {},
                      "git_commit": None, "versions": {}, "machine": "test", "wall_time": None,
                      "steps_per_second": None})  # fmt: skip
    for episode in range(episodes):
        rows = []
        for skill in SKILL_ORDER:
            count = passing.get(skill, 0)
            count = count[episode] if isinstance(count, list) else count
            for robot in range(ROBOTS):
                passed = robot < count
                reward = (rewards or {}).get(skill, PASSING if passed else FAILING)
                rows.append({"episode": episode, "robot": robot, "skill": skill, "max_reward": reward,
                             "passed": passed, "global_step": 100 * (episode + 1), "max_gated": reward,
                             "first_pass_step": 10 if passed else None})  # fmt: skip
        writer.append_episodes(rows)
    writer.update_run(status=status)


def verdicts(root) -> dict[tuple[str, str], claims.Finding]:
    results = load_results(root)
    return {(c.experiment, c.paper): c.check(results) for c in claims.CLAIMS}


def finding(root, experiment, contains="") -> claims.Finding:
    found = [f for (e, paper), f in verdicts(root).items() if e == experiment and contains in paper]
    assert len(found) == 1, found
    return found[0]


def test_acquisition_is_reproduced_only_above_the_floor(tmp_path):
    for seed in (0, 1):
        write_run(tmp_path, "full", seed, {"roll_over": [1, 3, 4]})
    assert finding(tmp_path, "full", "roll over").verdict == claims.OPEN  # no untrained run yet
    write_run(tmp_path, "untrained", 0, {"roll_over": 1})
    roll = finding(tmp_path, "full", "roll over")
    assert roll.verdict == claims.REPRODUCED
    assert roll.ours.startswith("episode 2 (seed 0), episode 2 (seed 1)")
    assert "100% (each of 2 seeds)" in roll.ours and "untrained: 25% pass" in roll.why
    assert finding(tmp_path, "full", "kneel").verdict == claims.NOT_AT_SCALE  # finished, never passed


def test_acquisition_is_open_while_the_run_goes_on_and_chance_is_not_learning(tmp_path):
    write_run(tmp_path, "full", 0, {"roll_over": 4}, status="running")
    write_run(tmp_path, "untrained", 0, {"roll_over": 2})
    assert finding(tmp_path, "full", "roll over").verdict == claims.NOT_AT_SCALE  # the floor passes it too
    kneel = finding(tmp_path, "full", "kneel")
    assert kneel.verdict == claims.OPEN and "seed 0: 3 of 3 episodes, running" in kneel.why


@pytest.mark.parametrize(("tree", "full", "verdict"), [
    ({"roll_over": 4}, {"roll_over": 4, "kneel": 3}, claims.REPRODUCED),
    ({"roll_over": 4}, {"roll_over": 4}, claims.NOT_AT_SCALE),  # full stops at prone too
    ({"roll_over": 4, "kneel": 2}, {"roll_over": 4, "kneel": 3}, claims.CONTRADICTED),
])  # fmt: skip
def test_tree_stuck_at_prone_needs_full_to_kneel(tmp_path, tree, full, verdict):
    write_run(tmp_path, "tree", 0, tree)
    write_run(tmp_path, "full", 0, full)
    assert finding(tmp_path, "tree").verdict == verdict
    if verdict == claims.CONTRADICTED:  # past prone: where the robots are says how far
        inspect(tmp_path, "tree", 0, {"hands_and_knees": 30, "prone": 10})
        assert finding(tmp_path, "tree").why == (
            "its median robot kneels in 1 seed(s); prone 25%, most often hands and knees 75% of the episode's "
            "second half (seed 0; `repro inspect` of the episode-3 policies, 2 robots each)")


@pytest.mark.parametrize(("no_clamp", "full", "verdict"), [
    (1, 4, claims.REPRODUCED),
    (1, 1, claims.NOT_AT_SCALE),  # full fails as often
    (3, 4, claims.CONTRADICTED),  # most of its robots roll over
])  # fmt: skip
def test_no_clamp_rarely_rolls_over_compared_with_full(tmp_path, no_clamp, full, verdict):
    write_run(tmp_path, "no-clamp", 0, {"roll_over": no_clamp})
    write_run(tmp_path, "full", 0, {"roll_over": full})
    found = finding(tmp_path, "no-clamp")
    assert found.verdict == verdict
    assert f"roll over {no_clamp / ROBOTS:.0%} (1 seed) (full {full / ROBOTS:.0%} (1 seed))" in found.ours


def test_an_ablation_that_passes_more_often_than_full_says_so(tmp_path):
    """no-ego kneeling more often than full is not the paper's claim, and the why names the other direction."""
    write_run(tmp_path, "no-ego", 0, {"roll_over": 4, "kneel": 1})
    write_run(tmp_path, "full", 0, {"roll_over": 4})
    found = finding(tmp_path, "no-ego")
    assert found.verdict == claims.NOT_AT_SCALE
    assert found.why.endswith("no-ego's pass kneel at least 20% more often than full's")


def test_no_cpg_and_single_are_checked_against_how_far_full_gets(tmp_path):
    write_run(tmp_path, "full", 0, {"roll_over": 4, "kneel": 4, "crawl": 3, "stand": 2})
    write_run(tmp_path, "no-cpg", 0, {"roll_over": 4, "kneel": 3, "crouch": 2})
    write_run(tmp_path, "single", 0, {"stand": 3})
    no_cpg = finding(tmp_path, "no-cpg")
    assert no_cpg.verdict == claims.REPRODUCED
    assert no_cpg.ours == "median robot passes: roll over, kneel, crouch (1 seed)"
    assert finding(tmp_path, "single").verdict == claims.CONTRADICTED  # its median robot stands
    assert finding(tmp_path, "sum").verdict == claims.OPEN  # no run


def inspect(root, experiment, seed, steps, checkpoint="episode0003.pth", actions="sampled", robots=2):
    """An inspection of the run's `checkpoint` whose robots each spend `steps[pose]` of the second half in a pose."""
    ending = max(steps, key=steps.get)
    record_poses(root / experiment / f"cpu-seed{seed}", [
        {"experiment": experiment, "preset": "cpu", "seed": seed, "checkpoint": checkpoint, "actions": actions,
         "robot_seed": robot, "pose": pose, "pose_steps": steps.get(pose, 0), "final": pose == ending}
        for robot in range(robots) for pose in POSE_ORDER])  # fmt: skip


def test_a_claimed_pose_shows_where_inspect_found_the_robots_of_each_seeds_newest_policy(tmp_path):
    """The pose claims cite poses.csv: per seed, the share of the second half in the named pose and in the most
    common one, full's share for contrast, of the newest checkpoint inspected with sampled actions; without an
    inspection they say it is not recorded. The verdict still rests on the skills passed."""
    write_run(tmp_path, "full", 0, {"roll_over": 4, "kneel": 4})
    for seed in (0, 1):
        write_run(tmp_path, "single", seed, {"roll_over": 4})
    write_run(tmp_path, "tree", 0, {"roll_over": 4})
    write_run(tmp_path, "linear", 0, {"roll_over": 4})
    inspect(tmp_path, "linear", 0, {"hands_and_knees": 10, "prone": 30})  # a gorilla-like motion has no pose name
    assert finding(tmp_path, "linear").why.endswith("; most often prone 75% of the episode's second half (seed 0; "
                                                    "`repro inspect` of the episode-3 policies, 2 robots each)")
    assert "not recorded yet" in finding(tmp_path, "single").why
    inspect(tmp_path, "single", 0, {"prone": 30, "sitting": 10}, checkpoint="episode0002.pth")  # older: ignored
    inspect(tmp_path, "single", 0, {"prone": 10, "sitting": 30})
    inspect(tmp_path, "single", 0, {"standing": 40}, actions="mean")  # not as in training: ignored
    inspect(tmp_path, "single", 1, {"supine": 24, "sitting": 16, "prone": 0})
    inspect(tmp_path, "full", 0, {"hands_and_knees": 36, "sitting": 4}, robots=3)
    single = finding(tmp_path, "single")
    assert single.verdict == claims.NOT_AT_SCALE
    assert single.why.endswith("sitting 75%/40%, most often sitting 75%/supine 60% of the episode's second half "
                               "(seeds 0/1; full's seed 0: sitting 10%; `repro inspect` of the episode-3 policies, "
                               "2 robots each)")  # fmt: skip
    inspect(tmp_path, "tree", 0, {"prone": 39, "on_the_side": 1})
    tree = finding(tmp_path, "tree")
    assert tree.verdict == claims.REPRODUCED  # the contrast is full's kneel; the poses are evidence
    assert tree.why.endswith("; prone 98% of the episode's second half (seed 0; full's seed 0: prone 0%; `repro "
                             "inspect` of the episode-3 policies, 2 robots each)")  # prone is the most common


def test_deployment_ratios_need_a_control_that_stands(tmp_path):
    for root, control_stands in ((tmp_path / "a", 1), (tmp_path / "b", 4)):
        write_run(root, "deploy-full", 0, {"stand": control_stands, "walk": control_stands})
        write_run(root, "deploy-no-clamp", 0, {}, rewards={"stand": 0.5, "walk": 0.4})
    assert finding(tmp_path / "a", "deploy-no-clamp").verdict == claims.NOT_AT_SCALE
    assert finding(tmp_path / "a", "deploy-no-clamp").ours == "-"  # the control's median robot passes nothing
    found = finding(tmp_path / "b", "deploy-no-clamp")
    assert found.verdict == claims.REPRODUCED
    assert f"walk {0.4 / PASSING:.0%} (paper 90%), stand {0.5 / PASSING:.0%} (paper 83%)" in found.ours


def test_a_deployment_of_a_policy_that_does_not_stand_shows_what_it_keeps_of_the_skills_it_has(tmp_path):
    write_run(tmp_path, "deploy-full", 0, {"roll_over": ROBOTS, "kneel": ROBOTS})
    write_run(tmp_path, "deploy-no-cpg", 0, {}, rewards={"roll_over": 0.45})
    found = finding(tmp_path, "deploy-no-cpg")
    assert found.verdict == claims.NOT_AT_SCALE
    kept = f"roll over {0.45 / PASSING:.0%}, kneel {FAILING / PASSING:.0%}"  # no robot of it passes kneel
    assert found.ours == f"{kept} of the control's median maximum reward"


def test_the_table_has_one_row_per_claim(tmp_path):
    write_run(tmp_path, "full", 0, {"roll_over": 4})
    text = claims.claims_markdown(load_results(tmp_path))
    rows = [line for line in text.splitlines() if line.startswith("| ") and "---" not in line][1:]
    assert len(rows) == len(claims.CLAIMS) == len(SKILL_ORDER) + 9
    assert text.count("**open**") + text.count("**not reproduced at this scale**") == len(rows)


def test_an_ablation_is_open_until_its_runs_finish_unless_they_contradict_the_claim(tmp_path):
    write_run(tmp_path, "full", 0, {"roll_over": 4})
    write_run(tmp_path, "sum", 0, {"roll_over": 4}, status="interrupted")
    write_run(tmp_path, "single", 0, {"stand": 3}, status="running")
    summed = finding(tmp_path, "sum")
    assert summed.verdict == claims.OPEN  # finished, it would be "not reproduced at this scale"
    assert summed.why.startswith(f"so far {claims.NOT_AT_SCALE}")
    assert "seed 0: 3 of 3 episodes, interrupted" in summed.why
    assert finding(tmp_path, "single").verdict == claims.CONTRADICTED  # a stand already passed stays passed


def test_an_ablation_is_open_while_full_the_contrast_is_unfinished(tmp_path):
    write_run(tmp_path, "full", 0, {"roll_over": 4}, status="running")
    write_run(tmp_path, "tree", 0, {"roll_over": 4})
    tree = finding(tmp_path, "tree")  # full does not kneel yet: "stuck at prone" has no contrast so far
    assert tree.verdict == claims.OPEN and "full: seed 0: 3 of 3 episodes, running" in tree.why


def table_row(text, experiment, contains=""):
    rows = [line for line in text.splitlines() if line.startswith(f"| {experiment} | ") and contains in line]
    assert len(rows) == 1, rows
    return rows[0]


def test_a_verdict_waits_for_the_campaigns_seeds_unless_contradicted(tmp_path):
    for seed in (0, 1, 2):
        write_run(tmp_path, "full", seed, {"roll_over": 4})
    write_run(tmp_path, "untrained", 0, {})
    write_run(tmp_path, "sum", 0, {"roll_over": 4})
    write_run(tmp_path, "single", 0, {"stand": 3})
    text = claims.claims_markdown(load_results(tmp_path))
    assert f"**{claims.REPRODUCED}**" in table_row(text, "full", "roll over by")  # full has its 3 seeds
    summed = table_row(text, "sum")
    assert f"**{claims.OPEN}** | so far {claims.NOT_AT_SCALE}" in summed
    assert "sum has 1 of the campaign's 2 seeds" in summed
    assert f"**{claims.CONTRADICTED}**" in table_row(text, "single")  # a stand passed stays passed
    assert main(["figures", "--results", str(tmp_path), "--out", str(tmp_path / "figures"), "--seeds", "1"]) == 0
    settled = (tmp_path / "figures" / "claims.md").read_text()
    assert f"**{claims.NOT_AT_SCALE}** | full does not stand either" in table_row(settled, "sum")
