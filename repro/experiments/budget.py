"""What a run needs before it starts: workers, memory, samples and gradient steps per update, time per epoch and in
total, and for a run longer than a day the cluster that fits it in one. `repro plan` prints it.

Every number comes from a measurement named beside it: `repro bench`'s figures/bench.json (the env side and the
update of a short `cpu`-preset training, the memory model of its worker processes, on the machine it names) or the
rates given on the command line (`--rate`, `--learner-ms`, e.g. from `scripts/gpu_check.py` on a GPU). The model:

* the simulation of an epoch takes `horizon x robots per worker / rate per worker`: the workers step in parallel,
  each on a core of its own (the bench's rate is per worker with one core each, the learner on the same machine);
* the learner's update takes `samples per update x time per sample`, the robots waiting (rl_games alternates
  rollouts and updates); the policy's inference during the rollout and rl_games' bookkeeping are not counted (4% of
  the bench's training epoch);
* memory is a worker process plus its robots (the bench's model), and the learner's process plus its rollout
  buffers (estimates: `LEARNER_MB`, `ROLLOUT_KB_PER_STEP`).

Import-light on purpose: the preset, the registry's experiment and a JSON file; no simulator, no torch.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from repro.envs.observation import OBSERVATION_SIZE
from repro.errors import ReproError
from repro.experiments.presets import Preset
from repro.experiments.registry import Experiment

BENCH_FILE = Path(__file__).resolve().parents[2] / "figures" / "bench.json"  # `make bench` writes it
DAY = 86400.0  # s
# Memory without a bench file: the model `repro bench` measured before it wrote one (README, "Speed").
DEFAULT_WORKER_MB, DEFAULT_ROBOT_MB = 85.0, 31.0
LEARNER_MB = 400  # the learner's process: torch, rl_games, the network (an estimate)
ROLLOUT_KB_PER_STEP = 4  # the learner's rollout buffers, per robot-step of one epoch (an estimate)
ESTIMATE = "estimate (repro/experiments/budget.py)"
OBSERVATION_BYTES = OBSERVATION_SIZE * 4  # float32: what each robot sends the learner every control step, at least


class BudgetError(ReproError):
    """A plan that cannot be made: no measurements to make it from, or robots that do not fit the minibatch."""


@dataclass(frozen=True)
class Measured:
    """A number and where it comes from (a bench.json key and the machine, or a command-line option)."""

    value: float
    source: str


@dataclass(frozen=True)
class Rates:
    """The measurements a plan is computed from."""

    simulation: Measured  # robot-steps/s of one worker on a core of its own
    learner: Measured | None  # s of update per sample on the plan's device; None: not measured there
    worker_mb: Measured  # a worker process without robots
    robot_mb: Measured  # each robot in a worker
    node_cores: int  # cores of the machine the simulation rate was measured on (a cluster node "like" it)
    node: str  # that machine, e.g. "AMD EPYC, 2 cores"
    learner_mini_epochs: int | None = None  # the update's passes over the samples when `learner` was measured


def _read_bench(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as error:
        raise BudgetError(f"{path} is not a readable bench file ({error}); run `make bench` to write it") from None


def _shown(path: Path) -> str:
    """`path` as a source names it: relative to the checkout when it is in it (figures/bench.json)."""
    try:
        return str(path.resolve().relative_to(BENCH_FILE.parents[1]))
    except ValueError:
        return str(path)


def _node(bench: dict[str, Any]) -> str:
    return f"{bench['machine']['cpu']}, {int(bench['machine']['cores'])} cores"


def memory_model(path: Path = BENCH_FILE) -> tuple[Measured, Measured]:
    """(MB of a worker process without robots, MB per robot) from the bench file, else the README's model.

    Raises:
        BudgetError: a bench file that is not JSON or lacks `memory_model_mb`.
    """
    bench = _read_bench(Path(path))
    if bench is None:
        fallback = f"README's memory model (no {_shown(Path(path))})"
        return Measured(DEFAULT_WORKER_MB, fallback), Measured(DEFAULT_ROBOT_MB, fallback)
    name = _shown(Path(path))
    try:
        memory, node = bench["memory_model_mb"], _node(bench)
        return (Measured(memory["per_worker_process"], f"{name} memory_model_mb.per_worker_process, {node}"),
                Measured(memory["per_robot"], f"{name} memory_model_mb.per_robot, {node}"))  # fmt: skip
    except (KeyError, TypeError) as error:
        raise BudgetError(f"{path} lacks the bench figure {error}: rewrite it with `make bench`") from None


def read_rates(path: Path = BENCH_FILE, rate: float | None = None, learner_ms: float | None = None,
               device: str = "cpu") -> Rates:  # fmt: skip
    """The rates in `path` (figures/bench.json), with `rate` (robot-steps/s per worker) and `learner_ms` (ms of
    update per sample on `device`) in place of the measured ones when given.

    The bench measures its learner on the CPU: on another device the learner is not measured unless `learner_ms`
    says. Without a bench file, `rate` is needed and memory falls back to `DEFAULT_WORKER_MB`/`DEFAULT_ROBOT_MB`.

    Raises:
        BudgetError: no bench file and no `rate`, or a bench file without the keys used here.
    """
    path = Path(path)
    bench = _read_bench(path)
    if bench is None and rate is None:
        raise BudgetError(f"no measured rates: {path} does not exist; run `make bench` (repro bench --json {path}) "
                          "on the kind of machine the run will use, or pass --rate and --learner-ms")  # fmt: skip
    name = _shown(path)
    node, cores = "no bench machine", 2
    simulation = Measured(rate, "--rate") if rate is not None else None
    learner = Measured(learner_ms / 1e3, "--learner-ms") if learner_ms is not None else None
    mini_epochs = None
    worker_mb, robot_mb = memory_model(path)
    if bench is not None:
        try:
            row, cores, node = bench["learner"], int(bench["machine"]["cores"]), _node(bench)
            samples = row["robots"] * row["horizon_length"] * row["epochs_counted"]
            if simulation is None:
                simulation = Measured(samples / row["env_step_s"] / row["workers"],
                                      f"{name} learner.env_step_s: the env side of {row['epochs_counted']} epochs of "
                                      f"`{row['preset']}`-preset training, {row['robots']} robots flailing "
                                      f"({row['experiment']}) on {row['workers']} workers, {node}")  # fmt: skip
            if learner is None and device == "cpu":
                learner = Measured(row["update_s"] / samples,
                                   f"{name} learner.update_s: the same epochs' updates ({row['mini_epochs']} "
                                   f"mini-epochs of minibatch {row['minibatch_size']}), CPU, {node}")  # fmt: skip
                mini_epochs = int(row["mini_epochs"])
        except (KeyError, TypeError, ZeroDivisionError) as error:
            raise BudgetError(f"{path} lacks the bench figure {error}: rewrite it with `make bench`") from None
    return Rates(simulation, learner, worker_mb, robot_mb, cores, node, mini_epochs)


def memory_mb(robots: int, workers: int, horizon: int, worker_mb: float, robot_mb: float) -> dict[str, float]:
    """MB a run needs: "worker" (the fullest worker), "workers" (all of them), "learner" (its process and rollout
    buffers) and "total"."""
    per_worker = worker_mb + math.ceil(robots / workers) * robot_mb
    workers_mb = workers * worker_mb + robots * robot_mb
    learner = LEARNER_MB + horizon * robots * ROLLOUT_KB_PER_STEP / 1024
    return {"worker": per_worker, "workers": workers_mb, "learner": learner, "total": workers_mb + learner}


def check_minibatch(preset: Preset, minibatch: int) -> None:
    """Refuse robots whose samples per update `minibatch` (the preset's, or --set's) does not divide, naming the
    robot counts that fit: `repro run` would shrink the minibatch to a divisor of the samples, down to a few samples
    for an awkward count (`Preset.with_overrides`). Fewer samples than one minibatch make one minibatch of them all.

    Raises:
        BudgetError: `preset`'s minibatch is not `minibatch` although its samples are more than one.
    """
    batch = preset.horizon_length * preset.num_robots
    if preset.minibatch_size == minibatch or batch < minibatch:
        return
    step = minibatch // math.gcd(minibatch, preset.horizon_length)
    below, above = preset.num_robots // step * step, (preset.num_robots // step + 1) * step
    raise BudgetError(
        f"--robots {preset.num_robots}: {preset.horizon_length} steps x {preset.num_robots} robots = {batch:,} samples "
        f"per update is not a multiple of the minibatch {minibatch:,}; valid: a multiple of {step} robots "
        f"({', '.join(str(n) for n in (below, above) if n)}), fewer than {step} (one minibatch of all the "
        f"samples), or --set minibatch_size=M with M dividing {batch:,}"
    )


@dataclass(frozen=True)
class Budget:
    """One run's needs, from its experiment, preset (with --robots/--workers/--set applied), backend and device.

    `workers` is the preset's (or --workers), else one per core of `cores_here`, as `repro run` starts them.
    """

    experiment: Experiment
    preset: Preset
    backend: str
    device: str
    rates: Rates
    cores_here: int

    @property
    def workers(self) -> int:
        return self.preset.num_workers or min(self.cores_here, self.preset.num_robots)

    @property
    def robots_per_worker(self) -> int:
        return math.ceil(self.preset.num_robots / self.workers)

    @property
    def memory(self) -> dict[str, float]:
        return memory_mb(self.preset.num_robots, self.workers, self.preset.horizon_length,
                         self.rates.worker_mb.value, self.rates.robot_mb.value)  # fmt: skip

    @property
    def samples_per_update(self) -> int:
        return self.preset.horizon_length * self.preset.num_robots

    @property
    def minibatches(self) -> int:
        return self.samples_per_update // self.preset.minibatch_size

    @property
    def gradient_steps(self) -> int:
        return self.minibatches * self.preset.ppo.mini_epochs

    @property
    def episodes(self) -> int:
        return self.experiment.episodes_at(self.preset)

    @property
    def epochs(self) -> int:
        """rl_games epochs of the run (as `RunPlan.max_epochs`)."""
        return -(-self.episodes * self.preset.episode_steps // self.preset.horizon_length)

    @property
    def shared_cores(self) -> float:
        """Cores per worker: 1, or fewer when the process backend starts more workers than this machine has cores."""
        return min(1.0, self.cores_here / self.workers) if self.backend == "process" else 1.0

    @property
    def simulation_s(self) -> float:
        """Seconds of simulation per epoch: the fullest worker's robots, at the measured rate per worker."""
        return self.preset.horizon_length * self.robots_per_worker / (self.rates.simulation.value * self.shared_cores)

    @property
    def updates(self) -> bool:
        """Whether the run updates a policy (a deployment test only plays one: no learner time)."""
        return not self.experiment.is_deployment

    @property
    def learner_s(self) -> float | None:
        """Seconds of update per epoch on the plan's device; None where that is not measured."""
        if not self.updates:
            return 0.0
        return None if self.rates.learner is None else self.samples_per_update * self.rates.learner.value

    @property
    def epoch_s(self) -> float | None:
        return None if self.learner_s is None else self.simulation_s + self.learner_s

    @property
    def total_s(self) -> float | None:
        return None if self.epoch_s is None else self.epochs * self.epoch_s


