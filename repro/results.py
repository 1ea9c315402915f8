"""The results schema: one module writes, reads and validates what training produces and figures consume.

Layout, one folder per run::

    <results>/<experiment>/<preset>-seed<S>/episodes.csv   one row per (episode, robot, skill)
    <results>/<experiment>/<preset>-seed<S>/epochs.csv     one row per (episode, epoch, skill)
    <results>/<experiment>/<preset>-seed<S>/diagnostics.csv one row per learner update (training runs only)
    <results>/<experiment>/<preset>-seed<S>/run.json       run metadata (preset, config, versions, status, ...)
    <results>/<experiment>/<preset>-seed<S>/poses.csv      where a checkpoint's robots are (`repro inspect`)

episodes.csv per (episode, robot, skill): `max_reward` (the raw skill reward's maximum in the episode), `passed`
(it reached the passing score of the run's own reward structure), `max_gated` (the maximum of the skill's gated
reward: the sum of the reward terms A_ij * R_j of the edges into it, or its raw reward if it is a root, 0 if the
structure does not reward it) and `first_pass_step` (control steps into the episode when it first passed, 1 = the
first step; empty if never). Files written before the last two existed still load: those columns read as NaN /
<NA> and `Results.legacy_runs` names the runs, so figures can say they are stale.

Rows are raw and tidy (never aggregated across robots before saving, except the per-epoch quartiles, which
cannot be rebuilt afterwards). They are appended and flushed as they are produced, so a killed run keeps every
row written before it died, and `RunWriter.truncate` lets a resumed run continue without lost or duplicated
rows. This module imports only the standard library, numpy and pandas, so figures can read results without
the simulator or the trainer.
"""

from __future__ import annotations

import io
import json
import os
import re
import secrets
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

# Same names and order as repro.rewards.skills.SKILL_NAMES (simplest skill first); repeated here so that reading
# results never imports the reward code. tests/test_results.py checks the two agree once both exist.
SKILL_ORDER = ("roll_over", "kneel", "crouch", "crawl", "stand", "walk")

EPISODES_FILE = "episodes.csv"
EPOCHS_FILE = "epochs.csv"
RUN_FILE = "run.json"

DIAGNOSTICS_FILE = "diagnostics.csv"

# The columns episodes.csv had before gated rewards and pass times were recorded (still readable).
LEGACY_EPISODE_COLUMNS = (
    "experiment", "preset", "seed", "episode", "robot", "skill", "max_reward", "passed", "global_step",
)  # fmt: skip
EPISODE_GATED_COLUMNS = ("max_gated", "first_pass_step")
EPISODE_COLUMNS = LEGACY_EPISODE_COLUMNS + EPISODE_GATED_COLUMNS
EPOCH_COLUMNS = ("experiment", "preset", "seed", "episode", "epoch", "skill", "q1", "median", "q3", "max")
# The quantiles across robots that epochs.csv's q1, median and q3 are, and that the figures draw for episodes.
QUARTILES = (0.25, 0.5, 0.75)
# One row per rl_games epoch (rollout + update). `update` is rl_games' epoch number (1-based, continues on resume);
# `episode`/`epoch` locate the rollout's first step; `global_step` counts robot-steps at the rollout's end.
# lr_start: the learning rate the update began with; lr_end: after the adaptive schedule (what the next one uses).
# kl, entropy, actor_loss, value_loss: means over the update's minibatches (as rl_games' TensorBoard scalars);
# action_std: mean over joints of the policy's action standard deviation after the update; clip_fraction and
# explained_variance come from rl_games' PPO diagnostics (empty when unavailable).
DIAGNOSTIC_COLUMNS = (
    "experiment", "preset", "seed", "update", "episode", "epoch", "global_step", "lr_start", "lr_end", "kl",
    "action_std", "entropy", "actor_loss", "value_loss", "clip_fraction", "explained_variance",
)  # fmt: skip
# Where a checkpoint's robots are, as `repro inspect` plays them: one row per (checkpoint, actions, robot_seed,
# pose). robot_seed: the start-pose seed the robot played from; actions: `ACTIONS`; pose_steps: the steps the robot
# spent in the pose in the episode's second half; final: its last step is in that pose. An inspection replaces the
# rows of an earlier one of the same checkpoint and actions.
POSES_FILE = "poses.csv"
POSE_COLUMNS = ("experiment", "preset", "seed", "checkpoint", "actions", "robot_seed", "pose", "pose_steps", "final")
# Same names and order as repro.rewards.poses.POSE_NAMES, for the same reason as SKILL_ORDER.
POSE_ORDER = ("supine", "on_the_side", "prone", "hands_and_knees", "sitting", "kneeling_upright", "squatting",
              "standing")  # fmt: skip
ACTIONS = ("sampled", "mean")  # the policy's sampled actions (as in training) or its mean
EPISODE_KEY = ("episode", "robot", "skill")
EPOCH_KEY = ("episode", "epoch", "skill")
DIAGNOSTIC_KEY = ("update",)
POSE_KEY = ("checkpoint", "actions", "robot_seed", "pose")

# run.json's list of the `<experiment>/<preset>` names a run had before `repro migrate` renamed it: its CSV rows keep
# the name they were written under and load as the run's own.
FORMER_NAMES = "former_names"
RUN_STATUSES = ("running", "finished", "failed", "interrupted")  # interrupted: stopped by SIGINT/SIGTERM
# Keys every run.json carries; values may be null while unknown (e.g. wall_time of a run that just started).
RUN_KEYS = (
    "experiment",
    "preset",
    "seed",
    "status",
    "num_robots",
    "config",
    "git_commit",
    "versions",
    "machine",
    "wall_time",
    "steps_per_second",
)

