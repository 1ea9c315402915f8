"""Run-folder safety: one process per run folder, honest resume, clean stops on SIGINT/SIGTERM, quiet rl_games.

Used by `training.train` and by the CLI around deployment tests. Import-light: no simulator, no torch.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import os
import signal
import sys
import threading
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from repro.errors import ConfigMismatchError, ReproError, RunExistsError, RunInterrupted, RunLockedError
from repro.results import UNLABELLED_PHYSICS
from repro.rewards.structures import get_structure

LOCK_FILE = ".lock"
LOG_DIR = "rl_games"  # rl_games' own folder in the run folder (kept out of git)
LOG_FILE = "output.log"  # rl_games' prints and the workers' standard output
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
# Fields that say where and how fast a run is computed, not what it computes: they may change on resume.
RUNTIME_FIELDS = ("preset.name", "preset.num_workers")
# Fields added after runs were recorded, each with the value that keeps the old behaviour: a run.json without the
# field matches a request at that value (and only at it), so a new option leaves earlier runs resumable.
ADDED_FIELDS: dict[str, Any] = {
    "preset.root_height": False, "env.root_height": False, "reward.rewards": "v1", "reward.gate": "paper",
    "reward.root_weight": 1.0, "preset.physics": UNLABELLED_PHYSICS, "env.simulation.limit_margin": 0.0,
    "env.simulation.end_stop": False,
}  # fmt: skip
CODE_PREFIX = "code."
# A default that can move between campaigns, which `repro migrate` (repro.experiments.migration) puts in run names.
MOVED_DEFAULTS = ("reward.rewards:",)


# --- the lock ---------------------------------------------------------------------------------------------------


@dataclasses.dataclass
class RunLock:
    """An exclusive lock on a run folder, held while the process lives (flock: the kernel drops it at exit)."""

    path: Path
    fd: int
    previous_owner: int | None  # the PID in a stale lock file: a process that died holding the run


def _read_pid(fd: int) -> int | None:
    os.lseek(fd, 0, os.SEEK_SET)
    text = os.read(fd, 64).decode(errors="replace").strip()
    return int(text) if text.isdigit() else None


@contextlib.contextmanager
def run_lock(folder: Path) -> Iterator[RunLock]:
    """Hold `folder/.lock` (created with the owner's PID) for the block; refuse if a live process holds it.

    Raises:
        RunLockedError: Another process holds the lock (the message names its PID).
        ReproError: The folder cannot be created or written (a file in the way, no permission).
    """
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ReproError(f"cannot create the run folder {folder}: {error.strerror or error}") from None
    path = folder / LOCK_FILE
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as error:
            raise ReproError(f"cannot write in the run folder {folder}: {error.strerror or error}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = _read_pid(fd)
            os.close(fd)
            who = f"process {owner}" if owner else "another process"
            raise RunLockedError(
                f"{folder} is being run by {who} right now; wait for it to end or stop it"
                + (f" (kill {owner})" if owner else "")
            ) from None
        try:  # the previous owner may have removed the file between our open and our lock: lock the new one
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    lock = RunLock(path, fd, _read_pid(fd))
    os.ftruncate(fd, 0)
    os.lseek(fd, 0, os.SEEK_SET)
    os.write(fd, f"{os.getpid()}\n".encode())
    try:
        yield lock
    finally:
        with contextlib.suppress(OSError):
            os.unlink(path)  # unlink before unlocking: a waiter that opened this inode retries on the new file
        os.close(fd)


# --- stopping on signals ----------------------------------------------------------------------------------------


class StopSignals:
    """SIGINT and SIGTERM become `RunInterrupted` in the main thread, once; later ones wait for the clean-up.

    With `shield_children`, the main thread blocks both signals (a helper thread receives them for the process),
    so worker processes it starts begin life with them blocked: a Ctrl-C to the whole process group while a worker
    is still importing cannot print a traceback there. Workers ignore them and are closed by this process.
    """

    def __init__(self, shield_children: bool = True):
        self.shield_children = shield_children
        self.received: int | None = None
        self.active = False
        self._previous: dict[int, Any] = {}
        self._wake = threading.Event()
        self._helper: threading.Thread | None = None

    def _handle(self, signum, frame) -> None:
        first = self.received is None
        self.received = self.received or signum
        if first and self.active:
            raise RunInterrupted(signum)

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is not threading.main_thread():
            return self  # signal handlers can only be set from the main thread
        self._previous = {s: signal.signal(s, self._handle) for s in STOP_SIGNALS}
        self.active = True
        if self.shield_children:
            self._helper = threading.Thread(target=self._wake.wait, name="repro-signals", daemon=True)
            self._helper.start()  # started before the block: it keeps the signals unblocked
            signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        return self

    def __exit__(self, *exc) -> None:
        if not self._previous:
            return
        self.active = False  # a signal pending from here on is only recorded
        if self._helper is not None:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
            self._wake.set()
            self._helper.join(1.0)
        for s, handler in self._previous.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)  # None: set outside Python
        self._previous = {}


# --- rl_games' output -------------------------------------------------------------------------------------------


def log_path(run_folder: Path) -> Path:
    return Path(run_folder) / LOG_DIR / LOG_FILE


@contextlib.contextmanager
def quiet_output(log: Path) -> Iterator[Path]:
    """Send what rl_games, PyBullet and the workers print to `log` for the block; Python's stderr stays the user's.

    rl_games prints its configuration, "MAX EPOCHS NUM!" and every checkpoint it saves (Python's stdout); PyBullet
    prints its build time in every process that loads it (file descriptor 2, which workers inherit). File
    descriptors 1 and 2 point at the log; `sys.stderr` (the progress line, warnings) keeps the original stream.
    """
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "a", encoding="utf-8") as handle, contextlib.ExitStack() as restore:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(AttributeError, ValueError, OSError):
                stream.flush()
        for fd in (1, 2):
            try:
                saved = os.dup(fd)
            except OSError:  # no such descriptor at all
                continue
            restore.callback(_restore_fd, fd, saved)
            if fd == 2 and _is_fd(sys.stderr, 2):
                user = open(os.dup(saved), "w", encoding="utf-8", errors="replace", buffering=1)
                restore.callback(user.close)
                restore.enter_context(contextlib.redirect_stderr(user))
            os.dup2(handle.fileno(), fd)
        restore.callback(_flush_c_streams)
        restore.callback(handle.flush)
        try:
            with contextlib.redirect_stdout(handle):
                yield log
        except BaseException as error:
            handle.write(f"\n{type(error).__name__}: {error}\n")  # the whole message (a worker's traceback)
            with contextlib.suppress(AttributeError):
                error.repro_log = log
            raise


def _is_fd(stream, fd: int) -> bool:
    try:
        return stream.fileno() == fd
    except (AttributeError, ValueError, OSError):
        return False


def _restore_fd(fd: int, saved: int) -> None:
    os.dup2(saved, fd)
    os.close(saved)


def _flush_c_streams() -> None:
    """C's buffered stdout would otherwise reach the terminal at exit, after the descriptors are restored."""
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).fflush(None)


# --- what a resumed run must share with its start ---------------------------------------------------------------


def _flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, Mapping):
        for key, item in value.items():
            _flatten(f"{prefix}.{key}", item, out)
    else:
        out[prefix] = list(value) if isinstance(value, tuple) else value