@dataclass(frozen=True)
class Cluster:
    """Nodes like the bench machine (`cores` each, one worker per core, through Ray) and what each one holds."""

    nodes: int
    cores: int
    robots_per_worker: int
    node_mb: float
    seconds: float  # the run's time on them (simulation, and the learner if `learner_s` was counted)

    @property
    def workers(self) -> int:
        return self.nodes * self.cores


def cluster_within(budget: Budget, seconds: float, learner_s: float) -> Cluster | None:
    """The fewest nodes like the bench machine on which `budget`'s run takes at most `seconds`, the learner taking
    `learner_s` per epoch; None if no count does (the learner alone takes that long)."""
    preset, rates = budget.preset, budget.rates
    cores = rates.node_cores
    for nodes in range(1, math.ceil(preset.num_robots / cores) + 1):
        per_worker = math.ceil(preset.num_robots / (nodes * cores))
        total = budget.epochs * (preset.horizon_length * per_worker / rates.simulation.value + learner_s)
        if total <= seconds:
            node_mb = cores * (rates.worker_mb.value + per_worker * rates.robot_mb.value)
            return Cluster(nodes, cores, per_worker, node_mb, total)
    return None


def observation_mb_per_s(robots: int, step_s: float) -> float:
    """MB/s of observations the learner's machine receives when every robot sends one each `step_s` seconds."""
    return robots * OBSERVATION_BYTES / 2**20 / step_s