# Raw skill rewards are in [0, 1]; the slack absorbs float32 rounding in the reward functions.
REWARD_MIN = 0.0
REWARD_MAX = 1.0
REWARD_SLACK = 1e-6

_RUN_FOLDER = re.compile(r"^(?P<preset>[A-Za-z0-9_.-]+?)-seed(?P<seed>\d+)$")
_INT_COLUMNS = ("seed", "episode", "robot", "epoch", "global_step", "update", "robot_seed", "pose_steps")
_BOOL_COLUMNS = ("passed", "final")
_CHOICES = {"skill": SKILL_ORDER, "pose": POSE_ORDER, "actions": ACTIONS}
_FLOAT_COLUMNS = ("max_reward", "q1", "median", "q3", "max")
_NULLABLE_INT_COLUMNS = ("first_pass_step",)  # empty: never
# Other float columns: (lowest, highest, may be empty). A gated reward sums the terms of every edge into a skill,
# so it can exceed 1; KL, entropy and the actor loss may be negative (rounding, a narrow Gaussian, advantages).
_BOUNDED_COLUMNS = {
    "max_gated": (0.0, np.inf, False),
    "lr_start": (0.0, np.inf, False),
    "lr_end": (0.0, np.inf, False),
    "kl": (-np.inf, np.inf, False),
    "action_std": (0.0, np.inf, False),
    "entropy": (-np.inf, np.inf, False),
    "actor_loss": (-np.inf, np.inf, False),
    "value_loss": (0.0, np.inf, False),
    "clip_fraction": (0.0, 1.0, True),
    "explained_variance": (-np.inf, 1.0, True),
}
_TRUE = ("true", "1")
_FALSE = ("false", "0")


class ResultsError(ValueError):
    """A results folder, file or row that does not follow the schema; the message names the file and the problem."""


@dataclass(frozen=True)
class RunKey:
    """Identity of one run: the folder `<experiment>/<preset>-seed<seed>`."""

    experiment: str
    preset: str
    seed: int

    def folder(self) -> str:
        """Return the run's folder path relative to the results root."""
        return f"{self.experiment}/{self.preset}-seed{self.seed}"


@dataclass
class Results:
    """Every run's rows and metadata, as loaded from a results folder.

    Attributes:
        episodes: Rows of every episodes.csv, columns `EPISODE_COLUMNS`.
        epochs: Rows of every epochs.csv, columns `EPOCH_COLUMNS`.
        runs: run.json contents by `RunKey`.
        root: The folder the results were loaded from.
        diagnostics: Rows of every diagnostics.csv, columns `DIAGNOSTIC_COLUMNS` (none for deployment runs).
        legacy_runs: Runs whose episodes.csv predates `EPISODE_GATED_COLUMNS` (those read as NaN / <NA>).
        poses: Rows of every poses.csv, columns `POSE_COLUMNS` (only runs someone inspected have any).
    """

    episodes: pd.DataFrame
    epochs: pd.DataFrame
    runs: dict[RunKey, dict[str, Any]] = field(default_factory=dict)
    root: Path | None = None
    diagnostics: pd.DataFrame = field(default_factory=lambda: empty_frame(DIAGNOSTIC_COLUMNS))
    legacy_runs: frozenset[RunKey] = frozenset()
    poses: pd.DataFrame = field(default_factory=lambda: empty_frame(POSE_COLUMNS))

    @property
    def experiments(self) -> tuple[str, ...]:
        """Experiment names that have at least one run, sorted."""
        return tuple(sorted({key.experiment for key in self.runs}))

    def presets(self, experiment: str | None = None) -> tuple[str, ...]:
        """Presets present (for one experiment, or overall), sorted."""
        return tuple(sorted({k.preset for k in self.runs if experiment is None or k.experiment == experiment}))

    def select(self, experiment: str | None = None, preset: str | None = None, seed: int | None = None) -> Results:
        """Return the subset of runs matching every given field."""

        def keep(frame: pd.DataFrame) -> pd.DataFrame:
            mask = np.ones(len(frame), dtype=bool)
            for column, value in (("experiment", experiment), ("preset", preset), ("seed", seed)):
                if value is not None:
                    mask &= (frame[column] == value).to_numpy()
            return frame.loc[mask].reset_index(drop=True)

        runs = {
            k: v
            for k, v in self.runs.items()
            if (experiment is None or k.experiment == experiment)
            and (preset is None or k.preset == preset)
            and (seed is None or k.seed == seed)
        }
        legacy = frozenset(k for k in self.legacy_runs if k in runs)
        return Results(keep(self.episodes), keep(self.epochs), runs, self.root, keep(self.diagnostics), legacy,
                       keep(self.poses))


def run_dir(results_dir: str | os.PathLike, experiment: str, preset: str, seed: int) -> Path:
    """Return the folder of one run: `<results_dir>/<experiment>/<preset>-seed<seed>`."""
    return Path(results_dir) / RunKey(experiment, preset, int(seed)).folder()


# A run folder's preset part is the preset, `-physics<P>` unless its physics is v1 (the runs recorded before physics
# had names), whatever the preset's default, so that a moved default renames no committed run; then a label per
# changed field (`cpu-physicsv2-robots128`), so that a campaign's variants share its prefix. Written and read here
# alone: training names runs, migration renames them and figures group them by campaign.
UNLABELLED_PHYSICS = "v1"
_PHYSICS_LABEL = re.compile(r"-physics(?P<physics>[A-Za-z0-9_.]+?)(?=-|$)")


