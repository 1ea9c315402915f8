"""The learner's device: `cpu` (the default), `cuda` or `cuda:N`. The simulation always runs on CPU workers.

`parse_device` checks the spelling without importing torch (`repro plan` uses it); `check_device` also asks torch
whether this machine has that device, before a run writes anything; `LearnerDevice` is what rl_games is given.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from repro.errors import ReproError

DEFAULT_DEVICE = "cpu"
DEVICE_SPELLINGS = "cpu, cuda, cuda:N (N a GPU index from 0)"
_SPELLING = re.compile(r"cpu|cuda(:\d+)?")
# rl_games 1.6.5 autocasts the update to bfloat16 on CUDA when `mixed_precision` is set (HumanoidPPO sets it);
# bfloat16 runs natively from compute capability 8.0 (Ampere) on.
BF16_CAPABILITY = (8, 0)


class DeviceError(ReproError):
    """A `--device` this machine cannot train on, or one that is not a device at all."""


@dataclass(frozen=True)
class LearnerDevice:
    """Where rl_games trains: `name` as torch spells it, whether the update autocasts to bfloat16, which GPU."""

    name: str = DEFAULT_DEVICE
    mixed_precision: bool = False
    gpu: str | None = None  # torch.cuda.get_device_name, for run.json


CPU = LearnerDevice()


def parse_device(text: str) -> str:
    """`text` if it spells a device (`cpu`, `cuda`, `cuda:N`); no torch import, nothing checked on this machine.

    Raises:
        DeviceError: anything else, naming the valid spellings.
    """
    if not isinstance(text, str) or not _SPELLING.fullmatch(text):
        raise DeviceError(f"--device {text!r} is not a device; valid: {DEVICE_SPELLINGS}")
    return text


def check_device(text: str) -> LearnerDevice:
    """The learner device `text` names, checked on this machine (`cuda` is `cuda:0`).

    Mixed precision (rl_games' `mixed_precision`, HumanoidPPO's setting) is on where the GPU runs bfloat16 natively;
    the CPU never autocasts (the preset's `ppo.mixed_precision`, False, is the CPU's value).

    Raises:
        DeviceError: not a device, no usable CUDA (a CPU build of torch, no GPU visible), or no GPU of that index;
            the message names the devices this machine has.
    """
    name = parse_device(text)
    if name == "cpu":
        return CPU
    import torch

    if not torch.cuda.is_available():
        why = (f"torch {torch.__version__} is a CPU build" if torch.version.cuda is None
               else f"no CUDA GPU is visible to torch {torch.__version__} (driver, CUDA_VISIBLE_DEVICES)")  # fmt: skip
        raise DeviceError(f"--device {text}: this machine cannot train on CUDA: {why}; valid here: cpu")
    count = torch.cuda.device_count()
    index = int(name.partition(":")[2] or 0)
    if index >= count:
        valid = ", ".join(["cpu", "cuda", *(f"cuda:{i}" for i in range(count))])
        raise DeviceError(f"--device {text}: this machine has {count} CUDA device{'s' * (count != 1)}; valid here: "
                          f"{valid}")  # fmt: skip
    bf16 = torch.cuda.get_device_capability(index) >= BF16_CAPABILITY
    return LearnerDevice(f"cuda:{index}", mixed_precision=bf16, gpu=torch.cuda.get_device_name(index))


def rl_games_config(device: LearnerDevice) -> dict[str, object]:
    """The rl_games `params.config` entries for `device` (rl_games 1.6.5 assumes CUDA and torch.compile unless told)."""
    return {"device": device.name, "device_name": device.name, "torch_compile": False,
            "mixed_precision": device.mixed_precision}  # fmt: skip
