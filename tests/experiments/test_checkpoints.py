"""A run folder keeps one checkpoint: the newest, resumable while the run lives, the policy alone once finished."""

from __future__ import annotations

import torch

from repro.experiments import checkpoints


def _full_state(value: float) -> dict:
    """The keys rl_games saves (`get_full_state_weights`), with tensors standing in for the real weights."""
    return {"model": {"w": torch.full((3,), value)}, "epoch": 4, "frame": 128, "optimizer": {"state": {}},
            "last_mean_rewards": -1.0, "env_state": None}  # fmt: skip


def test_newest_is_kept_and_finished_runs_keep_their_policy(tmp_path):
    """keep_newest deletes all but the newest; finish rewrites it with the weights alone and deletes rl_games'
    own copies; the weights are untouched."""
    folder, run = tmp_path / "run" / "checkpoints", tmp_path / "run"
    folder.mkdir(parents=True)
    for episode in (1, 2, 3):
        torch.save(_full_state(float(episode)), folder / checkpoints.checkpoint_name(episode))
    nn = run / "rl_games" / "full-smoke-seed0" / "nn"
    nn.mkdir(parents=True)
    torch.save(_full_state(9.0), nn / "last_full-smoke-seed0_ep_8.pth")

    assert [p.name for p in checkpoints.keep_newest(folder)] == ["episode0001.pth", "episode0002.pth"]
    assert "optimizer" in torch.load(folder / "episode0003.pth", weights_only=False)  # resumable until finished
    kept = checkpoints.finish(folder, run)
    assert kept == folder / "episode0003.pth" and checkpoints.checkpoints(folder) == [kept]
    state = torch.load(kept, weights_only=False)
    assert set(state) == {"model"} and torch.equal(state["model"]["w"], torch.full((3,), 3.0))
    assert not list(nn.iterdir()) and not list(folder.glob("partial-*"))
    assert checkpoints.finish(tmp_path / "none", tmp_path) is None
