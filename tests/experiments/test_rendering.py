"""`repro render`: a policy from a tiny checkpoint plays headless and leaves a non-blank filmstrip and a GIF."""

import dataclasses

import imageio.v3 as iio
import numpy as np

from repro.experiments.plan import RunPlan
from repro.experiments.presets import SMOKE
from repro.experiments.registry import EXPERIMENTS
from repro.experiments.rendering import render_policy
from repro.experiments.training import train


def test_render_writes_a_filmstrip_and_a_gif(tmp_path):
    """A one-episode smoke checkpoint renders with PyBullet's CPU renderer into images that show something."""
    preset = dataclasses.replace(SMOKE, episodes=1)
    spec = RunPlan(EXPERIMENTS["full"], preset, seed=0, results_dir=tmp_path / "results")
    train(spec, progress=False)
    checkpoint = spec.checkpoint_dir / "episode0001.pth"
    strip, gif = render_policy(checkpoint, EXPERIMENTS["full"], preset, tmp_path / "out", steps=12)
    image = iio.imread(strip)
    assert image.ndim == 3 and image.shape[0] > 100 and image[..., :3].std() > 10  # not a blank canvas
    frames = iio.imread(gif, index=None)
    assert frames.shape[0] >= 3  # the start and one frame every GIF_EVERY steps
    first = frames[0][..., :3].astype(float)
    assert first.std() > 5 and not np.all(first == first[0, 0])


def test_best_of_replays_the_furthest_robot_exactly(tmp_path):
    """A seed fixes a robot's episode: played without and with rendering it passes the same skills at the same
    steps with the same best rewards, so `best_of` can pick unrendered and draw the replay; frames are large."""
    from repro.envs.render import FRAME_SIZE
    from repro.experiments.evaluation import load_policy
    from repro.experiments.rendering import _play

    preset = dataclasses.replace(SMOKE, episodes=1)
    plan = RunPlan(EXPERIMENTS["full"], preset, seed=0, results_dir=tmp_path / "results")
    train(plan, progress=False)
    checkpoint = plan.checkpoint_dir / "episode0001.pth"
    player = load_policy(plan, checkpoint)
    quiet = _play(player, plan, 3, 20, stochastic=True, render=False)
    drawn = _play(player, plan, 3, 20, stochastic=True, render=True)
    assert (quiet.passes, quiet.best) == (drawn.passes, drawn.best) and not quiet.frames
    assert drawn.moments[0][2].shape == (FRAME_SIZE[1], FRAME_SIZE[0], 3)
    strip, gif = render_policy(checkpoint, EXPERIMENTS["full"], preset, tmp_path / "out", steps=12, best_of=2)
    assert strip.is_file() and gif.is_file()
