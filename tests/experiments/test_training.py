"""Every experiment trains (or deploys) at the smoke preset with real rl_games and PyBullet; resume is exact."""

import dataclasses
import functools
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
import torch

from repro.errors import ReproError
from repro.experiments.plan import RunPlan
from repro.experiments.presets import SMOKE
from repro.experiments.registry import EXPERIMENTS
from repro.experiments.training import fork, train
from repro.machine import cpu, is_x86
from repro.results import load_results

REPO = Path(__file__).resolve().parents[2]
# The CSVs every experiment writes at smoke, seed 0 (docs/testing.md): a refactor must leave them byte for byte the
# same. Regenerate them (`make golden`) only for a change meant to change results (last: the seat rule of crouch and
# stand). They depend on the CPU model even with the kernels pinned (tests/conftest.py): an Intel Xeon VM's differ from
# an AMD EPYC VM's, and a Zen 4 EPYC's (family 25, model 17) from the first EPYC VM's (23-1). So a set is named by the
# exact identity of the CPU that made it, kernel capability and repro.machine.cpu's key (AVX2-Linux-AuthenticAMD-23-1),
# and is used on that CPU only. On a CPU with no set the byte comparison is skipped, saying so in one line at the end
# of the run, and the schema checks still run; instead of the set, a second run of each DETERMINISM_EXPERIMENTS must
# write the same bytes as the first (the golden comparison covers that where there is a set).
CPU = cpu()
THIS_CPU_SET = f"{torch.backends.cpu.get_cpu_capability()}-{CPU.key}"
GOLDEN_ROOT = Path(__file__).resolve().parent / "golden"
GOLDEN_SET_VARIABLE = "REPRO_GOLDEN_SET"  # a set's name: compare with it on any CPU; "none": as on a CPU with no set
NO_SET = "none"
# Run twice on a CPU with no set: training experiments (rl_games' learner, the worker processes, the physics; a
# deployment's second run would need the full checkpoint in its folder), each about one smoke run's time
DETERMINISM_EXPERIMENTS = ("full",)


@dataclasses.dataclass(frozen=True)
class Golden:
    """The golden set a test session compares the smoke runs' CSVs with."""

    folder: Path | None  # None: no set for this CPU, or forced off (the runs' determinism is checked instead)
    regenerate: bool  # `make golden`: the runs' CSVs are written into `folder` first
    line: str  # the one line the session ends with, saying which set was compared (tests/conftest.py prints it)


def golden_set(forced: str | None, regenerate: bool = False, this_cpu: str = THIS_CPU_SET,
               root: Path = GOLDEN_ROOT) -> Golden:  # fmt: skip
    """This CPU's set, or the one GOLDEN_SET_VARIABLE names (`forced`); never another CPU's set, of the same vendor
    or not, whose comparison would fail on floats alone. ValueError for a forced set that is not there."""
    name = forced or this_cpu
    folder = root / name
    skipped = "so the byte comparison is skipped (schema and determinism checked)"
    if forced == NO_SET:
        if regenerate:
            raise ValueError(f"{GOLDEN_SET_VARIABLE}={NO_SET} with --regenerate-golden: there is no set to write")
        have = "committed" if (root / this_cpu).is_dir() else "none yet"
        return Golden(None, False, f"golden CSVs: {GOLDEN_SET_VARIABLE}={NO_SET} (as on a CPU with no set), {skipped}; "
                      f"this CPU's set {this_cpu}: {have}")  # fmt: skip
    if regenerate:
        return Golden(folder, True, f"golden CSVs: written to {folder} (`make golden`): commit them with the change")
    if folder.is_dir():
        why = f"{GOLDEN_SET_VARIABLE}={forced}; this CPU is {this_cpu}" if forced else "this CPU"
        return Golden(folder, False, f"golden CSVs: compared byte for byte with {folder.name} ({why})")
    if forced:
        sets = ", ".join(sorted(p.name for p in root.iterdir() if p.is_dir()))
        raise ValueError(f"{GOLDEN_SET_VARIABLE}={forced}: no such set in {root} (sets: {sets}; or {NO_SET})")
    return Golden(None, False, f"golden CSVs: no set for this CPU ({this_cpu}, {CPU.name}), {skipped}; "
                  "`make golden` makes a set for it")  # fmt: skip


def smoke(name, results, seed=0, preset=SMOKE):
    return RunPlan(EXPERIMENTS[name], preset, seed, Path(results))


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """A results folder with the full method trained at smoke (the deployment tests play its checkpoint)."""
    folder = tmp_path_factory.mktemp("results")
    train(smoke("full", folder), progress=False)
    return folder


@pytest.fixture(scope="module")
def session_golden(request):
    try:
        return golden_set(os.environ.get(GOLDEN_SET_VARIABLE), request.config.getoption("--regenerate-golden"))
    except ValueError as error:
        pytest.fail(str(error), pytrace=False)


