"""Per-episode checkpoints kept small enough to commit with the results.

While a run lives, its folder keeps only the newest per-episode checkpoint: the whole rl_games state, optimizer
included, which `--resume` needs; older ones are deleted once the newer one is safely renamed into place. When the
run finishes, that checkpoint is rewritten as the policy alone (`POLICY_KEYS`: the network weights with the input and
value normalizers, a third of the size), which is all the deployment tests and `repro render` load, and rl_games'
own final copy (`rl_games/**/nn/last_*.pth`) is deleted.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

PATTERN = "episode*.pth"
POLICY_KEYS = ("model",)  # rl_games' players restore only these (the normalizers are in the model's state dict)


def checkpoint_name(episode: int) -> str:
    """The file of the checkpoint taken when `episode` episodes are done."""
    return f"episode{episode:04d}.pth"


def checkpoints(folder: Path) -> list[Path]:
    """The per-episode checkpoints in `folder`, oldest first."""
    return sorted(Path(folder).glob(PATTERN))


def keep_newest(folder: Path) -> list[Path]:
    """Delete every per-episode checkpoint in `folder` but the newest; returns the deleted files."""
    older = checkpoints(folder)[:-1]
    for path in older:
        path.unlink()
    return older


def policy_only(path: Path) -> Path:
    """Rewrite the checkpoint at `path` with only `POLICY_KEYS` (written aside, then renamed into place)."""
    state = torch.load(path, map_location="cpu", weights_only=False)
    aside = path.with_name(f"partial-{path.name}")
    torch.save({key: state[key] for key in POLICY_KEYS}, aside)
    os.replace(aside, path)
    return path


def drop_rl_games_copies(run_folder: Path) -> list[Path]:
    """Delete rl_games' own checkpoint files under `run_folder/rl_games` (ours are the per-episode ones)."""
    copies = sorted((Path(run_folder) / "rl_games").glob("**/nn/*.pth"))
    for path in copies:
        path.unlink()
    return copies


def finish(folder: Path, run_folder: Path) -> Path | None:
    """A finished run's checkpoints: the newest as its policy alone, nothing else. Returns it (None if none)."""
    keep_newest(folder)
    drop_rl_games_copies(run_folder)
    found = checkpoints(folder)
    return policy_only(found[-1]) if found else None
