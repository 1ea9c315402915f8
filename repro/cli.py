"""The `repro` command: list, status, plan, run, reproduce, figures, bench, render, inspect, ladder."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import statistics
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

from repro import bench
from repro.envs.pool import available_cores
from repro.envs.robots import ROBOTS
from repro.errors import ReproError, RunInterrupted, UsageError
from repro.experiments import budget
from repro.experiments.device import DEFAULT_DEVICE, DEVICE_SPELLINGS, parse_device
from repro.experiments.presets import PRESET_CHANGES, PRESETS, Preset, parse_setting, with_settings
from repro.experiments.registry import (
    CAMPAIGN_SEEDS,
    DEFAULT_CAMPAIGN_SEEDS,
    EXPERIMENTS,
    Experiment,
    campaign,
    with_rewards,
)
from repro.machine import cpu as machine_cpu
from repro.rewards.skills import DEFAULT_REWARDS, REWARD_VERSIONS

if TYPE_CHECKING:
    from repro.experiments.plan import RunPlan

DEFAULT_PRESET = "cpu"
DEFAULT_RESULTS = "results"
MEMORY_FRACTION = 0.9  # of the memory available now
# `repro status` estimates from the finished runs made on this CPU model once there are this many (one run's speed
# says as much about what shared its cores as about the machine), else from every finished run.
SAME_CPU_RUNS = 3


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors: `repro run: error: ... (see repro run --help)`, exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def count(minimum: int):
    """An argparse type: an integer of at least `minimum`."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
        return value

    parse.__name__ = "integer"  # argparse names the type in its messages
    return parse


