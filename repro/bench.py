"""`repro bench`: simulation throughput of this build against a naive PyBullet setup, on this machine, in one run.

Every figure is control steps per second (60 Hz control; this build's rows run the default physics,
`SimulationConfig()`, named in the table's header; the naive rows 4 substeps of 1/240 s), for robots lying on the
ground under zero action (contact-heavy, the hard case) and under uniform random actions:

(a)  naive: the iCub URDF from `icub-models` loaded as-is with PyBullet's default settings (no self-collision, no
     `URDF_USE_INERTIA_FROM_FILE`, the original meshes; `URDF_MERGE_FIXED_LINKS` is the one flag it needs, since
     PyBullet cannot read the state of the unmerged 213-link body), run by the same control loop: torque re-sent
     every substep, then the state an env needs read back (base, joints, links with velocities, ground contacts).
     Also measured with self-collision on, the like-for-like physics of (b).
(b)  this build's single robot: `ICubDevelopEnv.step` (cleaned model, motor model, observation, reward), with
     self-collision on.
(c)  the vector env with 1 worker and with W workers, the same N robots (robot-steps per second, all robots).

Also: shared memory against pipes for the vector env, where the single robot's step time goes, and a short training
at the `cpu` preset (its robots flailing, PPO included, through rl_games as `repro run` drives it) run three times
in the same bench: as the first campaign trained (`OLD_PHYSICS`, 240 Hz x 4 substeps, torch's threads throughout),
with today's threads (the same physics, one torch thread in the learner during rollouts: `LearnerThreads`), and as
`repro run` trains now, on physics v2 too (`NEW_PHYSICS`, the `paper` and `cpu` presets' after the first campaign);
`train_new_over_old` is the last over the first, `thread_split_speedup` the second over the first. The three are
timed in interleaved rounds (each round runs them in a rotated order) and each reports its median round, so that a
minute's slowdown of a shared VM falls on all three alike. The training runs give the learner's share of wall time
and the workers' peak memory per robot at the preset's robots per worker (peak RSS / robots).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from repro.envs.physics import PHYSICS, SimulationConfig
from repro.machine import cpu as machine_cpu
from repro.rewards.structures import DEFAULT_STRUCTURE, make_reward

TIMED_SECONDS = 5.0  # s of stepping per measured case
QUICK_SECONDS = 0.4  # s per case with --quick (a test of the bench, not a measurement)
WARMUP_STEPS = 5  # control steps before timing starts
NAIVE_SETTLE_STEPS = 90  # control steps the naive robot lies still before timing (as SimulationConfig.settle_steps)
LEARNER_EXPERIMENT = "no-clamp"  # full torque from the first step: the robots flail, as late in a training episode
LEARNER_EPOCHS = 3  # rl_games epochs of the learner-share run; the first one is left out of the share
LEARNER_ROUNDS = 3  # interleaved rounds of the three training rows; each reports its median round
QUICK_LEARNER_ROBOTS = 4
QUICK_LEARNER_EPOCHS = 2
QUICK_LEARNER_ROUNDS = 1
BENCH_EPISODE_STEPS = 10**9  # no window end inside a measurement
TARGET_SINGLE_OVER_NAIVE = 1.2  # (b) / (a), contact-heavy, self-collision on
TARGET_WORKER_SCALING = 1.8  # (c) 2 workers / (c) 1 worker
TARGET_MEMORY_PER_ROBOT = 40.0  # MB
TARGET_TRAIN_OVER_NAIVE = 1.2  # robot-steps/s of cpu-preset training (PPO included) / (a) contact
TARGET_LEARNER_SHARE = 0.2  # of training wall time
TARGET_TRAIN_NEW_OVER_OLD = 1.6  # cpu-preset training robot-steps/s, today's over the first campaign's
OLD_PHYSICS = PHYSICS["v1"]  # the default, 240 Hz x 4
NEW_PHYSICS = PHYSICS["v2"]  # today's cpu and paper presets' physics
BATCH_ROBOTS = 16  # robots of the in-process batch row (a cpu-preset worker's share)
QUICK_BATCH_ROBOTS = 2
CASES = ("contact", "random")
BUSY_LOAD = 0.5  # 1-minute load average above which the table warns that other work shared the cores


def physics_name(config: SimulationConfig) -> str:
    """A `SimulationConfig`'s time step as "240 Hz x 4" (physics rate x substeps per control step)."""
    return f"{1.0 / config.physics_dt:.0f} Hz x {config.substeps}"


