"""The project's own errors: what a user can cause and fix. The CLI prints their message on one line.

Anything else is a bug and keeps its traceback. `ResultsError` (repro.results) and `WorkerError`
(repro.envs.vector) are user-facing too; the CLI names them explicitly.
"""

from __future__ import annotations

import signal


class ReproError(Exception):
    """A problem the user can fix; `exit_status` is what the CLI returns."""

    exit_status = 1


class UsageError(ReproError):
    """A bad command-line argument or combination of them."""

    exit_status = 2


class RunLockedError(ReproError):
    """Another live process holds the run folder's lock."""


class RunExistsError(ReproError, FileExistsError):
    """An unfinished run is in the folder and `--resume` was not given."""


class ConfigMismatchError(ReproError):
    """`--resume` asked for a configuration other than the one the run was started with."""


class CheckpointError(ReproError):
    """A checkpoint that is missing, truncated or not an rl_games checkpoint."""


class EnvClosedError(ReproError, RuntimeError):
    """An env used after `close()` (or after a worker failure shut every worker down)."""


class RunInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped a run: results are flushed and run.json says `interrupted`."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    @property
    def exit_status(self) -> int:
        return 128 + self.signum  # the shell's convention: 130 for SIGINT, 143 for SIGTERM