def positive(text: str) -> float:
    """An argparse type: a number above 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def _preset(args) -> Preset:
    """The preset named on the command line with --robots / --episodes / --workers applied.

    Only a real change renames it (`cpu-robots16`): a flag equal to the preset's value is the preset itself. The
    physics is named unless it is v1, whatever the preset's default (`results.run_name`). The worker count is where
    the robots run, not what they compute, so it never renames.
    """
    base = PRESETS[args.preset]
    wanted = (("robots", "num_robots", args.robots), ("episodes", "episodes", args.episodes),
              ("", "robot", getattr(args, "robot", None)))  # fmt: skip
    changed = [(label, key, value) for label, key, value in wanted if value is not None and getattr(base, key) != value]
    preset = base.with_overrides(**{key: value for _, key, value in changed})
    settings = {}
    for text in getattr(args, "set", None) or []:
        try:
            key, value = parse_setting(base, text)
        except ValueError as error:
            raise UsageError(f"--set: {error}") from None
        current = getattr(base.ppo, key[4:]) if key.startswith("ppo.") else getattr(base, key)
        if current != value:
            settings[key] = value
    try:
        preset = with_settings(preset, settings)
    except ValueError as error:  # e.g. a minibatch that does not divide the batch
        raise UsageError(f"--set: {error}") from None
    changed += [(key.removeprefix("ppo."), key, value) for key, value in settings.items() if key != "physics"]
    labels = [f"{label}{_short(value)}" for label, _, value in changed]
    from repro.results import run_name  # pandas loads late

    preset = dataclasses.replace(preset, name=run_name(base.name, labels, preset.physics))
    workers = getattr(args, "workers", None)
    if workers is not None and workers > preset.num_robots:
        raise UsageError(f"--workers {workers} is more than the {preset.num_robots} robots: every worker needs at "
                         f"least one robot; use --workers 1 to {preset.num_robots}")  # fmt: skip
    if workers is None and preset.num_workers is not None and preset.num_workers > preset.num_robots:
        workers = preset.num_robots  # the preset's default, fitted to fewer robots
    return preset if workers is None else dataclasses.replace(preset, num_workers=workers)


def _short(value) -> str:
    return ",".join(map(str, value)) if isinstance(value, tuple) else str(value)


def _check_memory(preset: Preset, backend: str) -> None:
    """Refuse up front a run this machine cannot hold, rather than swap for minutes and fail."""
    if backend != "process":
        return  # Ray actors run on the cluster's machines
    workers = preset.num_workers or min(available_cores(), preset.num_robots)
    worker, robot = budget.memory_model()  # `repro bench`'s, see `repro plan`
    needed = budget.memory_mb(preset.num_robots, workers, preset.horizon_length, worker.value, robot.value)["total"]
    available = _available_mb()
    if available is not None and needed > MEMORY_FRACTION * available:
        raise ReproError(
            f"{preset.num_robots} robots need about {budget.format_mb(needed)} of memory ({robot.value:.0f} MB per "
            f"robot, {worker.value:.0f} MB per worker, {budget.LEARNER_MB} MB for the learner); this machine has "
            f"{budget.format_mb(available)} available: use fewer --robots, or --backend ray on a cluster"
        )


def _available_mb() -> float | None:
    try:
        with open("/proc/meminfo", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES") / 2**20
    except (ValueError, OSError, AttributeError):
        return None


def _check_writable(folder: Path, what: str) -> None:
    """The folder exists (created if needed) and accepts files; else one line saying why."""
    if folder.exists() and not folder.is_dir():
        raise ReproError(f"{what} {folder} is a file, not a folder: pass another path")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as error:
        raise ReproError(f"cannot write {what} in {folder}: {error.strerror or error}") from None


def _plan(args, name: str):
    """The run plan of experiment `name` as the command line asks for it (built once per run)."""
    from repro.experiments.plan import RunPlan

    experiment = EXPERIMENTS[name]
    if getattr(args, "reward_graph", None):
        if experiment.is_deployment:
            raise UsageError(f"--reward-graph trains a new policy; {name!r} deploys the trained full policy")
        experiment = with_reward_graph(experiment, args.reward_graph)
    rewards = getattr(args, "rewards", None)
    if rewards is not None and rewards != DEFAULT_REWARDS and experiment.is_deployment:
        raise UsageError(f"--rewards {rewards} trains a new policy; {name!r} deploys the trained full policy")
    experiment = with_rewards(experiment, rewards)  # named <experiment>-rewards_<version> unless v1
    return RunPlan(experiment, _preset(args), args.seed, Path(args.results), args.backend, args.ray_address)


def with_reward_graph(experiment: Experiment, path: str | Path) -> Experiment:
    """`experiment` trained with the reward structure in the JSON file `path`, named `<experiment>-<graph name>`."""
    from repro.rewards.structures import load_structure

    try:
        structure = load_structure(path)
    except ValueError as error:  # load_structure's way of naming the file and the problem
        raise ReproError(str(error)) from None
    return dataclasses.replace(experiment, name=f"{experiment.name}-{structure.name}", reward=structure,
                               summary=f"{experiment.summary}; reward graph {path}")  # fmt: skip


def _same_command(args, name: str, resume: bool = True) -> str:
    """The `repro run` command for this run (to quote in messages), with the user's own options."""
    parts = ["repro run", name, "--preset", args.preset]
    for flag, value in (("--robots", args.robots), ("--episodes", args.episodes), ("--workers", args.workers)):
        if value is not None:
            parts += [flag, str(value)]
    if args.seed:
        parts += ["--seed", str(args.seed)]
    if args.results != DEFAULT_RESULTS:
        parts += ["--results", str(args.results)]
    if getattr(args, "reward_graph", None):
        parts += ["--reward-graph", str(args.reward_graph)]
    if getattr(args, "rewards", None):
        parts += ["--rewards", args.rewards]
    if getattr(args, "device", DEFAULT_DEVICE) != DEFAULT_DEVICE:
        parts += ["--device", args.device]
    return " ".join(parts + (["--resume"] if resume else []))


def _import_training():
    """Import the trainer with standard output muted: PyBullet prints its build time when it loads."""
    from repro.experiments import runs

    with runs.quiet_output(Path(os.devnull)):
        import repro.experiments.training  # noqa: F401


def run_one(args, name: str) -> tuple[dict, RunPlan]:
    """Validate everything up front (arguments, memory, the checkpoint a deployment plays, the results folder), then
    train or deploy-test; returns the run's metadata and its plan."""
    _import_training()
    plan = _plan(args, name)
    return _run_plan(args, plan), plan


