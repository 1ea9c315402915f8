"""The session's fixture results folder (see results_fixture.py)."""

from __future__ import annotations

import numpy as np
import pytest
from results_fixture import (
    FIXTURE_DEPLOY_EPISODES,
    FIXTURE_EPISODES,
    FIXTURE_EPOCHS,
    FIXTURE_EXPERIMENTS,
    FIXTURE_ROBOTS,
    fake_run,
)

from repro.results import RunWriter


@pytest.fixture(scope="session")
def results_dir(tmp_path_factory):
    """A results folder with a few training and deployment experiments at the smoke preset."""
    root = tmp_path_factory.mktemp("results")
    rng = np.random.default_rng(20240601)
    for name in FIXTURE_EXPERIMENTS:
        deployed = name.startswith("deploy-")
        episodes = FIXTURE_DEPLOY_EPISODES if deployed else FIXTURE_EPISODES
        fake_run(RunWriter(root, name, "smoke", 0), rng, episodes, FIXTURE_ROBOTS, FIXTURE_EPOCHS,
                 diagnostics=not deployed)  # fmt: skip
    return root
