"""Safe to run twice, honest to resume: the run-folder lock, stop signals, the resume check and figure selection.

Real `repro run full --preset smoke` processes throughout (a whole run takes seconds).
"""

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from repro.errors import ReproError
from repro.experiments import runs
from repro.experiments.presets import SMOKE
from repro.experiments.registry import EXPERIMENTS
from repro.machine import cpu
from repro.results import load_results

REPO = Path(__file__).resolve().parents[2]
RUN = Path("full") / "smoke-seed0"
TIMEOUT = 300


def repro(*args, **options) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "repro.cli", *map(str, args)], cwd=REPO, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **options)  # fmt: skip


def smoke(results, *extra, **options) -> subprocess.Popen:
    return repro("run", "full", "--preset", "smoke", "--results", results, "--quiet", *extra, **options)


def finish(process: subprocess.Popen) -> tuple[int, str]:
    _, err = process.communicate(timeout=TIMEOUT)
    return process.returncode, err


def wait_for(path: Path, process: subprocess.Popen, ready: Callable[[Path], bool] = Path.exists) -> None:
    deadline = time.monotonic() + TIMEOUT
    while not ready(path):
        assert process.poll() is None, f"the run ended before {path} appeared: {process.communicate()[1]}"
        assert time.monotonic() < deadline, f"{path} did not appear"
        time.sleep(0.05)


def workers(pid: int) -> list[int]:
    """The simulation workers among a process's children (not multiprocessing's resource tracker)."""
    found = [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    return [p for p in found if b"spawn_main" in Path(f"/proc/{p}/cmdline").read_bytes()]


def gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] == "Z"  # reaped or a zombie
    except FileNotFoundError:
        return True


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A smoke run through the CLI, held (SIGSTOP) mid-way while two more processes try its folder, one with
    --resume; returns the results folder, the run's PID and the others' (exit status, stderr)."""
    results = tmp_path_factory.mktemp("reference")
    first = smoke(results, start_new_session=True)
    wait_for(results / RUN / "epochs.csv", first)
    os.killpg(first.pid, signal.SIGSTOP)  # it cannot finish before the others have tried
    try:
        others = [smoke(results), smoke(results, "--resume")]
        refused = [finish(process) for process in others]
    finally:
        os.killpg(first.pid, signal.SIGCONT)
    status, err = finish(first)
    assert status == 0, err
    return results, first.pid, refused


def test_second_process_on_a_live_run_is_refused(reference):
    """While one process runs a folder, a second (with or without --resume) is refused naming its PID; the run goes
    on to finish with every row once, and releases the lock."""
    results, pid, refused = reference
    for status, err in refused:
        assert status == 1 and f"is being run by process {pid}" in err, err
        assert "Traceback" not in err
    assert not (results / RUN / runs.LOCK_FILE).exists()
    loaded = load_results(results)  # validates: no duplicate row
    assert loaded.runs[next(iter(loaded.runs))]["status"] == "finished"
    assert len(loaded.episodes) == SMOKE.episodes * SMOKE.num_robots * 6


@pytest.mark.parametrize(
    "stop, to_group, resume",
    [(signal.SIGTERM, False, True), (signal.SIGINT, False, False), (signal.SIGINT, True, False)],
    ids=["SIGTERM-parent", "SIGINT-parent", "SIGINT-group"],
)
def test_stop_signal_ends_the_run_cleanly_and_resume_completes_it(tmp_path, reference, stop, to_group, resume):
    """SIGTERM/SIGINT, to the parent or its whole group, stop a run within seconds: status interrupted, the
    workers gone without a traceback, the lock released, exit 128 + signal; --resume then gives the same rows (after
    SIGTERM: the resume does not depend on the signal that stopped the run), and run.json's wall time counts both
    sessions."""
    process = smoke(tmp_path, start_new_session=True)
    # The resumed cases stop after the first checkpoint; the other mid-way through the first episode.
    wait_for(tmp_path / RUN / ("checkpoints/episode0001.pth" if resume else "epochs.csv"), process)
    if resume:  # and run.json's record of that checkpoint, written just after it
        wait_for(tmp_path / RUN / "run.json", process, lambda path: json.loads(path.read_text())["episodes_done"] == 1)
    started = workers(process.pid)
    assert len(started) == SMOKE.num_workers
    sent = time.monotonic()
    os.killpg(process.pid, stop) if to_group else os.kill(process.pid, stop)
    status, err = finish(process)
    assert status == 128 + stop, err
    assert time.monotonic() - sent < 15
    meta = json.loads((tmp_path / RUN / "run.json").read_text())
    assert meta["status"] == "interrupted" and meta["stopped_by"] == stop.name
    assert meta["machine"]["cpu"] and meta["machine"]["cpu"] == cpu().name  # which machine made it
    lines = err.strip().splitlines()
    assert f"stopped by {stop.name}" in lines[-1] and "--resume` continues it" in lines[-1]
    assert "Traceback" not in err and "Traceback" not in runs.log_path(tmp_path / RUN).read_text()
    assert not (tmp_path / RUN / runs.LOCK_FILE).exists()
    assert all(gone(pid) for pid in started)
    if resume:
        assert meta["wall_time"] > 0  # the seconds behind the first checkpoint
        earlier = 1000.0  # as if the sessions before had taken that long
        (tmp_path / RUN / "run.json").write_text(json.dumps({**meta, "wall_time": earlier}))
        began = time.monotonic()
        status, err = finish(smoke(tmp_path, "--resume"))
        assert status == 0, err
        resumed = json.loads((tmp_path / RUN / "run.json").read_text())
        assert resumed["status"] == "finished"
        assert earlier < resumed["wall_time"] < earlier + time.monotonic() - began  # the sessions before, and this
        for name in ("episodes.csv", "epochs.csv"):
            assert (tmp_path / RUN / name).read_text() == (reference[0] / RUN / name).read_text()


def test_a_finished_run_keeps_its_tensorboard_summaries_with_the_skills(reference):
    """What `tensorboard --logdir results` shows (the README): one event file per run, with rl_games' own scalars
    and the per-skill ones beside them, also now that training closes rl_games' writer itself."""
    events = list((reference[0] / RUN / runs.LOG_DIR).glob("**/events.out.tfevents*"))
    assert len(events) == 1, events
    written = events[0].read_bytes()
    assert b"losses/a_loss" in written and all(f"skills/{s}_best".encode() in written for s in ("roll_over", "walk"))


