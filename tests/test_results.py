"""The results schema: append-only writing, resume truncation, atomic metadata, validation of bad input."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from repro import results as schema
from repro.results import (
    DIAGNOSTIC_COLUMNS,
    EPISODE_COLUMNS,
    EPOCH_COLUMNS,
    LEGACY_EPISODE_COLUMNS,
    POSE_COLUMNS,
    POSE_ORDER,
    SKILL_ORDER,
    ResultsError,
    RunKey,
    RunWriter,
    load_results,
    record_poses,
    validate,
)

ROBOTS = 3
EPOCHS = 4

META = {
    "status": "running",
    "num_robots": ROBOTS,
    "config": {"horizon_length": 32},
    "git_commit": "abc123",
    "versions": {"rl_games": "1.6.5"},
    "machine": "test",
    "wall_time": None,
    "steps_per_second": None,
}


def episode_rows(rng: np.random.Generator, episode: int) -> pd.DataFrame:
    """Seeded random rows of one episode (all robots and skills)."""
    rewards = rng.uniform(0, 1, ROBOTS * len(SKILL_ORDER))
    passed = rewards > 0.5
    return pd.DataFrame(
        {
            "episode": episode,
            "robot": np.repeat(np.arange(ROBOTS), len(SKILL_ORDER)),
            "skill": np.tile(SKILL_ORDER, ROBOTS),
            "max_reward": rewards,
            "passed": passed,
            "global_step": (episode + 1) * 96,
            "max_gated": rewards * rng.uniform(0, 1.5, rewards.size),  # a sum of edge terms may pass 1
            "first_pass_step": pd.Series(rng.integers(1, 33, rewards.size), dtype="Int64").where(passed, pd.NA),
        }
    )


def diagnostic_rows(rng: np.random.Generator, episode: int, first_update: int = 1) -> list[dict]:
    """Seeded random diagnostics of one episode's epochs (one update each)."""
    return [
        {"update": first_update + epoch + episode * EPOCHS, "episode": episode, "epoch": epoch,
         "global_step": (episode * EPOCHS + epoch + 1) * 32 * ROBOTS, "lr_start": rng.uniform(0, 5e-3),
         "lr_end": rng.uniform(0, 5e-3), "kl": rng.uniform(0, 2), "action_std": rng.uniform(0.5, 1.5),
         "entropy": rng.normal(45, 1), "actor_loss": rng.normal(), "value_loss": rng.uniform(0, 3),
         "clip_fraction": None if epoch == 0 else rng.uniform(0, 1), "explained_variance": rng.uniform(-3, 1)}
        for epoch in range(EPOCHS)
    ]  # fmt: skip


def epoch_rows(rng: np.random.Generator, episode: int) -> list[dict]:
    """Seeded random quartile rows of one episode's epochs, computed from per-robot means."""
    rows = []
    for epoch in range(EPOCHS):
        for skill in SKILL_ORDER:
            means = rng.uniform(0, 1, ROBOTS)
            q1, median, q3 = np.quantile(means, [0.25, 0.5, 0.75])
            rows.append(
                {"episode": episode, "epoch": epoch, "skill": skill, "q1": q1, "median": median, "q3": q3}
                | {"max": means.max()}
            )
    return rows


def write_episodes(writer: RunWriter, episodes: range, seed: int = 0) -> None:
    """Write whole episodes (epochs first, then the episode rows, as training does)."""
    rng = np.random.default_rng(seed)
    for episode in range(episodes.stop):
        epochs, rows, diagnostics = epoch_rows(rng, episode), episode_rows(rng, episode), diagnostic_rows(rng, episode)
        if episode in episodes:
            writer.append_epochs(epochs)
            writer.append_diagnostics(diagnostics)
            writer.append_episodes(rows)


@pytest.fixture
def writer(tmp_path):
    """A writer for results/full/smoke-seed0 with run.json written."""
    w = RunWriter(tmp_path, "full", "smoke", 0)
    w.write_run(META)
    return w