def bench_env_config():
    """The task as measured: no clamp ramp (random actions are full random torques), no stagnation ending."""
    from repro.envs.icub_env import EnvConfig

    return EnvConfig(episode_steps=BENCH_EPISODE_STEPS, clamp=False, stagnation_steps=None)


def _timed(step: Callable[[np.ndarray], None], actions: Callable[[], np.ndarray], seconds: float,
           on_start: Callable[[], None] | None = None) -> float:  # fmt: skip
    """Control steps per second of `step(actions())`, stepping for at least `seconds` (`on_start` marks t = 0)."""
    for _ in range(WARMUP_STEPS):
        step(actions())
    if on_start is not None:
        on_start()
    count, start = 0, time.perf_counter()
    while True:
        step(actions())
        count += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return count / elapsed


def _case_actions(case: str, shape: tuple[int, ...], rng: np.random.Generator) -> Callable[[], np.ndarray]:
    if case == "contact":
        zero = np.zeros(shape)
        return lambda: zero
    return lambda: rng.uniform(-1.0, 1.0, shape)


class NaiveRobot:
    """The as-is iCub in PyBullet with default settings, stepped by the same control loop as this build."""

    def __init__(self, self_collision: bool = False):
        import pybullet as p
        import pybullet_data

        from repro.envs.model import source_urdf_path
        from repro.envs.simulation import SUPINE_ORIENTATION
        from repro.robot.joints import JOINT_NAMES, STALL_TORQUE

        self.p = p
        self.client = c = p.connect(p.DIRECT)
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        self.plane = p.loadURDF(str(Path(pybullet_data.getDataPath()) / "plane.urdf"), physicsClientId=c)
        flags = p.URDF_MERGE_FIXED_LINKS | (p.URDF_USE_SELF_COLLISION if self_collision else 0)
        with _silenced(1, 2):  # Bullet prints a warning per massless link and a line per merged one
            self.robot = p.loadURDF(str(source_urdf_path()), [0, 0, 1], flags=flags, physicsClientId=c)
        joints = {}
        for i in range(p.getNumJoints(self.robot, physicsClientId=c)):
            info = p.getJointInfo(self.robot, i, physicsClientId=c)
            p.setJointMotorControl2(self.robot, i, p.VELOCITY_CONTROL, force=0, physicsClientId=c)
            if info[2] == p.JOINT_REVOLUTE:
                joints[info[1].decode()] = (i, info[8], info[9])
        self.joint_ids = [joints[n][0] for n in JOINT_NAMES]
        self.link_ids = list(range(p.getNumJoints(self.robot, physicsClientId=c)))
        self.stall_torque = STALL_TORQUE
        self.mass = sum(p.getDynamicsInfo(self.robot, i, physicsClientId=c)[0] for i in [-1, *self.link_ids])
        q = np.clip(0.0, [joints[n][1] for n in JOINT_NAMES], [joints[n][2] for n in JOINT_NAMES])
        p.resetBasePositionAndOrientation(self.robot, [0, 0, 1], SUPINE_ORIENTATION, physicsClientId=c)
        for j, angle in zip(self.joint_ids, q, strict=True):
            p.resetJointState(self.robot, j, float(angle), physicsClientId=c)
        lowest = min(p.getAABB(self.robot, i, physicsClientId=c)[0][2] for i in [-1, *self.link_ids])
        p.resetBasePositionAndOrientation(self.robot, [0, 0, 1.005 - lowest], SUPINE_ORIENTATION, physicsClientId=c)
        zero = np.zeros(len(JOINT_NAMES))
        for _ in range(NAIVE_SETTLE_STEPS):
            self.step(zero)

    def step(self, action: np.ndarray) -> None:
        p, c, robot = self.p, self.client, self.robot
        torque = (np.clip(action, -1, 1) * self.stall_torque).tolist()
        for _ in range(4):
            p.setJointMotorControlArray(robot, self.joint_ids, p.TORQUE_CONTROL, forces=torque, physicsClientId=c)
            p.stepSimulation(physicsClientId=c)
        self.read_state()

    def read_state(self) -> None:
        p, c, robot = self.p, self.client, self.robot
        p.getBasePositionAndOrientation(robot, physicsClientId=c)
        p.getBaseVelocity(robot, physicsClientId=c)
        p.getJointStates(robot, self.joint_ids, physicsClientId=c)
        p.getLinkStates(robot, self.link_ids, computeLinkVelocity=1, physicsClientId=c)
        p.getContactPoints(robot, self.plane, physicsClientId=c)

    def close(self) -> None:
        self.p.disconnect(self.client)


