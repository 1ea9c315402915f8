"""Per-step skill rewards of N robots -> the results rows (episodes.csv, epochs.csv), with a progress line;
rl_games' per-update statistics -> diagnostics.csv."""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
import torch

from repro.experiments.rlgames_lib import DefaultDiagnostics, PpoDiagnostics
from repro.results import QUARTILES, RunWriter

if TYPE_CHECKING:
    from repro.experiments.plan import RunPlan


def gated_rewards(reward_terms: Mapping[str, np.ndarray], skills: tuple[str, ...], num_robots: int) -> np.ndarray:
    """(N, S) gated reward per skill: the sum of the terms `parent->skill`, or the term `skill` of a root; 0 if none."""
    gated = np.zeros((num_robots, len(skills)))
    for term, value in reward_terms.items():
        child = term.rsplit("->", 1)[-1]
        if child not in skills:
            raise KeyError(f"reward term {term!r} names no known skill; the skills are {list(skills)}")
        gated[:, skills.index(child)] += np.asarray(value, dtype=np.float64).reshape(-1)
    return gated


class EpisodeRecorder:
    """Turns each control step's raw skill rewards and reward terms into result rows as episodes and epochs complete.

    Episodes are synchronized windows of `episode_steps` steps; an epoch is `horizon` steps of a window (the last
    one shorter when the window is not a multiple of it). Which window and step a step is, is the vector env's own
    count (`record(..., episode, window_step)`), checked against the steps recorded. Rows are written when their
    epoch or episode completes.
    `passing_scores` are the run's own (its reward structure's `passing_scores`): they decide `passed` and the first
    pass. `for_plan` takes all of these from a run plan.
    """

    @classmethod
    def for_plan(cls, plan: RunPlan, start_episode: int = 0, progress: bool = True) -> EpisodeRecorder:
        """The recorder of a run: its writer, robots, episode and epoch lengths, passing scores and episodes."""
        return cls(plan.writer, plan.num_robots, plan.episode_steps, plan.horizon_length, plan.passing_scores,
                   plan.episodes, start_episode=start_episode, progress=progress)  # fmt: skip

    def __init__(
        self,
        writer: RunWriter,
        num_robots: int,
        episode_steps: int,
        horizon: int,
        passing_scores: dict[str, float],
        episodes: int,
        start_episode: int = 0,
        progress: bool = True,
    ):
        self.writer = writer
        self.num_robots = num_robots
        self.episode_steps = episode_steps
        self.horizon = horizon
        self.skills = tuple(passing_scores)
        self.passing_scores = np.array([passing_scores[s] for s in self.skills])
        self.episodes = episodes
        self.episode = start_episode
        self.window_step = 0
        self.best = np.zeros(len(self.skills))  # best raw reward of any robot so far, for the progress line
        self._new_window()
        self.progress = Progress(episodes * episode_steps * num_robots, start_episode * episode_steps * num_robots,
                                 enabled=progress)  # fmt: skip

    def _new_window(self) -> None:
        self.episode_max = np.zeros((self.num_robots, len(self.skills)))
        self.episode_gated = np.zeros((self.num_robots, len(self.skills)))
        self.first_pass = np.zeros((self.num_robots, len(self.skills)), dtype=np.int64)  # 0: not yet
        self._new_epoch()

    def _new_epoch(self) -> None:
        self.epoch_sum = np.zeros((self.num_robots, len(self.skills)))
        self.epoch_count = 0

    @property
    def done(self) -> bool:
        return self.episode >= self.episodes

    def record(self, skill_rewards: Mapping[str, np.ndarray], reward_terms: Mapping[str, np.ndarray],
               episode: int, window_step: int) -> int | None:  # fmt: skip
        """Add one control step: raw skill rewards (skill -> (N,)) and the reward evaluator's terms (term -> (N,)).

        Args:
            skill_rewards: Raw skill reward per skill, (N,) each.
            reward_terms: The reward evaluator's terms, (N,) each.
            episode: The vector env's window counter for this step (its info's "episode"; rl_games' infos name it
                "episode_window"); with `window_step`, it places the step.
            window_step: Control steps taken in that window, this one included (the info's "window_step").

        Returns:
            The episode that just ended, if any.

        Raises:
            ValueError: The counters are not those of the step after the last one recorded (a step was lost or
                repeated, or the recorder follows another env).
        """
        if self.done:
            return None  # rl_games finishes its last epoch past the final episode: not part of the run
        if (int(episode), int(window_step)) != (self.episode, self.window_step + 1):
            raise ValueError(f"step {window_step} of episode window {episode} came after step {self.window_step} of "
                             f"window {self.episode}: a step was lost or repeated")  # fmt: skip
        missing = [s for s in self.skills if s not in skill_rewards]
        if missing:
            raise KeyError(f"step info lacks skill rewards {missing}; it has {sorted(skill_rewards)}")
        values = np.stack([np.asarray(skill_rewards[s], dtype=np.float64).reshape(-1) for s in self.skills], axis=1)
        self.episode_max = np.maximum(self.episode_max, values)
        self.episode_gated = np.maximum(self.episode_gated, gated_rewards(reward_terms, self.skills, self.num_robots))
        self.epoch_sum += values
        self.epoch_count += 1
        self.window_step = int(window_step)
        newly = (values >= self.passing_scores) & (self.first_pass == 0)
        self.first_pass[newly] = self.window_step  # control steps into the episode, as the env's window_step
        self.best = np.maximum(self.best, values.max(axis=0))
        if self.window_step % self.horizon == 0 or self.window_step == self.episode_steps:
            self._write_epoch()
        self.progress.update(self.num_robots, self._postfix())
        if self.window_step < self.episode_steps:
            return None
        ended = self.episode
        self._write_episode()
        self.episode += 1
        self.window_step = 0
        self._new_window()
        return ended

    def _write_epoch(self) -> None:
        mean = self.epoch_sum / self.epoch_count  # (N, S): each robot's mean raw reward over the epoch
        q1, median, q3 = np.quantile(mean, list(QUARTILES), axis=0)
        epoch = (self.window_step - 1) // self.horizon
        self.writer.append_epochs(
            [
                {"episode": self.episode, "epoch": epoch, "skill": skill, "q1": q1[k], "median": median[k],
                 "q3": q3[k], "max": mean[:, k].max()}  # fmt: skip
                for k, skill in enumerate(self.skills)
            ]
        )
        self._new_epoch()

    def _write_episode(self) -> None:
        global_step = (self.episode + 1) * self.episode_steps * self.num_robots  # robot-steps at the episode's end
        passed = self.first_pass > 0  # the same test as episode_max >= passing score, step by step
        self.writer.append_episodes(
            [
                {"episode": self.episode, "robot": robot, "skill": skill, "max_reward": self.episode_max[robot, k],
                 "passed": bool(passed[robot, k]), "global_step": global_step,
                 "max_gated": self.episode_gated[robot, k],
                 "first_pass_step": int(self.first_pass[robot, k]) if passed[robot, k] else None}  # fmt: skip
                for robot in range(self.num_robots)
                for k, skill in enumerate(self.skills)
            ]
        )

    def _postfix(self) -> str:
        skills = " ".join(f"{s}={b:.2f}" for s, b in zip(self.skills, self.best, strict=True))
        epoch = max(self.window_step - 1, 0) // self.horizon  # the epoch the last recorded step belongs to
        return f"episode {self.episode}/{self.episodes} epoch {epoch} best {skills}"

    def close(self) -> None:
        self.progress.close()


