"""Presets, the experiment registry and the resolved rl_games config (no training here)."""

import dataclasses
import subprocess
import sys

import pytest

from repro.experiments.plan import RunPlan
from repro.experiments.presets import CPU, PAPER, PRESETS, SMOKE, Preset, get_preset
from repro.experiments.registry import EXPERIMENTS, FLOOR_EPISODES, Experiment, Registry, campaign
from repro.experiments.training import rl_games_params
from repro.machine import cpu

TRAINING = ["full", "single", "sum", "linear", "tree", "no-ego", "no-cpg", "no-clamp", "untrained",
            "untrained-no-clamp"]  # fmt: skip
DEPLOYMENT = ["deploy-full", "deploy-no-cpg", "deploy-no-clamp"]


def test_paper_preset_resolves_to_the_papers_numbers(tmp_path):
    """The paper preset's rl_games config carries the paper's network and hyperparameters, on the CPU."""
    params = rl_games_params(RunPlan(EXPERIMENTS["full"], PAPER, seed=3, results_dir=tmp_path))
    config = params["config"]
    assert params["algo"]["name"] == "a2c_continuous"
    assert params["network"]["mlp"]["units"] == [800, 400, 200, 100]
    assert params["network"]["mlp"]["activation"] == "elu"
    assert config["minibatch_size"] == 65536
    assert config["learning_rate"] == 5e-3
    assert config["gamma"] == 0.99
    assert config["horizon_length"] == 32
    assert config["env_config"]["plan"].env.episode_steps == 3000
    assert config["num_actors"] % 2048 == 0 and config["num_actors"] * 32 % 65536 == 0
    assert config["max_epochs"] >= 5000 and config["max_epochs"] * 32 * config["num_actors"] > 1.9e9  # ~2e9 steps
    assert (config["device"], config["device_name"], config["torch_compile"]) == ("cpu", "cpu", False)
    assert params["seed"] == config["env_config"]["plan"].seed == 3  # one seed feeds rl_games and the robots


def test_smaller_presets_change_only_what_must_change():
    """cpu changes only robots, minibatch and episodes (it trains the paper's V3, chosen by measurement, on the
    paper preset's physics v2); smoke also shortens episodes, epochs and settling and uses the lighter V2_7 on
    physics v1, the physics of its reference sets."""

    def changed(preset):
        return {f.name for f in dataclasses.fields(Preset) if getattr(preset, f.name) != getattr(PAPER, f.name)}

    assert changed(CPU) == {"name", "num_robots", "minibatch_size", "episodes"}
    assert changed(SMOKE) <= {"name", "num_robots", "minibatch_size", "episodes", "episode_steps", "horizon_length",
                              "num_workers", "settle_steps", "robot", "physics"}  # fmt: skip
    assert (PAPER.physics, CPU.physics, SMOKE.physics) == ("v2", "v2", "v1")
    assert SMOKE.aligned and not PAPER.aligned  # 3000 / 32 is not whole: paper-scale resume restarts the episode


def test_preset_refuses_a_minibatch_that_does_not_divide_the_batch():
    """rl_games needs horizon x robots to be a multiple of the minibatch; a preset that breaks it is refused."""
    with pytest.raises(ValueError, match="multiple of minibatch_size"):
        dataclasses.replace(CPU, num_robots=33)
    assert CPU.with_overrides(num_robots=8).minibatch_size == 256


def test_unknown_preset_lists_the_valid_ones():
    """An unknown preset name raises with the valid names."""
    with pytest.raises(KeyError, match="cpu"):
        get_preset("gpu")
    assert set(PRESETS) == {"paper", "cpu", "smoke"}


def test_registry_holds_every_experiment_of_the_paper():
    """Training and deployment experiments are registered by the names the issues use, tagged."""
    assert [e.name for e in EXPERIMENTS.training] == TRAINING
    assert [e.name for e in EXPERIMENTS.deployment] == DEPLOYMENT
    assert all(e.evaluates == "full" for e in EXPERIMENTS.deployment)
    assert [e.name for e in EXPERIMENTS.tagged("reward-structure")] == ["single", "sum", "linear", "tree"]
    assert [e.name for e in EXPERIMENTS.tagged("control")] == ["untrained", "untrained-no-clamp", "deploy-full"]
    full, control = EXPERIMENTS["full"], EXPERIMENTS["deploy-full"]
    assert (control.ego_centric, control.cpg, control.clamp, control.reward) == (True, True, True, full.reward)


