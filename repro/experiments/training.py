"""Training through rl_games: the params tree from a run plan, the training loop's observer, checkpoints, run.json.

rl_games itself is reached here and in `repro.experiments.rlgames_adapter` (the env it steps), imported through
`repro.experiments.rlgames_lib`; evaluation plays its checkpoints with the same params tree.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import platform
import random
import shutil
import subprocess
import threading
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch

from repro.errors import ReproError
from repro.experiments import checkpoints, runs
from repro.experiments.device import CPU, LearnerDevice, check_device, rl_games_config
from repro.experiments.plan import RunPlan
from repro.experiments.recording import DiagnosticsRecorder, EpisodeRecorder
from repro.experiments.rlgames_adapter import ENV_NAME  # importing it registers the env with rl_games
from repro.experiments.rlgames_lib import AlgoObserver, Runner
from repro.machine import cpu
from repro.results import DIAGNOSTICS_FILE, EPISODES_FILE, EPOCHS_FILE, RunWriter, load_run_folder
from repro.rewards.skills import PASSING_SCORES

SUMMARY_CLOSE_SECONDS = 10.0  # TensorBoard's last summaries are flushed well within this
PROGRESS_WARMUP_EPOCHS = 3  # the first epochs include start-up: no rate or time left before they are done
VERSIONED_PACKAGES = ("repro", "torch", "rl-games", "pybullet", "gymnasium", "numpy", "pandas", "icub-models", "ray")


def episode_seed(seed: int, episode: int) -> int:
    """The learner's RNG seed at the start of `episode`: a resumed run restarts from exactly this state."""
    return int(np.random.SeedSequence([seed, episode]).generate_state(1)[0])


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def rl_games_params(plan: RunPlan, start_episode: int = 0, device: LearnerDevice = CPU) -> dict[str, Any]:
    """The rl_games params tree for a run, built from its plan (no YAML copies per ablation), its learner on `device`
    (`repro.experiments.device.check_device`; the robots always run on CPU workers)."""
    preset, ppo = plan.preset, plan.preset.ppo
    name = plan.name
    return {
        "seed": plan.seed,
        "algo": {"name": "a2c_continuous"},
        "model": {"name": "continuous_a2c_logstd"},
        "network": {
            "name": "actor_critic",
            "separate": False,
            "space": {
                "continuous": {
                    "mu_activation": "None",
                    "sigma_activation": "None",
                    "mu_init": {"name": "default"},
                    "sigma_init": {"name": "const_initializer", "val": ppo.sigma_init},
                    "fixed_sigma": ppo.fixed_sigma,
                }
            },
            "mlp": {
                "units": list(preset.units),
                "activation": preset.activation,
                "d2rl": False,
                "initializer": {"name": "default"},
                "regularizer": {"name": "None"},
            },
        },
        "config": {
            "name": name,
            "full_experiment_name": name,
            "train_dir": str(plan.path / runs.LOG_DIR),  # rl_games' own TensorBoard summaries live here
            "env_name": ENV_NAME,
            # rl_games adds "seed" (= the plan's); the env hands rl_games its observations on the learner's device
            "env_config": {"plan": plan, "start_episode": start_episode, "device": device.name},
            **rl_games_config(device),  # device, device_name, torch_compile off, mixed_precision where it can
            "multi_gpu": False,
            "ppo": True,
            "normalize_input": ppo.normalize_input,
            "normalize_value": ppo.normalize_value,
            "value_bootstrap": ppo.value_bootstrap,
            "normalize_advantage": ppo.normalize_advantage,
            "num_actors": plan.num_robots,  # rl_games' name for the robot count
            "reward_shaper": {"scale_value": ppo.reward_scale},
            "gamma": preset.gamma,
            "tau": ppo.tau,
            # An experiment without updates (untrained) runs the same rollouts and update code with a zero rate.
            "learning_rate": preset.learning_rate if plan.experiment.updates else 0.0,
            "lr_schedule": ppo.lr_schedule if plan.experiment.updates else None,
            "kl_threshold": ppo.kl_threshold,
            "score_to_win": float("inf"),  # HumanoidPPO stops at 20000; a developmental run always runs its episodes
            "max_epochs": plan.max_epochs,
            "save_best_after": plan.max_epochs + 1,  # checkpoints are ours, one per episode
            "save_frequency": 0,
            "print_stats": False,
            "grad_norm": ppo.grad_norm,
            "entropy_coef": ppo.entropy_coef,
            "truncate_grads": ppo.truncate_grads,
            "e_clip": ppo.e_clip,
            "horizon_length": preset.horizon_length,
            "minibatch_size": preset.minibatch_size,
            "mini_epochs": ppo.mini_epochs,
            "critic_coef": ppo.critic_coef,
            "clip_value": ppo.clip_value,
            "seq_length": ppo.seq_length,
            "bounds_loss_coef": ppo.bounds_loss_coef,
        },
    }