@pytest.fixture
def golden(session_golden, record_property):
    """The golden set; the test records its line, which the session prints once at its end."""
    record_property("golden", session_golden.line)  # tests/conftest.py's GOLDEN_PROPERTY
    return session_golden


def smoke_run(name, results):
    """Makes experiment `name`'s smoke run, seed 0, into `results` (a deployment plays the full checkpoint there)."""
    if EXPERIMENTS[name].is_deployment:
        from repro.experiments.evaluation import evaluate

        evaluate(smoke(name, results), progress=False)
    else:
        train(smoke(name, results), progress=False)


def check_run(results, name, golden, rerun=smoke_run):
    """The run finished with every row the schema asks for; its CSVs are byte-identical to the golden set's or, with no
    set, to those of the same run made again (`rerun(name, folder)`) for each of DETERMINISM_EXPERIMENTS."""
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
    if golden.regenerate:
        write_golden(run_dir, golden.folder / name)
    if golden.folder is not None:
        check_golden(run_dir, golden.folder / name)
    elif name in DETERMINISM_EXPERIMENTS:
        with tempfile.TemporaryDirectory(prefix=f"rerun-{name}-") as again:
            rerun(name, Path(again))
            check_same_run(run_dir, Path(again) / name / "smoke-seed0")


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


def check_same_run(run_dir, again_dir):
    """A second run of the same experiment, preset and seed on this machine wrote the same CSVs, byte for byte."""
    names = sorted(p.name for p in run_dir.glob("*.csv"))
    assert names and names == sorted(p.name for p in again_dir.glob("*.csv")), f"{again_dir} has other CSVs"
    for name in names:
        assert (again_dir / name).read_bytes() == (run_dir / name).read_bytes(), (
            f"the same smoke run made twice on this machine wrote different {name}: the runs are not deterministic")


def test_regenerated_golden_csvs_match_and_a_changed_byte_does_not(tmp_path):
    """`make golden`'s files are the run's (stale ones gone), and one changed byte fails the comparison."""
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


def test_a_golden_set_is_used_on_its_own_cpu_only_or_when_named(tmp_path):
    """A CPU gets the set named by its exact identity; a new model of a known vendor gets none (its vendor's set, or
    another model's, would fail on floats alone), and neither does `REPRO_GOLDEN_SET=none`; a set named in the variable
    is used on any CPU, and a name with no set is refused, listing the sets."""
    for name in ("AVX2-AuthenticAMD", "AVX2-Linux-AuthenticAMD-23-1", "AVX2-Linux-GenuineIntel-model_unrecorded"):
        (tmp_path / name).mkdir()
    choose = functools.partial(golden_set, root=tmp_path)
    assert choose(None, this_cpu="AVX2-Linux-AuthenticAMD-23-1").folder == tmp_path / "AVX2-Linux-AuthenticAMD-23-1"
    unseen = choose(None, this_cpu="AVX2-Linux-AuthenticAMD-25-17")
    assert unseen.folder is None and "no set for this CPU (AVX2-Linux-AuthenticAMD-25-17" in unseen.line
    assert "`make golden` makes a set for it" in unseen.line
    assert choose(None, this_cpu="AVX2-Linux-GenuineIntel-6-85").folder is None
    forced_off = choose("none", this_cpu="AVX2-Linux-AuthenticAMD-23-1")
    assert forced_off.folder is None and "REPRO_GOLDEN_SET=none" in forced_off.line
    forced = choose("AVX2-Linux-GenuineIntel-model_unrecorded", this_cpu="AVX2-Linux-AuthenticAMD-23-1")
    assert forced.folder == tmp_path / "AVX2-Linux-GenuineIntel-model_unrecorded"
    with pytest.raises(ValueError, match="no such set.*AVX2-Linux-AuthenticAMD-23-1"):
        choose("AVX2-Linux-AuthenticAMD-25-17", this_cpu="AVX2-Linux-AuthenticAMD-23-1")
    made = choose(None, regenerate=True, this_cpu="AVX2-Linux-AuthenticAMD-25-17")  # `make golden` on a new CPU
    assert made.regenerate and made.folder == tmp_path / "AVX2-Linux-AuthenticAMD-25-17"
    with pytest.raises(ValueError, match="no set to write"):
        choose("none", regenerate=True)


