"""Per-episode checkpoints kept small enough to commit with the results.

While a run lives, its folder keeps only the newest per-episode checkpoint: the whole rl_games state, optimizer
included, which `--resume` needs; older ones are deleted once the newer one is safely renamed into place. When the
run finishes, that checkpoint is rewritten as the policy alone (`POLICY_KEYS`: the network weights with the input and
value normalizers, a third of the size), which is all the deployment tests and `repro render` load, and rl_games'
own final copy (`rl_games/**/nn/last_*.pth`) is deleted.

Checkpoints are written with every tensor on the CPU (`save`) and read onto the learner's device (`load`, torch's
`map_location`), so a run trained on a GPU resumes, forks, deploys and renders on a machine without one, and back.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

PATTERN = "episode*.pth"
POLICY_KEYS = ("model",)  # rl_games' players restore only these (the normalizers are in the model's state dict)


def checkpoint_name(episode: int) -> str:
    """The file of the checkpoint taken when `episode` episodes are done."""
    return f"episode{episode:04d}.pth"


def checkpoints(folder: Path) -> list[Path]:
    """The per-episode checkpoints in `folder`, oldest first."""
    return sorted(Path(folder).glob(PATTERN))


def save(state: dict[str, Any], path: Path) -> Path:
    """Write an rl_games state (`algo.get_full_state_weights()`) to `path` with every tensor moved to the CPU."""
    torch.save(_on_cpu(state), path)
    return Path(path)


def load(path: Path, device: str | torch.device = "cpu") -> dict[str, Any]:
    """An rl_games checkpoint with its tensors on `device`, wherever they were when it was saved."""
    return torch.load(path, map_location=device, weights_only=False)


def _on_cpu(value: Any) -> Any:
    if isinstance(value, torch.Tensor):
        return value.cpu()  # the tensor itself when it is on the CPU already
    if isinstance(value, dict):
        return {k: _on_cpu(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_on_cpu(v) for v in value)
    return value


def keep_newest(folder: Path) -> list[Path]:
    """Delete every per-episode checkpoint in `folder` but the newest; returns the deleted files."""
    older = checkpoints(folder)[:-1]
    for path in older:
        path.unlink()
    return older


def policy_only(path: Path) -> Path:
    """Rewrite the checkpoint at `path` with only `POLICY_KEYS` (written aside, then renamed into place)."""
    state = load(path)
    aside = path.with_name(f"partial-{path.name}")
    save({key: state[key] for key in POLICY_KEYS}, aside)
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
