"""`repro migrate`: after a default moves, the runs made under the old one get the names today's defaults give them.

Real smoke runs (rl_games, PyBullet); a default is moved by patching the preset or the rewards' default version.
"""

import dataclasses
import json
import shutil
from pathlib import Path

import pytest

from repro.errors import ReproError
from repro.experiments import migration
from repro.experiments.plan import RunPlan
from repro.experiments.presets import PRESETS, SMOKE
from repro.experiments.registry import EXPERIMENTS, with_rewards
from repro.experiments.runs import RunLockedError, run_lock
from repro.experiments.training import train
from repro.results import ResultsError, load_results

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """`full` at smoke on the v1 and on the v2 skill rewards, seed 0, trained while v1 and smoke's physics are the
    defaults."""
    results = tmp_path_factory.mktemp("made")
    for experiment in (EXPERIMENTS["full"], with_rewards(EXPERIMENTS["full"], "v2")):
        train(RunPlan(experiment, SMOKE, 0, results), progress=False)
    return results


@pytest.fixture
def results(made, tmp_path):
    shutil.copytree(made, tmp_path, dirs_exist_ok=True)
    return tmp_path


def rows(results):
    loaded = load_results(results)
    return {key.folder(): len(loaded.select(key.experiment, key.preset, key.seed).episodes) for key in loaded.runs}


def test_a_moved_physics_default_renames_the_old_runs_and_they_load_and_are_reused_under_the_new_name(
        results, monkeypatch):  # fmt: skip
    before = rows(results)
    monkeypatch.setitem(PRESETS, "smoke", dataclasses.replace(SMOKE, physics="v2"))

    moves = migration.migrate(results)

    renamed = {str(a.relative_to(results)): str(b.relative_to(results)) for a, b in moves}
    assert renamed == {"full/smoke-seed0": "full/smoke-physicsv1-seed0",
                       "full-rewards_v2/smoke-seed0": "full-rewards_v2/smoke-physicsv1-seed0"}  # fmt: skip
    assert rows(results) == {renamed[old]: count for old, count in before.items()}  # every row, under the new name
    folder = results / "full" / "smoke-physicsv1-seed0"
    meta = json.loads((folder / "run.json").read_text())
    assert (meta["experiment"], meta["preset"], meta["former_names"]) == ("full", "smoke-physicsv1", ["full/smoke"])
    assert (folder / "checkpoints").is_dir() and not (results / "full" / "smoke-seed0").exists()
    assert migration.migrate(results) == []  # once is enough
    # What `repro run full --preset smoke --set physics=v1` asks for now: the same run, finished, reused as it is.
    again = train(RunPlan(EXPERIMENTS["full"], dataclasses.replace(SMOKE, name="smoke-physicsv1"), 0, results),
                  progress=False)  # fmt: skip
    assert again["finished"] == meta["finished"]
    # The CSV rows still carry the old name: the former names in run.json are what make them the run's own.
    (folder / "run.json").write_text(json.dumps({**meta, "former_names": []}))
    with pytest.raises(ResultsError, match="preset is 'smoke' but this run is 'smoke-physicsv1'"):
        load_results(results)


def test_a_moved_rewards_default_swaps_the_two_versions_names(results, monkeypatch):
    """The v1 run moves out of `full` first, then the v2 run takes its place."""
    monkeypatch.setattr(migration, "DEFAULT_REWARDS", "v2")

    moves = [(str(a.relative_to(results)), str(b.relative_to(results))) for a, b in migration.migrate(results)]

    assert moves == [("full/smoke-seed0", "full-rewards_v1/smoke-seed0"),
                     ("full-rewards_v2/smoke-seed0", "full/smoke-seed0")]  # fmt: skip
    loaded = load_results(results)
    assert [k.folder() for k in loaded.runs] == ["full/smoke-seed0", "full-rewards_v1/smoke-seed0"]
    assert set(loaded.episodes["experiment"]) == {"full", "full-rewards_v1"}


def test_a_name_taken_by_a_run_that_stays_is_refused_and_nothing_moves(results, monkeypatch):
    monkeypatch.setitem(PRESETS, "smoke", dataclasses.replace(SMOKE, physics="v2"))
    shutil.copytree(results / "full" / "smoke-seed0", results / "full" / "smoke-physicsv1-seed0")  # made by hand
    meta_path = results / "full" / "smoke-physicsv1-seed0" / "run.json"
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({**meta, "experiment": "full", "preset": "smoke-physicsv1"}))

    with pytest.raises(ReproError, match="full/smoke-seed0 is to be named .*full/smoke-physicsv1-seed0, which holds"):
        migration.migrate(results)
    assert (results / "full" / "smoke-seed0" / "run.json").exists()


def test_a_run_a_live_process_holds_is_not_moved(results, monkeypatch):
    monkeypatch.setitem(PRESETS, "smoke", dataclasses.replace(SMOKE, physics="v2"))
    folder = results / "full" / "smoke-seed0"
    with run_lock(folder), pytest.raises(RunLockedError):
        migration.rename_run(folder, results / "full" / "smoke-physicsv1-seed0")
    assert (folder / "run.json").exists() and not (results / "full" / "smoke-physicsv1-seed0").exists()


def test_every_committed_run_has_todays_name():
    """A change of a default (a preset's physics, the skill rewards' version) comes with `repro migrate` of results/,
    so that no run of the old default sits in the new default's folder."""
    assert migration.planned_moves(REPO / "results") == []