STUCK_SUMMARIES = """
import sys, threading
from tensorboardX import SummaryWriter
from repro.experiments.training import close_summaries

class Algo:
    writer = SummaryWriter(sys.argv[1])

never = threading.Event()
Algo.writer.file_writer.event_writer._ev_writer.write_event = lambda event: never.wait()
Algo.writer.add_scalar("loss", 1.0, 0)  # the logger thread takes it and never returns
close_summaries(Algo, timeout=0.5)
print("closed", flush=True)
"""


def test_a_summary_writer_that_cannot_close_does_not_hang_the_exit(tmp_path):
    """tensorboardX joins its logger thread at exit with no timeout, and after a stop signal that thread was seen
    stuck (the run hung after "stopped by"): `close_summaries` bounds the wait, so the process still exits."""
    done = subprocess.run([sys.executable, "-c", STUCK_SUMMARIES, tmp_path], cwd=REPO, text=True,
                          capture_output=True, timeout=120)  # fmt: skip
    assert done.returncode == 0 and done.stdout == "closed\n", done.stderr


def test_resume_with_a_changed_graph_is_refused_naming_each_field(tmp_path):
    """A run started with one reward graph resumes only with that graph: a changed passing score and an added edge
    are named. A flag equal to the preset's value (--robots 4 at smoke) finds the same folder."""
    graph = {"name": "squat_first", "roots": ["roll_over"],
             "edges": [["roll_over", "crouch"], ["crouch", "stand", 0.5], ["stand", "walk"]]}  # fmt: skip
    first = tmp_path / "graph.json"
    first.write_text(json.dumps(graph))
    process = smoke(tmp_path / "results", "--reward-graph", first)
    folder = tmp_path / "results" / "full-squat_first" / "smoke-seed0"
    wait_for(folder / "run.json", process)
    process.send_signal(signal.SIGTERM)  # an unfinished run, stopped before any training
    assert finish(process)[0] == 143
    graph["edges"][1][2] = 0.4
    graph["edges"].append(["roll_over", "kneel"])
    changed = tmp_path / "changed.json"
    changed.write_text(json.dumps(graph))
    before = (folder / "run.json").read_text()
    status, err = finish(smoke(tmp_path / "results", "--reward-graph", changed, "--resume"))
    assert status == 1 and "was started with a different configuration" in err, err
    assert "reward.edges.crouch->stand: run has 0.5, asked 0.4" in err
    assert "reward.edges.roll_over->kneel: run has 'absent', asked 0.8" in err
    assert (folder / "run.json").read_text() == before  # nothing touched
    # one after the other: each holds the folder's lock while it checks, so side by side one may meet the other
    status, err = finish(smoke(tmp_path / "results", "--reward-graph", first, "--robots", 4, "--workers", 1))
    assert status == 1 and f"{folder} holds an unfinished run (status interrupted" in err and "--resume" in err
    assert sorted(p.name for p in folder.parent.iterdir()) == ["smoke-seed0"]