def _run_plan(args, plan: RunPlan) -> dict:
    from repro.experiments.device import check_device

    name = plan.experiment.name
    device = check_device(getattr(args, "device", DEFAULT_DEVICE))  # no CUDA, no such GPU: one line, nothing written
    _check_memory(plan.preset, plan.backend)
    trained = _trained_checkpoint(args, plan) if plan.experiment.is_deployment else None
    _check_writable(plan.results_dir, "results")
    print(f"{name}: preset {plan.preset.name} ({plan.num_robots} robots, {plan.episodes} episodes), "
          f"seed {plan.seed}, results in {plan.path}", file=sys.stderr)  # fmt: skip
    if trained is not None:
        return _deploy(args, plan, trained)
    from repro.experiments.training import train

    fork_from = getattr(args, "fork_from", None)
    return train(plan, resume=args.resume, progress=not args.quiet, allow_code_change=args.allow_code_change,
                 fork_from=Path(fork_from) if fork_from else None, device=device)  # fmt: skip


def _trained_checkpoint(args, plan) -> tuple[int, Path]:
    """The final policy a deployment test plays, or one line saying which command makes it."""
    from repro.experiments.evaluation import trained_checkpoint

    trained = dataclasses.replace(plan, experiment=EXPERIMENTS[plan.experiment.evaluates])
    try:
        found = trained_checkpoint(trained)
    except FileNotFoundError:
        raise ReproError(
            f"{plan.experiment.name} plays the trained {trained.experiment.name} policy, and {trained.checkpoint_dir} "
            f"holds no finished one: run `{_same_command(args, trained.experiment.name, resume=False)}` first"
        ) from None
    if found[0] < trained.episodes:
        print(f"{plan.experiment.name}: the finished {trained.experiment.name} run ended after {found[0]} of its "
              f"{trained.episodes} episodes; playing that policy", file=sys.stderr)  # fmt: skip
    return found


def _deploy(args, plan, checkpoint: tuple[int, Path]) -> dict:
    from repro.experiments import runs
    from repro.experiments.evaluation import evaluate

    with contextlib.ExitStack() as stack:
        stack.enter_context(runs.run_lock(plan.path))
        stop = stack.enter_context(runs.StopSignals(shield_children=plan.backend == "process"))
        stack.enter_context(runs.quiet_output(runs.log_path(plan.path)))
        stack.enter_context(runs.guarded(plan.writer, stop))
        return evaluate(plan, progress=not args.quiet, checkpoint=checkpoint)


def cmd_list(args) -> int:
    width = max(len(n) for n in EXPERIMENTS)
    for experiment in EXPERIMENTS.values():
        print(f"{experiment.name:<{width}}  [{', '.join(experiment.tags)}] {experiment.summary}")
    print("\npresets:")
    for name, change in PRESET_CHANGES.items():
        print(f"  {name:<7} {change}")
    return 0


def campaign_status(results_dir: Path, preset: str, seeds: int | None = None) -> list[str]:
    """One line per run of the campaign at `preset`: finished, how many episodes an unfinished one has, or not
    started; then how many are finished and, at a registered preset, the episodes left and their time at the median
    speed of the finished training runs. A registered preset is today's (`cpu`: the `cpu-physicsv2-*` folders);
    another name is a run folder's preset as written (`cpu-physicsv2-robots128`)."""
    from repro.results import ResultsError, RunWriter, parse_run_folder, read_run, run_dir, run_name

    registered = PRESETS.get(preset)
    if registered is not None:
        preset = run_name(preset, [], registered.physics)
    lines, finished, started = [], 0, 0
    left, speeds = 0, []  # episodes still to play; the finished training runs' robot-steps/s
    plan = campaign(0, seeds)
    width = max(len(e.name) for e, _ in plan)
    for experiment, seed in plan:
        folder = run_dir(results_dir, experiment.name, preset, seed)
        if not (folder / "run.json").is_file():
            state = "not started"
            if registered is not None:
                left += experiment.episodes_at(registered)
        else:
            started += 1
            try:
                meta = read_run(folder)
                done = len(RunWriter(results_dir, experiment.name, preset, seed).completed_episodes())
                planned = meta.get("episodes", "?")
                state = f"{meta['status']}, {done} of {planned} episodes"
                finished += meta["status"] == "finished"
                if meta["status"] != "finished" and isinstance(planned, int):
                    left += planned - done
                trained = experiment.updates and not experiment.is_deployment
                if meta["status"] == "finished" and trained and meta.get("steps_per_second"):
                    machine = meta.get("machine")
                    speeds.append((meta["steps_per_second"], isinstance(machine, dict) and machine.get("cpu")))
            except ResultsError as error:
                state = f"unreadable: {error}"
        lines.append(f"{experiment.name:<{width}}  seed {seed}  {state}")
    if not started:
        found = sorted({parse_run_folder(f).preset for f in Path(results_dir).glob("*/*-seed[0-9]*") if f.is_dir()})
        lines.append(f"no campaign runs at preset {preset!r} in {results_dir}; presets with runs: "
                     f"{', '.join(found) or 'none'}")
    then = "`repro reproduce` continues where they stopped"
    if finished == len(plan):
        then = "the campaign is complete; `repro figures` draws it"
    lines.append(f"{finished} of {len(plan)} campaign runs finished at preset {preset} in {results_dir}; {then}")
    if left and registered is not None:
        robot_steps = left * registered.num_robots * registered.episode_steps
        estimate = f"{left} episodes ({robot_steps:,} robot-steps) left"
        cpu = machine_cpu().name
        here = [speed for speed, made_on in speeds if cpu and made_on == cpu]  # machines differ about 2x in speed
        here = here if len(here) >= SAME_CPU_RUNS else []
        if speeds:
            chosen = here or [speed for speed, _ in speeds]
            speed = statistics.median(chosen)
            hours = robot_steps / speed / 3600
            time_left = f"{hours:.1f} hours" if hours >= 1 else f"{hours * 60:.0f} minutes"
            runs = f"{len(chosen)} finished training run" + ("" if len(chosen) == 1 else "s")
            where = f"on this machine's CPU ({cpu})" if here else "here (on the machines that made them)"
            estimate += f": about {time_left} at {speed:.0f} robot-steps/s, the median speed of the {runs} {where}"
        lines.append(estimate)
    return lines


