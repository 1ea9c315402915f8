"""The untrained floor and the deploy-full control, with real rl_games and PyBullet at the smoke preset."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from repro.experiments import training
from repro.experiments.plan import RunPlan
from repro.experiments.presets import SMOKE
from repro.experiments.registry import EXPERIMENTS
from repro.experiments.training import train
from repro.results import load_results
from repro.rewards.skills import PASSING_SCORES
from repro.rewards.structures import get_structure


def smoke(name, results):
    return RunPlan(EXPERIMENTS[name], SMOKE, 0, Path(results))


def checkpoint_model(results, name, episode):
    path = results / name / "smoke-seed0" / "checkpoints" / f"episode{episode:04d}.pth"
    return torch.load(path, weights_only=False, map_location="cpu")["model"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """full and untrained trained at smoke (seed 0), each one's weights as rl_games built them, and deploy-full."""
    from repro.experiments.evaluation import evaluate

    folder = tmp_path_factory.mktemp("results")
    initial = {}
    original = training.TrainingObserver.after_init

    def capture(observer, algo):  # the weights before the first rollout
        initial[observer.plan.experiment.name] = {k: v.clone() for k, v in algo.model.state_dict().items()}
        original(observer, algo)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(training.TrainingObserver, "after_init", capture)
        for name in ("full", "untrained"):
            train(smoke(name, folder), progress=False)
    evaluate(smoke("deploy-full", folder), progress=False)
    return folder, initial


def test_untrained_weights_never_change_and_start_as_full(runs):
    """Every tensor of the untrained model (weights, log std, normalizer statistics) stays at its initial value,
    which is the same seeded initialization full trains from; full's weights do change."""
    folder, initial = runs
    assert initial["untrained"].keys() == initial["full"].keys()
    final = checkpoint_model(folder, "untrained", 2)  # a finished run keeps its final policy only
    for key, value in initial["untrained"].items():
        assert torch.equal(value, initial["full"][key]), key
        assert torch.equal(final[key], value), key
    trained = checkpoint_model(folder, "full", 2)
    assert not all(torch.equal(trained[k], v) for k, v in initial["full"].items())


def test_untrained_plays_trainings_first_rollout_exactly(runs):
    """With the same weights and seeds, untrained's first epoch is full's first epoch, row for row."""
    folder, _ = runs
    loaded = load_results(folder)
    first = {}
    for name in ("full", "untrained"):
        epochs = loaded.select(experiment=name).epochs
        first[name] = epochs.loc[(epochs["episode"] == 0) & (epochs["epoch"] == 0)].drop(columns="experiment")
    assert len(first["full"]) == 6
    assert first["full"].reset_index(drop=True).equals(first["untrained"].reset_index(drop=True))
    assert loaded.runs[next(k for k in loaded.runs if k.experiment == "untrained")]["status"] == "finished"


def test_diagnostics_record_every_update(runs):
    """One diagnostics row per rl_games epoch: full starts at the paper's rate and adapts it; untrained stays at 0
    with the initial action noise (std 1 on every joint) and constant entropy."""
    folder, _ = runs
    loaded = load_results(folder)
    epochs_per_episode = SMOKE.episode_steps // SMOKE.horizon_length
    for name in ("full", "untrained"):
        rows = loaded.select(experiment=name).diagnostics
        assert rows["update"].tolist() == list(range(1, SMOKE.episodes * epochs_per_episode + 1))
        assert rows["episode"].tolist() == np.repeat(np.arange(SMOKE.episodes), epochs_per_episode).tolist()
        assert rows["global_step"].tolist() == (rows["update"] * SMOKE.horizon_length * SMOKE.num_robots).tolist()
        assert rows["clip_fraction"].notna().all() and rows["value_loss"].gt(0).all()
    full = loaded.select(experiment="full").diagnostics
    assert full["lr_start"].iloc[0] == SMOKE.learning_rate and full["lr_end"].iloc[0] != SMOKE.learning_rate
    np.testing.assert_array_equal(full["lr_start"].iloc[1:].to_numpy(), full["lr_end"].iloc[:-1].to_numpy())
    assert full["action_std"].iloc[-1] != 1.0
    untrained = loaded.select(experiment="untrained").diagnostics
    assert (untrained["lr_start"] == 0).all() and (untrained["lr_end"] == 0).all()
    assert (untrained["action_std"] == 1.0).all() and untrained["entropy"].nunique() == 1
    assert (untrained["clip_fraction"] == 0).all()
    assert (untrained["kl"] < 1e-3).all() and full["kl"].iloc[0] > 100 * untrained["kl"].iloc[0]


