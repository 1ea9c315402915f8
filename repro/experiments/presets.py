"""Training presets: the paper's numbers in one place, and the smaller presets derived from them.

`paper` holds every number the paper gives (Experimental Setup: MLP 800-400-200-100 ELU, minibatch 65536, learning
rate 5e-3, gamma 0.99, 32 steps per epoch, 3000 steps per episode). What the paper does not give comes from rl_games'
standard humanoid configuration, IsaacGymEnvs `cfg/train/HumanoidPPO.yaml`, field by field in `PPOSettings`.
`cpu` and `smoke` change only what must change to fit a 2-core machine or a test (see `PRESET_CHANGES`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from repro.envs.physics import PHYSICS

HUMANOID_PPO = "IsaacGymEnvs cfg/train/HumanoidPPO.yaml"


@dataclass(frozen=True)
class PPOSettings:
    """rl_games a2c_continuous settings the paper does not state; every value is HumanoidPPO's unless noted."""

    normalize_input: bool = True
    normalize_value: bool = True
    value_bootstrap: bool = True
    normalize_advantage: bool = True
    reward_scale: float = 0.01  # reward_shaper.scale_value
    tau: float = 0.95  # GAE lambda
    lr_schedule: str = "adaptive"
    kl_threshold: float = 0.008
    grad_norm: float = 1.0
    truncate_grads: bool = True
    entropy_coef: float = 0.0
    e_clip: float = 0.2
    mini_epochs: int = 5
    critic_coef: float = 4.0
    clip_value: bool = True
    seq_length: int = 4
    bounds_loss_coef: float = 0.0001
    sigma_init: float = 0.0  # initial log standard deviation of the actions (HumanoidPPO: 0, i.e. std 1)
    fixed_sigma: bool = True  # True: one learned log std per joint (state-independent); False: the network outputs it
    # Deviations from HumanoidPPO, forced by CPU training:
    mixed_precision: bool = False  # HumanoidPPO: True (CUDA autocast); there is no GPU here


@dataclass(frozen=True)
class Preset:
    """A complete training scale. Units: robots, control steps (1/60 s), epochs of `horizon_length` steps."""

    name: str
    num_robots: int  # robots trained in parallel (the paper's vectorized envs)
    minibatch_size: int  # samples per gradient step; horizon_length * num_robots must be a multiple of it
    episodes: int  # synchronized episode windows to train
    episode_steps: int = 3000  # control steps per episode (paper)
    horizon_length: int = 32  # control steps per robot per epoch (paper)
    units: tuple[int, ...] = (800, 400, 200, 100)  # MLP hidden layers (paper)
    activation: str = "elu"  # (paper)
    learning_rate: float = 5e-3  # (paper)
    gamma: float = 0.99  # discount (paper)
    eval_episodes: int = 1  # episodes played by a deployment experiment (quartiles are across robots)
    num_workers: int | None = None  # simulation worker processes; None: one per core
    settle_steps: int | None = None  # overrides SimulationConfig.settle_steps when set
    robot: str = "icub-v3"  # the robot model (`repro.envs.robots.ROBOTS`); the paper trains the V3 iCub
    physics: str = "v1"  # the physics setting (`repro.envs.physics.PHYSICS`): time step and limit guard
    root_height: bool = False  # EnvConfig.root_height: a reading of the paper's ego-centric frame to try (--set)
    ppo: PPOSettings = field(default_factory=PPOSettings)

    def __post_init__(self):
        if self.physics not in PHYSICS:
            raise ValueError(f"preset {self.name!r}: unknown physics {self.physics!r}; valid: {', '.join(PHYSICS)}")
        batch = self.horizon_length * self.num_robots
        if self.num_robots < 1 or self.episodes < 1 or self.minibatch_size < 1:
            raise ValueError(f"preset {self.name!r}: robots, episodes and minibatch must be positive")
        if batch % self.minibatch_size:
            raise ValueError(
                f"preset {self.name!r}: horizon_length x num_robots = {batch} is not a multiple of minibatch_size "
                f"{self.minibatch_size} (rl_games needs it)"
            )

    @property
    def epochs_per_episode(self) -> float:
        return self.episode_steps / self.horizon_length

    @property
    def aligned(self) -> bool:
        """Episodes end exactly on epoch ends: checkpoints then fall on episode boundaries and resume is exact."""
        return self.episode_steps % self.horizon_length == 0

    def with_overrides(self, **changes) -> Preset:
        """A copy with `changes` (None values ignored); the minibatch follows the robot count when it must."""
        changes = {k: v for k, v in changes.items() if v is not None}
        if "num_robots" in changes and "minibatch_size" not in changes:
            batch = self.horizon_length * changes["num_robots"]
            changes["minibatch_size"] = min(self.minibatch_size, batch)
            while batch % changes["minibatch_size"]:
                changes["minibatch_size"] -= 1
        return dataclasses.replace(self, **changes)