def cmd_plan(args) -> int:
    """What a run needs (`repro.experiments.budget`), from the bench's measurements or --rate/--learner-ms: nothing
    is simulated and torch is not imported."""
    parse_device(args.device)
    base = PRESETS[args.preset]
    preset = _preset(args)
    minibatch = base.minibatch_size
    for text in args.set or []:
        key, value = parse_setting(base, text)  # _preset has checked them
        minibatch = value if key == "minibatch_size" else minibatch
    budget.check_minibatch(preset, minibatch)
    rates = budget.read_rates(args.bench, args.rate, args.learner_ms, args.device)
    needs = budget.Budget(EXPERIMENTS[args.name], preset, args.backend, args.device, rates, available_cores())
    print("\n".join(budget.plan_lines(needs, _available_mb())))
    return 0


def cmd_status(args) -> int:
    print("\n".join(campaign_status(Path(args.results), args.preset, args.seeds)))
    return 0


def cmd_run(args) -> int:
    meta, plan = run_one(args, args.name)
    print(f"{plan.experiment.name}: {meta['status']}, {meta.get('steps_per_second') or 0:,.0f} robot-steps/s")
    if not plan.experiment.is_deployment:
        from repro.experiments import runs

        print(f"checkpoint in {plan.checkpoint_dir} (a finished run keeps its final policy only); rl_games' output and "
              f"TensorBoard summaries in {runs.log_path(plan.path).parent}", file=sys.stderr)  # fmt: skip
    return 0


def cmd_reproduce(args) -> int:
    """The campaign (`registry.campaign`): every experiment at its seeds, the deployment tests after each round's
    full run; finished runs are skipped, unfinished resumed."""
    args.resume = True
    first = args.seed
    plan = campaign(first, args.seeds)
    for k, (experiment, seed) in enumerate(plan, 1):
        args.seed = seed
        meta, _ = run_one(args, experiment.name)
        print(f"[{k}/{len(plan)}] {experiment.name} seed {seed}: {meta['status']}", file=sys.stderr)
    return 0