def run_name(base: str, labels: Iterable[str], physics: str) -> str:
    """The preset part of a run folder's name: preset `base`, its physics unless it is `UNLABELLED_PHYSICS`, then
    `labels`."""
    physics_label = [] if physics == UNLABELLED_PHYSICS else [f"physics{physics}"]
    return "-".join([base, *physics_label, *labels])


def preset_base(preset: str) -> str:
    """The registered preset a run name starts from: `cpu-physicsv2-robots128` is a variant of `cpu`."""
    return preset.partition("-")[0]


def split_physics(preset: str) -> tuple[str, str]:
    """(`preset` without its physics label, the physics it names): `cpu-physicsv2-robots128` gives
    (`cpu-robots128`, `v2`), an unlabelled name `UNLABELLED_PHYSICS`. `run_name` undoes it."""
    match = _PHYSICS_LABEL.search(preset)
    if match is None:
        return preset, UNLABELLED_PHYSICS
    return preset[: match.start()] + preset[match.end() :], match["physics"]


def parse_run_folder(path: str | os.PathLike) -> RunKey:
    """Return the `RunKey` of a run folder `<experiment>/<preset>-seed<S>`.

    Raises:
        ResultsError: The folder name does not have the form `<preset>-seed<S>`.
    """
    path = Path(path)
    match = _RUN_FOLDER.match(path.name)
    if match is None:
        raise ResultsError(f"{path}: run folder name must be '<preset>-seed<S>' (e.g. 'cpu-seed0'), got {path.name!r}")
    return RunKey(path.parent.name, match["preset"], int(match["seed"]))