def _jsonable(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and value != value:
        return "nan"
    if isinstance(value, float) and value in (float("inf"), float("-inf")):
        return str(value)
    if isinstance(value, Path):
        return str(value)
    return value


def _reward_fields(reward: Any) -> dict[str, Any]:
    """A reward structure as named fields: its name, roots, skill rewards' version, gate, root weight and every
    edge's passing score (an older run.json's structure, without a version, gate or root weight, has v1's, the
    paper's and 1)."""
    if isinstance(reward, str):
        try:
            reward = get_structure(reward)
        except ValueError:
            return {"reward.name": reward}
    if isinstance(reward, Mapping):  # as stored in a run.json
        roots, edges, name = reward.get("roots", []), reward.get("edges", []), reward.get("name")
        edges = [(e["parent"], e["child"], e["passing_score"]) for e in edges]
        rewards = reward.get("rewards", ADDED_FIELDS["reward.rewards"])
        gate = reward.get("gate", ADDED_FIELDS["reward.gate"])
        root_weight = reward.get("root_weight", ADDED_FIELDS["reward.root_weight"])
    elif hasattr(reward, "edges"):
        roots, name, rewards, gate = reward.roots, reward.name, reward.rewards, reward.gate
        root_weight = reward.root_weight
        edges = [(e.parent, e.child, e.passing_score) for e in reward.edges]
    else:
        return {"reward.name": getattr(reward, "__name__", repr(reward))}
    fields = {"reward.name": name, "reward.roots": sorted(roots), "reward.rewards": rewards, "reward.gate": gate,
              "reward.root_weight": float(root_weight)}  # fmt: skip
    fields.update({f"reward.edges.{parent}->{child}": float(score) for parent, child, score in edges})
    return fields


def fingerprint(preset: Any, experiment: Any, env: Any, passing_scores: Mapping[str, float],
                code: Mapping[str, Any]) -> dict[str, Any]:  # fmt: skip
    """Everything that decides what a run computes, as flat dotted names -> JSON values (stored in run.json).

    Preset fields, the experiment's switches, the environment (simulation and robot model included), the reward
    structure with every passing score, and the code version.
    """
    out: dict[str, Any] = {}
    _flatten("preset", _jsonable(preset), out)
    switches = {k: v for k, v in _jsonable(experiment).items() if k not in ("name", "summary", "tags", "reward")}
    _flatten("experiment", switches, out)
    _flatten("env", _jsonable(env), out)
    out.update(_reward_fields(experiment.reward))
    _flatten("passing_scores", {k: float(v) for k, v in passing_scores.items()}, out)
    _flatten("code", dict(code), out)
    return out


def stored_fingerprint(meta: Mapping[str, Any]) -> dict[str, Any] | None:
    """The fingerprint a run.json holds, or what can be read from an older run.json's config (None: nothing)."""
    if isinstance(meta.get("fingerprint"), Mapping):
        return dict(meta["fingerprint"])
    config = meta.get("config")
    if not isinstance(config, Mapping) or not isinstance(config.get("preset"), Mapping):
        return None
    out: dict[str, Any] = {}
    _flatten("preset", config["preset"], out)
    experiment = config.get("experiment") or {}
    switches = {k: v for k, v in experiment.items() if k not in ("name", "summary", "tags", "reward")}
    _flatten("experiment", switches, out)
    env = (config.get("rl_games") or {}).get("config", {}).get("env_config", {}).get("env_config")
    if isinstance(env, Mapping):
        _flatten("env", env, out)
    if "reward" in experiment:
        out.update(_reward_fields(experiment["reward"]))
    out["code.git_commit"] = meta.get("git_commit")
    out["code.repro"] = (meta.get("versions") or {}).get("repro")
    return out


def differences(stored: Mapping[str, Any], requested: Mapping[str, Any], legacy: bool = False) -> list[str]:
    """'name: run has X, asked Y' for every field that differs (runtime-only fields ignored)."""
    names = set(stored) if legacy else set(stored) | set(requested)
    found = []
    for name in sorted(names - set(RUNTIME_FIELDS)):
        old, new = stored.get(name, ADDED_FIELDS.get(name, "absent")), requested.get(name, "absent")
        if old != new:
            found.append(f"{name}: run has {old!r}, asked {new!r}")
    return found


def check_same_config(meta: Mapping[str, Any], requested: Mapping[str, Any], folder: Path, resuming: bool,
                      allow_code_change: bool = False) -> list[str]:  # fmt: skip
    """Refuse a resume (or a finished run's reuse) whose configuration differs from the run's.

    Code-version differences are refused on resume unless `allow_code_change`; a finished run is only returned,
    so they do not matter there. Returns the code differences that were let through.

    Raises:
        ConfigMismatchError: Naming every differing field.
    """
    stored = stored_fingerprint(meta)
    if stored is None:
        return []
    found = differences(stored, requested, legacy="fingerprint" not in meta)
    code = [d for d in found if d.startswith(CODE_PREFIX)]
    blocking = [d for d in found if not d.startswith(CODE_PREFIX)]
    if resuming and not allow_code_change:
        blocking += code
    if blocking:
        what = "was started" if resuming else "finished"
        hint = ("use the same settings, another --results folder, or remove the folder to start over"
                + ("; --allow-code-change resumes across code versions" if code and resuming else "")
                + ("; a run made before that default changed gets its own name from `repro migrate`"
                   if any(d.startswith(MOVED_DEFAULTS) for d in blocking) else ""))  # fmt: skip
        raise ConfigMismatchError(f"{folder} {what} with a different configuration ({'; '.join(blocking)}): {hint}")
    return code


def refuse_unfinished(folder: Path, meta: Mapping[str, Any], lock: RunLock, checkpoint: int | None) -> None:
    """An unfinished run and no --resume: say what is there and that --resume continues it.

    `checkpoint` is the episode the last checkpoint starts (None: no checkpoint yet).
    """
    total = meta.get("episodes")
    of = f" of {total}" if isinstance(total, int) else ""
    progress = f", checkpoint at episode {checkpoint}{of}" if checkpoint else ", no checkpoint yet"
    owner = f"; its process {lock.previous_owner} is gone" if lock.previous_owner else ""
    raise RunExistsError(
        f"{folder} holds an unfinished run (status {meta.get('status')}{progress}{owner}): pass --resume to "
        "continue it, or remove the folder to start over"
    )


@contextlib.contextmanager
def guarded(writer: Any, stop: StopSignals) -> Iterator[None]:
    """Mark run.json `interrupted` when a stop signal ended the block (whatever exception surfaced first).

    A SIGTERM to the whole process group also reaches the workers, so the parent may first see a worker gone;
    the signal is still the cause.
    """
    try:
        yield
    except BaseException as error:
        if stop.received is None:
            raise
        name = signal.Signals(stop.received).name
        with contextlib.suppress(Exception):
            if writer.run_path.exists():
                writer.update_run(status="interrupted", stopped_by=name)
        if isinstance(error, RunInterrupted):
            raise
        raise RunInterrupted(stop.received) from error