def test_rows_round_trip_exactly(writer, tmp_path):
    """Rows written through RunWriter load back with the same values, types and column order."""
    rng = np.random.default_rng(1)
    rows = episode_rows(rng, 0)
    writer.append_episodes(rows)
    writer.append_epochs(epoch_rows(rng, 0))
    loaded = load_results(tmp_path)
    assert tuple(loaded.episodes.columns) == EPISODE_COLUMNS
    assert tuple(loaded.epochs.columns) == EPOCH_COLUMNS
    assert list(loaded.runs) == [RunKey("full", "smoke", 0)]
    got = loaded.episodes.sort_values(["robot", "skill"]).reset_index(drop=True)
    want = rows.sort_values(["robot", "skill"]).reset_index(drop=True)
    np.testing.assert_array_equal(got["max_reward"].to_numpy(), want["max_reward"].to_numpy())
    np.testing.assert_array_equal(got["passed"].to_numpy(), want["passed"].to_numpy())
    np.testing.assert_array_equal(got["max_gated"].to_numpy(), want["max_gated"].to_numpy())
    assert got["first_pass_step"].dtype == "Int64" and got["first_pass_step"].isna().any()
    assert got["first_pass_step"].equals(want["first_pass_step"])
    assert (got["experiment"] == "full").all() and (got["preset"] == "smoke").all() and (got["seed"] == 0).all()
    assert got["episode"].dtype == np.int64 and got["passed"].dtype == bool
    assert len(loaded.epochs) == EPOCHS * len(SKILL_ORDER)


def test_header_written_once(writer):
    """Appending several batches writes the header once, at the top."""
    write_episodes(writer, range(3))
    lines = writer.episodes_path.read_text().splitlines()
    assert lines[0] == ",".join(EPISODE_COLUMNS)
    assert sum(line.startswith("experiment,") for line in lines) == 1
    assert len(lines) == 1 + 3 * ROBOTS * len(SKILL_ORDER)


def test_rows_survive_sigkill(tmp_path):
    """Rows appended before the process is SIGKILLed are on disk and load as a running run."""
    script = textwrap.dedent(
        f"""
        import os, signal, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_results import META, RunWriter, write_episodes
        w = RunWriter({str(tmp_path)!r}, "full", "smoke", 0)
        w.write_run(META)
        write_episodes(w, range(2))
        os.kill(os.getpid(), signal.SIGKILL)
        """
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=60)
    assert done.returncode == -signal.SIGKILL, done.stderr.decode()
    loaded = load_results(tmp_path)
    assert sorted(loaded.episodes["episode"].unique()) == [0, 1]
    assert len(loaded.episodes) == 2 * ROBOTS * len(SKILL_ORDER)
    assert len(loaded.epochs) == 2 * EPOCHS * len(SKILL_ORDER)
    assert loaded.runs[RunKey("full", "smoke", 0)]["status"] == "running"


def test_rows_written_before_an_exception_are_kept(writer):
    """A batch with a bad row raises and writes nothing, while earlier batches stay on disk."""
    write_episodes(writer, range(1))
    before = writer.episodes_path.read_bytes()
    bad = episode_rows(np.random.default_rng(3), 1)
    bad.loc[4, "max_reward"] = 2.0
    with pytest.raises(ResultsError, match="max_reward"):
        writer.append_episodes(bad)
    assert writer.episodes_path.read_bytes() == before
    assert writer.completed_episodes() == (0,)