class RunWriter:
    """Append-only writer of one run's results, used by training and deployment.

    Each `append_*` call validates its rows, writes them in one go and flushes them to disk before returning,
    so a run killed at any point keeps every row it wrote. The header is written once, when the file is
    created. run.json is replaced atomically (temporary file + `os.replace`).

    Args:
        results_dir: The results root folder.
        experiment: Experiment name (the registry's name, e.g. `full`, `deploy-no-cpg`).
        preset: Preset name (e.g. `paper`, `cpu`, `smoke`).
        seed: The run's seed.
    """

    def __init__(self, results_dir: str | os.PathLike, experiment: str, preset: str, seed: int):
        self.key = RunKey(str(experiment), str(preset), int(seed))
        self.path = run_dir(results_dir, experiment, preset, seed)
        parsed = parse_run_folder(self.path)
        if parsed != self.key or "/" in self.key.experiment or not self.key.experiment:
            raise ResultsError(
                f"{self.path}: experiment {experiment!r} and preset {preset!r} must be plain names "
                "(letters, digits, '_', '.', '-') so the run folder can be read back"
            )
        self.path.mkdir(parents=True, exist_ok=True)
        self.episodes_path = self.path / EPISODES_FILE
        self.epochs_path = self.path / EPOCHS_FILE
        self.diagnostics_path = self.path / DIAGNOSTICS_FILE
        self.run_path = self.path / RUN_FILE

    def append_episodes(self, rows: pd.DataFrame | Sequence[Mapping[str, Any]]) -> int:
        """Validate and append rows to episodes.csv, flushed before returning.

        Args:
            rows: Rows with the columns `EPISODE_COLUMNS`; `experiment`, `preset` and `seed` may be left out and
                are then filled in from this writer. `first_pass_step` is None (or NaN) for a skill never passed,
                and must be given exactly where `passed` is true.

        Returns:
            The number of rows written.

        Raises:
            ResultsError: A row misses a column, has an unknown column or a bad value.
        """
        return self._append(self.episodes_path, rows, EPISODE_COLUMNS, EPISODE_KEY)

    def append_epochs(self, rows: pd.DataFrame | Sequence[Mapping[str, Any]]) -> int:
        """Validate and append rows to epochs.csv, flushed before returning.

        Args:
            rows: Rows with the columns `EPOCH_COLUMNS`; `experiment`, `preset` and `seed` may be left out.

        Returns:
            The number of rows written.

        Raises:
            ResultsError: A row misses a column, has an unknown column or a bad value.
        """
        return self._append(self.epochs_path, rows, EPOCH_COLUMNS, EPOCH_KEY)

    def append_diagnostics(self, rows: pd.DataFrame | Sequence[Mapping[str, Any]]) -> int:
        """Validate and append rows to diagnostics.csv (one per learner update), flushed before returning.

        Args:
            rows: Rows with the columns `DIAGNOSTIC_COLUMNS`; `experiment`, `preset` and `seed` may be left out;
                `clip_fraction` and `explained_variance` may be None where rl_games did not compute them.

        Returns:
            The number of rows written.

        Raises:
            ResultsError: A row misses a column, has an unknown column or a bad value.
        """
        return self._append(self.diagnostics_path, rows, DIAGNOSTIC_COLUMNS, DIAGNOSTIC_KEY)

    def write_run(self, meta: Mapping[str, Any]) -> Path:
        """Atomically write run.json.

        Args:
            meta: Every key of `RUN_KEYS` (experiment, preset and seed may be left out and are filled in; values
                may be None while unknown) plus anything else. `status` is one of `RUN_STATUSES`.

        Returns:
            The path of run.json.

        Raises:
            ResultsError: A key is missing, a value is invalid or not JSON-serialisable.
        """
        meta = dict(meta)
        for name, value in (("experiment", self.key.experiment), ("preset", self.key.preset), ("seed", self.key.seed)):
            meta.setdefault(name, value)
        validate_run(meta, self.run_path, expected=self.key)
        try:
            text = json.dumps(meta, indent=2, sort_keys=True, allow_nan=False) + "\n"
        except (TypeError, ValueError) as error:
            raise ResultsError(f"{self.run_path}: run metadata is not JSON-serialisable: {error}") from error
        _atomic_write(self.run_path, text)
        return self.run_path

    def update_run(self, **changes: Any) -> Path:
        """Read run.json, apply `changes` (e.g. `status="finished"`) and write it back atomically."""
        meta = self.read_run()
        meta.update(changes)
        return self.write_run(meta)

    def read_run(self) -> dict[str, Any]:
        """Return run.json's contents.

        Raises:
            ResultsError: run.json is missing, is not valid JSON or does not follow the schema.
        """
        return read_run(self.path)

    def completed_episodes(self) -> tuple[int, ...]:
        """Return the sorted episode numbers present in episodes.csv (each episode's rows are written at its end)."""
        frame = _read_table(self.episodes_path, EPISODE_COLUMNS, drop_partial_tail=True)
        return tuple(int(e) for e in sorted(frame["episode"].unique()))

    def truncate(self, episode: int) -> None:
        """Drop every row with episode >= `episode` from the CSVs, and the poses of checkpoints after `episode`'s,
        each file replaced atomically.

        Used by `--resume`: a run restarted from the checkpoint taken at the start of `episode` first removes
        what the killed run wrote for that episode and later, so the resumed run ends with exactly the rows an
        uninterrupted run has. An unfinished last line left by a kill is dropped too.

        Args:
            episode: The first episode to drop (diagnostics rows go by the episode their rollout started in).

        Raises:
            ResultsError: Rows would be kept in an episodes.csv written before `EPISODE_GATED_COLUMNS` existed
                (its rows cannot be continued in the current format; nothing is changed).
        """
        tables = ((self.episodes_path, EPISODE_COLUMNS), (self.epochs_path, EPOCH_COLUMNS),
                  (self.diagnostics_path, DIAGNOSTIC_COLUMNS))  # fmt: skip
        if int(episode) > 0 and self.episodes_path.exists() and _is_legacy(self.episodes_path):
            raise ResultsError(
                f"{self.episodes_path}: written before the columns {list(EPISODE_GATED_COLUMNS)} existed, so this "
                "run cannot be continued in the current format; move the run folder away and run it again"
            )
        for path, columns in tables:
            if not path.exists():
                continue
            frame = _read_table(path, columns, drop_partial_tail=True, optional=_optional(columns))
            kept = frame.loc[frame["episode"] < int(episode)]
            _atomic_write(path, _to_csv(kept, columns, header=True))
        poses_path = self.path / POSES_FILE
        if poses_path.exists():  # inspections of checkpoints past `episode`, which the resumed run makes anew
            poses = _read_table(poses_path, POSE_COLUMNS, drop_partial_tail=False)
            kept = poses.loc[~(checkpoint_episode(poses["checkpoint"]) > int(episode))]
            if len(kept) < len(poses):
                _atomic_write(poses_path, _to_csv(kept, POSE_COLUMNS, header=True))

    def _append(
        self, path: Path, rows: pd.DataFrame | Sequence[Mapping[str, Any]], columns: tuple[str, ...], key: tuple
    ) -> int:
        frame = pd.DataFrame(rows).copy() if not isinstance(rows, pd.DataFrame) else rows.copy()
        if frame.empty:
            return 0
        for name, value in (("experiment", self.key.experiment), ("preset", self.key.preset), ("seed", self.key.seed)):
            if name not in frame.columns:
                frame[name] = value
        unknown = sorted(set(frame.columns) - set(columns))
        if unknown:
            raise ResultsError(f"{path}: unknown column(s) {unknown}; the columns are {list(columns)}")
        frame = _coerce(frame, columns, path, first_line=None)
        _check_identity(frame, self.key, path)
        _check_unique(frame, key, path)
        _repair_partial_tail(path)
        if columns == EPISODE_COLUMNS:
            _check_passes(frame, path, first_line=None)
        new_file = not path.exists() or path.stat().st_size == 0
        if not new_file:
            _check_header(path, columns)
        text = _to_csv(frame, columns, header=new_file)
        with open(path, "a", encoding="utf-8", newline="") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        return len(frame)


def checkpoint_episode(names: pd.Series) -> pd.Series:
    """The episodes done at each checkpoint file name (`episode0020.pth`: 20, as `repro.experiments.checkpoints`
    names them); NaN for any other name."""
    return pd.to_numeric(names.str.extract(r"^episode(\d+)\.pth$", expand=False))