class DiagnosticsRecorder:
    """One diagnostics.csv row per rl_games epoch (rollout + update), from the values rl_games computes anyway.

    `attach(algo)` wraps the agent's `train_epoch` (its return value holds the losses, entropies and KLs that
    rl_games averages for TensorBoard) and turns on rl_games' PPO diagnostics (clip fraction, explained variance)
    when they are off; `epoch_done(algo, update)` (from the observer's `after_print_stats`) writes the row.
    The rollout's position is counted here: every rollout is `horizon` control steps.
    """

    def __init__(self, writer: RunWriter, num_robots: int, episode_steps: int, horizon: int, episodes: int,
                 start_episode: int = 0):  # fmt: skip
        self.writer = writer
        self.num_robots, self.episode_steps, self.horizon = num_robots, episode_steps, horizon
        self.end = episodes * episode_steps
        self.next_start = start_episode * episode_steps  # control step at which the next rollout starts
        self.rollout_start: int | None = None
        self.stats: tuple | None = None
        self.lr_start: float | None = None

    @classmethod
    def for_plan(cls, plan: RunPlan, start_episode: int = 0) -> DiagnosticsRecorder:
        return cls(plan.writer, plan.num_robots, plan.episode_steps, plan.horizon_length, plan.episodes,
                   start_episode)  # fmt: skip

    def attach(self, algo) -> None:
        if type(algo.diagnostics) is DefaultDiagnostics:
            algo.diagnostics = PpoDiagnostics()
        train_epoch, train_actor_critic = algo.train_epoch, algo.train_actor_critic

        def recorded_train_epoch():
            self.rollout_start, self.next_start = self.next_start, self.next_start + self.horizon
            self.lr_start = None
            self.stats = train_epoch()
            return self.stats

        def recorded_train_actor_critic(input_dict):
            if self.lr_start is None:  # the rate the optimizer holds for the update's first minibatch
                self.lr_start = float(algo.optimizer.param_groups[0]["lr"])
            return train_actor_critic(input_dict)

        algo.train_epoch = recorded_train_epoch
        algo.train_actor_critic = recorded_train_actor_critic

    def epoch_done(self, algo, update: int) -> None:
        if self.stats is None or self.rollout_start is None or self.rollout_start >= self.end:
            return  # rl_games' last epoch may run past the final episode: not part of the run
        # a2c_continuous: (step, play, update, total times, a_losses, c_losses, b_losses, entropies, kls, lr, mul)
        a_losses, c_losses, entropies, kls = self.stats[4], self.stats[5], self.stats[7], self.stats[8]

        def mean(values) -> float:
            return float(torch.stack([torch.as_tensor(v).detach().double().mean() for v in values]).mean())

        found = getattr(algo.diagnostics, "diag_dict", {})
        clips = [float(v) for k, v in found.items() if k.startswith("diagnostics/clip_frac/")]
        explained = found.get("diagnostics/exp_var")
        sigma = algo.model.a2c_network.sigma  # fixed_sigma: a log standard deviation per joint
        with torch.no_grad():
            std = float(torch.exp(sigma.detach().double()).mean())
        start = self.rollout_start
        self.writer.append_diagnostics(
            [
                {"update": int(update), "episode": start // self.episode_steps,
                 "epoch": (start % self.episode_steps) // self.horizon,
                 "global_step": (start + self.horizon) * self.num_robots, "lr_start": self.lr_start,
                 "lr_end": float(algo.last_lr), "kl": mean(kls), "action_std": std, "entropy": mean(entropies),
                 "actor_loss": mean(a_losses), "value_loss": mean(c_losses),
                 "clip_fraction": float(np.mean(clips)) if clips else None,
                 "explained_variance": _finite_or_none(explained)}  # fmt: skip
            ]
        )
        self.stats = None