def format_mb(mb: float) -> str:
    return f"{mb / 2**20:,.1f} TB" if mb >= 2**20 else f"{mb / 1024:,.1f} GB" if mb >= 1024 else f"{mb:.0f} MB"


def format_seconds(seconds: float) -> str:
    if seconds >= 2 * DAY:
        return f"{seconds / DAY:,.1f} days"
    if seconds >= 2 * 3600:
        return f"{seconds / 3600:.1f} hours"
    if seconds >= 120:
        return f"{seconds / 60:.1f} minutes"
    return f"{seconds:.1f} s" if seconds < 10 else f"{seconds:.0f} s"


class _Sources:
    """Footnotes: each distinct source once, numbered in order of use."""

    def __init__(self):
        self.found: list[str] = []

    def __call__(self, measured: Measured | str) -> str:
        source = measured.source if isinstance(measured, Measured) else measured
        if source not in self.found:
            self.found.append(source)
        return f"[{self.found.index(source) + 1}]"


def plan_lines(budget: Budget, available_mb: float | None = None, cluster: bool | None = None) -> list[str]:
    """What `repro plan` prints for `budget`: one line per number, each with its source's footnote.

    `available_mb` is this machine's free memory (the process backend's runs must fit it); `cluster` adds the nodes
    that fit the run in a day (default: for a run longer than a day, or the `paper` preset).
    """
    p, rates, mem, cite = budget.preset, budget.rates, budget.memory, _Sources()
    width = 19
    lines = [f"{budget.experiment.name} at preset {p.name}: {p.num_robots:,} robots, {budget.episodes} episodes of "
             f"{p.episode_steps} steps, robot {p.robot}; backend {budget.backend}, "
             f"learner on {budget.device}"]  # fmt: skip

    def row(label: str, text: str) -> None:
        lines.append(f"  {label:<{width}}{text}")

    if p.num_workers:
        why = "--workers, else the preset's"
    else:
        why = f"one per core of this machine's {budget.cores_here}"
        if budget.backend == "ray":
            why += "; on a cluster pass --workers: one per core of its nodes"
    row("workers", f"{budget.workers:,} ({why})")
    row("robots per worker", f"{budget.robots_per_worker:,}")
    row("memory per worker", f"{format_mb(mem['worker'])} = {rates.worker_mb.value:.0f} MB {cite(rates.worker_mb)} + "
        f"{budget.robots_per_worker:,} robots x {rates.robot_mb.value:.1f} MB {cite(rates.robot_mb)}")  # fmt: skip
    where = "on the workers' nodes" if budget.backend == "ray" else "on this machine"
    row("memory in total", f"{format_mb(mem['total'])}: the workers {format_mb(mem['workers'])} {where}, the learner "
        f"{format_mb(mem['learner'])} ({LEARNER_MB} MB + its rollout buffers) {cite(ESTIMATE)}")  # fmt: skip
    if budget.backend == "process" and available_mb is not None:
        fits = mem["total"] <= available_mb
        row("", f"this machine has {format_mb(available_mb)} available: "
            + ("it fits" if fits else "it does not fit (repro run refuses it): fewer --robots, or --backend ray"))
    row("samples per update", f"{budget.samples_per_update:,} = {p.horizon_length} steps x {p.num_robots:,} robots")
    row("gradient steps", f"{budget.gradient_steps:,} per update = {budget.minibatches:,} minibatch"
        f"{'es' * (budget.minibatches != 1)} of {p.minibatch_size:,} x {p.ppo.mini_epochs} mini-epochs")  # fmt: skip
    row("epochs", f"{budget.epochs:,} = {budget.episodes} episodes x {p.episode_steps} steps / {p.horizon_length} "
        "steps per epoch")  # fmt: skip
    shared = "" if budget.shared_cores == 1 else f" x {budget.shared_cores:.2f} (more workers than cores)"
    row("simulation", f"{format_seconds(budget.simulation_s)} per epoch = {p.horizon_length} steps x "
        f"{budget.robots_per_worker:,} robots / {rates.simulation.value:.0f} robot-steps/s per worker{shared} "
        f"{cite(rates.simulation)}")  # fmt: skip
    if not budget.updates:
        row("learner", "none: a deployment test plays its policy, it does not update it")
    elif rates.learner is None:
        row("learner", f"not measured on {budget.device}: run scripts/gpu_check.py there and pass its --learner-ms")
    else:
        row("learner", f"{format_seconds(budget.learner_s)} per epoch = {budget.samples_per_update:,} samples x "
            f"{rates.learner.value * 1e3:.3f} ms {cite(rates.learner)}")  # fmt: skip
        if rates.learner_mini_epochs and rates.learner_mini_epochs != p.ppo.mini_epochs:
            row("", f"(measured at {rates.learner_mini_epochs} mini-epochs; this run makes {p.ppo.mini_epochs})")
    if budget.total_s is not None:
        row("time", f"{format_seconds(budget.epoch_s)} per epoch, {format_seconds(budget.total_s)} in total")
    else:
        row("time", f"{format_seconds(budget.simulation_s)} of simulation per epoch, "
            f"{format_seconds(budget.epochs * budget.simulation_s)} in total, plus the learner's updates")  # fmt: skip
    if cluster is None:
        cluster = (budget.total_s or budget.epochs * budget.simulation_s) > DAY or p.name == "paper"
    if cluster:
        lines += _cluster_lines(budget, cite)
    lines.append("sources:")
    lines += [f"  [{k}] {source}" for k, source in enumerate(cite.found, 1)]
    return lines


