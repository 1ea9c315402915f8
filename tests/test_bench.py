"""`repro bench` in its quick form: it runs end to end and its JSON carries the figures and ratios."""

import json
import math

import pytest

from repro import bench, cli


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("bench") / "bench.json"
    assert cli.main(["bench", "--quick", "--workers", "2", "--robots", "2", "--json", str(path)]) == 0
    return json.loads(path.read_text())


def test_json_has_every_rate_and_ratio(quick_run):
    """Every case has positive finite rates, and the ratios are the quotients of those rates."""
    for key in ("naive", "naive_self_collision", "single", "vector_1", "vector_2"):
        for case in bench.CASES:
            assert math.isfinite(quick_run[key]["rates"][case]) and quick_run[key]["rates"][case] > 0
    ratios = quick_run["ratios"]

    def rate(key, case):
        return quick_run[key]["rates"][case]

    assert ratios["single_over_naive_contact"] == pytest.approx(rate("single", "contact") / rate("naive", "contact"))
    assert ratios["vector_2_over_1_contact"] == pytest.approx(rate("vector_2", "contact") / rate("vector_1", "contact"))
    assert ratios["shm_over_pipe_random"] == pytest.approx(rate("vector_2", "random") / rate("vector_2_pipe", "random"))
    assert 0 < ratios["learner_share"] < 1
    train = quick_run["learner"]["robot_steps_per_s"]
    assert ratios["train_over_naive"] == pytest.approx(train / rate("naive", "contact"))
    assert set(quick_run["targets"]) == {
        "single_over_naive_contact", "vector_2_over_1_contact", "memory_per_robot_mb_cpu_preset", "train_over_naive",
        "learner_share", "train_new_over_old",
    }  # fmt: skip
    assert all(isinstance(t["met"], bool) for t in quick_run["targets"].values())


def test_training_is_timed_as_the_first_campaign_with_todays_threads_and_on_todays_physics(quick_run):
    """Three training runs of one bench: as the first campaign trained (240 Hz x 4, torch's threads throughout),
    with today's threads (one learner thread in rollouts) and on physics v2 too, as `repro run` trains now;
    `train_new_over_old` is the last over the first, `thread_split_speedup` the second over the first, and the
    default's run gives the memory per robot at its robots per worker."""
    from repro.envs.physics import PHYSICS

    old, default, new = quick_run["learner_old"], quick_run["learner"], quick_run["learner_candidate"]
    ratios = quick_run["ratios"]
    assert (old["physics_dt"], old["substeps"], old["physics"]) == (1 / 240, 4, "240 Hz x 4")
    assert (default["physics_dt"], default["substeps"]) == (1 / 240, 4)
    assert [row["learner_threads_split"] for row in (old, default, new)] == [False, True, True]
    candidate = PHYSICS["v2"]
    assert (new["physics_dt"], new["substeps"]) == (candidate.physics_dt, candidate.substeps)
    for row in (old, default, new):
        assert math.isfinite(row["robot_steps_per_s"]) and row["robot_steps_per_s"] > 0
        assert row["robots_per_worker"] == [2, 2] and len(row["worker_peak_rss_mb"]) == 2
    for key in ("train_new_over_old", "memory_per_robot_mb_cpu_preset", "vector_2_over_1_contact"):
        assert math.isfinite(ratios[key]) and ratios[key] > 0
    assert ratios["train_new_over_old"] == pytest.approx(new["robot_steps_per_s"] / old["robot_steps_per_s"])
    assert ratios["thread_split_speedup"] == pytest.approx(default["robot_steps_per_s"] / old["robot_steps_per_s"])
    assert ratios["memory_per_robot_mb_cpu_preset"] == pytest.approx(
        sum(default["worker_peak_rss_mb"]) / default["robots"])  # fmt: skip


def test_the_physics_swap_keeps_the_plans_robot_and_settling():
    """`with_physics` changes a plan's time step only: its robot model and settling stay the preset's."""
    from repro.experiments.plan import RunPlan
    from repro.experiments.presets import SMOKE
    from repro.experiments.registry import EXPERIMENTS

    plan = RunPlan(EXPERIMENTS["full"], SMOKE)
    old = bench.with_physics(plan, bench.OLD_PHYSICS).env.simulation
    assert (old.physics_dt, old.substeps) == (1 / 240, 4)
    assert (old.robot, old.settle_steps) == (plan.env.simulation.robot, plan.env.simulation.settle_steps) == (
        SMOKE.robot, SMOKE.settle_steps)  # fmt: skip
    assert bench.with_physics(plan, bench.OLD_PHYSICS).env == plan.env  # the default is the old physics
    new = bench.with_physics(plan, bench.NEW_PHYSICS).env.simulation
    assert (new.physics_dt, new.substeps, new.end_stop) == (1 / 180, 3, True) and new.robot == SMOKE.robot


