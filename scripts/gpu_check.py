"""The learner on a GPU, for the day one is available: the short `cpu`-preset training `repro bench` times for the
learner's share (`repro.bench.measure_learner`), with its learner on CUDA, then the same on the CPU of that machine.

    .venv/bin/python scripts/gpu_check.py                   # cuda:0, then the CPU
    .venv/bin/python scripts/gpu_check.py --device cuda:1 --epochs 6 --json figures/gpu_check.json

It prints, for each device, the seconds of env steps and of updates, the learner's share of the time and its update
time per sample, then the `repro plan --learner-ms` that plans the paper's scale with that learner. The robots run on
CPU workers either way. The cpu preset's minibatch (1024) is small for a GPU, so its time per sample is an upper
bound for the paper's minibatch of 65536. Exit status 1, in one line, where the device is unusable (no CUDA).
`--device cpu` runs the same on the CPU alone (the project's test of this script).
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from pathlib import Path
from unittest import mock

from repro import bench
from repro.envs.pool import available_cores
from repro.errors import ReproError
from repro.experiments.device import CPU, LearnerDevice, check_device
from repro.experiments.presets import CPU as CPU_PRESET


def measure(device: LearnerDevice, workers: int, robots: int | None, epochs: int) -> dict:
    """`repro.bench.measure_learner`'s row with the learner on `device`, its update's ms per sample added."""
    from repro.experiments import training

    on_device = functools.partial(training.rl_games_params, device=device)
    with mock.patch.object(training, "rl_games_params", on_device):  # measure_learner builds its params with it
        row = bench.measure_learner(workers, robots, epochs)
    samples = row["robots"] * row["horizon_length"] * row["epochs_counted"]
    return {**row, "device": device.name, "gpu": device.gpu, "mixed_precision": device.mixed_precision,
            "update_ms_per_sample": row["update_s"] / samples * 1e3}  # fmt: skip


def describe(row: dict) -> str:
    where = row["device"] + (f" ({row['gpu']}, bfloat16 autocast {'on' if row['mixed_precision'] else 'off'})"
                             if row["gpu"] else "")  # fmt: skip
    epochs, workers = row["epochs_counted"], row["workers"]
    return (f"learner on {where}: {epochs} epoch{'s' * (epochs != 1)} of the {row['preset']} preset, {row['robots']} "
            f"robots on {workers} worker{'s' * (workers != 1)}: env steps {row['env_step_s']:.2f} s, updates "
            f"{row['update_s']:.3f} s, total {row['total_s']:.2f} s; learner share {row['learner_share']:.1%}, "
            f"{row['update_ms_per_sample']:.4f} ms of update per sample")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="gpu_check", description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cuda", help="the learner's device (default cuda: cuda:0)")
    parser.add_argument("--workers", type=int, default=max(2, available_cores()), help="simulation workers")
    parser.add_argument("--robots", type=int, help=f"robots (default the cpu preset's {CPU_PRESET.num_robots})")
    parser.add_argument("--epochs", type=int, default=bench.LEARNER_EPOCHS, help="epochs; the first is not counted")
    parser.add_argument("--no-cpu", action="store_true", help="do not run the same on the CPU after")
    parser.add_argument("--json", type=Path, help="also write the rows to this file")
    args = parser.parse_args(argv)
    try:
        device = check_device(args.device)
    except ReproError as error:
        print(f"gpu_check: {error}", file=sys.stderr)
        return 1
    rows = [measure(device, args.workers, args.robots, args.epochs)]
    print(describe(rows[0]))
    if device != CPU and not args.no_cpu:
        rows.append(measure(CPU, args.workers, args.robots, args.epochs))
        print(describe(rows[1]))
        print(f"the update on {device.name} is {rows[1]['update_s'] / rows[0]['update_s']:.1f}x the CPU's speed")
    print(f"the paper's scale with this learner: repro plan --preset paper --device {device.name} "
          f"--learner-ms {rows[0]['update_ms_per_sample']:.4f}")  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
