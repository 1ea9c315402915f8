"""A run on another version of the skill rewards (`repro run NAME --rewards v2`): its own experiment name and run
folder, the version in its plan, its fingerprint and run.json; the default (v1) runs exactly as before."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from repro.cli import build_parser, main, with_reward_graph
from repro.experiments.plan import RunPlan
from repro.experiments.presets import SMOKE
from repro.experiments.registry import EXPERIMENTS, with_rewards
from repro.experiments.training import run_fingerprint
from repro.rewards.structures import get_structure

REPO = Path(__file__).resolve().parents[2]


def test_another_version_names_its_own_experiment():
    """v2 makes `<experiment>-rewards_v2` paying the experiment's structure under v2; v1 (the default) leaves the
    registered experiment as it is; an unknown version raises."""
    full = EXPERIMENTS["full"]
    assert with_rewards(full) is full and with_rewards(full, "v1") is full
    v2 = with_rewards(full, "v2")
    assert v2.name == "full-rewards_v2" and v2.summary.endswith("; skill rewards v2")
    assert (v2.reward.name, v2.reward.rewards, v2.reward.edges) == ("graph", "v2", get_structure("graph").edges)
    assert with_rewards(EXPERIMENTS["untrained"], "v2").name == "untrained-rewards_v2"  # its own floor
    assert with_rewards(EXPERIMENTS["sum"], "v2").reward.name == "sum"
    with pytest.raises(ValueError, match="unknown reward version 'v9'"):
        with_rewards(full, "v9")


def test_a_reward_graph_naming_a_version_is_named_by_it(tmp_path):
    """A reward-graph file that sets "rewards": "v2" trains as `<experiment>-<graph>-rewards_v2` without --rewards;
    --rewards v1 pays v1 under the graph's own name."""
    path = tmp_path / "g.json"
    path.write_text(json.dumps({"name": "g", "roots": ["roll_over"], "edges": [["roll_over", "kneel"]],
                                "rewards": "v2"}))  # fmt: skip
    graph = with_reward_graph(EXPERIMENTS["full"], path)
    assert with_rewards(graph).name == "full-g-rewards_v2"
    back = with_rewards(graph, "v1")
    assert (back.name, back.reward.rewards) == ("full-g", "v1")


def test_the_plan_carries_the_version_to_the_folder_and_the_fingerprint(tmp_path):
    """A v2 plan's folder, structure and fingerprint say v2; v1's fingerprint says v1 and differs only there (and
    in nothing else a run computes)."""
    v1 = RunPlan(EXPERIMENTS["full"], SMOKE, 0, tmp_path)
    v2 = RunPlan(with_rewards(EXPERIMENTS["full"], "v2"), SMOKE, 0, tmp_path)
    assert v2.path == tmp_path / "full-rewards_v2" / "smoke-seed0" and v1.path == tmp_path / "full" / "smoke-seed0"
    assert (v1.rewards, v2.rewards, v2.reward.rewards) == ("v1", "v2", "v2")
    one, two = run_fingerprint(v1), run_fingerprint(v2)
    assert (one["reward.rewards"], two["reward.rewards"]) == ("v1", "v2")
    assert {k for k in one if one[k] != two.get(k)} == {"reward.rewards"}


def test_a_deployment_refuses_another_version(capsys):
    """A deployment test plays full's trained policy: --rewards v2 is refused (exit status 2) before anything runs."""
    assert main(["run", "deploy-full", "--preset", "smoke", "--rewards", "v2"]) == 2
    assert "--rewards v2 trains a new policy" in capsys.readouterr().err
    args = build_parser().parse_args(["run", "full", "--rewards", "v2"])
    assert args.rewards == "v2"


def test_cli_trains_v2_into_its_own_folder(tmp_path):
    """`repro run full --rewards v2` trains at smoke as full-rewards_v2, its run.json naming the version."""
    results = tmp_path / "results"
    done = subprocess.run([sys.executable, "-m", "repro.cli", "run", "full", "--preset", "smoke", "--quiet",
                           "--results", str(results), "--rewards", "v2"], cwd=REPO, capture_output=True, text=True,
                          timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("full-rewards_v2: finished, ")
    meta = json.loads((results / "full-rewards_v2" / "smoke-seed0" / "run.json").read_text())
    assert meta["experiment"] == "full-rewards_v2"
    assert meta["config"]["experiment"]["reward"]["rewards"] == "v2"
    assert meta["fingerprint"]["reward.rewards"] == "v2"