def test_untrained_runs_training_with_a_zero_fixed_learning_rate(tmp_path):
    """untrained resolves to full's rl_games config except a learning rate of 0 with no schedule and its
    `FLOOR_EPISODES` of epochs."""
    full = rl_games_params(RunPlan(EXPERIMENTS["full"], CPU, seed=1, results_dir=tmp_path))["config"]
    untrained = rl_games_params(RunPlan(EXPERIMENTS["untrained"], CPU, seed=1, results_dir=tmp_path))["config"]
    assert (full["learning_rate"], full["lr_schedule"]) == (5e-3, "adaptive")
    assert (untrained["learning_rate"], untrained["lr_schedule"]) == (0.0, None)
    different = {k for k in full if full[k] != untrained[k]}
    # env_config holds each run's plan (its experiment is another); the environment it builds is the same
    assert different == {"learning_rate", "lr_schedule", "name", "full_experiment_name", "train_dir", "env_config",
                         "max_epochs", "save_best_after"}  # fmt: skip
    assert untrained["max_epochs"] == -(-FLOOR_EPISODES * CPU.episode_steps // CPU.horizon_length)
    assert full["env_config"]["plan"].env == untrained["env_config"]["plan"].env


def test_untrained_no_clamp_is_untrained_without_the_clamp(tmp_path):
    """untrained-no-clamp plays untrained's policy and rl_games config in no-clamp's environment: only the clamp
    differs from untrained, so the two measure the clamp's effect on the floor."""
    untrained, unclamped, no_clamp = (EXPERIMENTS[n] for n in ("untrained", "untrained-no-clamp", "no-clamp"))
    assert dataclasses.replace(unclamped, name="untrained", summary=untrained.summary, clamp=True) == untrained
    plans = {n: RunPlan(EXPERIMENTS[n], CPU, seed=1, results_dir=tmp_path) for n in ("untrained-no-clamp", "no-clamp")}
    assert plans["untrained-no-clamp"].env == plans["no-clamp"].env and not no_clamp.clamp


def test_registry_refuses_duplicates_and_names_valid_experiments():
    """A duplicate name is refused; an unknown name raises with the list of valid names."""
    registry = Registry()
    registry.add(Experiment("a", "first", ()))
    with pytest.raises(ValueError, match="duplicate"):
        registry.add(Experiment("a", "again", ()))
    with pytest.raises(KeyError, match="full, single"):
        EXPERIMENTS.get_experiment("walk-faster")


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "repro.cli", *args], capture_output=True, text=True, timeout=120)


def test_cli_list_prints_every_experiment():
    """`repro list` prints one line per experiment and the presets."""
    out = run_cli("list")
    assert out.returncode == 0
    for name in TRAINING + DEPLOYMENT + list(PRESETS):
        assert name in out.stdout


@pytest.mark.parametrize("args", [("run", "walk-faster"), ("run", "full", "--preset", "gpu")])
def test_cli_unknown_name_exits_2_with_the_valid_names(args):
    """An unknown experiment or preset exits with status 2 and lists the valid choices."""
    out = run_cli(*args)
    assert out.returncode == 2
    assert "invalid choice" in out.stderr and ("deploy-no-clamp" in out.stderr or "smoke" in out.stderr)


def test_campaign_runs_whole_rounds_of_seeds():
    """Full gets 3 seeds and every other experiment 2, in rounds: each round starts with full, then its floors,
    and ends with the deployment tests of that round's full policy; every experiment and seed appears once."""
    plan = [(e.name, seed) for e, seed in campaign()]
    assert len(plan) == len(set(plan)) == 3 + 3 * len(EXPERIMENTS.deployment) + 2 * (len(EXPERIMENTS.training) - 1)
    for seed in (0, 1, 2):
        round_ = [name for name, s in plan if s == seed]
        assert round_[0] == "full"
        assert round_[-len(EXPERIMENTS.deployment):] == [e.name for e in EXPERIMENTS.deployment]
    assert [name for name, s in plan if s == 2] == ["full", *(e.name for e in EXPERIMENTS.deployment)]
    assert plan[1][0] == "untrained"  # the floor comes right after the method
    assert [seed for _, seed in campaign(first_seed=5, seeds=1)] == [5] * len(EXPERIMENTS)


def test_reproduce_runs_the_campaign_in_order_resuming(monkeypatch, capsys):
    """`repro reproduce` asks for each (experiment, seed) of the campaign in order, always resuming (the runs
    themselves are the training tests' subject); `--seed` moves the seeds and `--seeds` sets their number."""
    from repro import cli

    calls = []

    def record(args, name):
        calls.append((name, args.seed, args.resume))
        return {"status": "finished"}, None

    monkeypatch.setattr(cli, "run_one", record)
    assert cli.main(["reproduce", "--preset", "smoke", "--seed", "3", "--seeds", "2"]) == 0
    assert calls == [(e.name, seed, True) for e, seed in campaign(first_seed=3, seeds=2)]
    assert f"[{len(calls)}/{len(calls)}] deploy-no-clamp seed 4: finished" in capsys.readouterr().err


STATUS_META = {"num_robots": 4, "episodes": 2, "config": {}, "git_commit": None, "versions": {}, "machine": "test",
               "wall_time": None, "steps_per_second": None}  # fmt: skip


