"""`repro plan`: what a run needs, from the bench's measurements, each number naming its source; the paper's
cluster for a day; bad input in one line; no simulator and no torch."""

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from repro.cli import main
from repro.experiments import budget
from repro.experiments.budget import DAY, Budget, cluster_within, read_rates
from repro.experiments.presets import CPU, PAPER, SMOKE
from repro.experiments.registry import EXPERIMENTS

# A bench file with round numbers: 2048 robot-steps in 4.096 s on 2 workers (250 per worker), 0.1 ms of update per
# sample, a worker 100 MB + 25 MB per robot.
BENCH = {
    "machine": {"cpu": "Test CPU", "cores": 2},
    "learner": {"preset": "cpu", "experiment": "no-clamp", "robots": 32, "workers": 2, "horizon_length": 32,
                "minibatch_size": 1024, "mini_epochs": 5, "epochs_counted": 2, "env_step_s": 4.096,
                "update_s": 0.2048, "total_s": 4.5},  # fmt: skip
    "memory_model_mb": {"per_worker_process": 100.0, "per_robot": 25.0},
}


@pytest.fixture
def bench(tmp_path) -> Path:
    path = tmp_path / "bench.json"
    path.write_text(json.dumps(BENCH))
    return path


def plan_of(capsys, *args) -> str:
    assert main(["plan", *args]) == 0
    captured = capsys.readouterr()
    assert not captured.err
    return captured.out


def test_the_paper_presets_needs_from_the_bench_figures(bench):
    """Robots per worker, memory, samples and gradient steps per update, epochs and seconds follow from the preset and
    the bench's rates by the model in repro/experiments/budget.py."""
    rates = read_rates(bench)
    assert rates.simulation.value == pytest.approx(250.0) and rates.learner.value == pytest.approx(1e-4)
    assert (rates.worker_mb.value, rates.robot_mb.value, rates.node_cores) == (100.0, 25.0, 2)
    needs = Budget(EXPERIMENTS["full"], PAPER, "process", "cpu", rates, cores_here=2)
    assert (needs.workers, needs.robots_per_worker) == (2, 6144)
    assert needs.memory["worker"] == 100 + 6144 * 25
    assert needs.memory["total"] == pytest.approx(2 * 100 + 12288 * 25 + budget.LEARNER_MB + 32 * 12288 * 4 / 1024)
    assert (needs.samples_per_update, needs.minibatches, needs.gradient_steps) == (393216, 6, 30)
    assert needs.epochs == math.ceil(54 * 3000 / 32) == 5063
    assert needs.simulation_s == pytest.approx(32 * 6144 / 250)
    assert needs.learner_s == pytest.approx(393216 * 1e-4)
    assert needs.total_s == pytest.approx(5063 * (32 * 6144 / 250 + 39.3216))


def test_more_workers_than_cores_share_them_and_a_deployment_has_no_learner(bench):
    """On the process backend, 4 workers on 2 cores step at half the rate each; a deployment test only plays."""
    rates = read_rates(bench)
    shared = Budget(EXPERIMENTS["full"], CPU.with_overrides(num_workers=4), "process", "cpu", rates, cores_here=2)
    assert shared.simulation_s == pytest.approx(32 * 8 / (250 * 0.5))
    on_ray = Budget(EXPERIMENTS["full"], CPU.with_overrides(num_workers=4), "ray", "cpu", rates, cores_here=2)
    assert on_ray.simulation_s == pytest.approx(32 * 8 / 250)  # an actor holds a CPU of its own
    deployment = Budget(EXPERIMENTS["deploy-full"], CPU, "process", "cpu", rates, cores_here=2)
    assert deployment.learner_s == 0 and deployment.episodes == CPU.eval_episodes


def test_the_cluster_for_a_day_is_the_fewest_nodes_that_fit(bench):
    """The paper's simulation alone fits a day on N nodes of the bench machine's 2 cores and not on N - 1; with the
    bench's CPU learner no number fits; with a learner of half the day, more nodes than for the simulation alone."""
    needs = Budget(EXPERIMENTS["full"], PAPER, "ray", "cpu", read_rates(bench), cores_here=2)
    alone = cluster_within(needs, DAY, 0.0)

    def days(nodes: int, learner_s: float = 0.0) -> float:
        return needs.epochs * (32 * math.ceil(12288 / (2 * nodes)) / 250 + learner_s) / DAY

    assert days(alone.nodes) <= 1 < days(alone.nodes - 1)
    assert alone.workers == 2 * alone.nodes and alone.node_mb == 2 * (100 + alone.robots_per_worker * 25)
    assert needs.epochs * needs.learner_s > DAY and cluster_within(needs, DAY, needs.learner_s) is None
    half = cluster_within(needs, DAY, DAY / 2 / needs.epochs)
    assert days(half.nodes, DAY / 2 / needs.epochs) <= 1 < days(half.nodes - 1, DAY / 2 / needs.epochs)
    assert half.nodes > alone.nodes