def test_resume_across_code_versions_needs_allow_code_change():
    """A code-version difference blocks a resume unless allowed; any other difference always does."""
    stored = {"preset.num_robots": 4, "code.git_commit": "aaa", "preset.num_workers": 2}
    meta = {"fingerprint": stored}
    with pytest.raises(runs.ConfigMismatchError, match="code.git_commit: run has 'aaa', asked 'bbb'"):
        runs.check_same_config(meta, {**stored, "code.git_commit": "bbb"}, Path("r"), resuming=True)
    let_through = runs.check_same_config(meta, {**stored, "code.git_commit": "bbb", "preset.num_workers": 1},
                                         Path("r"), resuming=True, allow_code_change=True)  # fmt: skip
    assert let_through == ["code.git_commit: run has 'aaa', asked 'bbb'"]  # the worker count is not compared
    assert runs.check_same_config(meta, {**stored, "code.git_commit": "bbb"}, Path("r"), resuming=False) == [
        "code.git_commit: run has 'aaa', asked 'bbb'"]  # fmt: skip
    with pytest.raises(runs.ConfigMismatchError, match="preset.num_robots: run has 4, asked 8"):
        runs.check_same_config(meta, {**stored, "preset.num_robots": 8}, Path("r"), True, allow_code_change=True)


def test_a_run_recorded_before_an_option_existed_matches_only_the_options_old_value():
    """A field added since a run was made (runs.ADDED_FIELDS) is no difference at its old-behaviour value."""
    meta = {"fingerprint": {"preset.num_robots": 4}}
    assert runs.check_same_config(meta, {"preset.num_robots": 4, "env.root_height": False}, Path("r"), True) == []
    with pytest.raises(runs.ConfigMismatchError, match="env.root_height: run has False, asked True"):
        runs.check_same_config(meta, {"preset.num_robots": 4, "env.root_height": True}, Path("r"), resuming=True)