def test_status_lists_every_campaign_run(tmp_path):
    """`repro status` gives each campaign run its state from the results folder, and names the presets that have
    runs when the one asked for has none."""
    from repro import cli
    from repro.results import RunWriter

    writer = RunWriter(tmp_path, "full", "smoke", 0)
    writer.write_run(STATUS_META | {"status": "running"})
    writer.append_episodes([{"episode": 0, "robot": 0, "skill": "roll_over", "max_reward": 0.5, "passed": False,
                             "global_step": 64, "max_gated": 0.5, "first_pass_step": None}])  # fmt: skip
    lines = cli.campaign_status(tmp_path, "smoke", seeds=1)
    assert lines[0].split() == ["full", "seed", "0", "running,", "1", "of", "2", "episodes"]
    assert len(lines) == len(EXPERIMENTS) + 2 and all(line.endswith("not started") for line in lines[1:-2])
    assert lines[-2].startswith(f"0 of {len(EXPERIMENTS)} campaign runs finished at preset smoke")
    # full's last episode, 7 ablations and 2 floors of 2 episodes, 3 deployment tests of 1; no speed measured yet
    assert lines[-1] == f"22 episodes ({22 * 4 * 64:,} robot-steps) left"
    assert any("presets with runs: smoke" in line for line in cli.campaign_status(tmp_path, "cpu"))


def test_status_says_when_the_campaign_is_complete(tmp_path):
    """With every campaign run finished, the last line says the campaign is complete and points at the figures,
    not at `repro reproduce`, and no time is left to estimate."""
    from repro import cli
    from repro.results import RunWriter

    plan = cli.campaign(0, 1)
    for experiment, seed in plan[:-1]:
        RunWriter(tmp_path, experiment.name, "smoke", seed).write_run(STATUS_META | {"status": "finished"})
    one_left = cli.campaign_status(tmp_path, "smoke", seeds=1)
    assert one_left[-2].endswith("`repro reproduce` continues where they stopped") and "left" in one_left[-1]
    last, seed = plan[-1]
    RunWriter(tmp_path, last.name, "smoke", seed).write_run(STATUS_META | {"status": "finished"})
    lines = cli.campaign_status(tmp_path, "smoke", seeds=1)
    assert lines[-1] == (f"{len(plan)} of {len(plan)} campaign runs finished at preset smoke in {tmp_path}; the "
                         "campaign is complete; `repro figures` draws it")  # fmt: skip


def test_status_loads_no_simulator(tmp_path):
    """`repro status` reads results and the registry only: pybullet (whose import prints a banner on stdout) is not
    loaded, so the status lines are all its output."""
    code = ("import sys\nfrom repro import cli\n"
            f"lines = cli.campaign_status({str(tmp_path)!r}, 'cpu')\n"
            "print('pybullet' in sys.modules, lines[-1].split()[0])")  # fmt: skip
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    # episodes left: full 3 seeds x 20, 7 ablations x 2 seeds x 20, 2 floors x 2 x 2, 3 deployment tests x 3 x 1
    assert done.stdout.split() == ["False", str(3 * 20 + 7 * 2 * 20 + 2 * 2 * 2 + 3 * 3 * 1)]


def test_status_estimates_the_time_left_from_finished_training_runs(tmp_path):
    """The time left is at the median speed of the finished training runs (those made on this machine's CPU where
    there are any): a deployment test's speed (no learner updates) and an unfinished run's do not count."""
    from repro import cli
    from repro.results import RunWriter

    def run(name, status, speed):
        RunWriter(tmp_path, name, "smoke", 0).write_run(STATUS_META | {"status": status, "steps_per_second": speed})

    run("single", "finished", 100.0)
    run("sum", "finished", 300.0)
    run("linear", "finished", 200.0)
    run("tree", "running", 5000.0)
    run("deploy-full", "finished", 9000.0)
    left = 2 + 2 + 3 * 2 + 2 * 2 + 2  # full, tree, 3 ablations not started, 2 floors, 2 deployment tests of 1
    minutes = left * 4 * 64 / 200 / 60
    assert cli.campaign_status(tmp_path, "smoke", seeds=1)[-1] == (
        f"{left} episodes ({left * 4 * 64:,} robot-steps) left: about {minutes:.0f} minutes at 200 robot-steps/s, "
        "the median speed of the 3 finished training runs here (on the machines that made them)")
    # Once SAME_CPU_RUNS finished runs were made on this machine's CPU, the estimate is at their speeds alone.
    here = cpu().name
    for name, speed in (("no-ego", 150.0), ("no-cpg", 120.0), ("no-clamp", 180.0)):
        RunWriter(tmp_path, name, "smoke", 0).write_run(
            STATUS_META | {"status": "finished", "steps_per_second": speed, "machine": {"cpu": here}})
        left -= 2
        if name == "no-ego":  # one run here is too few: every finished run's median, (150 + 200) / 2
            assert cli.campaign_status(tmp_path, "smoke", seeds=1)[-1].endswith(
                "at 175 robot-steps/s, the median speed of the 4 finished training runs here (on the machines that "
                "made them)")  # fmt: skip
    assert cli.SAME_CPU_RUNS == 3
    minutes = left * 4 * 64 / 150 / 60
    assert cli.campaign_status(tmp_path, "smoke", seeds=1)[-1] == (
        f"{left} episodes ({left * 4 * 64:,} robot-steps) left: about {minutes:.0f} minutes at 150 robot-steps/s, "
        f"the median speed of the 3 finished training runs on this machine's CPU ({here})")