def test_on_a_cpu_with_no_set_a_second_run_must_write_the_same_bytes(results, tmp_path):
    """The unseen-CPU path: with no golden set, `full`'s CSVs are compared with a second run's. A second run that
    writes the same bytes passes; one that differs in a byte of any CSV, or lacks a CSV, fails."""
    no_set = golden_set(NO_SET)
    first = results / "full" / "smoke-seed0"

    def copy(changed=None, missing=None):
        def rerun(name, folder):
            again = folder / name / "smoke-seed0"
            shutil.copytree(first, again, ignore=shutil.ignore_patterns("checkpoints", "rl_games"))
            if changed:
                data = (again / changed).read_bytes()
                (again / changed).write_bytes(data[:-2] + bytes([data[-2] ^ 1]) + data[-1:])
            if missing:
                (again / missing).unlink()

        return rerun

    check_run(results, "full", no_set, rerun=copy())
    for csv in sorted(p.name for p in first.glob("*.csv")):
        with pytest.raises(AssertionError, match=f"different {csv}: the runs are not deterministic"):
            check_run(results, "full", no_set, rerun=copy(changed=csv))
    with pytest.raises(AssertionError, match="other CSVs"):
        check_run(results, "full", no_set, rerun=copy(missing="epochs.csv"))
    assert "full" in DETERMINISM_EXPERIMENTS and all(not EXPERIMENTS[n].is_deployment for n in DETERMINISM_EXPERIMENTS)


@pytest.mark.skipif(not is_x86(), reason="the pins are x86 kernels (tests/conftest.py)")
def test_cpu_kernels_are_pinned_for_the_golden_csvs():
    """torch runs its AVX2 kernels (or none) even on an AVX-512 CPU, and numpy dispatches to no AVX-512 target."""
    from numpy._core._multiarray_umath import __cpu_features__

    assert torch.backends.cpu.get_cpu_capability() in ("AVX2", "DEFAULT")
    assert not any(__cpu_features__[target] for target in ("X86_V4", "AVX512_ICL", "AVX512_SPR"))


@pytest.mark.skipif(not is_x86(), reason="the pins are x86 kernels (tests/conftest.py)")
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
def test_every_training_experiment_trains_at_smoke(results, name, golden):
    """Each training experiment runs real rl_games epochs and writes results that validate against the schema."""
    if name != "full":
        smoke_run(name, results)
    check_run(results, name, golden)
    assert (results / name / "smoke-seed0" / "checkpoints" / "episode0002.pth").exists()


@pytest.mark.parametrize("name", [e.name for e in EXPERIMENTS.deployment])
def test_every_deployment_experiment_plays_the_full_checkpoint(results, name, golden):
    """Deployment experiments play the trained full policy with their switch off and write the same format."""
    smoke_run(name, results)
    check_run(results, name, golden)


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


@pytest.fixture(scope="module")
def killed_results(tmp_path_factory):
    """Results holding a 3-episode smoke run SIGKILLed once its first checkpoint is in place (tests change copies)."""
    results = tmp_path_factory.mktemp("killed")
    killed_after_first_checkpoint(results)
    return results


def copy_of_killed_run(killed_results, results) -> Path:
    shutil.copytree(killed_results, results, dirs_exist_ok=True)
    return results / "full" / "smoke-episodes3-seed0"


def test_killed_run_resumes_with_exactly_the_uninterrupted_rows(tmp_path, killed_results):
    """A smoke run SIGKILLed mid-way and resumed (in another folder: a run folder moves) ends with exactly the rows
    of an uninterrupted run."""
    reference, killed = tmp_path / "reference", tmp_path / "killed"
    assert cli(reference).wait(timeout=300) == 0
    run = copy_of_killed_run(killed_results, killed)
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


def test_fork_continues_a_killed_run_from_its_checkpoint_with_its_own_settings(tmp_path, killed_results):
    """--fork-from starts a run with another setting from an unfinished run's newest checkpoint: the parent's earlier
    rows become the fork's own, training goes on under the new setting, run.json names the parent, and the parent
    is left as it was (still resumable)."""
    parent = copy_of_killed_run(killed_results, tmp_path)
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


def test_the_learner_has_one_torch_thread_in_rollouts_and_all_of_them_in_updates(tmp_path, monkeypatch):
    """`LearnerThreads`: the parent's forward passes during a rollout run on one thread (its others would take cores
    from the workers); the optimizer steps on torch's own count; the count is restored after the run."""
    from repro.experiments import training

    threads = torch.get_num_threads()
    if threads == 1:
        pytest.skip("torch has one thread here: a rollout's and an update's counts cannot differ")
    seen = {"rollout": set(), "update": set()}
    record_infos, optimizer_step = training.TrainingObserver.process_infos, torch.optim.Adam.step

    def process_infos(self, infos, done_indices):
        seen["rollout"].add(torch.get_num_threads())
        return record_infos(self, infos, done_indices)

    def step(self, *args, **kwargs):
        seen["update"].add(torch.get_num_threads())
        return optimizer_step(self, *args, **kwargs)

    monkeypatch.setattr(training.TrainingObserver, "process_infos", process_infos)
    monkeypatch.setattr(torch.optim.Adam, "step", step)
    train(smoke("full", tmp_path, preset=SMOKE.with_overrides(episodes=1)), progress=False)
    assert seen == {"rollout": {1}, "update": {threads}}
    assert torch.get_num_threads() == threads
