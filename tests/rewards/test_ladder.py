"""The ladder (`repro ladder`): v1's table is issue 38's, v1's ladder breaks where the issue says, v2's graph rises
at every step at every margin on both models, the check can fail, and docs/reward-ladder.md holds today's output."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from repro.cli import main
from repro.rewards import canonical
from repro.rewards.ladder import MARGINS, ROUTES, Ladder, failures, report, structure_of
from repro.rewards.structures import get_structure

DOC = Path(__file__).resolve().parents[2] / "docs" / "reward-ladder.md"

# Issue 38's table: graph on V3's canonical poses under the first campaign's rewards (v1), to two decimals.
ISSUE_GRAPH_V3 = {
    None: (0.10, 1.05, 1.26, 1.59, 1.37, 1.61, 1.89),
    0.1: (0.10, 1.03, 1.12, 1.23, 0.90, 0.95, 1.05),
    0.03: (0.10, 1.01, 1.04, 1.07, 0.74, 0.76, 0.79),
}


@pytest.mark.parametrize("margin", list(ISSUE_GRAPH_V3))
def test_v1_graph_table_is_the_issues(margin):
    """Under v1, graph's totals along the path on V3 are issue 38's, at each of its three margins."""
    row = Ladder(structure_of("graph", "v1"), "icub-v3").table_row(margin)
    assert tuple(round(row[stage], 2) for stage in canonical.STAGES) == ISSUE_GRAPH_V3[margin]


def test_v1_sum_pays_crawling_more_than_standing():
    """Issue 38: under v1, `sum` pays crawling 3.40 and standing 2.47 on V3 (the achievements do not matter)."""
    row = Ladder(structure_of("sum", "v1"), "icub-v3").table_row(0.03)
    assert (round(row["crawling"], 2), round(row["standing"], 2)) == (3.40, 2.47)


@pytest.mark.parametrize("robot", canonical.ROBOTS)
def test_v1_graph_ladder_breaks_before_standing(robot):
    """Under v1 the check fails on both models at every margin, where the issue says: hands and knees -> crouch and
    crawling -> standing fall (roll_over drops to 0.67 upright), and crouch -> standing gains too little."""
    found = failures(structure_of("graph", "v1"), robot)
    for margin in MARGINS:
        ladder = Ladder(structure_of("graph", "v1"), robot)
        broken = {(s.route, s.lower, s.upper) for s in ladder.steps(margin) if not s.ok}
        assert broken == {("via crouch", "hands_and_knees", "crouch"), ("via crouch", "crouch", "standing"),
                          ("via crawling", "crawling", "standing")}, (margin, broken)  # fmt: skip
        if margin is not None:  # at the margins robots reach, standing pays less than lying prone
            totals = {stage.pose: stage.total for stage in ladder.route(ROUTES["via crouch"], margin)}
            assert totals["standing"] < totals["prone"]
    assert len(found) == 9 and all(line.split(":")[0] in ("best case", "PS + 0.1", "PS + 0.03") for line in found)


@pytest.mark.parametrize("robot", canonical.ROBOTS)
@pytest.mark.parametrize("margin", MARGINS)
def test_v2_graph_ladder_rises(robot, margin):
    """Under v2, graph's total rises at every step of both routes up by at least half the smallest achievement
    (0.1 best case, 0.05 at + 0.1, 0.015 at + 0.03), and every look-alike pays less than the stage it imitates."""
    ladder = Ladder(structure_of("graph", "v2"), robot)
    assert ladder.required_rise(margin) == pytest.approx({None: 0.1, 0.1: 0.05, 0.03: 0.015}[margin])
    assert ladder.failures(margin) == []
    steps = {(s.lower, s.upper) for s in ladder.steps(margin)}
    assert {("prone", "hands_and_knees"), ("hands_and_knees", "crawling"), ("crawling", "standing"),
            ("hands_and_knees", "crouch"), ("crouch", "standing"), ("standing", "walking")} <= steps  # fmt: skip
    assert set(ladder.look_alikes(margin)) == set(canonical.LOOK_ALIKES)


def test_the_check_sees_a_look_alike_paying_as_much_as_its_stage():
    """With walk alone (`single`), kneeling upright (walk 0.023 on V3) pays more than hands and knees (0.016): the
    check names it."""
    found = Ladder(get_structure("single"), "icub-v3").failures(0.03)
    assert any(line.startswith("kneeling upright totals") for line in found), found


def test_achievements_follow_the_margin_and_the_gate():
    """An edge holds nothing until its parent passes; then its parent's passing score + margin minus the score
    (1 - score in the best case), and with the normalized gate that over 1 - score."""
    ladder = Ladder(structure_of("graph", "v2"), "icub-v3")
    edges = ladder.structure.edges
    names = frozenset(e.name for e in edges)
    assert ladder.achievements(frozenset(), 0.1).sum() == 0.0
    assert ladder.achievements(names, 0.03).ravel().tolist() == pytest.approx([0.03] * len(edges))
    assert ladder.achievements(names, None).ravel().tolist() == pytest.approx([1 - e.passing_score for e in edges])
    normalized = Ladder(dataclasses.replace(ladder.structure, gate="normalized"), "icub-v3")
    assert normalized.achievements(names, None).ravel().tolist() == pytest.approx([1.0] * len(edges))
    expected = [0.1 / (1 - e.passing_score) for e in edges]
    assert normalized.achievements(names, 0.1).ravel().tolist() == pytest.approx(expected)


def test_repro_ladder_checks(capsys):
    """`repro ladder --check` exits 0 for v2 and 1 for v1, naming each broken step."""
    assert main(["ladder", "--rewards", "v2", "--check"]) == 0
    out = capsys.readouterr().out
    assert "**graph under rewards v2 on icub-v3: rises at every step at every margin" in out
    assert "| graph | PS + 0.03 |" in out and "### icub-v2_7, rewards v2" in out
    assert main(["ladder", "--rewards", "v1", "--robot", "icub-v3", "--check"]) == 1
    err = capsys.readouterr().err
    assert "graph's ladder breaks in 9 place(s)" in err
    assert "v1 on icub-v3, PS + 0.03: via crawling: crawling -> standing rises -0.340 < 0.015" in err


def test_the_doc_holds_todays_ladder():
    """docs/reward-ladder.md shows `repro ladder`'s output as the code computes it today (rerun it after a change)."""
    assert report() in DOC.read_text()


def test_repro_ladder_checks_a_reward_graph_file(capsys, tmp_path):
    """`repro ladder --reward-graph FILE --check` checks the file's structure on its own skill rewards, beside the
    registered ones; a file whose ladder breaks exits 1 naming it, a malformed one names the file."""
    graph = Path(__file__).resolve().parents[2] / "reward_graphs" / "graph_root_weight02.json"
    assert main(["ladder", "--reward-graph", str(graph), "--robot", "icub-v3", "--check"]) == 0
    out = capsys.readouterr().out
    assert "### icub-v3, rewards v2" in out and "| graph_root_weight02 | PS + 0.03 | 0.02 | 0.21 |" in out
    assert "**graph_root_weight02 under rewards v2 on icub-v3: rises at every step" in out
    assert main(["ladder", "--reward-graph", str(graph), "--rewards", "v1", "--robot", "icub-v3", "--check"]) == 1
    assert "graph_root_weight02's ladder breaks in" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["ladder", "--reward-graph", str(bad)]) == 1
    assert f"{bad}: not valid JSON" in capsys.readouterr().err