# 2e9 steps over 5000 epochs of 32 steps (paper) = 12500 robots; 12288 = 6 x 2048 keeps 32 x robots a multiple
# of the 65536 minibatch. 5000 epochs x 32 steps / 3000 steps = 53.3 episodes: the paper's figures show 53.
# Physics v2 (180 Hz x 3, an end-stop guard) from the second campaign on: the checks v1 passes, at 3/4 of its steps.
PAPER = Preset(name="paper", num_robots=12288, minibatch_size=65536, episodes=54, physics="v2")
# The paper's V3 iCub, chosen by measurement over V2_7 (README, "Model": 2 episodes, 2 seeds each, V3 learns the
# early skills further above its untrained floor).
CPU = dataclasses.replace(PAPER, name="cpu", num_robots=32, minibatch_size=1024, episodes=20)
SMOKE = dataclasses.replace(
    PAPER,
    name="smoke",
    num_robots=4,
    minibatch_size=64,
    episodes=2,
    episode_steps=64,
    horizon_length=16,
    num_workers=2,
    settle_steps=10,
    robot="icub-v2_7",
    physics="v1",  # the physics the smoke reference sets (tests/experiments/golden) were made on
)

PRESETS: dict[str, Preset] = {p.name: p for p in (PAPER, CPU, SMOKE)}
PRESET_CHANGES: dict[str, str] = {
    "paper": "the paper's numbers (12288 robots, minibatch 65536, 54 episodes of 3000 steps), the V3 iCub, physics v2",
    "cpu": "32 robots, minibatch 1024, 20 episodes, the V3 iCub, physics v2: 1-2 hours per experiment on 2 cores",
    "smoke": "4 robots, 2 episodes of 64 steps, 16-step epochs, short settling, physics v1: an experiment in seconds",
}


def parse_setting(preset: Preset, text: str) -> tuple[str, object]:
    """`FIELD=VALUE` for a preset field (`learning_rate=1e-3`) or a PPO one (`ppo.kl_threshold=0.016`), typed as
    the field's default. Raises ValueError naming the valid fields."""
    field_name, sep, raw = text.partition("=")
    owner, _, name = field_name.rpartition(".")
    if not sep or owner not in ("", "ppo"):
        raise ValueError(f"--set takes FIELD=VALUE or ppo.FIELD=VALUE, got {text!r}")
    target = preset.ppo if owner == "ppo" else preset
    valid = {f.name for f in dataclasses.fields(target)} - {"name", "ppo"}
    if name not in valid:
        prefix = "ppo." if owner else ""
        raise ValueError(f"unknown field {field_name!r}; valid: {', '.join(prefix + v for v in sorted(valid))}")
    default = getattr(target, name)
    try:
        if isinstance(default, bool):
            if raw.lower() not in ("true", "false"):
                raise ValueError
            value: object = raw.lower() == "true"
        elif isinstance(default, tuple):
            value = tuple(int(v) for v in raw.split(","))
        elif default is None:
            value = None if raw.lower() == "none" else int(raw)
        else:
            value = type(default)(raw)
    except ValueError:
        raise ValueError(f"{field_name}={raw!r}: expected a {type(default).__name__} like {default!r}") from None
    return field_name, value


def with_settings(preset: Preset, settings: dict[str, object]) -> Preset:
    """A copy with `parse_setting` results applied (PPO fields as `ppo.NAME`)."""
    ppo = {k.removeprefix("ppo."): v for k, v in settings.items() if k.startswith("ppo.")}
    top = {k: v for k, v in settings.items() if not k.startswith("ppo.")}
    return dataclasses.replace(preset.with_overrides(**top), ppo=dataclasses.replace(preset.ppo, **ppo))


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise KeyError(f"unknown preset {name!r}; valid presets: {', '.join(PRESETS)}") from None