@contextlib.contextmanager
def _silenced(*fds: int):
    """Send these file descriptors to /dev/null (Bullet writes to the C streams, past Python's)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(fd) for fd in fds]
    with open(os.devnull, "w") as devnull:
        for fd in fds:
            os.dup2(devnull.fileno(), fd)
    try:
        yield
    finally:
        for fd, copy in zip(fds, saved, strict=True):
            os.dup2(copy, fd)
            os.close(copy)


def measure_naive(seconds: float, self_collision: bool = False, seed: int = 0) -> dict[str, Any]:
    """(a): rates of the naive setup, plus its mass (kg) to show what loading as-is gets wrong."""
    robot = NaiveRobot(self_collision)
    rng = np.random.default_rng(seed)
    rates = {case: _timed(robot.step, _case_actions(case, (32,), rng), seconds) for case in CASES}
    result = {"rates": rates, "mass_kg": robot.mass, "self_collision": self_collision}
    robot.close()
    return result


def measure_single(seconds: float, seed: int = 0) -> dict[str, Any]:
    """(b): rates of `ICubDevelopEnv.step`, and where one contact-heavy step's time goes (ms)."""
    from repro.envs.icub_env import ICubDevelopEnv

    env = ICubDevelopEnv(bench_env_config(), reward=make_reward(DEFAULT_STRUCTURE))
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    rates = {case: _timed(env.step, _case_actions(case, (32,), rng), seconds) for case in CASES}
    env.reset(seed=seed)
    breakdown = step_breakdown(env.batch, lambda: np.zeros((1, 32)), seconds)
    env.close()
    return {"rates": rates, "reward": DEFAULT_STRUCTURE, "breakdown_ms": breakdown}


def step_breakdown(batch, actions: Callable[[], np.ndarray], seconds: float) -> dict[str, float]:
    """Milliseconds per robot-step in each part of the real `RobotBatch.step`, timed inside it."""
    timer = batch.time_steps()
    total = _timed(batch.step, actions, seconds / 2, on_start=timer.reset)
    robots = batch.count
    out = {part: ms / robots for part, ms in timer.milliseconds_per_step().items()}
    out["sum"] = sum(out.values())
    out["step"] = 1e3 / (total * robots)
    return out


def measure_batch(robots: int, seconds: float, seed: int = 0) -> dict[str, Any]:
    """One worker's `RobotBatch` of `robots` flailing robots in this process: robot-steps/s and where they go."""
    from gymnasium.utils import seeding

    from repro.envs.batch import RobotBatch

    batch = RobotBatch(robots, bench_env_config(), make_reward(DEFAULT_STRUCTURE))
    batch.reset(range(robots), [seeding.np_random(seed + i)[0] for i in range(robots)])
    rng = np.random.default_rng(seed)
    breakdown = step_breakdown(batch, _case_actions("random", (robots, 32), rng), seconds)
    batch.close()
    return {"robots": robots, "rate": 1e3 / breakdown["step"], "breakdown_ms": breakdown}