def record_poses(run_folder: str | os.PathLike, rows: pd.DataFrame | Sequence[Mapping[str, Any]]) -> Path:
    """Write one inspection's rows (`POSE_COLUMNS`, one checkpoint and actions) into a run folder's poses.csv,
    replacing an earlier inspection of the same checkpoint and actions and keeping every other; atomic.

    Raises:
        ResultsError: The rows do not follow the schema, belong to another run or mix inspections.
    """
    run_folder = Path(run_folder)
    key, path = parse_run_folder(run_folder), run_folder / POSES_FILE
    frame = _coerce(pd.DataFrame(list(rows) if not isinstance(rows, pd.DataFrame) else rows, columns=POSE_COLUMNS),
                    POSE_COLUMNS, path, first_line=None)  # fmt: skip
    _check_identity(frame, key, path)
    inspections = frame[["checkpoint", "actions"]].drop_duplicates()
    if len(inspections) != 1:
        raise ResultsError(f"{path}: one inspection (one checkpoint and actions) at a time, got {len(inspections)}")
    checkpoint, actions = inspections.iloc[0]
    earlier = _under_current_name(_read_table(path, POSE_COLUMNS, drop_partial_tail=False), key, read_run(run_folder))
    kept = earlier[(earlier["checkpoint"] != checkpoint) | (earlier["actions"] != actions)]
    combined = pd.concat([kept, frame], ignore_index=True) if not kept.empty else frame
    _check_unique(combined, POSE_KEY, path)
    _atomic_write(path, _to_csv(combined, POSE_COLUMNS, header=True))
    return path


def read_run(run_folder: str | os.PathLike) -> dict[str, Any]:
    """Return a run folder's run.json, validated.

    Raises:
        ResultsError: run.json is missing, is not valid JSON or does not follow the schema.
    """
    run_folder = Path(run_folder)
    path = run_folder / RUN_FILE
    if not path.exists():
        raise ResultsError(f"{path}: run.json is missing (every run folder has one, written when the run starts)")
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as error:
        raise ResultsError(f"{path}: not valid JSON: {error}") from error
    validate_run(meta, path, expected=parse_run_folder(run_folder))
    return meta


