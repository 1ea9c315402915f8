"""A user's own reward graph from a JSON file: refused with a clear message when malformed, trained when valid."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from repro.results import load_results
from repro.rewards.structures import PASSING_SCORES, get_structure, load_structure


def write(tmp_path, data, name="graph.json"):
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def test_valid_graph_loads_with_default_and_explicit_passing_scores(tmp_path):
    """Edges take the parent's passing score unless one is given."""
    edges = [["roll_over", "crouch"], ["crouch", "stand", 0.5], ["stand", "walk"]]
    path = write(tmp_path, {"name": "squat_first", "roots": ["roll_over"], "edges": edges})
    structure = load_structure(path)
    assert [e.passing_score for e in structure.edges] == [PASSING_SCORES["roll_over"], 0.5, PASSING_SCORES["stand"]]


@pytest.mark.parametrize(
    "data, message",
    [
        ("{not json", "not valid JSON"),
        ({"roots": ["roll_over"]}, "keys name, roots, edges"),
        ({"name": "x", "roots": ["roll_over"], "edges": [["roll_over"]]}, "edge 0"),
        ({"name": "x", "roots": ["roll_over"], "edges": [["roll_over", "fly"]]}, "unknown skill 'fly'"),
        ({"name": "x", "roots": ["roll_over"], "edges": [["roll_over", "kneel", 1.5]]}, r"in \[0, 1\]"),
        ({"name": "x", "roots": ["roll_over"], "edges": [["kneel", "crouch"], ["crouch", "kneel"]]}, "cycle"),
    ],
)
def test_malformed_graph_is_refused_naming_the_file_and_problem(tmp_path, data, message):
    """Each kind of malformed graph raises a ValueError that names the file and the problem."""
    path = write(tmp_path, data)
    with pytest.raises(ValueError, match=message) as error:
        load_structure(path)
    assert str(path) in str(error.value)


def test_cli_trains_a_custom_graph_and_refuses_a_bad_one(tmp_path):
    """`repro run full --reward-graph FILE` trains at smoke into its own experiment folder, its root weight in the
    fingerprint; a bad file exits 1."""
    good = write(tmp_path, {"name": "squat_first", "roots": ["roll_over"], "root_weight": 0.5,
                            "edges": [["roll_over", "crouch"], ["crouch", "stand"], ["stand", "walk"]]})  # fmt: skip
    base = [sys.executable, "-m", "repro.cli", "run", "full", "--preset", "smoke", "--episodes", "1", "--quiet",
            "--results"]  # fmt: skip
    done = subprocess.run([*base, str(tmp_path / "results"), "--reward-graph", str(good)],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("full-squat_first: finished, ")  # the run's own name, as its first line says
    results = load_results(tmp_path / "results")
    assert results.experiments == ("full-squat_first",)
    run = next(iter(results.runs.values()))
    assert run["config"]["experiment"]["reward"]["name"] == "squat_first"
    assert run["config"]["experiment"]["reward"]["root_weight"] == run["fingerprint"]["reward.root_weight"] == 0.5
    bad = write(tmp_path, "{not json", "bad.json")
    refused = subprocess.run([*base, str(tmp_path / "other"), "--reward-graph", str(bad)],
                             capture_output=True, text=True, timeout=120)  # fmt: skip
    assert refused.returncode == 1 and "not valid JSON" in refused.stderr and not (tmp_path / "other").exists()


def test_the_committed_reward_graphs_load_and_differ_from_the_paper_graph_only_where_named():
    """reward_graphs/graph_roll_ps05.json (the campaign's fork) is the paper's graph with the roll_over -> kneel
    passing score at 0.5 and nothing else changed."""
    folder = Path(__file__).resolve().parents[2] / "reward_graphs"
    loaded = {path.name: load_structure(path) for path in sorted(folder.glob("*.json"))}
    assert "graph_roll_ps05.json" in loaded
    fork, paper = loaded["graph_roll_ps05.json"], get_structure("graph")
    assert fork.roots == paper.roots
    scores = [{e.name: e.passing_score for e in s.edges} for s in (fork, paper)]
    assert scores[0].keys() == scores[1].keys()
    changed = scores[0].items() - scores[1].items()
    assert changed == {("roll_over->kneel", 0.5)}