def peak_rss_mb(pid: int) -> float:
    """Peak resident memory of a process (VmHWM), MB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f"no VmHWM for pid {pid}")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time a process has used, s."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure_vector(workers: int, robots: int, seconds: float, transport: str = "shm", cases=CASES, seed: int = 0):
    """(c): total robot-steps per second of the vector env, its workers' CPU use and peak memory.

    `worker_cpu_utilization` is each worker's CPU time over the timed wall time, averaged: 1.0 means every worker
    ran the whole time; less means it waited (for the others, the parent, or cores taken by other work).
    """
    from repro.envs.vector import VectorEnv

    rng = np.random.default_rng(seed)
    config = bench_env_config()
    with VectorEnv(robots, workers, config, reward=DEFAULT_STRUCTURE, seed=seed, transport=transport) as env:
        env.reset()
        pids = env.worker_pids
        rates, utilization = {}, {}
        for case in cases:
            mark: dict[str, Any] = {}

            def start(mark=mark):
                mark.update(wall=time.perf_counter(), cpu=sum(cpu_seconds(pid) for pid in pids))

            rates[case] = robots * _timed(env.step, _case_actions(case, (robots, 32), rng), seconds, start)
            wall = time.perf_counter() - mark["wall"]
            utilization[case] = (sum(cpu_seconds(pid) for pid in pids) - mark["cpu"]) / (wall * workers)
        peaks = [peak_rss_mb(pid) for pid in pids]
    return {"rates": rates, "workers": workers, "robots": robots, "transport": transport,
            "worker_cpu_utilization": utilization, "worker_peak_rss_mb": peaks,
            "memory_per_robot_mb": sum(peaks) / robots}  # fmt: skip


BENCH_ENV_NAME = "repro_icub_timed"  # the adapter with its step timed, registered with rl_games like the adapter
BENCH_VECENV_TYPE = "REPRO_ICUB_TIMED"


def _register_timed_env() -> None:
    """Register env `BENCH_ENV_NAME`: the rl_games adapter whose `step` also adds up its own wall time (s), the env
    side of an epoch timed around the real call rl_games makes; through rl_games' own registries (no patch)."""
    from repro.experiments.rlgames_adapter import ENV_NAME, RlGamesVecEnv
    from repro.experiments.rlgames_lib import env_configurations, vecenv

    class TimedVecEnv(RlGamesVecEnv):
        step_seconds = 0.0

        def step(self, actions):
            start = time.perf_counter()
            out = super().step(actions)
            self.step_seconds += time.perf_counter() - start
            return out

    vecenv.register(BENCH_VECENV_TYPE, TimedVecEnv)
    creator = env_configurations.configurations[ENV_NAME]["env_creator"]  # players only; the same as the adapter's
    env_configurations.register(BENCH_ENV_NAME, {"vecenv_type": BENCH_VECENV_TYPE, "env_creator": creator})


def _epoch_timer(split: bool):
    """An rl_games observer keeping each epoch's (env step, update, total) seconds from its hooks.

    Total: the difference of rl_games' running `total_time` (its own per-epoch time) at `after_print_stats`; env
    step: the timed adapter's seconds over the epoch; update: from `after_steps` (rollout done, dataset prepared) to
    the epoch's `after_print_stats`. `split`: the learner's torch threads as in training (`LearnerThreads`).
    """
    from repro.experiments.training import LearnerThreads

    class EpochTimer(LearnerThreads):
        def __init__(self):
            super().__init__(split)
            self.epochs: list[tuple[float, float, float]] = []
            self.algo = None
            self._total = self._env = self._rollout_done = 0.0

        def after_init(self, algo):
            super().after_init(algo)
            self.algo = algo

        def after_steps(self):
            super().after_steps()
            self._rollout_done = time.perf_counter()

        def after_print_stats(self, frame, epoch_num, total_time):
            super().after_print_stats(frame, epoch_num, total_time)
            env = self.algo.vec_env.step_seconds
            update = time.perf_counter() - self._rollout_done
            self.epochs.append((env - self._env, update, total_time - self._total))
            self._total, self._env = total_time, env

    return EpochTimer()


def with_physics(plan, physics: SimulationConfig):
    """`plan` with its simulation's time step and physics settings those of `physics` (a `SimulationConfig`); its
    robot model and settling (the preset's) are kept. The plan is frozen and derives its env once: the bench sets
    the derived field as the plan's own `__post_init__` does."""
    import dataclasses

    own = plan.env.simulation
    simulation = dataclasses.replace(physics, robot=own.robot, settle_steps=own.settle_steps, render=own.render)
    plan = dataclasses.replace(plan)
    object.__setattr__(plan, "env", dataclasses.replace(plan.env, simulation=simulation))
    return plan


