"""Every experiment trains (or deploys) at the smoke preset with real rl_games and PyBullet; resume is exact."""

import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from repro.errors import ReproError
from repro.experiments.plan import RunPlan
from repro.experiments.presets import SMOKE
from repro.experiments.registry import EXPERIMENTS
from repro.experiments.training import fork, train
from repro.machine import cpuinfo
from repro.results import load_results

REPO = Path(__file__).resolve().parents[2]
# The CSVs every experiment writes at smoke, seed 0: a refactor must leave them byte for byte the same, and so must a
# second run with the same seed (this is the determinism test). Regenerate them (`make golden`) only for a change
# meant to change results (last: the seat rule of crouch and stand). They depend on the CPU kernels torch, MKL and
# numpy pick; tests/conftest.py pins them to AVX2, so one set serves every machine with AVX2 or newer of one CPU
# vendor: an Intel Xeon VM's smoke runs differ from an AMD EPYC VM's even so (vendor-specific library paths, MKL's
# for one), so each vendor has its set. A CPU model whose runs differ from its vendor's set gets its own folder, named
# by family and model (an AMD EPYC Zen 4 VM, 25-17, differs from the first EPYC VM's set): create it empty, then
# `make golden` fills it.
VENDOR_SET = f"{torch.backends.cpu.get_cpu_capability()}-{cpuinfo('vendor_id') or 'unknown'}"  # e.g. AVX2-GenuineIntel
MODEL_SET = f"{VENDOR_SET}-{cpuinfo('cpu family')}-{cpuinfo('model')}"  # e.g. AVX2-AuthenticAMD-25-17
GOLDEN_ROOT = Path(__file__).resolve().parent / "golden"
GOLDEN = GOLDEN_ROOT / (MODEL_SET if (GOLDEN_ROOT / MODEL_SET).is_dir() else VENDOR_SET)


def smoke(name, results, seed=0, preset=SMOKE):
    return RunPlan(EXPERIMENTS[name], preset, seed, Path(results))


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """A results folder with the full method trained at smoke (the deployment tests play its checkpoint)."""
    folder = tmp_path_factory.mktemp("results")
    train(smoke("full", folder), progress=False)
    return folder


@pytest.fixture
def regenerate(request):
    return request.config.getoption("--regenerate-golden")


def check_run(results, name, regenerate=False):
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
    run_dir = results / name / "smoke-seed0"
    if regenerate:
        write_golden(run_dir, GOLDEN / name)
    check_golden(run_dir, GOLDEN / name)


def write_golden(run_dir, golden_dir):
    """`make golden`: the run's CSVs become the committed ones (old files of the experiment removed)."""
    golden_dir.mkdir(parents=True, exist_ok=True)
    for old in golden_dir.glob("*.csv"):
        old.unlink()
    for csv in run_dir.glob("*.csv"):
        (golden_dir / csv.name).write_bytes(csv.read_bytes())


def check_golden(run_dir, golden_dir):
    """The run's CSVs are byte-identical to the committed ones of the same experiment, preset and seed."""
    golden = sorted(golden_dir.glob("*.csv"))
    assert golden, f"no golden CSVs in {golden_dir} (this CPU's torch kernels): `make golden` writes them"
    for expected in golden:
        written = run_dir / expected.name
        assert written.read_bytes() == expected.read_bytes(), (
            f"{written} differs from {expected}; if the change is meant to change results, `make golden` rewrites them")


def test_regenerated_golden_csvs_match_and_a_changed_byte_does_not(tmp_path):
    run_dir, golden_dir = tmp_path / "run", tmp_path / "golden"
    run_dir.mkdir()
    (run_dir / "episodes.csv").write_text("episode,skill\n0,walk\n")
    golden_dir.mkdir()
    (golden_dir / "stale.csv").write_text("gone\n")
    write_golden(run_dir, golden_dir)
    assert sorted(p.name for p in golden_dir.iterdir()) == ["episodes.csv"]
    check_golden(run_dir, golden_dir)
    (run_dir / "episodes.csv").write_text("episode,skill\n0,walk \n")
    with pytest.raises(AssertionError, match="make golden"):
        check_golden(run_dir, golden_dir)


