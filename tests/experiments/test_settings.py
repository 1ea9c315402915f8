"""`repro run --set FIELD=VALUE`: any preset or PPO field, typed, validated, and visible in the run's name."""

import pytest

from repro.experiments.plan import RunPlan
from repro.experiments.presets import CPU, parse_setting, with_settings
from repro.experiments.registry import EXPERIMENTS
from repro.experiments.training import rl_games_params


@pytest.mark.parametrize(
    "text, expected",
    [
        ("learning_rate=1e-3", ("learning_rate", 1e-3)),
        ("ppo.kl_threshold=0.016", ("ppo.kl_threshold", 0.016)),
        ("ppo.lr_schedule=linear", ("ppo.lr_schedule", "linear")),
        ("ppo.fixed_sigma=False", ("ppo.fixed_sigma", False)),
        ("ppo.mini_epochs=3", ("ppo.mini_epochs", 3)),
        ("units=256,128", ("units", (256, 128))),
    ],
)
def test_settings_are_typed_as_the_field(text, expected):
    """Each value takes its field's type (float, str, bool, int, tuple of ints)."""
    assert parse_setting(CPU, text) == expected


@pytest.mark.parametrize(
    "text, message",
    [("ppo.bogus=1", "valid: ppo.bounds_loss_coef"), ("lr=1", "valid: activation"), ("learning_rate", "FIELD=VALUE"),
     ("ppo.fixed_sigma=maybe", "expected a bool"), ("learning_rate=fast", "expected a float")],
)  # fmt: skip
def test_bad_settings_name_the_problem_and_the_valid_fields(text, message):
    with pytest.raises(ValueError, match=message):
        parse_setting(CPU, text)


def test_settings_reach_the_rl_games_params():
    """The initial action noise and the schedule set on the preset are what rl_games is given."""
    settings = dict(parse_setting(CPU, text) for text in ("ppo.sigma_init=-1.0", "ppo.lr_schedule=linear"))
    preset = with_settings(CPU, settings)
    params = rl_games_params(RunPlan(EXPERIMENTS.get_experiment("full"), preset))
    assert params["network"]["space"]["continuous"]["sigma_init"]["val"] == -1.0
    assert params["config"]["lr_schedule"] == "linear" and preset.ppo.kl_threshold == CPU.ppo.kl_threshold


def test_root_height_is_off_by_default_and_set_reaches_the_env():
    """`--set root_height=true` turns on the ego-centric root height in the plan's env; no preset has it on."""
    full = EXPERIMENTS.get_experiment("full")
    assert not RunPlan(full, CPU).env.root_height
    preset = with_settings(CPU, dict([parse_setting(CPU, "root_height=true")]))
    assert RunPlan(full, preset).env.root_height and RunPlan(full, preset).env.ego_centric


def test_the_paper_preset_trains_the_v3_robot_and_a_run_records_its_robot(tmp_path):
    """`paper` simulates the V3 iCub (as the paper does); `--robot` picks another model, renames the preset and is
    recorded in run.json, whence figure titles read it."""
    from repro.cli import main
    from repro.experiments.plan import env_config
    from repro.experiments.presets import PAPER, SMOKE
    from repro.plots.stats import scale_label
    from repro.results import RunKey, read_run

    full = EXPERIMENTS.get_experiment("full")
    assert env_config(full, PAPER).simulation.robot == "icub-v3"
    assert env_config(full, SMOKE).simulation.robot == "icub-v2_7"
    assert main(["run", "full", "--preset", "smoke", "--robot", "icub-v3", "--quiet", "--results", str(tmp_path)]) == 0
    meta = read_run(tmp_path / "full" / "smoke-icub-v3-seed0")
    assert meta["robot"] == "icub-v3"
    assert "icub-v3" in scale_label({RunKey("full", "smoke-icub-v3", 0): meta})