def test_truncate_then_resume_matches_uninterrupted_run(tmp_path):
    """A run truncated to its last checkpoint and continued has byte-identical CSVs to an uninterrupted one."""
    straight = RunWriter(tmp_path / "a", "full", "smoke", 0)
    write_episodes(straight, range(5))
    resumed = RunWriter(tmp_path / "b", "full", "smoke", 0)
    write_episodes(resumed, range(4))
    # The killed run had finished episode 3, written some epochs of episode 4 and half a line when it died; its
    # last checkpoint is from the start of episode 3, so the resume drops episode 3's rows too.
    rng = np.random.default_rng(0)
    for episode in range(5):
        partial_epochs = epoch_rows(rng, episode)
        episode_rows(rng, episode)
        diagnostic_rows(rng, episode)
    resumed.append_epochs(partial_epochs[:7])
    with open(resumed.epochs_path, "a") as handle:
        handle.write("full,smoke,0,4,1,kne")
    resumed.truncate(3)
    assert resumed.completed_episodes() == (0, 1, 2)
    assert set(pd.read_csv(resumed.epochs_path)["episode"]) == {0, 1, 2}
    assert set(pd.read_csv(resumed.diagnostics_path)["episode"]) == {0, 1, 2}
    write_episodes(resumed, range(3, 5))
    assert resumed.episodes_path.read_bytes() == straight.episodes_path.read_bytes()
    assert resumed.epochs_path.read_bytes() == straight.epochs_path.read_bytes()
    assert resumed.diagnostics_path.read_bytes() == straight.diagnostics_path.read_bytes()


def test_append_after_kill_mid_line_starts_a_fresh_line(writer):
    """An unfinished last line (kill mid-write) is cut before the next append, so no row is glued to it."""
    write_episodes(writer, range(1))
    with open(writer.episodes_path, "a") as handle:
        handle.write("full,smoke,0,1,0,roll_o")
    assert len(load_results(writer.path.parent.parent).episodes) == ROBOTS * len(SKILL_ORDER)
    write_episodes(writer, range(1, 2))
    assert writer.completed_episodes() == (0, 1)
    assert len(pd.read_csv(writer.episodes_path)) == 2 * ROBOTS * len(SKILL_ORDER)


def test_same_rows_give_identical_files(tmp_path):
    """Writing the same seeded rows twice gives byte-identical episodes.csv and epochs.csv."""
    first, second = RunWriter(tmp_path / "a", "full", "smoke", 0), RunWriter(tmp_path / "b", "full", "smoke", 0)
    write_episodes(first, range(3))
    write_episodes(second, range(3))
    assert first.episodes_path.read_bytes() == second.episodes_path.read_bytes()
    assert first.epochs_path.read_bytes() == second.epochs_path.read_bytes()


def test_run_json_is_replaced_atomically(writer, monkeypatch):
    """A failure while writing run.json leaves the previous file intact and no temporary file behind."""
    before = writer.run_path.read_text()

    def broken_fsync(fd):
        raise OSError("disk full")

    monkeypatch.setattr(schema.os, "fsync", broken_fsync)
    with pytest.raises(OSError, match="disk full"):
        writer.update_run(status="finished", wall_time=3.0)
    monkeypatch.undo()
    assert writer.run_path.read_text() == before
    assert sorted(p.name for p in writer.path.iterdir()) == ["run.json"]
    writer.update_run(status="finished", wall_time=3.0)
    assert writer.read_run()["status"] == "finished" and writer.read_run()["wall_time"] == 3.0


def test_atomic_files_follow_the_umask_like_the_csvs(writer):
    """run.json is readable by the group and others as episodes.csv is, not the 0600 of a temporary file."""
    write_episodes(writer, range(1))
    old = os.umask(0o022)
    try:
        writer.update_run(status="finished", wall_time=3.0)
    finally:
        os.umask(old)
    modes = {stat.S_IMODE(p.stat().st_mode) for p in (writer.run_path, writer.episodes_path)}
    assert modes == {0o644}


def test_a_taken_temporary_name_is_left_to_its_writer(writer, monkeypatch):
    """If run.json's temporary name is already taken (another writer), the write fails and leaves that file and
    run.json as they were."""
    before = writer.run_path.read_text()
    monkeypatch.setattr(schema.secrets, "token_hex", lambda nbytes: "cafe")
    taken = writer.path / f".run.json.{os.getpid()}.cafe.tmp"
    taken.write_text("another writer's")
    with pytest.raises(FileExistsError):
        writer.update_run(status="finished", wall_time=3.0)
    assert taken.read_text() == "another writer's" and writer.run_path.read_text() == before