def _cluster_lines(budget: Budget, cite: _Sources) -> list[str]:
    rates, epochs = budget.rates, budget.epochs
    lines = [f"in a day, on nodes of {rates.node_cores} cores like the bench machine ({rates.node}) "
             f"{cite(rates.simulation)}, one worker per core through Ray:"]  # fmt: skip

    def nodes_line(found: Cluster | None, what: str) -> str:
        if found is None:
            return f"  {what}: no number of nodes"
        return (f"  {what}: {found.nodes:,} nodes (--backend ray --workers {found.workers:,}), "
                f"{found.robots_per_worker:,} robots per worker, {format_mb(found.node_mb)} per node, "
                f"{format_seconds(found.seconds)}")  # fmt: skip

    lines.append(nodes_line(cluster_within(budget, DAY, 0.0), "the simulation alone"))
    if not budget.updates:
        return lines
    half_day = DAY / 2 / epochs  # s per update that leave the simulation half the day
    learner_s = budget.learner_s
    chosen = None if learner_s is None else cluster_within(budget, DAY, learner_s)
    if learner_s is None:
        lines.append(f"  the learner: not measured on {budget.device}; the whole run fits a day only with an update "
                     f"under {DAY / epochs:.1f} s ({epochs:,} updates in a day)")  # fmt: skip
    elif chosen is not None:
        lines.append(nodes_line(chosen, f"the whole run, the learner on {budget.device} taking "
                                f"{format_seconds(epochs * learner_s)}"))  # fmt: skip
    else:
        lines.append(f"  the learner on {budget.device} alone takes {format_seconds(epochs * learner_s)} "
                     f"({learner_s:.1f} s per update {cite(rates.learner)}): no number of nodes fits the run in a "
                     "day")  # fmt: skip
        lines.append(f"  its {epochs:,} updates fit a day at under {DAY / epochs:.1f} s each, "
                     f"{learner_s / (DAY / epochs):.1f}x faster (a GPU: --device cuda; scripts/gpu_check.py measures "
                     "it)")  # fmt: skip
    if chosen is None:
        chosen = cluster_within(budget, DAY, half_day)
        lines.append(nodes_line(chosen, f"with updates of {half_day:.1f} s (half the day)"))
    if chosen is not None:
        step_s = chosen.robots_per_worker / rates.simulation.value
        lines.append(f"  the learner's machine then receives at least "
                     f"{observation_mb_per_s(budget.preset.num_robots, step_s):,.0f} MB/s (every {step_s:.2f} s, "
                     f"{OBSERVATION_SIZE} float32 per robot) {cite(ESTIMATE)}")  # fmt: skip
    return lines