def validate_run(meta: Any, source: str | os.PathLike, expected: RunKey | None = None) -> None:
    """Check run metadata against the schema.

    Args:
        meta: The decoded run.json.
        source: The file named in error messages.
        expected: The run the metadata must describe (its folder), if known.

    Raises:
        ResultsError: Naming `source` and the problem.
    """
    if not isinstance(meta, Mapping):
        raise ResultsError(f"{source}: run metadata must be a JSON object, got {type(meta).__name__}")
    missing = [k for k in RUN_KEYS if k not in meta]
    if missing:
        raise ResultsError(f"{source}: run metadata misses key(s) {missing}; required keys are {list(RUN_KEYS)}")
    if meta["status"] not in RUN_STATUSES:
        raise ResultsError(f"{source}: status {meta['status']!r} is not one of {list(RUN_STATUSES)}")
    robots = meta["num_robots"]
    if isinstance(robots, bool) or not isinstance(robots, int) or robots < 1:
        raise ResultsError(f"{source}: num_robots must be a positive integer, got {robots!r}")
    seed = meta["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ResultsError(f"{source}: seed must be a non-negative integer, got {seed!r}")
    for name in ("wall_time", "steps_per_second"):
        value = meta[name]
        if value is not None and (not isinstance(value, int | float) or isinstance(value, bool) or value < 0):
            raise ResultsError(f"{source}: {name} must be a non-negative number or null, got {value!r}")
    former = meta.get(FORMER_NAMES, [])
    if not isinstance(former, list) or not all(isinstance(n, str) and n.count("/") == 1 for n in former):
        raise ResultsError(f"{source}: {FORMER_NAMES} must be a list of '<experiment>/<preset>' names, got {former!r}")
    if expected is not None:
        for name in ("experiment", "preset", "seed"):
            if meta[name] != getattr(expected, name):
                raise ResultsError(
                    f"{source}: {name} is {meta[name]!r} but the run folder says {getattr(expected, name)!r}"
                )


def load_run(run_folder: str | os.PathLike) -> tuple[RunKey, dict[str, Any], pd.DataFrame, pd.DataFrame]:
    """Load and validate one run folder's run.json, episodes.csv and epochs.csv (see `load_run_folder`)."""
    key, meta, tables, _ = load_run_folder(run_folder)
    return key, meta, tables[EPISODES_FILE], tables[EPOCHS_FILE]


def load_run_folder(
    run_folder: str | os.PathLike,
) -> tuple[RunKey, dict[str, Any], dict[str, pd.DataFrame], bool]:
    """Load and validate one run folder.

    A run still in progress (status running) loads whatever complete rows exist; an unfinished last line left
    by a write in progress is ignored. A missing CSV has no rows (deployment runs have no diagnostics.csv).

    Returns:
        The run's key, its metadata, its rows by file name (episodes.csv, epochs.csv, diagnostics.csv, poses.csv) and
        whether its episodes.csv is in the legacy format (without `EPISODE_GATED_COLUMNS`).

    Raises:
        ResultsError: Naming the file and the problem.
    """
    run_folder = Path(run_folder)
    key = parse_run_folder(run_folder)
    meta = read_run(run_folder)
    running = meta["status"] == "running"
    tables = {}
    for name, columns, unique in (
        (EPISODES_FILE, EPISODE_COLUMNS, EPISODE_KEY),
        (EPOCHS_FILE, EPOCH_COLUMNS, EPOCH_KEY),
        (DIAGNOSTICS_FILE, DIAGNOSTIC_COLUMNS, DIAGNOSTIC_KEY),
        (POSES_FILE, POSE_COLUMNS, POSE_KEY),
    ):
        frame = _read_table(run_folder / name, columns, drop_partial_tail=running, optional=_optional(columns))
        frame = _under_current_name(frame, key, meta)
        _check_identity(frame, key, run_folder / name)
        _check_unique(frame, unique, run_folder / name)
        tables[name] = frame
    episodes = tables[EPISODES_FILE]
    bad_robot = episodes["robot"] >= meta["num_robots"]
    if bad_robot.any():
        line = int(np.flatnonzero(bad_robot.to_numpy())[0]) + 2
        raise ResultsError(
            f"{run_folder / EPISODES_FILE}: line {line}: robot {int(episodes['robot'][line - 2])} is out of range "
            f"for num_robots={meta['num_robots']} in run.json"
        )
    legacy = (run_folder / EPISODES_FILE).exists() and _is_legacy(run_folder / EPISODES_FILE)
    return key, meta, tables, legacy


def load_results(results_dir: str | os.PathLike, experiments: Iterable[str] | None = None) -> Results:
    """Load every run under a results folder.

    Args:
        results_dir: The results root (`<results>/<experiment>/<preset>-seed<S>/`).
        experiments: Only load these experiments (all when None). Names without results are simply absent.

    Returns:
        All runs' rows and metadata. Rows are sorted by experiment, preset, seed, episode and then robot or
        epoch, with skills in `SKILL_ORDER`; diagnostics by experiment, preset, seed and update.

    Raises:
        ResultsError: The folder is missing, or a run folder, CSV or run.json does not follow the schema.
    """
    root = Path(results_dir)
    if not root.is_dir():
        raise ResultsError(f"{root}: results folder does not exist (train something first, e.g. `repro run full`)")
    wanted = None if experiments is None else set(experiments)
    runs: dict[RunKey, dict[str, Any]] = {}
    legacy = set()
    frames: dict[str, list[pd.DataFrame]] = {EPISODES_FILE: [], EPOCHS_FILE: [], DIAGNOSTICS_FILE: [], POSES_FILE: []}
    for experiment_dir in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        if wanted is not None and experiment_dir.name not in wanted:
            continue
        for folder in sorted(p for p in experiment_dir.iterdir() if p.is_dir() and not p.name.startswith(".")):
            key, meta, tables, old = load_run_folder(folder)
            runs[key] = meta
            if old:
                legacy.add(key)
            for name, frame in tables.items():
                frames[name].append(frame)
    run_order = ["experiment", "preset", "seed"]
    episodes = _concat(frames[EPISODES_FILE], EPISODE_COLUMNS, [*run_order, "episode", "robot", "skill"])
    epochs = _concat(frames[EPOCHS_FILE], EPOCH_COLUMNS, [*run_order, "episode", "epoch", "skill"])
    diagnostics = _concat(frames[DIAGNOSTICS_FILE], DIAGNOSTIC_COLUMNS, [*run_order, "update"])
    poses = _concat(frames[POSES_FILE], POSE_COLUMNS, [*run_order, *POSE_KEY])
    return Results(episodes, epochs, runs, root, diagnostics, frozenset(legacy), poses)


def validate(results_dir: str | os.PathLike, experiments: Iterable[str] | None = None) -> Results:
    """Validate a results folder against the schema and return what it holds.

    Same as `load_results`; named for callers (and tests) whose point is the check.

    Raises:
        ResultsError: Naming the file and the problem.
    """
    return load_results(results_dir, experiments)


def empty_frame(columns: Sequence[str]) -> pd.DataFrame:
    """Return an empty frame with the schema's column types."""
    return _typed(pd.DataFrame({c: pd.Series([], dtype=object) for c in columns}), columns)


def _typed(frame: pd.DataFrame, columns: Sequence[str]) -> pd.DataFrame:
    out = pd.DataFrame(index=frame.index)
    for column in columns:
        if column in _INT_COLUMNS:
            out[column] = frame[column].astype(np.int64)
        elif column in _NULLABLE_INT_COLUMNS:
            out[column] = frame[column].astype("Int64")
        elif column in _FLOAT_COLUMNS or column in _BOUNDED_COLUMNS:
            out[column] = frame[column].astype(np.float64)
        elif column in _BOOL_COLUMNS:
            out[column] = frame[column].astype(bool)
        else:
            out[column] = frame[column].astype(str)
    return out


def _optional(columns: tuple[str, ...]) -> tuple[str, ...]:
    """Columns a file of this table may lack (it was written before they existed)."""
    return EPISODE_GATED_COLUMNS if columns == EPISODE_COLUMNS else ()


def _header(path: Path) -> list[str]:
    with open(path, encoding="utf-8") as handle:
        return handle.readline().rstrip("\r\n").split(",")


def _is_legacy(path: Path) -> bool:
    """An episodes.csv with the columns it had before `EPISODE_GATED_COLUMNS` (an empty file is not legacy)."""
    return path.stat().st_size > 0 and tuple(_header(path)) == LEGACY_EPISODE_COLUMNS


def _concat(frames: list[pd.DataFrame], columns: Sequence[str], order: list[str]) -> pd.DataFrame:
    frames = [f for f in frames if not f.empty]
    if not frames:
        return empty_frame(columns)
    frame = pd.concat(frames, ignore_index=True)
    if "skill" not in order:
        return frame.sort_values(order, kind="stable").reset_index(drop=True)
    frame["_skill"] = frame["skill"].map(SKILL_ORDER.index)
    order = [("_skill" if c == "skill" else c) for c in order]
    return frame.sort_values(order, kind="stable").drop(columns="_skill").reset_index(drop=True)


def _read_table(
    path: Path, columns: tuple[str, ...], drop_partial_tail: bool, optional: tuple[str, ...] = ()
) -> pd.DataFrame:
    """Read one schema CSV; a missing or empty file has no rows. `optional` columns absent from it read as empty."""
    if not path.exists():
        return empty_frame(columns)
    text = path.read_text(encoding="utf-8")
    if drop_partial_tail and text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    if not text.strip():
        return empty_frame(columns)
    try:
        raw, typed = _typed_csv(text), True
    except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError):  # read as text: `_coerce` names the value
        raw, typed = _text_csv(text, path), False
    absent = [c for c in optional if c not in raw.columns]
    if absent and len(absent) < len(optional):
        raise ResultsError(f"{path}: missing column(s) {absent}; the columns are {list(columns)}")
    missing = [c for c in columns if c not in raw.columns and c not in absent]
    if missing:
        raise ResultsError(f"{path}: missing column(s) {missing}; the columns are {list(columns)}")
    present = tuple(c for c in columns if c not in absent)
    try:
        frame = _coerce(raw[list(present)], present, path, first_line=2)
    except ResultsError:
        if not typed:
            raise
        frame = _coerce(_text_csv(text, path)[list(present)], present, path, first_line=2)  # the value as written
    if "passed" in present and "first_pass_step" in present:
        _check_passes(frame, path, first_line=2)
    for column in absent:  # a legacy file: the value is unknown, not zero or "never"
        frame[column] = pd.Series(pd.NA, index=frame.index, dtype="Int64") if column in _NULLABLE_INT_COLUMNS \
            else np.nan  # fmt: skip
    return frame.loc[:, list(columns)]