def test_every_committed_cpu_run_matches_todays_configuration_but_for_the_code():
    """The committed cpu runs stay reusable: apart from the code version, each run.json's fingerprint is what its
    experiment (its own reward graph or skill rewards' version, if any), the cpu preset at the physics its name gives
    (`cpu-seed*`: v1, the first campaign's; `cpu-physicsv2-seed*`: v2, today's default) and its seed give today; at
    the other physics they differ (a run never mixes two physics)."""
    from repro.cli import with_reward_graph
    from repro.experiments.plan import RunPlan
    from repro.experiments.presets import CPU
    from repro.experiments.registry import with_rewards
    from repro.experiments.training import run_fingerprint

    paths = {physics: sorted((REPO / "results").glob(f"*/{folder}-seed*/run.json"))
             for physics, folder in (("v1", "cpu"), ("v2", "cpu-physicsv2"))}  # fmt: skip
    assert all(paths.values()), "no committed cpu runs at one of the physics"
    for physics, found in paths.items():
        preset = dataclasses.replace(CPU, physics=physics)
        for path in found:
            meta, name = json.loads(path.read_text()), path.parts[-3]
            name, _, rewards = name.partition("-rewards_")
            if name in EXPERIMENTS:
                experiment = EXPERIMENTS[name]
            else:  # a run of `repro run BASE --reward-graph reward_graphs/GRAPH.json`, named BASE-GRAPH
                base = max((n for n in EXPERIMENTS if name.startswith(f"{n}-")), key=len)
                graph = REPO / "reward_graphs" / f"{name[len(base) + 1:]}.json"
                experiment = with_reward_graph(EXPERIMENTS[base], graph)
            if rewards:  # and of `--rewards VERSION`
                experiment = with_rewards(experiment, rewards)
            plan = RunPlan(experiment, preset, seed=meta["seed"])
            runs.check_same_config(meta, run_fingerprint(plan), path.parent, resuming=False)  # raises on a difference
    first = REPO / "results" / "full" / "cpu-seed0"
    with pytest.raises(ReproError, match="physics_dt: run has 0.00416"):
        plan = RunPlan(EXPERIMENTS["full"], CPU, seed=0)
        runs.check_same_config(json.loads((first / "run.json").read_text()), run_fingerprint(plan), first, False)


def test_figures_ignore_an_empty_run_beside_a_complete_one(tmp_path, reference):
    """An unfinished `cpu` run with no complete episode does not hide a complete smoke run; stale files are named,
    and --prune removes them."""
    results = tmp_path / "results"
    shutil.copytree(reference[0] / RUN, results / RUN, ignore=shutil.ignore_patterns("checkpoints", "rl_games"))
    process = repro("run", "full", "--preset", "cpu", "--results", results, "--quiet")
    wait_for(results / "full" / "cpu-physicsv2-seed0" / "run.json", process)
    process.send_signal(signal.SIGTERM)
    assert finish(process)[0] == 143
    out = tmp_path / "figures"
    out.mkdir()
    (out / "deployment.png").write_bytes(b"an old figure")
    done = subprocess.run([sys.executable, "-m", "repro.cli", "figures", "--results", results, "--out", out],
                          cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert str(out / "training_full.png") in done.stdout.splitlines()
    assert "drawing preset 'smoke'" in done.stderr and "pass --preset NAME" in done.stderr
    assert f"stale, not redrawn (their results are not at this preset): {out / 'deployment.png'}" in done.stderr
    pruned = subprocess.run([sys.executable, "-m", "repro.cli", "figures", "--results", results, "--out", out,
                             "--preset", "smoke", "--prune"], cwd=REPO, capture_output=True, text=True,
                            timeout=TIMEOUT)  # fmt: skip
    assert pruned.returncode == 0 and "removed 1 stale figure(s)" in pruned.stderr, pruned.stderr
    assert not (out / "deployment.png").exists() and (out / "training_full.png").exists()


def test_render_reads_experiment_preset_and_seed_from_the_run_folder(reference):
    """A checkpoint in `<run>/checkpoints/` plays at the preset and seed its run.json records."""
    from repro.experiments.rendering import run_of_checkpoint

    experiment, preset, seed = run_of_checkpoint(reference[0] / RUN / "checkpoints" / "episode0002.pth")
    assert experiment is EXPERIMENTS["full"] and preset == SMOKE and seed == 0
    assert run_of_checkpoint(reference[0] / "elsewhere.pth") is None
