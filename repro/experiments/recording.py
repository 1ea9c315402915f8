"""Per-step skill rewards of N robots -> the results rows (episodes.csv, epochs.csv), with a progress line."""

from __future__ import annotations

import sys
import time

import numpy as np

from repro.results import RunWriter


class EpisodeRecorder:
    """Turns each control step's raw skill rewards into result rows as episodes and epochs complete.

    Episodes are synchronized windows of `episode_steps` steps; an epoch is `horizon` steps of a window (the last
    one shorter when the window is not a multiple of it). Rows are written when their epoch or episode completes.
    """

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
        self._new_epoch()

    def _new_epoch(self) -> None:
        self.epoch_sum = np.zeros((self.num_robots, len(self.skills)))
        self.epoch_count = 0

    @property
    def done(self) -> bool:
        return self.episode >= self.episodes

    def record(self, skill_rewards: dict[str, np.ndarray]) -> int | None:
        """Add one control step of raw skill rewards (skill -> (N,)). Returns the episode that just ended, if any."""
        if self.done:
            return None  # rl_games finishes its last epoch past the final episode: not part of the run
        missing = [s for s in self.skills if s not in skill_rewards]
        if missing:
            raise KeyError(f"step info lacks skill rewards {missing}; it has {sorted(skill_rewards)}")
        values = np.stack([np.asarray(skill_rewards[s], dtype=np.float64).reshape(-1) for s in self.skills], axis=1)
        self.episode_max = np.maximum(self.episode_max, values)
        self.epoch_sum += values
        self.epoch_count += 1
        self.window_step += 1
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
        q1, median, q3 = np.quantile(mean, [0.25, 0.5, 0.75], axis=0)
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
        passed = self.episode_max >= self.passing_scores
        self.writer.append_episodes(
            [
                {"episode": self.episode, "robot": robot, "skill": skill, "max_reward": self.episode_max[robot, k],
                 "passed": bool(passed[robot, k]), "global_step": global_step}  # fmt: skip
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


class Progress:
    """A one-line progress report on stderr: robot-steps done, steps/s, time left, and a caller's postfix."""

    INTERVAL = 2.0  # s between refreshes

    def __init__(self, total: int, done: int = 0, enabled: bool = True):
        self.total, self.done, self.enabled = total, done, enabled
        self.start, self.start_done, self.last = time.perf_counter(), done, 0.0

    @property
    def steps_per_second(self) -> float:
        elapsed = time.perf_counter() - self.start
        return (self.done - self.start_done) / elapsed if elapsed > 0 else 0.0

    def update(self, steps: int, postfix: str) -> None:
        self.done += steps
        now = time.perf_counter()
        if self.enabled and (now - self.last > self.INTERVAL or self.done >= self.total):
            self.last = now
            rate = self.steps_per_second
            left = (self.total - self.done) / rate if rate > 0 else float("nan")
            percent = 100.0 * self.done / self.total
            print(f"\r[{percent:5.1f}%] {postfix} | {rate:,.0f} steps/s | {_duration(left)} left ",
                  end="", file=sys.stderr, flush=True)  # fmt: skip

    def close(self) -> None:
        if self.enabled:
            print(file=sys.stderr, flush=True)


def _duration(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "?"
    minutes, second = divmod(int(seconds), 60)
    hours, minute = divmod(minutes, 60)
    return f"{hours}h{minute:02d}m" if hours else f"{minute}m{second:02d}s"