def test_cpu_kernels_are_pinned_for_the_golden_csvs():
    """torch runs its AVX2 kernels (or none) even on an AVX-512 CPU, and numpy dispatches to no AVX-512 target."""
    from numpy._core._multiarray_umath import __cpu_features__

    assert torch.backends.cpu.get_cpu_capability() in ("AVX2", "DEFAULT")
    assert not any(__cpu_features__[target] for target in ("X86_V4", "AVX512_ICL", "AVX512_SPR"))


def test_the_kernel_variables_are_honoured_below_this_cpu():
    """The pins work on any CPU only if these torch and numpy versions read the variables: pinned one level lower
    than AVX2, a fresh process runs torch's default kernels and numpy's AVX2 target off."""
    code = ("import torch; from numpy._core._multiarray_umath import __cpu_features__ as f; "
            "print(torch.backends.cpu.get_cpu_capability(), f['X86_V3'])")  # fmt: skip
    env = {**os.environ, "ATEN_CPU_CAPABILITY": "default",
           "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"}  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["DEFAULT", "False"], out.stderr


@pytest.mark.parametrize("name", [e.name for e in EXPERIMENTS.training])
def test_every_training_experiment_trains_at_smoke(results, name, regenerate):
    """Each training experiment runs real rl_games epochs and writes results that validate against the schema."""
    if name != "full":
        train(smoke(name, results), progress=False)
    check_run(results, name, regenerate)
    assert (results / name / "smoke-seed0" / "checkpoints" / "episode0002.pth").exists()


@pytest.mark.parametrize("name", [e.name for e in EXPERIMENTS.deployment])
def test_every_deployment_experiment_plays_the_full_checkpoint(results, name, regenerate):
    """Deployment experiments play the trained full policy with their switch off and write the same format."""
    from repro.experiments.evaluation import evaluate

    evaluate(smoke(name, results), progress=False)
    check_run(results, name, regenerate)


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