def _text_csv(text: str, path: Path) -> pd.DataFrame:
    try:
        return pd.read_csv(io.StringIO(text), dtype=str, keep_default_na=False, na_filter=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as error:
        raise ResultsError(f"{path}: malformed CSV: {str(error).strip()}") from error


def _typed_csv(text: str) -> pd.DataFrame:
    """A schema CSV parsed by pandas' C reader straight into its columns' types: integer columns as int64, other
    number columns as float64 (blank as NaN only where a column may be empty), the rest as text. Raises ValueError
    where a value does not parse (a blank elsewhere, a word in a number column); the file is then read as text
    (`_text_csv`) and `_coerce` names the value. Several times faster than converting text column by column."""
    header = pd.read_csv(io.StringIO(text), nrows=0).columns
    numbers = [c for c in header if c in _FLOAT_COLUMNS or c in _BOUNDED_COLUMNS or c in _NULLABLE_INT_COLUMNS]
    dtypes = {c: str for c in header} | {c: np.float64 for c in numbers} | {c: np.int64 for c in header
                                                                           if c in _INT_COLUMNS}  # fmt: skip
    blank_is_nan = [c for c in numbers if c in _NULLABLE_INT_COLUMNS or _BOUNDED_COLUMNS.get(c, (0, 0, False))[2]]
    return pd.read_csv(io.StringIO(text), dtype=dtypes, keep_default_na=False,
                       na_values={c: [""] for c in blank_is_nan}, float_precision="round_trip")  # fmt: skip


def _coerce(frame: pd.DataFrame, columns: tuple[str, ...], path: Path, first_line: int | None) -> pd.DataFrame:
    """Convert a frame to the schema's types, raising on the first bad value (with its CSV line when known)."""
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise ResultsError(f"{path}: missing column(s) {missing}; the columns are {list(columns)}")
    frame = frame.reset_index(drop=True)

    def fail(column: str, row: int, problem: str) -> ResultsError:
        where = f"line {row + first_line}" if first_line is not None else f"row {row}"
        return ResultsError(f"{path}: {where}: column {column!r} {problem}, got {frame[column].iloc[row]!r}")

    def empty(values: pd.Series) -> pd.Series:
        if values.dtype.kind in "iuf":
            return values.isna()
        text = values.map(lambda v: v if isinstance(v, str) else "x")  # only text can be blank
        return values.isna().astype(bool) | text.str.strip().eq("")

    def numbers(values: pd.Series, blank: pd.Series | None = None) -> pd.Series:
        """The column as numbers (NaN where blank or not a number); a typed read's column as it is."""
        if values.dtype.kind in "iuf":
            return values
        return pd.to_numeric(values if blank is None else values.where(~blank, None), errors="coerce")

    def check(column: str, bad: np.ndarray, problem: str) -> None:
        if bad.any():
            raise fail(column, int(np.flatnonzero(bad)[0]), problem)

    def as_float(series: pd.Series) -> np.ndarray:
        return series.to_numpy(np.float64, na_value=np.nan)

    out = {}
    for column in columns:
        values = frame[column]
        if column in _INT_COLUMNS:
            ints = numbers(values)
            x = as_float(ints)
            check(column, np.isnan(x) | (x < 0) | (x != np.floor(x)), "must be a non-negative integer")
            out[column] = ints.astype(np.int64)
        elif column in _NULLABLE_INT_COLUMNS:
            blank = empty(values)
            ints = numbers(values, blank)
            x = as_float(ints)
            bad = ~blank.to_numpy(bool) & (np.isnan(x) | (x < 0) | (x != np.floor(x)))
            check(column, bad, "must be a non-negative integer or empty")
            out[column] = ints.astype("Int64")
        elif column in _FLOAT_COLUMNS:
            x = as_float(numbers(values))
            bad = ~np.isfinite(x) | (x < REWARD_MIN - REWARD_SLACK) | (x > REWARD_MAX + REWARD_SLACK)
            check(column, bad, f"must be a number in [{REWARD_MIN}, {REWARD_MAX}]")
            out[column] = x
        elif column in _BOUNDED_COLUMNS:
            low, high, nullable = _BOUNDED_COLUMNS[column]
            blank = empty(values)
            x = as_float(numbers(values, blank))
            bad = ~np.isfinite(x) | (x < low - REWARD_SLACK) | (x > high + REWARD_SLACK)
            if nullable:
                bad &= ~blank.to_numpy(bool)
            check(column, bad, f"must be a finite number in [{low}, {high}]" + (" or empty" if nullable else ""))
            out[column] = x
        elif column in _BOOL_COLUMNS:
            text = values.astype(str).str.strip().str.lower()
            check(column, ~text.isin(_TRUE + _FALSE).to_numpy(bool), "must be True or False")
            out[column] = text.isin(_TRUE).to_numpy(bool)
        else:
            out[column] = values.astype(str)
    out = pd.DataFrame(out, index=frame.index)
    for column in out.columns.intersection(list(_CHOICES)):
        bad = ~out[column].isin(_CHOICES[column])
        if bad.any():
            raise fail(column, int(np.flatnonzero(bad.to_numpy())[0]), f"must be one of {list(_CHOICES[column])}")
    if "median" in out.columns:
        order = (out["q1"] <= out["median"]) & (out["median"] <= out["q3"]) & (out["q3"] <= out["max"])
        if not order.all():
            row = int(np.flatnonzero(~order.to_numpy())[0])
            where = f"line {row + first_line}" if first_line is not None else f"row {row}"
            values = ", ".join(f"{c}={float(out[c].iloc[row])!r}" for c in ("q1", "median", "q3", "max"))
            raise ResultsError(f"{path}: {where}: quartiles must satisfy q1 <= median <= q3 <= max, got {values}")
    return out


def _check_passes(frame: pd.DataFrame, path: Path, first_line: int | None) -> None:
    """A skill has a first pass step exactly when it passed in the episode."""
    bad = frame["passed"].to_numpy(dtype=bool) != frame["first_pass_step"].notna().to_numpy(dtype=bool)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        where = f"line {row + first_line}" if first_line is not None else f"row {row}"
        raise ResultsError(
            f"{path}: {where}: passed is {bool(frame['passed'].iloc[row])} but first_pass_step is "
            f"{frame['first_pass_step'].iloc[row]!r}; a skill has a first pass step exactly when it passed"
        )


def _under_current_name(frame: pd.DataFrame, key: RunKey, meta: Mapping[str, Any]) -> pd.DataFrame:
    """The rows with a former name of the run (`FORMER_NAMES`) given its current one; other rows untouched."""
    former = {tuple(name.split("/")) for name in meta.get(FORMER_NAMES, [])}
    if frame.empty or not former:
        return frame
    renamed = pd.Series(list(zip(frame["experiment"], frame["preset"], strict=True)), index=frame.index).isin(former)
    if renamed.any():
        frame = frame.copy()
        frame.loc[renamed, "experiment"], frame.loc[renamed, "preset"] = key.experiment, key.preset
    return frame


def _check_identity(frame: pd.DataFrame, key: RunKey, path: Path) -> None:
    for name in ("experiment", "preset", "seed"):
        bad = frame[name] != getattr(key, name)
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            value = frame[name].tolist()[row]  # a Python value: the message shows 3, not np.int64(3)
            raise ResultsError(f"{path}: row {row}: {name} is {value!r} but this run is {getattr(key, name)!r}")


def _check_unique(frame: pd.DataFrame, key: tuple, path: Path) -> None:
    duplicated = frame.duplicated(list(key))
    if duplicated.any():
        row = frame.loc[duplicated].iloc[0]
        where = ", ".join(f"{k}={row[k]}" for k in key)
        raise ResultsError(f"{path}: duplicate row for ({where}); each ({', '.join(key)}) appears once")


def _check_header(path: Path, columns: tuple[str, ...]) -> None:
    header = _header(path)
    if columns == EPISODE_COLUMNS and tuple(header) == LEGACY_EPISODE_COLUMNS:
        raise ResultsError(
            f"{path}: written before the columns {list(EPISODE_GATED_COLUMNS)} existed; not appending rows of the "
            "current format to it (move the run folder away and run it again)"
        )
    if tuple(header) != columns:
        raise ResultsError(f"{path}: header is {header}, expected {list(columns)}; not appending to a foreign file")


def _repair_partial_tail(path: Path) -> None:
    """Cut an unfinished last line (left by a kill mid-write) so the next append starts on a fresh line."""
    if not path.exists() or path.stat().st_size == 0:
        return
    with open(path, "rb") as handle:
        handle.seek(-1, os.SEEK_END)
        if handle.read(1) == b"\n":
            return
    text = path.read_text(encoding="utf-8")
    _atomic_write(path, text[: text.rfind("\n") + 1])


def _to_csv(frame: pd.DataFrame, columns: tuple[str, ...], header: bool) -> str:
    # repr-precision floats: the CSV round-trips exactly and equal runs give byte-identical files.
    return frame.loc[:, list(columns)].to_csv(index=False, header=header, lineterminator="\n", float_format=None)


def _atomic_write(path: Path, text: str) -> None:
    # A fresh name opened exclusively, not mkstemp: its 0600 would make run.json private where the CSVs follow
    # the umask.
    temporary = path.parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    out = open(temporary, "x", encoding="utf-8", newline="")  # a name another writer holds raises, untouched
    try:
        with out:
            out.write(text)
            out.flush()
            os.fsync(out.fileno())
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
