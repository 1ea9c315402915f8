"""Give the runs made under an earlier skill-rewards default the names today's default gives them (`repro migrate`).

A run folder's name says how the run differs from today's registry: `full-rewards_v2/cpu-physicsv2-seed0` paid v2
skill rewards on v2 physics. When the rewards' default moves, the runs made under the old one sit in the new
default's folders, where a new run refuses them (a different configuration) and the figures would pool them with it.
Migration moves each to the name it gets today (`full/cpu-seed0` to `full-rewards_v1/cpu-seed0`) and records the names
it had in run.json, so that its CSV rows, written under those, still load as its own (`repro.results.FORMER_NAMES`);
the CSVs are not rewritten. The physics needs no migration: a name labels any physics but v1, whatever the preset's
default (`results.run_name`), so moving `cpu` to v2 renamed nothing.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from repro.errors import ReproError
from repro.experiments.runs import ADDED_FIELDS, run_lock, stored_fingerprint
from repro.results import FORMER_NAMES, RUN_FILE, RunKey, RunWriter, parse_run_folder, read_run, run_name, split_physics
from repro.rewards.skills import DEFAULT_REWARDS

_REWARDS_LABEL = re.compile(r"-rewards_[A-Za-z0-9_.]+$")


def todays_key(key: RunKey, meta: Mapping[str, Any]) -> RunKey:
    """The name a run with this run.json gets from today's defaults: `-physics<P>` after the preset when its physics
    is not v1, whatever the preset's default (`results.run_name`), `-rewards_<V>` on the experiment when its skill
    rewards are not `DEFAULT_REWARDS`."""
    fingerprint = stored_fingerprint(meta) or {}
    physics = fingerprint.get("preset.physics", ADDED_FIELDS["preset.physics"])
    rewards = fingerprint.get("reward.rewards", ADDED_FIELDS["reward.rewards"])
    base, *labels = split_physics(key.preset)[0].split("-")
    preset = run_name(base, labels, physics)
    experiment = _REWARDS_LABEL.sub("", key.experiment)
    if rewards != DEFAULT_REWARDS:
        experiment += f"-rewards_{rewards}"
    return RunKey(experiment, preset, key.seed)


def planned_moves(results_dir: str | os.PathLike) -> list[tuple[Path, Path]]:
    """(folder, new folder) for every run under `results_dir` whose name is not today's, in an order that never moves
    onto a folder still to be moved away.

    Raises:
        ReproError: Two runs would get one name, a new name is taken by a run that stays, or the moves form a cycle.
    """
    root = Path(results_dir)
    moves: dict[Path, Path] = {}
    for folder in sorted(p for p in root.glob("*/*-seed*") if (p / RUN_FILE).is_file()):  # no run.json: nothing ran
        key = parse_run_folder(folder)
        new = todays_key(key, read_run(folder))
        if new != key:
            moves[folder] = root / new.folder()
    targets: dict[Path, Path] = {}
    for folder, target in moves.items():
        if target in targets:
            raise ReproError(f"{targets[target]} and {folder} would both be named {target}: move one away by hand")
        if target.exists() and target not in moves:
            raise ReproError(f"{folder} is to be named {target}, which holds another run: move one of them away first")
        targets[target] = folder
    ordered: list[tuple[Path, Path]] = []
    while moves:
        ready = [f for f, t in moves.items() if t not in moves]
        if not ready:
            raise ReproError(f"the renames form a cycle ({', '.join(map(str, moves))}): move one run away by hand")
        ordered += [(f, moves.pop(f)) for f in ready]
    return ordered


def rename_run(folder: Path, target: Path) -> None:
    """Move one run folder to `target` and write its new name into run.json, its former name kept there.

    Raises:
        RunLockedError: A live process holds the run.
        ReproError: `target` exists.
    """
    old, new = parse_run_folder(folder), parse_run_folder(target)
    with run_lock(folder):
        if target.exists():
            raise ReproError(f"cannot rename {folder}: {target} exists")
        meta = read_run(folder)
        target.parent.mkdir(parents=True, exist_ok=True)
        os.rename(folder, target)
    _write_name(target, meta, old, new)


def _write_name(folder: Path, meta: dict[str, Any], old: RunKey, new: RunKey) -> None:
    meta = {**meta, "experiment": new.experiment, "preset": new.preset,
            FORMER_NAMES: [*meta.get(FORMER_NAMES, []), f"{old.experiment}/{old.preset}"]}  # fmt: skip
    config = meta.get("config") or {}
    if isinstance(config.get("experiment"), dict):
        config["experiment"]["name"] = new.experiment
    if isinstance(config.get("preset"), dict):
        config["preset"]["name"] = new.preset
    if isinstance(meta.get("fingerprint"), dict) and "preset.name" in meta["fingerprint"]:
        meta["fingerprint"]["preset.name"] = new.preset
    RunWriter(folder.parent.parent, new.experiment, new.preset, new.seed).write_run(meta)


def migrate(results_dir: str | os.PathLike, dry_run: bool = False) -> list[tuple[Path, Path]]:
    """Rename every run under `results_dir` to today's name (`planned_moves`); returns the moves made (or, with
    `dry_run`, the moves that would be made)."""
    moves = planned_moves(results_dir)
    if not dry_run:
        for folder, target in moves:
            rename_run(folder, target)
    return moves