def test_repro_plan_names_the_source_of_every_number(capsys):
    """`repro plan --preset paper` on the committed figures/bench.json: each figure it uses is cited by its key and
    the machine that measured it, and the cluster that fits the paper in a day follows."""
    bench = json.loads(budget.BENCH_FILE.read_text())
    out = plan_of(capsys, "--preset", "paper")
    machine = f"{bench['machine']['cpu']}, {bench['machine']['cores']} cores"
    for key in ("learner.env_step_s", "learner.update_s", "memory_model_mb.per_worker_process",
                "memory_model_mb.per_robot"):  # fmt: skip
        assert re.search(rf"\[\d\] figures/bench\.json {re.escape(key)}\b.*{re.escape(machine)}", out), (key, out)
    for label in ("workers", "robots per worker", "memory per worker", "memory in total", "samples per update",
                  "gradient steps", "epochs", "simulation", "learner", "time"):  # fmt: skip
        assert re.search(rf"^  {label} +\S", out, re.MULTILINE), (label, out)
    assert "samples per update 393,216 = 32 steps x 12,288 robots" in out
    assert "gradient steps     30 per update = 6 minibatches of 65,536 x 5 mini-epochs" in out
    assert re.search(r"in a day, on nodes of 2 cores like the bench machine .*\n  the simulation alone: \d+ nodes "
                     r"\(--backend ray --workers \d+\)", out)  # fmt: skip


def test_rates_given_on_the_command_line_replace_the_bench_and_a_gpu_learner_is_unmeasured(capsys, bench):
    """--rate and --learner-ms are cited as such; on cuda without --learner-ms the learner is said to be unmeasured
    and the day's cluster is given for a learner of half the day."""
    out = plan_of(capsys, "--preset", "cpu", "--bench", str(bench), "--rate", "500", "--learner-ms", "0.5")
    assert "1.0 s per epoch = 32 steps x 16 robots / 500 robot-steps/s per worker [" in out
    assert re.search(r"\[\d\] --rate$", out, re.MULTILINE) and re.search(r"\[\d\] --learner-ms$", out, re.MULTILINE)
    out = plan_of(capsys, "--preset", "paper", "--bench", str(bench), "--device", "cuda")
    assert "learner            not measured on cuda: run scripts/gpu_check.py there and pass its --learner-ms" in out
    assert re.search(r"with updates of 8\.5 s \(half the day\): \d+ nodes", out)
    assert "learner.update_s" not in out  # the bench's CPU update says nothing about a GPU


@pytest.mark.parametrize(
    "args, status, pattern",
    [
        (["--preset", "huge"], 2, r"repro plan: error: argument --preset: invalid choice: 'huge' \(choose from "
                                  r"'?paper'?, '?cpu'?, '?smoke'?\)"),  # fmt: skip
        (["--preset", "paper", "--robots", "3000"], 1, r"repro plan: --robots 3000: 32 steps x 3000 robots = 96,000 "
         r"samples per update is not a multiple of the minibatch 65,536; valid: a multiple of 2048 robots \(2048, "
         r"4096\), fewer than 2048 .*, or --set minibatch_size=M with M dividing 96,000"),  # fmt: skip
        (["--preset", "cpu", "--robots", "40"], 1, r"repro plan: --robots 40: .* valid: a multiple of 32 robots "
                                                   r"\(32, 64\)"),  # fmt: skip
        (["--device", "tpu"], 1, r"repro plan: --device 'tpu' is not a device; valid: cpu, cuda, cuda:N"),
        (["--bench", "/nonexistent/bench.json"], 1, r"repro plan: no measured rates: /nonexistent/bench.json "
                                                    r"does not exist; run `make bench`.* or pass --rate"),  # fmt: skip
        (["--preset", "smoke", "--workers", "5"], 2, r"repro plan: --workers 5 is more than the 4 robots"),
    ],
)
def test_bad_input_is_one_line_naming_the_valid_choices(capsys, args, status, pattern):
    """An unknown preset, robots the minibatch does not fit, a device that is none, no measurements: one line."""
    try:
        assert main(["plan", *args]) == status
    except SystemExit as stop:  # argparse's own errors
        assert stop.code == status
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert re.match(pattern, err.strip()), err


def test_fewer_robots_than_a_minibatch_make_one_minibatch_as_repro_run_does(capsys):
    """--robots under one minibatch's worth is planned with all its samples as the minibatch."""
    out = plan_of(capsys, "--preset", "paper", "--robots", "1000")
    assert "gradient steps     5 per update = 1 minibatch of 32,000 x 5 mini-epochs" in out
    assert SMOKE.num_robots * SMOKE.horizon_length == SMOKE.minibatch_size  # smoke: one minibatch already


def test_repro_plan_starts_no_simulator_and_no_torch(modules_loaded_by):
    """`repro plan --preset paper` loads neither PyBullet, torch, rl_games nor Ray, and answers within 2 s of the
    command's start (the interpreter's own start-up aside)."""
    heavy = {"pybullet", "torch", "rl_games", "ray"}
    assert not modules_loaded_by("repro.cli", "repro.experiments.budget") & heavy
    code = ("import json, sys, time; start = time.perf_counter(); from repro.cli import main; "
            "status = main(['plan', '--preset', 'paper']); "
            "print(json.dumps([status, time.perf_counter() - start, sorted(sys.modules)]))")  # fmt: skip
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    status, seconds, modules = json.loads(done.stdout.strip().splitlines()[-1])
    assert status == 0 and not heavy & set(modules)
    assert seconds < 2.0