def _finite_or_none(value) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if np.isfinite(value) else None


class Progress:
    """A one-line progress report on stderr: robot-steps done, steps/s, time left, and a caller's postfix."""

    INTERVAL = 2.0  # s between refreshes

    def __init__(self, total: int, done: int = 0, enabled: bool = True):
        self.total, self.done, self.enabled = total, done, enabled
        self.start, self.start_done, self.last = time.perf_counter(), done, 0.0
        self.warmup, self.mark = 0, (self.start, done)  # the rate is measured from `mark` (time, steps done)

    def warm_up(self, steps: int) -> None:
        """Show no rate or time left until `steps` more robot-steps are done: start-up would skew them."""
        self.warmup, self.mark = steps, None

    def _estimate(self, now: float) -> str:
        if self.mark is None or self.done == self.mark[1]:
            return "estimating time left"
        rate = (self.done - self.mark[1]) / max(now - self.mark[0], 1e-9)
        return f"{rate:,.0f} steps/s | {_duration((self.total - self.done) / rate)} left"

    @property
    def steps_per_second(self) -> float:
        elapsed = time.perf_counter() - self.start
        return (self.done - self.start_done) / elapsed if elapsed > 0 else 0.0

    def update(self, steps: int, postfix: str) -> None:
        self.done += steps
        now = time.perf_counter()
        if self.mark is None and self.done - self.start_done >= self.warmup:
            self.mark = (now, self.done)
        if self.enabled and (now - self.last > self.INTERVAL or self.done >= self.total):
            self.last = now
            percent = 100.0 * self.done / self.total
            print(f"\r[{percent:5.1f}%] {postfix} | {self._estimate(now)} ", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.enabled:
            print(file=sys.stderr, flush=True)


def _duration(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "?"
    minutes, second = divmod(int(seconds), 60)
    hours, minute = divmod(minutes, 60)
    return f"{hours}h{minute:02d}m" if hours else f"{minute}m{second:02d}s"