def test_run_json_rejects_unserialisable_and_invalid(writer):
    """run.json refuses values JSON cannot hold, unknown statuses and missing keys, keeping the old file."""
    before = writer.run_path.read_text()
    with pytest.raises(ResultsError, match="JSON-serialisable"):
        writer.update_run(config={"device": object()})
    with pytest.raises(ResultsError, match="status 'done' is not one of"):
        writer.update_run(status="done")
    with pytest.raises(ResultsError, match=r"misses key\(s\) \['git_commit'\]"):
        writer.write_run({k: v for k, v in META.items() if k != "git_commit"})
    with pytest.raises(ResultsError, match="preset is 'cpu' but the run folder says 'smoke'"):
        writer.update_run(preset="cpu")
    assert writer.run_path.read_text() == before


def test_writer_rejects_unknown_and_missing_columns(writer):
    """Rows with an unknown column or without a schema column are refused, naming the column."""
    rows = episode_rows(np.random.default_rng(0), 0)
    with pytest.raises(ResultsError, match=r"unknown column\(s\) \['reward'\]"):
        writer.append_episodes(rows.assign(reward=1.0))
    with pytest.raises(ResultsError, match=r"missing column\(s\) \['global_step'\]"):
        writer.append_episodes(rows.drop(columns="global_step"))
    with pytest.raises(ResultsError, match="duplicate row"):
        writer.append_episodes(pd.concat([rows, rows.iloc[:1]]))
    with pytest.raises(ResultsError, match="experiment is 'no-cpg' but this run is 'full'"):
        writer.append_episodes(rows.assign(experiment="no-cpg"))
    assert not writer.episodes_path.exists()


def test_writer_refuses_a_foreign_header(writer):
    """Appending to a CSV whose header is not the schema's raises instead of mixing formats."""
    writer.episodes_path.write_text("a,b,c\n1,2,3\n")
    with pytest.raises(ResultsError, match="header is"):
        write_episodes(writer, range(1))


def test_missing_results_folder_is_named(tmp_path):
    """Loading a folder that does not exist raises naming it."""
    missing = tmp_path / "nope"
    with pytest.raises(ResultsError, match=f"{missing}: results folder does not exist"):
        load_results(missing)


def _corrupt(path: Path, old: str, new: str, count: int = 1) -> None:
    path.write_text(path.read_text().replace(old, new, count))


CORRUPTIONS = {
    "malformed CSV": (
        "episodes.csv",
        lambda p: p.write_text(p.read_text() + "1,2,3,4,5,6,7,8,9,10,11,12,13\n"),
        "malformed CSV",
    ),
    "missing column": (
        "epochs.csv",
        lambda p: p.write_text(pd.read_csv(p).drop(columns="q3").to_csv(index=False)),
        r"missing column\(s\) \['q3'\]",
    ),
    "bad boolean": ("episodes.csv", lambda p: _corrupt(p, ",True,", ",yes,"), "column 'passed' must be True or False"),
    "unknown skill": ("episodes.csv", lambda p: _corrupt(p, ",kneel,", ",jump,"), "column 'skill' must be one of"),
    "out of range": (
        "episodes.csv",
        lambda p: _corrupt(p, ",0,roll_over,", ",7,roll_over,"),
        "robot 7 is out of range",
    ),
    "bad quartiles": (
        "epochs.csv",
        lambda p: p.write_text(pd.read_csv(p).assign(q1=1.0).to_csv(index=False)),
        "q1 <= median <= q3 <= max",
    ),
    "duplicate": ("episodes.csv", lambda p: p.write_text(p.read_text() + p.read_text().splitlines()[1] + "\n"), "dup"),
    "bad json": ("run.json", lambda p: p.write_text("{"), "not valid JSON"),
    "no run.json": ("run.json", lambda p: p.unlink(), "run.json is missing"),
}


