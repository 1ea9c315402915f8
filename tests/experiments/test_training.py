"""Every experiment trains (or deploys) at the smoke preset with real rl_games and PyBullet; resume is exact."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from repro.experiments.plan import RunPlan
from repro.experiments.presets import SMOKE
from repro.experiments.registry import EXPERIMENTS
from repro.experiments.training import train
from repro.results import load_results

REPO = Path(__file__).resolve().parents[2]
# The CSVs every experiment wrote at smoke, seed 0, at commit a9493c2 (before the run-plan refactor of issue 11):
# a refactor must leave them byte for byte the same. Regenerate only for a change meant to change results.
GOLDEN = Path(__file__).resolve().parent / "golden"


def smoke(name, results, seed=0, preset=SMOKE):
    return RunPlan(EXPERIMENTS[name], preset, seed, Path(results))


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """A results folder with the full method trained at smoke (the deployment tests play its checkpoint)."""
    folder = tmp_path_factory.mktemp("results")
    train(smoke("full", folder), progress=False)
    return folder


def check_run(results, name):
    loaded = load_results(results, [name])  # validates every file against the schema
    run = loaded.runs[next(iter(loaded.runs))]
    assert run["status"] == "finished" and run["preset"] == "smoke"
    episodes = loaded.episodes
    expected_episodes = SMOKE.eval_episodes if EXPERIMENTS[name].is_deployment else SMOKE.episodes
    assert sorted(episodes["episode"].unique()) == list(range(expected_episodes))
    assert len(episodes) == expected_episodes * SMOKE.num_robots * 6
    epochs_per_episode = SMOKE.episode_steps // SMOKE.horizon_length
    assert len(loaded.epochs) == expected_episodes * epochs_per_episode * 6
    assert episodes["max_reward"].between(0, 1).all()
    check_golden(results, name)


def check_golden(results, name):
    """The run's CSVs are byte-identical to the committed ones of the same experiment, preset and seed."""
    golden = sorted((GOLDEN / name).glob("*.csv"))
    assert golden, f"no golden CSVs for {name} in {GOLDEN}"
    for expected in golden:
        written = results / name / "smoke-seed0" / expected.name
        assert written.read_bytes() == expected.read_bytes(), f"{written} differs from {expected}"


@pytest.mark.parametrize("name", [e.name for e in EXPERIMENTS.training])
def test_every_training_experiment_trains_at_smoke(results, name):
    """Each training experiment runs real rl_games epochs and writes results that validate against the schema."""
    if name != "full":
        train(smoke(name, results), progress=False)
    check_run(results, name)
    assert (results / name / "smoke-seed0" / "checkpoints" / "episode0002.pth").exists()


@pytest.mark.parametrize("name", [e.name for e in EXPERIMENTS.deployment])
def test_every_deployment_experiment_plays_the_full_checkpoint(results, name):
    """Deployment experiments play the trained full policy with their switch off and write the same format."""
    from repro.experiments.evaluation import evaluate

    evaluate(smoke(name, results), progress=False)
    check_run(results, name)


def test_finished_run_is_not_retrained_and_unfinished_needs_resume(results):
    """Re-running a finished run returns its metadata untouched; an unfinished one refuses without --resume."""
    before = (results / "full" / "smoke-seed0" / "episodes.csv").read_bytes()
    assert train(smoke("full", results), progress=False)["status"] == "finished"
    assert (results / "full" / "smoke-seed0" / "episodes.csv").read_bytes() == before
    writer = smoke("full", results, seed=9).writer
    writer.write_run({"status": "running", "num_robots": 4, "config": None, "git_commit": None, "versions": None,
                      "machine": None, "wall_time": None, "steps_per_second": None})  # fmt: skip
    with pytest.raises(FileExistsError, match="--resume"):
        train(smoke("full", results, seed=9), progress=False)


def test_same_seed_gives_identical_episodes(tmp_path, results):
    """Two runs with the same seed write byte-identical episodes.csv and epochs.csv."""
    train(smoke("full", tmp_path), progress=False)
    for name in ("episodes.csv", "epochs.csv"):
        assert (tmp_path / "full/smoke-seed0" / name).read_bytes() == (results / "full/smoke-seed0" / name).read_bytes()


def cli(results, *extra):
    command = [sys.executable, "-m", "repro.cli", "run", "full", "--preset", "smoke", "--episodes", "3",
               "--results", str(results), "--quiet", *extra]  # fmt: skip
    return subprocess.Popen(command, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def test_killed_run_resumes_with_exactly_the_uninterrupted_rows(tmp_path):
    """A smoke run SIGKILLed mid-way and resumed ends with exactly the rows of an uninterrupted run."""
    reference, killed = tmp_path / "reference", tmp_path / "killed"
    assert cli(reference).wait(timeout=300) == 0
    run = killed / "full" / "smoke-episodes3-seed0"
    process = cli(killed)
    deadline = time.monotonic() + 300
    while not (run / "checkpoints" / "episode0001.pth").exists():
        assert process.poll() is None and time.monotonic() < deadline, "the run ended before its first checkpoint"
        time.sleep(0.05)
    os.kill(process.pid, signal.SIGKILL)
    process.wait(timeout=30)
    assert (run / "checkpoints" / "episode0001.pth").exists() and not (run / "checkpoints/episode0003.pth").exists()
    resumed = cli(killed, "--resume")
    assert resumed.wait(timeout=300) == 0, resumed.stderr.read()
    for name in ("episodes.csv", "epochs.csv"):
        expected = (reference / "full" / "smoke-episodes3-seed0" / name).read_text()
        assert (run / name).read_text() == expected