def cmd_figures(args) -> int:
    from repro.plots import documents, stale_figures
    from repro.plots.figures import main as draw_figures

    _check_writable(Path(args.out), "figures")
    if args.study:
        from repro.plots.study import write_study

        for path in write_study(Path(args.results), Path(args.out), args.study):
            print(path)
        return 0

    def log(line: str) -> None:
        print(line.replace("pass preset= to draw those", "pass --preset NAME to draw those"), file=sys.stderr)

    written = draw_figures(Path(args.results), Path(args.out), preset=args.preset, log=log, seeds=args.seeds,
                           force=args.force, workers=args.jobs, rewards=args.rewards)  # fmt: skip
    for path in written:
        print(path)
    for document in documents.documents():  # README.md and docs/*.md show some of the tables: filled from them
        if changed := documents.fill(document, written):
            print(f"{document}: {changed} table(s) filled in from {args.out}", file=sys.stderr)
    stale = stale_figures(Path(args.out), written)
    if stale and args.prune:
        for path in stale:
            path.unlink()
        print(f"removed {len(stale)} stale figure(s): {', '.join(str(p) for p in stale)}", file=sys.stderr)
    elif stale:
        print(f"stale, not redrawn (their results are not at this preset): {', '.join(str(p) for p in stale)}; "
              "--prune removes them", file=sys.stderr)  # fmt: skip
    return 0


class CheckpointRun(NamedTuple):
    """What to play a checkpoint in: its run folder's experiment, preset and seed, overridden by the flags."""

    experiment: Experiment
    preset: Preset
    seed: int
    as_trained: bool  # the run folder's own experiment and preset: what the checkpoint was trained in


def _checkpoint_run(args, command: str) -> CheckpointRun:
    """Where to play `args.checkpoint` (`CheckpointRun`)."""
    from repro.experiments.rendering import check_checkpoint, run_of_checkpoint

    checkpoint = Path(args.checkpoint)
    check_checkpoint(checkpoint)
    found = run_of_checkpoint(checkpoint)  # (experiment, preset, seed) of the run folder it was saved in
    if found is None and (args.experiment is None or args.preset is None):
        print(f"repro {command}: {checkpoint} is not in a run folder with a run.json; playing it as experiment "
              f"{args.experiment or 'full'} at preset {args.preset or DEFAULT_PRESET}", file=sys.stderr)  # fmt: skip
    experiment, preset, seed = found or (EXPERIMENTS["full"], PRESETS[DEFAULT_PRESET], 0)
    experiment = EXPERIMENTS[args.experiment] if args.experiment else experiment
    preset = PRESETS[args.preset] if args.preset else preset
    as_trained = found is not None and found[:2] == (experiment, preset)
    return CheckpointRun(experiment, preset, seed if args.seed is None else args.seed, as_trained)


def cmd_render(args) -> int:
    from repro.experiments.rendering import render_policy

    run = _checkpoint_run(args, "render")
    for path in render_policy(Path(args.checkpoint), run.experiment, run.preset, Path(args.out), steps=args.steps,
                              seed=run.seed, stochastic=args.stochastic, best_of=args.best_of):  # fmt: skip
        print(path)
    return 0


def cmd_inspect(args) -> int:
    from repro.experiments.rendering import inspect_policy

    checkpoint = Path(args.checkpoint)
    run = _checkpoint_run(args, "inspect")
    record_in = checkpoint.parent.parent if run.as_trained else None  # poses belong to the run that made it
    print(inspect_policy(checkpoint, run.experiment, run.preset, robots=args.robots, seed=run.seed, steps=args.steps,
                         stochastic=not args.mean_actions, log=lambda line: print(line, file=sys.stderr),
                         record_in=record_in))  # fmt: skip
    return 0


def cmd_ladder(args) -> int:
    """The ladder tables (`repro.rewards.ladder.report`); with --check, exit status 1 when graph's ladder breaks."""
    from repro.rewards.canonical import ROBOTS as CANONICAL_ROBOTS
    from repro.rewards.ladder import LADDER_STRUCTURES, failures, report, structure_of

    checked = "graph"
    if args.reward_graph:
        from repro.rewards.structures import load_structure

        try:
            checked = load_structure(args.reward_graph)
        except ValueError as error:  # names the file and the problem
            raise ReproError(str(error)) from None
    versions = args.rewards or ([checked.rewards] if args.reward_graph else list(REWARD_VERSIONS))
    robots = args.robot or list(CANONICAL_ROBOTS)
    structures = (*LADDER_STRUCTURES, checked) if args.reward_graph else LADDER_STRUCTURES
    print(report(versions, robots, structures, checked), end="")
    broken = [f"{version} on {robot}, {line}" for version in versions for robot in robots
              for line in failures(structure_of(checked, version), robot)]  # fmt: skip
    if args.check and broken:
        name = checked.name if args.reward_graph else checked
        print(f"repro ladder: {name}'s ladder breaks in {len(broken)} place(s):\n  " + "\n  ".join(broken),
              file=sys.stderr)  # fmt: skip
        return 1
    return 0