@pytest.mark.parametrize("case", CORRUPTIONS)
def test_bad_files_raise_naming_file_and_problem(writer, tmp_path, case):
    """Each kind of bad file raises a ResultsError whose message names the file and the problem."""
    write_episodes(writer, range(2))
    writer.update_run(status="finished")
    name, corrupt, problem = CORRUPTIONS[case]
    corrupt(writer.path / name)
    with pytest.raises(ResultsError, match=problem) as error:
        validate(tmp_path)
    assert str(writer.path / name) in str(error.value)


def test_bad_run_folder_name_is_named(tmp_path):
    """A folder under an experiment that is not '<preset>-seed<S>' raises naming it and the expected form."""
    (tmp_path / "full" / "latest").mkdir(parents=True)
    with pytest.raises(ResultsError, match="latest.*<preset>-seed<S>"):
        load_results(tmp_path)


@pytest.mark.parametrize("base, labels, physics, name", [
    ("cpu", [], "v1", "cpu"),
    ("cpu", [], "v2", "cpu-physicsv2"),
    ("cpu", ["robots128"], "v2", "cpu-physicsv2-robots128"),
    ("cpu", ["episodes2", "icub-v2_7"], "v1", "cpu-episodes2-icub-v2_7"),
    ("cpu", ["learning_rate0.001"], "v2.1", "cpu-physicsv2.1-learning_rate0.001"),
])  # fmt: skip
def test_a_run_name_labels_any_physics_but_v1_and_splits_back(base, labels, physics, name):
    """The preset part of a run's name carries its physics after the preset unless it is v1, and `split_physics`
    reads the physics back and gives the name without it; the name starts from its registered preset."""
    assert schema.run_name(base, labels, physics) == name
    assert schema.split_physics(name) == ("-".join([base, *labels]), physics)
    assert schema.preset_base(name) == base


def test_running_run_loads_existing_rows_and_filter(tmp_path):
    """A run with status running loads the rows it has; `experiments=` loads only those named."""
    full = RunWriter(tmp_path, "full", "smoke", 0)
    full.write_run(META)
    write_episodes(full, range(2))
    other = RunWriter(tmp_path, "no-cpg", "smoke", 1)
    other.write_run(META)
    loaded = load_results(tmp_path, experiments=["full"])
    assert loaded.experiments == ("full",) and set(loaded.episodes["episode"]) == {0, 1}
    everything = load_results(tmp_path)
    assert everything.experiments == ("full", "no-cpg")
    assert everything.select(experiment="no-cpg").episodes.empty
    assert json.loads(other.run_path.read_text())["seed"] == 1


def test_skill_order_matches_reward_module():
    """SKILL_ORDER repeats repro.rewards.skills.SKILL_NAMES (checked once the reward module exists)."""
    skills = pytest.importorskip("repro.rewards.skills")
    assert SKILL_ORDER == tuple(skills.SKILL_NAMES)


def test_pose_order_matches_reward_module():
    """POSE_ORDER repeats repro.rewards.poses.POSE_NAMES."""
    poses = pytest.importorskip("repro.rewards.poses")
    assert POSE_ORDER == tuple(poses.POSE_NAMES)


def pose_rows(checkpoint: str, steps: dict[str, int], robots: int = 2, actions: str = "sampled") -> list[dict]:
    """One inspection: every robot spends `steps` in each named pose and ends in the last of them."""
    return [{"experiment": "full", "preset": "smoke", "seed": 0, "checkpoint": checkpoint, "actions": actions,
             "robot_seed": robot, "pose": pose, "pose_steps": steps.get(pose, 0), "final": pose == list(steps)[-1]}
            for robot in range(robots) for pose in POSE_ORDER]  # fmt: skip


