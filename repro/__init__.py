"""The iCub, from rolling over to walking, on a CPU.

`import repro` registers the gymnasium env `repro/ICubDevelop-v0` (as gymnasium env packages do), lazily: nothing
heavy is imported here (no gymnasium, PyBullet or torch); the id is registered as soon as gymnasium is imported,
before or after this package, and the simulator loads only at `gym.make`.

    import gymnasium as gym
    import repro

    env = gym.make("repro/ICubDevelop-v0")
"""

from __future__ import annotations

import sys

ENV_ID = "repro/ICubDevelop-v0"
ENTRY_POINT = "repro.envs.icub_env:ICubDevelopEnv"


def register_env() -> None:
    """Register `repro/ICubDevelop-v0` with gymnasium (idempotent; imports gymnasium, not the simulator)."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(ENV_ID, entry_point=ENTRY_POINT)


class _RegisterAfterImport:
    """A meta-path finder and loader: finds `gymnasium` as the other finders do, registers the env once it ran."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)  # one use; also lets the real finders answer below
        spec = None
        for finder in sys.meta_path:
            spec = finder.find_spec(name, path, target) if hasattr(finder, "find_spec") else None
            if spec is not None:
                break
        if spec is None or spec.loader is None:
            return spec
        self._loader = spec.loader
        spec.loader = self
        return spec

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module):
        module.__loader__ = module.__spec__.loader = self._loader
        self._loader.exec_module(module)
        register_env()


if "gymnasium" in sys.modules:
    register_env()
elif not any(isinstance(finder, _RegisterAfterImport) for finder in sys.meta_path):
    sys.meta_path.insert(0, _RegisterAfterImport())