def cli(results, *extra):
    command = [sys.executable, "-m", "repro.cli", "run", "full", "--preset", "smoke", "--episodes", "3",
               "--results", str(results), "--quiet", *extra]  # fmt: skip
    return subprocess.Popen(command, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def killed_after_first_checkpoint(results, *extra, folder="smoke-episodes3-seed0", episode=1) -> Path:
    """The folder of a 3-episode smoke run SIGKILLed once its per-episode checkpoint `episode` is in place."""
    run = results / "full" / folder
    process = cli(results, *extra)
    deadline = time.monotonic() + 300
    while not (run / "checkpoints" / f"episode{episode:04d}.pth").exists():
        assert process.poll() is None and time.monotonic() < deadline, "the run ended before its first checkpoint"
        time.sleep(0.05)
    os.kill(process.pid, signal.SIGKILL)
    process.wait(timeout=30)
    return run


def test_killed_run_resumes_with_exactly_the_uninterrupted_rows(tmp_path):
    """A smoke run SIGKILLed mid-way and resumed ends with exactly the rows of an uninterrupted run."""
    reference, killed = tmp_path / "reference", tmp_path / "killed"
    assert cli(reference).wait(timeout=300) == 0
    run = killed_after_first_checkpoint(killed)
    assert (run / "checkpoints" / "episode0001.pth").exists() and not (run / "checkpoints/episode0003.pth").exists()
    resumed = cli(killed, "--resume")
    assert resumed.wait(timeout=300) == 0, resumed.stderr.read()
    for name in ("episodes.csv", "epochs.csv"):
        expected = (reference / "full" / "smoke-episodes3-seed0" / name).read_text()
        assert (run / name).read_text() == expected


def test_a_run_resumed_where_episodes_end_mid_epoch_still_plays_every_episode(tmp_path):
    """With 2.5 epochs per episode the first run's episodes begin mid-epoch and a resumed run's at an epoch's start:
    after two resumes the epochs of the whole run no longer hold it (3 + 3 + 3 > 8), so the epochs left are counted
    from each resume and the last episode is played whole and recorded."""
    longer = ("--set", "episode_steps=40")
    folder = "smoke-episodes3-episode_steps40-seed0"
    killed_after_first_checkpoint(tmp_path, *longer, folder=folder)
    killed_after_first_checkpoint(tmp_path, *longer, "--resume", folder=folder, episode=2)
    resumed = cli(tmp_path, *longer, "--resume")
    assert resumed.wait(timeout=300) == 0, resumed.stderr.read()
    loaded = load_results(tmp_path, ["full"])
    assert next(iter(loaded.runs.values()))["status"] == "finished"
    assert sorted(loaded.episodes["episode"].unique()) == [0, 1, 2]
    epochs = loaded.epochs.loc[loaded.epochs["skill"] == "roll_over"]
    assert epochs.groupby("episode").size().tolist() == [3, 3, 3]  # 16 + 16 + 8 steps each


def test_fork_continues_a_killed_run_from_its_checkpoint_with_its_own_settings(tmp_path):
    """--fork-from starts a run with another setting from an unfinished run's newest checkpoint: the parent's earlier
    rows become the fork's own, training goes on under the new setting, run.json names the parent, and the parent
    is left as it was (still resumable)."""
    parent = killed_after_first_checkpoint(tmp_path)
    parent_files = {f.name: f.read_bytes() for f in parent.glob("*.csv")}

    forked = cli(tmp_path, "--set", "ppo.kl_threshold=0.016", "--fork-from", str(parent))
    assert forked.wait(timeout=300) == 0, forked.stderr.read()
    loaded = load_results(tmp_path, ["full"])
    (key,) = [k for k in loaded.runs if k.preset != "smoke-episodes3"]
    meta = loaded.runs[key]
    assert meta["status"] == "finished" and meta["forked_from"] == {
        "run": str(parent), "episode": 1, "git_commit": meta["forked_from"]["git_commit"]}  # fmt: skip
    assert meta["config"]["preset"]["ppo"]["kl_threshold"] == 0.016
    episodes = loaded.episodes
    fork_rows = episodes[episodes["preset"] == key.preset]
    parent_rows = episodes[episodes["preset"] == "smoke-episodes3"]
    assert sorted(fork_rows["episode"].unique()) == [0, 1, 2]
    columns = ["episode", "robot", "skill", "max_reward", "passed", "first_pass_step"]
    copied = fork_rows[fork_rows["episode"] == 0][columns].reset_index(drop=True)
    assert copied.equals(parent_rows[parent_rows["episode"] == 0][columns].reset_index(drop=True))
    assert {f.name: f.read_bytes() for f in parent.glob("*.csv")} == parent_files
    assert (parent / "checkpoints" / "episode0001.pth").exists()

    def sigma(run):
        state = torch.load(run / "checkpoints" / "episode0001.pth", map_location="cpu", weights_only=False)
        return state["model"]["a2c_network.sigma"]

    learnt = sigma(parent)
    quieter = dataclasses.replace(SMOKE, name="smoke-quieter", episodes=3,
                                  ppo=dataclasses.replace(SMOKE.ppo, sigma_init=-1.0))  # fmt: skip
    plan = RunPlan(EXPERIMENTS["full"], quieter, 0, tmp_path)
    assert fork(plan, parent, {}) == 1
    assert torch.equal(sigma(plan.path), torch.full_like(learnt, -1.0)) and not torch.equal(learnt, sigma(plan.path))
    assert plan.writer.read_run()["forked_from"]["sigma_reset"] == -1.0
    assert torch.equal(sigma(parent), learnt)


def test_fork_refuses_a_finished_run_and_its_own_folder(results, tmp_path):
    """A finished run keeps only its policy (no optimizer to continue); a fork with no changed setting would be
    its parent's own folder. Both are refused, naming what to do, before a run is written."""
    finished = results / "full" / "smoke-seed0"
    other = RunPlan(EXPERIMENTS["full"], dataclasses.replace(SMOKE, name="smoke-forked"), 0, tmp_path)
    with pytest.raises(ReproError, match="no resumable checkpoint"):
        train(other, progress=False, fork_from=finished)
    same = RunPlan(EXPERIMENTS["full"], SMOKE, 0, results)
    with pytest.raises(ReproError, match="its own run folder"):
        train(same, progress=False, fork_from=same.path)
    assert not (other.path / "run.json").exists() and not other.checkpoint_dir.exists()