def test_an_inspection_replaces_the_same_checkpoints_poses_and_keeps_the_others(writer, tmp_path):
    """Poses load back typed; inspecting a checkpoint again (same actions) replaces its rows, another checkpoint's
    or the mean actions' stay, and runs nobody inspected have none."""
    record_poses(writer.path, pose_rows("episode0001.pth", {"supine": 3, "prone": 5}))
    record_poses(writer.path, pose_rows("episode0002.pth", {"sitting": 8}))
    record_poses(writer.path, pose_rows("episode0002.pth", {"sitting": 8}, actions="mean"))
    record_poses(writer.path, pose_rows("episode0001.pth", {"prone": 1, "hands_and_knees": 7}, robots=3))
    RunWriter(tmp_path, "full", "smoke", 1).write_run(META)
    poses = load_results(tmp_path).poses
    assert tuple(poses.columns) == POSE_COLUMNS and set(poses["seed"]) == {0}
    first = poses[poses["checkpoint"] == "episode0001.pth"]
    assert len(first) == 3 * len(POSE_ORDER)  # the second inspection, not both
    assert first.groupby("pose")["pose_steps"].sum().to_dict() == {p: {"prone": 3, "hands_and_knees": 21}.get(p, 0)
                                                                   for p in POSE_ORDER}  # fmt: skip
    assert first.loc[first["final"], "pose"].tolist() == ["hands_and_knees"] * 3
    assert poses.groupby(["checkpoint", "actions"]).size().to_dict() == {
        ("episode0001.pth", "sampled"): 24, ("episode0002.pth", "mean"): 16, ("episode0002.pth", "sampled"): 16}


def test_a_truncating_resume_drops_the_poses_of_the_checkpoints_it_makes_again(writer):
    """Resuming from the episode-1 checkpoint drops episode 2's inspection (that checkpoint will be made anew) and
    keeps episode 1's."""
    record_poses(writer.path, pose_rows("episode0001.pth", {"prone": 5}))
    record_poses(writer.path, pose_rows("episode0002.pth", {"sitting": 8}))
    writer.truncate(1)
    kept = pd.read_csv(writer.path / "poses.csv")
    assert set(kept["checkpoint"]) == {"episode0001.pth"} and len(kept) == 2 * len(POSE_ORDER)


@pytest.mark.parametrize("change, problem", [
    ({"pose": "dancing"}, "'pose' must be one of"), ({"actions": "greedy"}, "'actions' must be one of"),
    ({"pose_steps": -1}, "'pose_steps' must be a non-negative integer"), ({"seed": 3}, "seed is 3 but this run is 0"),
    ({"checkpoint": "episode0009.pth"}, "one inspection"), ({"pose": "prone"}, "duplicate row")])  # fmt: skip
def test_poses_that_break_the_schema_are_refused_and_the_file_kept(writer, change, problem):
    """A bad pose row is refused, naming the column or the problem, and poses.csv keeps the earlier inspection."""
    record_poses(writer.path, pose_rows("episode0001.pth", {"prone": 5}))
    before = (writer.path / "poses.csv").read_text()
    rows = pose_rows("episode0002.pth", {"prone": 5})
    rows[1].update(change)
    with pytest.raises(ResultsError, match=problem):
        record_poses(writer.path, rows)
    assert (writer.path / "poses.csv").read_text() == before


def test_results_module_is_import_light(modules_loaded_by):
    """Importing repro.results pulls in neither the simulator nor the trainer."""
    assert not modules_loaded_by("repro.results") & {"pybullet", "torch", "rl_games"}


def test_diagnostics_round_trip(writer, tmp_path):
    """Diagnostics rows load back with their values; an unavailable clip fraction stays empty (NaN)."""
    rows = diagnostic_rows(np.random.default_rng(11), 0) + diagnostic_rows(np.random.default_rng(12), 1)
    writer.append_diagnostics(rows)
    loaded = load_results(tmp_path)
    assert tuple(loaded.diagnostics.columns) == DIAGNOSTIC_COLUMNS
    got = loaded.diagnostics
    want = pd.DataFrame(rows)
    assert got["update"].tolist() == want["update"].tolist() == list(range(1, 2 * EPOCHS + 1))
    for column in ("lr_start", "lr_end", "kl", "action_std", "entropy", "actor_loss", "value_loss"):
        np.testing.assert_array_equal(got[column].to_numpy(), want[column].to_numpy(dtype=float))
    clip = want["clip_fraction"].to_numpy(dtype=float)
    np.testing.assert_array_equal(np.isnan(got["clip_fraction"]), np.isnan(clip))
    assert np.isnan(got["clip_fraction"].iloc[0])
    assert loaded.select(experiment="full").diagnostics.equals(got) and loaded.select(seed=5).diagnostics.empty


