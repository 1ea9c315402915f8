"""rl_games, imported in one place, without compiling the test network it ships.

`rl_games.envs.test_network` decorates a method with `torch.compile` when imported, which loads torch's inductor
compiler: half of rl_games' import time (5 s of each run's start on this project's loaded 2-core machines). This
project never compiles (`torch_compile: False`), so `torch.compile` passes its argument through while rl_games is
imported, and only that network, which nothing here uses, is left uncompiled.
"""

from __future__ import annotations

import torch

_compile = torch.compile
torch.compile = lambda model=None, **_: model if model is not None else (lambda m: m)
try:
    from rl_games.common import env_configurations, vecenv
    from rl_games.common.algo_observer import AlgoObserver
    from rl_games.common.diagnostics import DefaultDiagnostics, PpoDiagnostics
    from rl_games.common.ivecenv import IVecEnv
    from rl_games.torch_runner import Runner
finally:
    torch.compile = _compile

__all__ = ["AlgoObserver", "DefaultDiagnostics", "IVecEnv", "PpoDiagnostics", "Runner", "env_configurations",
           "vecenv"]  # fmt: skip