def jsonable(value: Any) -> Any:
    """Dataclasses and paths as plain JSON values (for run.json)."""
    if dataclasses.is_dataclass(value):
        return {k: jsonable(v) for k, v in dataclasses.asdict(value).items()}
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and not np.isfinite(value):
        return str(value)
    return value


def git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).parent)  # fmt: skip
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def versions() -> dict[str, str | None]:
    found = {}
    for package in VERSIONED_PACKAGES:
        try:
            found[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            found[package] = None
    return found


def machine() -> dict[str, Any]:
    here = cpu()  # also where /proc/cpuinfo is missing (macOS, Windows)
    return {"node": platform.node(), "processor": platform.machine(), "cpu": here.name, "vendor": here.vendor,
            "cpus": os.cpu_count(),
            "python": platform.python_version(), "system": platform.platform()}  # fmt: skip


def run_metadata(plan: RunPlan, params: dict, status: str, **extra) -> dict[str, Any]:
    return {
        "experiment": plan.experiment.name,
        "preset": plan.preset.name,
        "seed": plan.seed,
        "status": status,
        "num_robots": plan.num_robots,
        "robot": plan.robot,
        "episodes": plan.episodes,
        "config": jsonable({"experiment": plan.experiment, "preset": plan.preset, "rl_games": params}),
        "git_commit": git_commit(),
        "versions": versions(),
        "machine": machine(),
        "wall_time": None,
        "steps_per_second": None,
        **extra,
    }


def latest_checkpoint(plan: RunPlan) -> tuple[int, Path] | None:
    """(episode to start at, checkpoint file) of the newest per-episode checkpoint of a run, if any."""
    found = checkpoints.checkpoints(plan.checkpoint_dir)
    if not found:
        return None
    return int(found[-1].stem.removeprefix("episode")), found[-1]


def restore(algo, checkpoint: Path) -> None:
    """rl_games' `restore` of a training checkpoint, onto the learner's device wherever the checkpoint was saved."""
    algo.set_full_state_weights(checkpoints.load(checkpoint, algo.ppo_device), set_epoch=True)


@contextlib.contextmanager
def rollout_threads():
    """One torch thread in this process while the workers step the robots (a deployment test, all rollout); torch's
    own count again after. See `LearnerThreads`."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


class LearnerThreads(AlgoObserver):
    """Torch threads in the learner's process: one while the workers step the robots, all of them for the update.

    During a rollout the parent's forward passes are small, and its OpenMP threads compete with the workers for the
    cores: with other work on the cores, rollouts ran 1.2x faster with one thread; alone on a 2-core VM the
    difference was within its noise (docs/speed.md). During the update the workers wait. Results do not change: the
    paper network's forward and gradients are bit-equal at 1 and 2 threads, and the golden CSVs match either way.
    `split=False` keeps torch's own thread count throughout (the bench's first-campaign row).
    """

    def __init__(self, split: bool = True):
        super().__init__()
        self.split = split
        self.update_threads = torch.get_num_threads()

    def after_init(self, algo):
        self.rollout_threads()

    def after_steps(self):  # the rollout is done and its dataset prepared: the update follows
        if self.split:
            torch.set_num_threads(self.update_threads)

    def after_print_stats(self, frame, epoch_num, total_time):  # the epoch is done: the next rollout follows
        self.rollout_threads()

    def rollout_threads(self) -> None:
        if self.split:
            torch.set_num_threads(1)

    def restore_threads(self) -> None:
        torch.set_num_threads(self.update_threads)


class TrainingObserver(LearnerThreads):
    """Feeds rl_games' per-step infos to the recorder; checkpoints and reseeds at every episode boundary.

    A resumed run's checkpoint is restored here (`restore`), not by rl_games' runner, whose `torch.load` has no
    `map_location`: a checkpoint saved on a GPU would not load on a CPU.
    """

    def __init__(self, plan: RunPlan, recorder: EpisodeRecorder, start_episode: int, checkpoint: Path | None = None,
                 wall_time_before: float = 0.0):  # fmt: skip
        super().__init__()
        self.plan = plan
        self.recorder = recorder
        self.start_episode = start_episode
        self.checkpoint = checkpoint
        self.wall_time_before = wall_time_before  # the seconds behind the checkpoint resumed from
        self.started = time.perf_counter()
        self.ended_in_epoch: int | None = None
        self.resumed = start_episode > 0
        self.algo = None
        self.diagnostics = DiagnosticsRecorder.for_plan(plan, start_episode)

    def after_init(self, algo):
        super().after_init(algo)
        self.algo = algo
        self.diagnostics.attach(algo)
        if not self.plan.experiment.updates:
            freeze_normalizers(algo.model)
        if self.checkpoint is not None:
            restore(algo, self.checkpoint)
        seed_everything(episode_seed(self.plan.seed, self.start_episode))  # last RNG use before the first rollout

    def process_infos(self, infos, done_indices):
        if self.resumed:  # rl_games restores the optimizer (and its lr) but starts its own lr variable afresh
            self.algo.last_lr = self.algo.optimizer.param_groups[0]["lr"]
            # It restores its epoch count too, but a resumed run starts its episode at an epoch's start where the
            # first run's episodes began mid-epoch: count the epochs left from here, or the last episode is cut.
            left = self.plan.epochs_of(self.plan.episodes - self.start_episode)
            self.algo.max_epochs = self.algo.epoch_num - 1 + left  # epoch_num already counts the current epoch
            self.resumed = False
        skills = {k: _numpy(v) for k, v in infos["skill_rewards"].items()}
        terms = {k: _numpy(v) for k, v in infos["reward_terms"].items()}
        ended = self.recorder.record(skills, terms, int(infos["episode_window"]), int(infos["window_step"]))
        if ended is not None:
            self.ended_in_epoch = ended

    def after_print_stats(self, frame, epoch_num, total_time):
        super().after_print_stats(frame, epoch_num, total_time)
        self.diagnostics.epoch_done(self.algo, epoch_num)
        writer = getattr(self.algo, "writer", None)
        if writer is not None:
            for skill, best in zip(self.recorder.skills, self.recorder.best, strict=True):
                writer.add_scalar(f"skills/{skill}_best", best, frame)
        if self.ended_in_epoch is None:
            return
        next_episode = self.ended_in_epoch + 1
        self.ended_in_epoch = None
        self.plan.checkpoint_dir.mkdir(parents=True, exist_ok=True)
        # Written aside, then renamed: a kill never leaves a half-written checkpoint where --resume looks.
        name = checkpoints.checkpoint_name(next_episode)
        partial = self.plan.checkpoint_dir / f"partial-{name}"
        checkpoints.save(self.algo.get_full_state_weights(), partial)  # rl_games' `save`, on the CPU
        os.replace(partial, self.plan.checkpoint_dir / name)
        checkpoints.keep_newest(self.plan.checkpoint_dir)  # the newest resumes; older ones only cost space
        rate = self.recorder.progress.steps_per_second
        self.plan.writer.update_run(episodes_done=next_episode, steps_per_second=rate, wall_time=self.wall_time())
        seed_everything(episode_seed(self.plan.seed, next_episode))

    def wall_time(self) -> float:
        """Seconds of training behind the rows so far, over every session the run took (a killed session's time
        after its last checkpoint is not: a resume plays those steps again)."""
        return self.wall_time_before + time.perf_counter() - self.started


def freeze_normalizers(model: torch.nn.Module) -> None:
    """Keep the input and value normalizers at their initial statistics (they update whenever in train mode)."""
    for module in model.modules():  # rl_games' RunningMeanStd, TorchScript-compiled: found by its buffers
        if {"running_mean", "running_var", "count"} <= {name for name, _ in module.named_buffers(recurse=False)}:
            module.eval()
            module.train = lambda mode=True, module=module: module  # rl_games switches modes every epoch


def _numpy(value) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        return value.detach().cpu().numpy()
    return np.asarray(value)


def run_fingerprint(plan: RunPlan) -> dict[str, Any]:
    """What decides the rows a run writes (see `runs.fingerprint`); stored in run.json, compared on resume.

    The structure's own passing scores are among its `reward.edges.*` fields; `passing_scores` records the skills'
    defaults (`PASSING_SCORES`), as every run.json written so far does.
    """
    code = {"git_commit": git_commit(), "repro": versions()["repro"]}
    return runs.fingerprint(plan.preset, plan.experiment, plan.env, PASSING_SCORES, code)


def train(plan: RunPlan, resume: bool = False, progress: bool = True, allow_code_change: bool = False,
          fork_from: Path | None = None, device: str | LearnerDevice = CPU) -> dict[str, Any]:  # fmt: skip
    """Train one experiment at one preset; returns the final run metadata.

    `device` is the learner's (`cpu`, `cuda`, `cuda:N`; checked before anything is written, see `check_device`),
    recorded in run.json's `device`; the robots run on CPU workers whatever it is. A run may resume on another device
    (its checkpoints load on either): run.json's `device_history` then says from which episode each one trained.

    `fork_from`, an unfinished run's folder, starts a new run from that run's newest checkpoint (see `fork`); once
    the fork exists it is continued like any run, with `resume=True`.

    A finished run is not retrained. An unfinished one needs `resume=True`: it restarts from the last per-episode
    checkpoint after dropping the rows of the episodes that follow it, so no row is lost or written twice.

    The run folder is locked while this runs (a second process is refused, naming this one's PID). Resuming, or
    asking again for a finished run, with another configuration is refused naming each differing field;
    `allow_code_change` lets a resume cross code versions (recorded in run.json's `code_history`). SIGINT and
    SIGTERM stop the run between two steps: run.json says `interrupted` and `RunInterrupted` is raised.
    rl_games' output goes to `<run>/rl_games/output.log`.
    """
    if plan.experiment.is_deployment:
        raise ReproError(f"{plan.experiment.name!r} is a deployment experiment: evaluate it, do not train it")
    device = check_device(device) if isinstance(device, str) else device
    requested = run_fingerprint(plan)
    with runs.run_lock(plan.path) as lock:
        writer = plan.writer
        start_episode, checkpoint = 0, None
        extra = {"fingerprint": requested, "device": device.name, **({"gpu": device.gpu} if device.gpu else {})}
        if fork_from is not None and Path(fork_from).resolve() == plan.path.resolve():
            raise ReproError(f"a fork needs its own run folder, and {plan.path} is its parent's: change a setting "
                             "(--set, --reward-graph, --episodes) or continue the parent with --resume")  # fmt: skip
        if fork_from is not None and not writer.run_path.exists():
            fork(plan, Path(fork_from), requested)
            resume = True
        if writer.run_path.exists():
            meta = writer.read_run()
            if meta.get("forked_from"):
                extra["forked_from"] = meta["forked_from"]
            if meta["status"] == "finished":
                runs.check_same_config(meta, requested, writer.path, resuming=False)
                return meta
            found = latest_checkpoint(plan)
            if not resume:
                runs.refuse_unfinished(writer.path, meta, lock, found[0] if found else None)
            crossed = runs.check_same_config(meta, requested, writer.path, True, allow_code_change)
            if found is not None:
                start_episode, checkpoint = found
                extra["wall_time"] = meta.get("wall_time")  # as of that checkpoint: the resume adds its own
            history = list(meta.get("code_history") or []) + ([{"from_episode": start_episode, "changes": crossed}]
                                                               if crossed else [])  # fmt: skip
            if history:
                extra["code_history"] = history
            devices = meta.get("device_history") or [{"from_episode": 0, "device": meta.get("device", CPU.name)}]
            if devices[-1]["device"] != device.name:
                devices = [*devices, {"from_episode": start_episode, "device": device.name}]
            if len(devices) > 1:
                extra["device_history"] = devices
        with runs.StopSignals(shield_children=plan.backend == "process") as stop, \
                runs.quiet_output(runs.log_path(writer.path)), runs.guarded(writer, stop):  # fmt: skip
            return _train_from(plan, start_episode, checkpoint, progress, extra, device)


def fork(plan: RunPlan, parent: Path, fingerprint: dict[str, Any]) -> int:
    """Make `plan`'s run a fork of the unfinished run in `parent`, to try a change from an already trained policy.

    The parent's rows before its newest checkpoint are copied under this run's experiment, preset and seed (with the
    parent's passes: they were judged by its passing scores), and that checkpoint (optimizer included) becomes this
    run's; run.json records `forked_from`. Training then continues from it with this plan's settings (its reward
    structure, learning-rate schedule, ...), so the fork and the parent's own continuation are an A/B from the same
    policy. A restored policy keeps its learnt action noise, so a fork with another `ppo.sigma_init` restarts the
    noise at that log standard deviation (recorded as `forked_from.sigma_reset`). Returns the episode the fork
    continues from.

    Raises:
        ReproError: `parent` holds no run or no resumable checkpoint (a finished run keeps only its policy), or
            trains another number of robots or robot model.
    """
    if not (parent / "run.json").is_file():
        raise ReproError(f"--fork-from {parent}: no run.json there; give a run folder such as results/full/cpu-seed0")
    _, meta, tables, _ = load_run_folder(parent)  # validated; a killed parent's unfinished last line left out
    for field, ours in (("num_robots", plan.num_robots), ("robot", plan.robot)):
        if meta.get(field) != ours:
            raise ReproError(f"--fork-from {parent}: it trains {field} {meta.get(field)!r}, this run {ours!r}; a "
                             "fork continues the parent's policy and optimizer, so both must match")  # fmt: skip
    found = checkpoints.checkpoints(parent / "checkpoints")
    if not found or set(torch.load(found[-1], map_location="cpu", weights_only=False)) <= set(checkpoints.POLICY_KEYS):
        raise ReproError(f"--fork-from {parent}: no resumable checkpoint in {parent / 'checkpoints'} (a finished run "
                         "keeps only its policy); fork an unfinished run")  # fmt: skip
    episode = int(found[-1].stem.removeprefix("episode"))
    writer = plan.writer
    for file, append in ((EPISODES_FILE, writer.append_episodes), (EPOCHS_FILE, writer.append_epochs),
                         (DIAGNOSTICS_FILE, writer.append_diagnostics)):  # fmt: skip
        rows = tables[file]
        append(rows.loc[rows["episode"] < episode].drop(columns=["experiment", "preset", "seed"]))
    forked = {"run": str(parent), "episode": episode, "git_commit": meta.get("git_commit")}
    sigma_init = plan.preset.ppo.sigma_init
    reset_noise = sigma_init != meta["config"]["preset"]["ppo"]["sigma_init"]
    if reset_noise and not plan.preset.ppo.fixed_sigma:
        raise ReproError(f"--fork-from {parent}: ppo.sigma_init can restart only a learnt per-joint noise "
                         "(ppo.fixed_sigma=true), not one the network outputs")  # fmt: skip
    plan.checkpoint_dir.mkdir(parents=True, exist_ok=True)
    if reset_noise:
        state = torch.load(found[-1], map_location="cpu", weights_only=False)
        state["model"]["a2c_network.sigma"].fill_(sigma_init)
        torch.save(state, plan.checkpoint_dir / found[-1].name)
        forked["sigma_reset"] = sigma_init
    else:
        shutil.copyfile(found[-1], plan.checkpoint_dir / found[-1].name)
    writer.write_run(run_metadata(plan, rl_games_params(plan, episode), "running", episodes_done=episode,
                                  fingerprint=fingerprint, forked_from=forked))  # fmt: skip
    return episode


def _train_from(plan: RunPlan, start_episode: int, checkpoint: Path | None, progress: bool,
                extra: dict[str, Any], device: LearnerDevice = CPU) -> dict[str, Any]:  # fmt: skip
    """The training itself, in a locked run folder, from `start_episode` (and its checkpoint, if any)."""
    writer = plan.writer
    writer.truncate(start_episode)

    params = rl_games_params(plan, start_episode, device)
    writer.write_run(run_metadata(plan, params, "running", episodes_done=start_episode, started=time.time(),
                                  **extra))  # fmt: skip
    recorder = EpisodeRecorder.for_plan(plan, start_episode=start_episode, progress=progress)
    recorder.progress.warm_up(PROGRESS_WARMUP_EPOCHS * plan.horizon_length * plan.num_robots)
    observer = TrainingObserver(plan, recorder, start_episode, checkpoint, extra.get("wall_time") or 0.0)
    runner = Runner(algo_observer=observer)
    runner.load({"params": params})
    seed_everything(plan.seed)  # the network's initial weights: whatever ran before in this process
    try:
        if not recorder.done:
            runner.run({"train": True, "play": False, "checkpoint": None, "sigma": None})  # restored by the observer
    except BaseException:
        writer.update_run(status="failed")
        raise
    finally:
        observer.restore_threads()
        recorder.close()
        close_summaries(observer.algo)
        _close_env(observer.algo)
    checkpoints.finish(plan.checkpoint_dir, plan.path)  # the final policy alone: small enough to commit
    return _finish(writer, observer.wall_time(), recorder.progress.steps_per_second)


def _finish(writer: RunWriter, wall_time: float, steps_per_second: float) -> dict[str, Any]:
    meta = writer.read_run()
    meta.update(status="finished", wall_time=wall_time, steps_per_second=steps_per_second, finished=time.time())
    writer.write_run(meta)
    return meta


def close_summaries(algo, timeout: float = SUMMARY_CLOSE_SECONDS) -> None:
    """Close rl_games' TensorBoard writer now, waiting at most `timeout` seconds.

    Left open, tensorboardX closes it at interpreter exit by joining its logger thread with no timeout; after a
    stop signal that thread was seen never to return, so the process hung after printing "stopped by". A writer
    that does not close in time is marked closed (its exit hook then does nothing) and its unflushed summaries are
    lost: the CSVs are the run's record, and a resume makes those summaries again.
    """
    writer = getattr(algo, "writer", None) if algo is not None else None
    file_writers = list((getattr(writer, "all_writers", None) or {}).values())
    if not file_writers:
        return
    closing = threading.Thread(target=writer.close, name="repro-close-summaries", daemon=True)
    closing.start()
    closing.join(timeout)
    if closing.is_alive():
        for file_writer in file_writers:
            file_writer.event_writer._closed = True  # private, but the one flag tensorboardX's exit hook reads


def _close_env(algo) -> None:
    env = getattr(algo, "vec_env", None) if algo is not None else None
    if env is not None and hasattr(env, "close"):
        env.close()