@pytest.mark.parametrize(
    "change, problem",
    [
        ({"clip_fraction": 1.5}, "clip_fraction"),
        ({"lr_end": -1e-3}, "lr_end"),
        ({"action_std": float("nan")}, "action_std"),
        ({"update": 1}, "duplicate row"),
    ],
)
def test_diagnostics_reject_bad_values(writer, change, problem):
    """A diagnostics row out of its range, not a number or duplicating an update is refused, naming the column."""
    rows = diagnostic_rows(np.random.default_rng(13), 0)
    rows[1].update(change)
    with pytest.raises(ResultsError, match=problem):
        writer.append_diagnostics(rows)
    assert not writer.diagnostics_path.exists()


def test_first_pass_step_must_match_passed(writer):
    """A passed skill needs its first pass step and a skill not passed must have none."""
    rows = episode_rows(np.random.default_rng(14), 0)
    flipped = rows.copy()
    flipped["passed"] = ~flipped["passed"]
    with pytest.raises(ResultsError, match="first pass step exactly when it passed"):
        writer.append_episodes(flipped)
    bad = rows.copy()
    bad.loc[bad["passed"].idxmax(), "first_pass_step"] = -3
    with pytest.raises(ResultsError, match="first_pass_step"):
        writer.append_episodes(bad)


def write_legacy_run(tmp_path: Path) -> RunWriter:
    """A run whose episodes.csv has only the columns written before gated rewards and pass steps existed."""
    old = RunWriter(tmp_path, "full", "smoke", 0)
    old.write_run(META | {"status": "finished"})
    rows = episode_rows(np.random.default_rng(15), 0).assign(experiment="full", preset="smoke", seed=0)
    old.episodes_path.write_text(rows.loc[:, list(LEGACY_EPISODE_COLUMNS)].to_csv(index=False))
    old.append_epochs(epoch_rows(np.random.default_rng(16), 0))
    return old


def test_legacy_episodes_load_with_unknown_gated_columns(tmp_path):
    """An episodes.csv from before max_gated / first_pass_step loads: those read as unknown and the run is named."""
    write_legacy_run(tmp_path)
    loaded = load_results(tmp_path)
    assert loaded.legacy_runs == frozenset({RunKey("full", "smoke", 0)})
    assert tuple(loaded.episodes.columns) == EPISODE_COLUMNS and len(loaded.episodes) == ROBOTS * len(SKILL_ORDER)
    assert loaded.episodes["max_gated"].isna().all() and loaded.episodes["first_pass_step"].isna().all()
    assert loaded.episodes["passed"].any() and loaded.diagnostics.empty
    assert loaded.select(experiment="full").legacy_runs == loaded.legacy_runs
    assert not loaded.select(experiment="no-cpg").legacy_runs


def test_legacy_episodes_are_not_continued_in_the_new_format(tmp_path):
    """Appending to or resuming a legacy episodes.csv is refused (no mixed formats); starting over works."""
    old = write_legacy_run(tmp_path)
    before = old.episodes_path.read_bytes()
    with pytest.raises(ResultsError, match="written before the columns"):
        old.append_episodes(episode_rows(np.random.default_rng(17), 1))
    with pytest.raises(ResultsError, match="move the run folder away"):
        old.truncate(1)
    assert old.episodes_path.read_bytes() == before
    old.truncate(0)
    write_episodes(old, range(2))
    assert not load_results(tmp_path).legacy_runs


def test_committed_results_still_load():
    """The results committed under results/ (made by real runs, some before the new columns) pass validation."""
    root = Path(__file__).resolve().parents[1] / "results"
    if not root.is_dir():
        pytest.skip("no committed results")
    loaded = validate(root)
    assert not loaded.episodes.empty and set(loaded.legacy_runs) <= set(loaded.runs)