def cmd_migrate(args) -> int:
    from repro.experiments.migration import migrate

    moves = migrate(args.results, dry_run=args.dry_run)
    root = Path(args.results)
    for folder, target in moves:
        print(f"{folder.relative_to(root)} -> {target.relative_to(root)}")
    done = "would be renamed" if args.dry_run else "renamed"
    print(f"repro migrate: {len(moves)} run(s) {done} under {root}" if moves else
          f"repro migrate: every run under {root} has today's name")  # fmt: skip
    return 0


def cmd_bench(args) -> int:
    if args.robots is not None and args.robots < args.workers:
        raise UsageError(f"--robots ({args.robots}) must be at least --workers ({args.workers})")
    return bench.main(args.workers, args.robots, args.seconds, args.quick, args.json)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="repro", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)

    commands.add_parser("list", help="experiment names and presets, one line each").set_defaults(func=cmd_list)
    status = commands.add_parser("status", help="the campaign's runs at a preset: finished, how far, not started")
    status.add_argument("--preset", default=DEFAULT_PRESET, help=f"preset name (default {DEFAULT_PRESET})")
    status.add_argument("--results", default=DEFAULT_RESULTS)
    status.add_argument("--seeds", type=count(1), help="seeds per experiment (default: the campaign's)")
    status.set_defaults(func=cmd_status)

    def scale_options(p):  # what a run is and where it runs: `repro plan` takes these too
        p.add_argument("--preset", default=DEFAULT_PRESET, choices=list(PRESETS))
        p.add_argument("--robots", type=count(1), help="override the preset's number of robots")
        p.add_argument("--episodes", type=count(1), help="override the preset's number of episodes")
        p.add_argument("--robot", choices=sorted(ROBOTS), help="robot model (default: the preset's; paper: icub-v3)")
        p.add_argument("--set", action="append", metavar="FIELD=VALUE",
                       help="override any preset field (learning_rate=1e-3) or PPO setting (ppo.lr_schedule=linear, "
                            "ppo.kl_threshold=0.016, ppo.sigma_init=-1); renames the preset. Repeatable")  # fmt: skip
        p.add_argument("--workers", type=count(1), help="simulation worker processes (default: the preset's, else "
                       "one per core); does not change the results or the run folder")  # fmt: skip
        p.add_argument("--backend", default="process", choices=["process", "ray"], help="simulation workers")
        p.add_argument("--device", default=DEFAULT_DEVICE, metavar="DEVICE", help=f"the learner's device: "
                       f"{DEVICE_SPELLINGS}; default {DEFAULT_DEVICE}. The robots stay on CPU workers; deployment "
                       "tests play on the CPU")  # fmt: skip

    def training_options(p):
        scale_options(p)
        p.add_argument("--seed", type=count(0), default=0)
        p.add_argument("--results", default=DEFAULT_RESULTS, help="results folder (default: results)")
        p.add_argument("--ray-address", help="Ray cluster to join (default: RAY_ADDRESS, else a local Ray)")
        p.add_argument("--allow-code-change", action="store_true",
                       help="resume a run started with another code version (recorded in run.json)")  # fmt: skip
        p.add_argument("--quiet", action="store_true", help="no progress line")

    plan = commands.add_parser("plan", help="what a run needs, before it starts: workers, memory, updates, time per "
                               "epoch and in total, each with its measurement (no simulator started)")  # fmt: skip
    plan.add_argument("name", nargs="?", default="full", choices=list(EXPERIMENTS), metavar="NAME",
                      help="experiment (default full)")  # fmt: skip
    scale_options(plan)
    plan.add_argument("--rate", type=positive, metavar="ROBOT_STEPS_PER_S", help="simulation robot-steps/s of one "
                      "worker on a core of its own, instead of figures/bench.json's")  # fmt: skip
    plan.add_argument("--learner-ms", type=positive, metavar="MS", help="learner's update time per sample on "
                      "--device, instead of bench.json's (CPU only; scripts/gpu_check.py measures a GPU's)")
    plan.add_argument("--bench", type=Path, default=budget.BENCH_FILE, metavar="JSON",
                      help="the rates `repro bench --json` wrote (default: the checkout's figures/bench.json)")
    plan.set_defaults(func=cmd_plan)

    run = commands.add_parser("run", help="train (or deploy-test) one experiment by name")
    run.add_argument("name", choices=list(EXPERIMENTS), metavar="NAME", help=f"one of: {', '.join(EXPERIMENTS)}")
    run.add_argument("--resume", action="store_true", help="continue an unfinished run from its last checkpoint")
    run.add_argument("--reward-graph", metavar="JSON", help="train with your own reward structure (see README)")
    run.add_argument("--rewards", choices=list(REWARD_VERSIONS), help=f"skill rewards' version (default "
                     f"{DEFAULT_REWARDS}); another names the run <experiment>-rewards_<version> "
                     "(docs/reward-ladder.md)")  # fmt: skip
    run.add_argument("--fork-from", metavar="RUN_FOLDER", help="start from the newest checkpoint of this "
                     "unfinished run (its rows before it copied), to try a change (--set, --reward-graph) from its "
                     "policy")  # fmt: skip
    training_options(run)
    run.set_defaults(func=cmd_run)

    reproduce = commands.add_parser("reproduce", help="the campaign: every experiment at its seeds (full "
                                    f"{CAMPAIGN_SEEDS['full']}, others {DEFAULT_CAMPAIGN_SEEDS}), with the deployment "
                                    "tests; resumable")  # fmt: skip
    training_options(reproduce)
    reproduce.add_argument("--seeds", type=count(1), help="seeds per experiment, from --seed on (default: full "
                           f"{CAMPAIGN_SEEDS['full']}, every other {DEFAULT_CAMPAIGN_SEEDS})")  # fmt: skip
    reproduce.set_defaults(func=cmd_reproduce)

    figures = commands.add_parser("figures", help="redraw figures/ from results/ only")
    figures.add_argument("--results", default=DEFAULT_RESULTS)
    figures.add_argument("--out", default="figures")
    figures.add_argument("--preset", help="draw this preset's runs (default: the largest preset with a complete "
                         "episode, e.g. cpu-episodes6)")  # fmt: skip
    figures.add_argument("--rewards", choices=list(REWARD_VERSIONS), help="draw only the runs on these skill "
                         "rewards, under their experiments' own names (full-rewards_v2 as full); default: the runs on "
                         "other rewards are experiments of their own")  # fmt: skip
    figures.add_argument("--prune", action="store_true", help="remove figures the results no longer draw")
    figures.add_argument("--seeds", type=count(1), help="seeds per experiment the claims table waits for before a "
                         "verdict (default: the campaign's, as in reproduce)")  # fmt: skip
    figures.add_argument("--study", metavar="BASE", help="draw only the learning study of preset BASE and its "
                         "--set/--robot variants (study_BASE.png, .md) against their untrained floors")  # fmt: skip
    figures.add_argument("--force", action="store_true", help="redraw every figure, also those whose inputs (runs, "
                         "drawing code) are as when they were drawn")  # fmt: skip
    figures.add_argument("--jobs", type=count(1), default=available_cores(), help="processes to draw in (default: "
                         "one per core)")  # fmt: skip
    figures.set_defaults(func=cmd_figures)

    def checkpoint_options(command) -> None:
        command.add_argument("--checkpoint", required=True)
        command.add_argument("--experiment", choices=list(EXPERIMENTS), help="default: the checkpoint's run folder's")
        command.add_argument("--preset", choices=list(PRESETS), help="default: the checkpoint's run folder's")
        command.add_argument("--steps", type=count(1), default=None,
                             help="control steps to play (default: one episode)")  # fmt: skip
        command.add_argument("--seed", type=count(0), default=None, help="default: the checkpoint's run's seed")

    render = commands.add_parser("render", help="play a checkpoint headless: filmstrip PNG and GIF")
    checkpoint_options(render)
    render.add_argument("--out", default="figures")
    render.add_argument("--stochastic", action="store_true", help="sample actions as in training (default: mean)")
    render.add_argument("--best-of", type=count(1), default=1, metavar="N",
                        help="play the robots of N seeds from --seed and draw the one that gets furthest")  # fmt: skip
    render.set_defaults(func=cmd_render)

    inspect = commands.add_parser("inspect", help="play a checkpoint's robots: which condition of each skill holds "
                                  "in the states they reach")  # fmt: skip
    checkpoint_options(inspect)
    inspect.add_argument("--robots", type=count(1), default=8, help="robots to play, one episode each (default 8)")
    inspect.add_argument("--mean-actions", action="store_true", help="the policy's mean action (default: sampled "
                         "as in training)")  # fmt: skip
    inspect.set_defaults(func=cmd_inspect)

    ladder = commands.add_parser("ladder", help="each reward structure's total at each stage of the developmental "
                                 "path, at the margins robots reach (seconds, no simulation)")  # fmt: skip
    ladder.add_argument("--rewards", action="append", choices=list(REWARD_VERSIONS),
                        help="skill rewards' version to show (default: every one); repeatable")  # fmt: skip
    ladder.add_argument("--robot", action="append", choices=sorted(ROBOTS), help="robot model (default: both)")
    ladder.add_argument("--reward-graph", metavar="JSON", help="check this reward-graph file instead of graph (its own "
                        "skill rewards unless --rewards), shown beside the registered structures")  # fmt: skip
    ladder.add_argument("--check", action="store_true", help="exit status 1 when the checked ladder does not rise at "
                        "every step at every margin, or a look-alike pays as much as its stage")  # fmt: skip
    ladder.set_defaults(func=cmd_ladder)

    migrating = commands.add_parser("migrate", help="rename runs made under an earlier skill-rewards default "
                                    "to the names today's default gives them")  # fmt: skip
    migrating.add_argument("--results", default=DEFAULT_RESULTS)
    migrating.add_argument("--dry-run", action="store_true", help="list the renames and make none")
    migrating.set_defaults(func=cmd_migrate)

    timing = commands.add_parser("bench", help="simulation throughput vs the naive PyBullet baseline, one run",
                                 description=bench.__doc__.split("\n\n")[0])  # fmt: skip
    timing.add_argument("--json", type=Path, metavar="PATH", help="also write every figure to this JSON file")
    timing.add_argument("--seconds", type=positive, default=bench.TIMED_SECONDS,
                        help=f"timed seconds per case (default {bench.TIMED_SECONDS:g})")  # fmt: skip
    timing.add_argument("--workers", type=count(1), default=max(2, available_cores()),
                        help="workers of the parallel vector env row (default: cores, at least 2)")  # fmt: skip
    timing.add_argument("--robots", type=count(1), help="robots in the vector env rows (default 2 x workers)")
    timing.add_argument("--quick", action="store_true", help="a fast smoke run (figures are not measurements)")
    timing.set_defaults(func=cmd_bench)
    return parser