def test_real_runs_record_gated_maxima_within_the_structure_bounds(runs):
    """A root's gated maximum is its raw maximum; a child's is at most sum over its edges of (1 - PS) x its raw max."""
    folder, _ = runs
    episodes = load_results(folder, ["full"]).episodes
    assert episodes["max_gated"].notna().all() and not episodes["max_gated"].isna().any()
    structure = get_structure("graph")
    for skill, rows in episodes.groupby("skill"):
        if skill in structure.roots:
            np.testing.assert_array_equal(rows["max_gated"].to_numpy(), rows["max_reward"].to_numpy())
        else:
            bound = sum(1 - e.passing_score for e in structure.edges if e.child == skill)
            assert (rows["max_gated"] <= bound * rows["max_reward"] + 1e-12).all(), skill
    assert (episodes["passed"] == episodes["first_pass_step"].notna()).all()
    passed = episodes.loc[episodes["passed"]]
    assert passed["first_pass_step"].between(1, SMOKE.episode_steps).all()
    assert (passed["max_reward"] >= passed["skill"].map(PASSING_SCORES)).all()


def test_deploy_full_plays_the_trained_checkpoint_with_nothing_removed(runs):
    """deploy-full plays full's final checkpoint with CPG and clamp on and writes the training format."""
    folder, _ = runs
    loaded = load_results(folder, ["deploy-full"])
    run = next(iter(loaded.runs.values()))
    assert run["status"] == "finished"
    played = run["config"]["rl_games"]  # deployment runs record the checkpoint and env there
    assert played["checkpoint"].endswith("full/smoke-seed0/checkpoints/episode0002.pth")
    assert played["policy_episodes"] == SMOKE.episodes
    assert played["env"]["cpg"] and played["env"]["clamp"] and played["env"]["ego_centric"]
    episodes = loaded.episodes
    assert len(episodes) == SMOKE.eval_episodes * SMOKE.num_robots * 6
    assert episodes["max_gated"].notna().all() and loaded.diagnostics.empty


def test_a_run_that_finished_short_of_its_plan_deploys_its_final_policy(runs, tmp_path, capsys):
    """A finished run whose last episode was lost (an interrupted resume) still deploys: the policy it ended with,
    its episode count named on stderr and in run.json. An unfinished run is not deployed."""
    import json
    import shutil

    from repro.cli import main

    folder, _ = runs
    trained = tmp_path / "full" / "smoke-seed0"
    shutil.copytree(folder / "full" / "smoke-seed0", trained)
    (trained / "checkpoints" / "episode0002.pth").rename(trained / "checkpoints" / "episode0001.pth")
    command = ["run", "deploy-full", "--preset", "smoke", "--results", str(tmp_path), "--quiet"]
    assert main(command) == 0
    assert "ended after 1 of its 2 episodes; playing that policy" in capsys.readouterr().err
    played = json.loads((tmp_path / "deploy-full" / "smoke-seed0" / "run.json").read_text())["config"]["rl_games"]
    assert played["policy_episodes"] == 1 and played["checkpoint"].endswith("episode0001.pth")

    meta = json.loads((trained / "run.json").read_text())
    (trained / "run.json").write_text(json.dumps(meta | {"status": "running"}))
    shutil.rmtree(tmp_path / "deploy-full")
    assert main(command) == 1
    assert "holds no finished one" in capsys.readouterr().err


def test_an_untrained_floor_stops_after_floor_episodes_at_any_preset(tmp_path):
    """Without updates every episode repeats the same policy, so a floor plays at most FLOOR_EPISODES of a longer
    preset (same preset, same folder as every experiment beside it) and finishes there; training plays them all."""
    from repro.experiments.registry import FLOOR_EPISODES

    longer = dataclasses.replace(SMOKE, episodes=FLOOR_EPISODES + 1)
    floor = RunPlan(EXPERIMENTS["untrained"], longer, 0, tmp_path)
    assert floor.episodes == FLOOR_EPISODES
    assert RunPlan(EXPERIMENTS["full"], longer, 0, tmp_path).episodes == longer.episodes
    meta = train(floor, progress=False)
    assert meta["status"] == "finished" and meta["episodes"] == FLOOR_EPISODES
    episodes = load_results(tmp_path).episodes
    assert sorted(episodes["episode"].unique()) == list(range(FLOOR_EPISODES))
