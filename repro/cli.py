"""The `repro` command: list, run, reproduce, figures, bench, render."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from repro.experiments.presets import PRESET_CHANGES, PRESETS, Preset
from repro.experiments.registry import EXPERIMENTS

DEFAULT_PRESET = "cpu"


def _preset(args) -> Preset:
    """The preset named on the command line, with --robots / --episodes applied; a changed preset is renamed."""
    preset = PRESETS[args.preset]
    changed = preset.with_overrides(num_robots=args.robots, episodes=args.episodes)
    if changed != preset:
        suffix = "".join(f"-{k}{v}" for k, v in (("robots", args.robots), ("episodes", args.episodes)) if v)
        changed = dataclasses.replace(changed, name=preset.name + suffix)
    return changed


def _spec(args, name: str):
    from repro.experiments.training import RunSpec

    experiment = EXPERIMENTS[name]
    if getattr(args, "reward_graph", None):
        from repro.rewards.structures import load_structure

        if experiment.is_deployment:
            raise ValueError(f"--reward-graph trains a new policy; {name!r} deploys the trained full policy")
        structure = load_structure(args.reward_graph)
        experiment = dataclasses.replace(experiment, name=f"{name}-{structure.name}", reward=structure,
                                         summary=f"{experiment.summary}; reward graph {args.reward_graph}")  # fmt: skip
    return RunSpec(experiment, _preset(args), args.seed, Path(args.results), args.backend, args.ray_address)


def run_one(args, name: str) -> dict:
    spec = _spec(args, name)
    print(f"{name}: preset {spec.preset.name} ({spec.preset.num_robots} robots, {spec.preset.episodes} episodes), "
          f"seed {spec.seed}, results in {spec.path}", file=sys.stderr)  # fmt: skip
    if spec.experiment.is_deployment:
        from repro.experiments.evaluation import evaluate

        return evaluate(spec, progress=not args.quiet)
    from repro.experiments.training import train

    return train(spec, resume=args.resume, progress=not args.quiet)


def cmd_list(args) -> int:
    width = max(len(n) for n in EXPERIMENTS)
    for experiment in EXPERIMENTS.values():
        print(f"{experiment.name:<{width}}  [{', '.join(experiment.tags)}] {experiment.summary}")
    print("\npresets:")
    for name, change in PRESET_CHANGES.items():
        print(f"  {name:<7} {change}")
    return 0


def cmd_run(args) -> int:
    meta = run_one(args, args.name)
    print(f"{args.name}: {meta['status']}, {meta.get('steps_per_second') or 0:,.0f} robot-steps/s")
    return 0


def cmd_reproduce(args) -> int:
    """Every training experiment, then every deployment test; finished runs are skipped, unfinished resumed."""
    args.resume = True
    for experiment in EXPERIMENTS.training + EXPERIMENTS.deployment:
        meta = run_one(args, experiment.name)
        print(f"{experiment.name}: {meta['status']}", file=sys.stderr)
    return 0


def cmd_figures(args) -> int:
    from repro.plots.figures import main as draw_figures
    from repro.results import ResultsError

    try:
        written = draw_figures(Path(args.results), Path(args.out))
    except ResultsError as error:
        print(f"repro figures: {error}", file=sys.stderr)
        return 1
    for path in written:
        print(path)
    return 0


def cmd_render(args) -> int:
    from repro.experiments.rendering import render_policy

    for path in render_policy(Path(args.checkpoint), EXPERIMENTS[args.experiment], PRESETS[args.preset],
                              Path(args.out), steps=args.steps, seed=args.seed,
                              stochastic=args.stochastic):  # fmt: skip
        print(path)
    return 0


def cmd_bench(argv: list[str]) -> int:
    from repro.bench import main as bench_main

    return bench_main(argv)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="repro", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    commands.add_parser("list", help="experiment names and presets, one line each").set_defaults(func=cmd_list)

    def training_options(p):
        p.add_argument("--preset", default=DEFAULT_PRESET, choices=list(PRESETS))
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--robots", type=int, help="override the preset's number of robots")
        p.add_argument("--episodes", type=int, help="override the preset's number of episodes")
        p.add_argument("--results", default="results", help="results folder (default: results)")
        p.add_argument("--backend", default="process", choices=["process", "ray"], help="simulation workers")
        p.add_argument("--ray-address", help="Ray cluster to join (default: RAY_ADDRESS, else a local Ray)")
        p.add_argument("--quiet", action="store_true", help="no progress line")

    run = commands.add_parser("run", help="train (or deploy-test) one experiment by name")
    run.add_argument("name", choices=list(EXPERIMENTS), metavar="NAME", help=f"one of: {', '.join(EXPERIMENTS)}")
    run.add_argument("--resume", action="store_true", help="continue an unfinished run from its last checkpoint")
    run.add_argument("--reward-graph", metavar="JSON", help="train with your own reward structure (see README)")
    training_options(run)
    run.set_defaults(func=cmd_run)

    reproduce = commands.add_parser("reproduce", help="every experiment, then the deployment tests")
    training_options(reproduce)
    reproduce.set_defaults(func=cmd_reproduce)

    figures = commands.add_parser("figures", help="redraw figures/ from results/ only")
    figures.add_argument("--results", default="results")
    figures.add_argument("--out", default="figures")
    figures.set_defaults(func=cmd_figures)

    render = commands.add_parser("render", help="play a checkpoint headless: filmstrip PNG and GIF")
    render.add_argument("--checkpoint", required=True)
    render.add_argument("--experiment", default="full", choices=list(EXPERIMENTS))
    render.add_argument("--preset", default=DEFAULT_PRESET, choices=list(PRESETS))
    render.add_argument("--out", default="figures")
    render.add_argument("--steps", type=int, default=None, help="control steps to play (default: one episode)")
    render.add_argument("--seed", type=int, default=0)
    render.add_argument("--stochastic", action="store_true", help="sample actions as in training (default: mean)")
    render.set_defaults(func=cmd_render)

    commands.add_parser("bench", help="simulation throughput vs the naive PyBullet baseline", add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["bench"]:
        return cmd_bench(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (FileExistsError, FileNotFoundError, ValueError) as error:
        print(f"repro {args.command}: {error}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