def _stopped(args, argv: list[str], stop: RunInterrupted) -> str:
    """What a stopped run keeps and the command that continues it."""
    again = " ".join(["repro", *argv])
    if args.command == "run" and "--resume" not in argv:
        again += " --resume"
    return (f"stopped by {stop}: the rows of finished epochs are kept and run.json says interrupted; "
            f"`{again}` continues it")  # fmt: skip


def _user_error(error: BaseException) -> bool:
    """Errors of the project's own types that a user causes: a results file, a worker that died or hung."""
    if isinstance(error, ReproError):
        return True
    for module, name in (("repro.results", "ResultsError"), ("repro.envs.pool", "WorkerError")):
        kind = getattr(sys.modules.get(module), name, None)  # not imported: cannot be the error
        if kind is not None and isinstance(error, kind):
            return True
    return False


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(argv)
    where = f"repro {args.command}"
    try:
        return args.func(args)
    except RunInterrupted as stop:
        print(f"{where}: {_stopped(args, argv, stop)}", file=sys.stderr)
        return stop.exit_status
    except KeyboardInterrupt:  # before a run had set up its own handling
        print(f"{where}: interrupted", file=sys.stderr)
        return 130
    except Exception as error:
        if not _user_error(error):
            raise  # a bug: keep the traceback
        first, *rest = str(error).strip().splitlines() or [type(error).__name__]
        log = getattr(error, "repro_log", None)  # set by runs.quiet_output, which saved the whole message there
        more = f" (the whole message is in {log})" if rest and log else "".join(f"\n  {line}" for line in rest)
        print(f"{where}: {first}{more}", file=sys.stderr)
        return getattr(error, "exit_status", 1)


if __name__ == "__main__":
    sys.exit(main())
