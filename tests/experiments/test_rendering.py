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