def measure_learner(workers: int, robots: int | None, epochs: int = LEARNER_EPOCHS,
                    physics: SimulationConfig = OLD_PHYSICS, split_threads: bool = True) -> dict[str, Any]:  # fmt: skip
    """A short rl_games training at the `cpu` preset (paper network): robot-steps/s, PPO included, the learner's
    share of wall time, and the workers' peak memory per robot at the preset's robots per worker.

    The robots flail at full torque from the first step (the `no-clamp` experiment): a training episode's first
    epochs under the clamp's low torque, robots lying still, would time the cheapest part of the episode only.
    `physics` (a `SimulationConfig`, default the default physics) sets the time step (`with_physics`); `split_threads`
    gives the learner one torch thread during rollouts, as training does (`LearnerThreads`).
    """
    from repro.experiments.plan import RunPlan
    from repro.experiments.presets import CPU
    from repro.experiments.registry import EXPERIMENTS
    from repro.experiments.rlgames_lib import Runner
    from repro.experiments.training import rl_games_params

    preset = CPU.with_overrides(num_robots=robots, num_workers=workers)
    _register_timed_env()
    timer = _epoch_timer(split_threads)
    with tempfile.TemporaryDirectory() as folder:
        plan = RunPlan(EXPERIMENTS.get_experiment(LEARNER_EXPERIMENT), preset, seed=0, results_dir=Path(folder))
        plan = with_physics(plan, physics)
        params = rl_games_params(plan)
        params["config"].update(max_epochs=epochs, train_dir=folder, env_name=BENCH_ENV_NAME)
        runner = Runner(algo_observer=timer)
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # rl_games prints its config and every epoch
                runner.load({"params": params})
                runner.run({"train": True, "play": False, "checkpoint": None, "sigma": None})
        finally:
            timer.restore_threads()
        peaks = [peak_rss_mb(pid) for pid in timer.algo.vec_env.env.worker_pids]
        timer.algo.vec_env.close()
    counted = timer.epochs[1:] or timer.epochs  # the first epoch carries one-time setup
    env_s, update_s, total_s = (sum(column) for column in zip(*counted, strict=True))
    robot_steps = preset.num_robots * preset.horizon_length * len(counted)
    return {"preset": preset.name, "experiment": LEARNER_EXPERIMENT, "robots": preset.num_robots, "workers": workers,
            "units": list(preset.units),
            "horizon_length": preset.horizon_length, "minibatch_size": preset.minibatch_size,
            "mini_epochs": preset.ppo.mini_epochs, "epochs_counted": len(counted), "env_step_s": env_s,
            "update_s": update_s, "total_s": total_s, "learner_share": 1.0 - env_s / total_s,
            "robot_steps_per_s": robot_steps / total_s, "physics": physics_name(plan.env.simulation),
            "learner_threads_split": split_threads,
            "physics_dt": plan.env.simulation.physics_dt, "substeps": plan.env.simulation.substeps,
            "robots_per_worker": [len(r) for r in timer.algo.vec_env.env.slices], "worker_peak_rss_mb": peaks,
            "memory_per_robot_mb": sum(peaks) / preset.num_robots,
            "source": "repro.experiments.training.rl_games_params(cpu preset) run through rl_games Runner"}  # fmt: skip