def test_naive_baseline_is_the_as_is_model(quick_run):
    """The naive baseline loads the raw URDF: PyBullet gives its massless links 1 kg each (208 kg, not 33 kg)."""
    assert quick_run["naive"]["mass_kg"] > 150
    assert quick_run["naive_self_collision"]["self_collision"] and not quick_run["naive"]["self_collision"]


def test_memory_and_breakdown_are_plausible(quick_run):
    """Memory per robot is the workers' peak RSS over robots; CPU use is a fraction; the breakdown has every part."""
    vector = quick_run["vector_2"]
    assert vector["memory_per_robot_mb"] == pytest.approx(sum(vector["worker_peak_rss_mb"]) / vector["robots"])
    assert 5 < vector["memory_per_robot_mb"] < 2000
    for key in ("vector_1", "vector_2"):
        assert all(0 < u < 1.1 for u in quick_run[key]["worker_cpu_utilization"].values())
    parts = quick_run["single"]["breakdown_ms"]
    assert {"physics", "motor_model", "state_readout", "observation", "reward", "checks", "step"} <= set(parts)
    assert parts["physics"] > 0 and parts["step"] > parts["physics"]
    assert quick_run["batch"]["robots"] == 2 and quick_run["batch"]["breakdown_ms"]["physics"] > 0


def test_learner_times_are_parts_of_the_epoch(quick_run):
    """The learner run's env time (the timed adapter's) and update time are each a part of rl_games' own epoch
    total, and the learner share is what the env time leaves of it."""
    learner = quick_run["learner"]
    assert 0 < learner["env_step_s"] < learner["total_s"] and 0 < learner["update_s"] < learner["total_s"]
    assert learner["env_step_s"] + learner["update_s"] < learner["total_s"]
    assert learner["learner_share"] == pytest.approx(1 - learner["env_step_s"] / learner["total_s"])


@pytest.mark.parametrize("argv, message", [(["--seconds", "0"], "--seconds"), (["--seconds", "x"], "--seconds"),
                                           (["--workers", "2", "--robots", "1"], "--robots")])  # fmt: skip
def test_bad_arguments_are_refused(argv, message, capsys):
    """Bad options end with a usage error (exit status 2) naming the option, before anything is measured."""
    try:
        status = cli.main(["bench", *argv])
    except SystemExit as stop:
        status = stop.code
    assert status == 2
    err = capsys.readouterr().err
    assert err.startswith("repro bench:") and message in err


def test_bench_is_a_subcommand_of_the_one_parser(capsys):
    """`repro --help` lists bench, and `repro bench --help` is the CLI parser's (its options, no separate one)."""
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    assert "bench" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        cli.main(["bench", "--help"])
    out = capsys.readouterr().out
    assert out.startswith("usage: repro bench") and all(f"--{o}" in out for o in ("json", "seconds", "workers",
                                                                                   "robots", "quick"))  # fmt: skip


def test_training_rows_are_timed_in_interleaved_rotated_rounds_and_report_their_median_round():
    """Three rounds of three rows: each round starts one row later, so no row always runs first; each row keeps
    its median round (the whole result of that round) and every round's rate."""
    from repro.bench import interleaved

    order, rates = [], {"a": iter([30, 10, 20]), "b": iter([1, 3, 2]), "c": iter([5, 5, 9])}

    def measure(name):
        def run():
            order.append(name)
            rate = next(rates[name])
            return {"robot_steps_per_s": rate, "update_s": rate / 10}
        return run

    out = interleaved({name: measure(name) for name in "abc"}, 3, log=lambda *a, **k: None)
    assert order == ["a", "b", "c", "b", "c", "a", "c", "a", "b"]
    assert out["a"] == {"robot_steps_per_s": 20, "update_s": 2.0, "rounds_robot_steps_per_s": [30, 10, 20]}
    assert out["b"]["robot_steps_per_s"] == 2 and out["c"]["robot_steps_per_s"] == 5
