"""`repro migrate`: after the skill rewards' default moves, the runs made under the old one get today's names; a
moved physics default renames nothing.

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
from repro.results import load_results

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


def test_a_moved_physics_default_renames_nothing_and_the_new_default_gets_its_own_folder(results, monkeypatch):
    """A name labels any physics but v1, whatever the preset's default: moving smoke to v2 (as cpu moved) leaves
    the v1 runs' names true, and the runs at the new default land beside them, labelled."""
    from repro.cli import _preset, build_parser

    def preset(*flags):
        return _preset(build_parser().parse_args(["run", "full", *flags]))

    before = rows(results)
    monkeypatch.setitem(PRESETS, "smoke", dataclasses.replace(SMOKE, physics="v2"))

    assert migration.migrate(results) == [] and rows(results) == before
    assert (preset("--preset", "smoke").name, preset("--preset", "smoke").physics) == ("smoke-physicsv2", "v2")
    assert preset("--preset", "smoke", "--set", "physics=v1").name == "smoke"  # the old runs' own name
    wide = preset("--robots", "128")  # cpu: physics v2 by default
    assert (wide.name, wide.physics, wide.minibatch_size) == ("cpu-physicsv2-robots128", "v2", 1024)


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
    monkeypatch.setattr(migration, "DEFAULT_REWARDS", "v2")
    shutil.copytree(results / "full" / "smoke-seed0", results / "full-rewards_v1" / "smoke-seed0")  # made by hand
    meta_path = results / "full-rewards_v1" / "smoke-seed0" / "run.json"
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({**meta, "experiment": "full-rewards_v1"}))

    with pytest.raises(ReproError, match="full/smoke-seed0 is to be named .*full-rewards_v1/smoke-seed0, which hold"):
        migration.migrate(results)
    assert (results / "full" / "smoke-seed0" / "run.json").exists()
    assert (results / "full-rewards_v2" / "smoke-seed0" / "run.json").exists()


def test_a_run_a_live_process_holds_is_not_moved(results):
    folder = results / "full" / "smoke-seed0"
    with run_lock(folder), pytest.raises(RunLockedError):
        migration.rename_run(folder, results / "full-rewards_v1" / "smoke-seed0")
    assert (folder / "run.json").exists() and not (results / "full-rewards_v1" / "smoke-seed0").exists()


def test_every_committed_run_has_todays_name():
    """A change of the skill rewards' default comes with `repro migrate` of results/, so that no run of the old
    default sits in the new default's folder; the physics default moved (cpu: v2) and no run needed a new name."""
    assert migration.planned_moves(REPO / "results") == []