def interleaved(measures: dict[str, Callable[[], dict[str, Any]]], rounds: int,
                log=print) -> dict[str, dict[str, Any]]:  # fmt: skip
    """Run each measure once per round, the order rotated each round; each name gets its median round's result
    (by `robot_steps_per_s`; the lower middle for an even count) with `rounds_robot_steps_per_s`, every round's
    rate in the order run."""
    names, runs = list(measures), {name: [] for name in measures}
    for r in range(rounds):
        for name in names[r % len(names):] + names[: r % len(names)]:
            log(f"  measuring {name} (round {r + 1} of {rounds}) ...", flush=True)
            runs[name].append(measures[name]())
    out = {}
    for name, results in runs.items():
        ranked = sorted(results, key=lambda result: result["robot_steps_per_s"])
        out[name] = {**ranked[(len(ranked) - 1) // 2],
                     "rounds_robot_steps_per_s": [result["robot_steps_per_s"] for result in results]}  # fmt: skip
    return out


def machine_info() -> dict[str, Any]:
    from repro.envs.pool import available_cores

    cpu = machine_cpu().name
    versions = {}
    for package in ("pybullet", "numpy", "torch", "rl-games"):
        with contextlib.suppress(metadata.PackageNotFoundError):
            versions[package] = metadata.version(package)
    return {"cpu": cpu, "cores": available_cores(), "platform": platform.platform(),
            "python": platform.python_version(), "load_average_at_start": list(os.getloadavg()),
            "versions": versions}  # fmt: skip


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 else float("nan")


def run(seconds: float, workers: int, robots: int, learner_robots: int | None = None,
        learner_epochs: int = LEARNER_EPOCHS, batch_robots: int = BATCH_ROBOTS,
        learner_rounds: int = LEARNER_ROUNDS, log=print) -> dict[str, Any]:  # fmt: skip
    """Every measurement of `repro bench`, as one JSON-ready dict."""
    started = time.perf_counter()
    results: dict[str, Any] = {"machine": machine_info(), "seconds_per_case": seconds}
    steps = [
        ("naive", lambda: measure_naive(seconds)),
        ("naive_self_collision", lambda: measure_naive(seconds, self_collision=True)),
        ("single", lambda: measure_single(seconds)),
        ("batch", lambda: measure_batch(batch_robots, seconds)),
        ("vector_1", lambda: measure_vector(1, robots, seconds)),
        (f"vector_{workers}", lambda: measure_vector(workers, robots, seconds)),
        (f"vector_{workers}_pipe", lambda: measure_vector(workers, robots, seconds, "pipe", cases=("random",))),
    ]
    for name, measure in steps:
        log(f"  measuring {name} ...", flush=True)
        results[name] = measure()
    results.update(interleaved({
        "learner_old": lambda: measure_learner(workers, learner_robots, learner_epochs, OLD_PHYSICS, False),
        "learner": lambda: measure_learner(workers, learner_robots, learner_epochs, OLD_PHYSICS),
        "learner_candidate": lambda: measure_learner(workers, learner_robots, learner_epochs, NEW_PHYSICS),
    }, learner_rounds, log))  # fmt: skip

    def rate(key: str, case: str) -> float:
        return results[key]["rates"][case]

    many = f"vector_{workers}"
    memory = min(results["vector_1"]["memory_per_robot_mb"], results[many]["memory_per_robot_mb"])
    if workers > 1:  # one worker: base + N m; W workers: W base + N m (m: a robot's own memory)
        one, all_ = sum(results["vector_1"]["worker_peak_rss_mb"]), sum(results[many]["worker_peak_rss_mb"])
        results["memory_model_mb"] = {"per_worker_process": (all_ - one) / (workers - 1),
                                      "per_robot": (workers * one - all_) / (robots * (workers - 1))}  # fmt: skip
    results["ratios"] = {
        "single_over_naive_contact": _ratio(rate("single", "contact"), rate("naive", "contact")),
        "single_over_naive_random": _ratio(rate("single", "random"), rate("naive", "random")),
        "single_over_naive_self_collision_contact": _ratio(
            rate("single", "contact"), rate("naive_self_collision", "contact")
        ),
        f"vector_{workers}_over_1_contact": _ratio(rate(many, "contact"), rate("vector_1", "contact")),
        f"vector_{workers}_over_1_random": _ratio(rate(many, "random"), rate("vector_1", "random")),
        "shm_over_pipe_random": _ratio(rate(many, "random"), rate(f"{many}_pipe", "random")),
        "learner_share": results["learner"]["learner_share"],
        "train_over_naive": _ratio(results["learner"]["robot_steps_per_s"], rate("naive", "contact")),
        "train_new_over_old": _ratio(
            results["learner_candidate"]["robot_steps_per_s"], results["learner_old"]["robot_steps_per_s"]
        ),
        "thread_split_speedup": _ratio(
            results["learner"]["robot_steps_per_s"], results["learner_old"]["robot_steps_per_s"]
        ),
        "memory_per_robot_mb": memory,
        "memory_per_robot_mb_cpu_preset": results["learner"]["memory_per_robot_mb"],
    }
    ratios = results["ratios"]
    results["targets"] = {
        "single_over_naive_contact": _target(ratios["single_over_naive_contact"], TARGET_SINGLE_OVER_NAIVE, ">="),
        f"vector_{workers}_over_1_contact": _target(
            ratios[f"vector_{workers}_over_1_contact"], TARGET_WORKER_SCALING if workers == 2 else None, ">="
        ),
        "memory_per_robot_mb_cpu_preset": _target(
            ratios["memory_per_robot_mb_cpu_preset"], TARGET_MEMORY_PER_ROBOT, "<="
        ),
        "train_new_over_old": _target(ratios["train_new_over_old"], TARGET_TRAIN_NEW_OVER_OLD, ">="),
        "train_over_naive": _target(ratios["train_over_naive"], TARGET_TRAIN_OVER_NAIVE, ">="),
        "learner_share": _target(ratios["learner_share"], TARGET_LEARNER_SHARE, "<="),
    }
    results["wall_time_s"] = time.perf_counter() - started
    results["machine"]["load_average_at_end"] = list(os.getloadavg())
    return results


def _target(measured: float, target: float | None, relation: str) -> dict[str, Any]:
    if target is None:  # the scaling target is stated for 2 workers
        return {"measured": measured, "target": None, "met": None}
    met = measured >= target if relation == ">=" else measured <= target
    return {"measured": measured, "target": f"{relation} {target}", "met": bool(met)}


def format_table(results: dict[str, Any], workers: int, robots: int) -> str:
    """The human-readable table of a bench run."""
    m = results["machine"]
    rows = [
        ("(a) naive: as-is URDF, PyBullet defaults", "naive", 1),
        ("(a') naive + self-collision", "naive_self_collision", 1),
        ("(b) this build, 1 robot, self-collision on", "single", 1),
        (f"(c) vector env, 1 worker, {robots} robots", "vector_1", robots),
        (f"(c) vector env, {workers} workers, {robots} robots", f"vector_{workers}", robots),
        ("(c) same, pipes instead of shared memory", f"vector_{workers}_pipe", robots),
    ]
    old, default, new = results["learner_old"], results["learner"], results["learner_candidate"]
    lines = [
        f"repro bench: {m['cpu']}, {m['cores']} cores, load average {m['load_average_at_start'][0]:.2f} at start",
        f"control steps/s (60 Hz control; physics: this build {default['physics']}, (a) 240 Hz x 4); vector rows are "
        "all robots together",
        f"{'case':50s} {'contact (zero action)':>22s} {'random actions':>15s}",
    ]
    for label, key, _ in rows:
        rates = results[key]["rates"]
        cells = [f"{rates[c]:22.0f}" if c in rates else f"{'-':>22s}" for c in ("contact",)]
        cells += [f"{rates['random']:15.0f}" if "random" in rates else f"{'-':>15s}"]
        lines.append(f"{label:50s} {cells[0]} {cells[1]}")
    r, many = results["ratios"], f"vector_{workers}"
    lines += [
        "",
        f"(b)/(a) contact {r['single_over_naive_contact']:.2f}x (target >= {TARGET_SINGLE_OVER_NAIVE}), random "
        f"{r['single_over_naive_random']:.2f}x; (b)/(a') contact {r['single_over_naive_self_collision_contact']:.2f}x",
        f"(c) {workers} workers / 1 worker: contact {r[f'vector_{workers}_over_1_contact']:.2f}x, random "
        f"{r[f'vector_{workers}_over_1_random']:.2f}x (target >= {TARGET_WORKER_SCALING} for 2 workers)",
        "worker CPU utilization (contact): "
        + ", ".join(f"{k} {results[k]['worker_cpu_utilization']['contact']:.0%}" for k in ("vector_1", many)),
        f"shared memory / pipes: {r['shm_over_pipe_random']:.3f}x",
        f"peak memory per robot: {r['memory_per_robot_mb_cpu_preset']:.1f} MB at the {default['preset']} preset's "
        f"{max(default['robots_per_worker'])} robots per worker (target <= {TARGET_MEMORY_PER_ROBOT:.0f} MB); "
        f"{r['memory_per_robot_mb']:.1f} MB in the vector rows" + _memory_model(results),
        f"training ({default['preset']} preset, {default['robots']} robots flailing ({default['experiment']}), "
        f"{default['workers']} workers, PPO included): {default['robot_steps_per_s']:.0f} robot-steps/s = "
        f"{r['train_over_naive']:.2f}x (a) contact (target >= {TARGET_TRAIN_OVER_NAIVE}); learner share "
        f"{r['learner_share']:.1%} (target <= {TARGET_LEARNER_SHARE:.0%})",
        f"training, as the first campaign ({old['physics']}, torch's threads throughout) "
        f"{old['robot_steps_per_s']:.0f}, "
        f"with today's threads ({default['physics']}, one learner thread in rollouts) "
        f"{default['robot_steps_per_s']:.0f} = {r['thread_split_speedup']:.2f}x, as repro run trains now "
        f"({new['physics']}) {new['robot_steps_per_s']:.0f} robot-steps/s = {r['train_new_over_old']:.2f}x "
        f"(target >= {TARGET_TRAIN_NEW_OVER_OLD}); update {old['update_s']:.2f} / {default['update_s']:.2f} / "
        f"{new['update_s']:.2f} s, rollouts {old['env_step_s']:.2f} / {default['env_step_s']:.2f} / "
        f"{new['env_step_s']:.2f} s (each the median of {len(default['rounds_robot_steps_per_s'])} interleaved "
        "round(s): " + "; ".join(", ".join(f"{rate:.0f}" for rate in row["rounds_robot_steps_per_s"])
                                 for row in (old, default, new)) + ")",
        "(b) step time, ms: " + _parts(results["single"]["breakdown_ms"]),
        f"one worker's batch of {results['batch']['robots']} flailing robots: {results['batch']['rate']:.0f} "
        "robot-steps/s; ms per robot-step: " + _parts(results["batch"]["breakdown_ms"]),
        f"wall time {results['wall_time_s']:.0f} s",
    ]
    if m["load_average_at_start"][0] > BUSY_LOAD:
        lines.append(
            f"note: load average {m['load_average_at_start'][0]:.2f} at start: other work shared the cores, so the "
            "multi-worker figures are lower bounds"
        )
    return "\n".join(lines)


def _parts(breakdown: dict[str, float]) -> str:
    return ", ".join(f"{k} {v:.2f}" for k, v in breakdown.items())


def _memory_model(results: dict[str, Any]) -> str:
    model = results.get("memory_model_mb")
    if not model:
        return ""
    return f"; a worker process {model['per_worker_process']:.0f} MB + {model['per_robot']:.0f} MB per robot"


def main(workers: int, robots: int | None = None, seconds: float = TIMED_SECONDS, quick: bool = False,
         json_path: Path | None = None) -> int:  # fmt: skip
    """`repro bench` (its options are the CLI's): measure, print the table, optionally write the JSON.

    Args:
        workers: Workers of the parallel vector env row.
        robots: Robots in the vector env rows (default 2 x workers; at least `workers`).
        seconds: Timed seconds per case.
        quick: A fast smoke run (short cases, a small learner run): a test of the bench, not a measurement.
        json_path: Also write every figure to this JSON file.

    Returns:
        The exit status.
    """
    robots = 2 * workers if robots is None else robots
    seconds = QUICK_SECONDS if quick else seconds
    learner_robots = QUICK_LEARNER_ROBOTS if quick else None
    learner_epochs = QUICK_LEARNER_EPOCHS if quick else LEARNER_EPOCHS
    learner_rounds = QUICK_LEARNER_ROUNDS if quick else LEARNER_ROUNDS
    batch_robots = QUICK_BATCH_ROBOTS if quick else BATCH_ROBOTS
    print(f"repro bench: {seconds:g} s per case, {workers} workers, {robots} robots", flush=True)
    results = run(seconds, workers, robots, learner_robots, learner_epochs, batch_robots, learner_rounds)
    results["quick"] = quick
    print(format_table(results, workers, robots))
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(results, indent=2) + "\n")
        print(f"wrote {json_path}")
    return 0
