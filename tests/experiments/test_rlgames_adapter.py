"""The rl_games adapter: registration, the run plan as its only config, torch tensors out, real a2c epochs."""

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
import torch

from repro.experiments import rlgames_adapter
from repro.experiments.plan import RunPlan
from repro.experiments.presets import SMOKE
from repro.experiments.registry import EXPERIMENTS
from repro.experiments.rlgames_adapter import ENV_NAME, RLGAMES_CPU_CONFIG, VECENV_TYPE, RlGamesVecEnv
from repro.experiments.rlgames_lib import AlgoObserver, Runner, env_configurations, vecenv

ROBOTS = 4
HORIZON = 8  # control steps per epoch
EPOCHS = 3
WINDOW = 12  # control steps per episode window: the second epoch crosses a window end
PRESET = dataclasses.replace(SMOKE, name="adapter", num_robots=ROBOTS, minibatch_size=ROBOTS * HORIZON, episodes=2,
                             episode_steps=WINDOW, horizon_length=HORIZON, num_workers=2, settle_steps=3)  # fmt: skip


def plan(tmp_path) -> RunPlan:
    return RunPlan(EXPERIMENTS["full"], PRESET, seed=5, results_dir=tmp_path)


class RecordingObserver(AlgoObserver):
    """Keeps what rl_games hands an observer, to check the skill rewards and time-outs reach it."""

    def __init__(self):
        self.infos, self.done_indices, self.epochs = [], [], 0

    def after_init(self, algo):
        self.algo = algo
        self.initial_weights = [p.detach().clone() for p in algo.model.parameters()]

    def process_infos(self, infos, done_indices):
        self.infos.append(infos)
        self.done_indices.append(done_indices.flatten().tolist())

    def after_print_stats(self, frame, epoch_num, total_time):
        self.epochs = epoch_num


def params(train_dir) -> dict:
    config = {
        "name": "adapter_test",
        "env_name": ENV_NAME,
        "env_config": {"plan": plan(train_dir)},
        "num_actors": ROBOTS,
        "horizon_length": HORIZON,
        "minibatch_size": ROBOTS * HORIZON,
        "mini_epochs": 1,
        "max_epochs": EPOCHS,
        "learning_rate": 3e-4,
        "lr_schedule": "fixed",
        "gamma": 0.99,
        "tau": 0.95,
        "e_clip": 0.2,
        "clip_value": True,
        "entropy_coef": 0.0,
        "critic_coef": 2.0,
        "bounds_loss_coef": 0.0001,
        "normalize_advantage": True,
        "normalize_input": True,
        "normalize_value": True,
        "value_bootstrap": True,
        "reward_shaper": {"scale_value": 1.0},
        "truncate_grads": True,
        "grad_norm": 1.0,
        "kl_threshold": 0.008,
        "score_to_win": 1e9,
        "save_frequency": 0,
        "save_best_after": 10**6,
        "print_stats": False,
        "ppo": True,
        "train_dir": str(train_dir),
        "full_experiment_name": "adapter_test",
        **RLGAMES_CPU_CONFIG,
    }
    network = {
        "name": "actor_critic",
        "separate": False,
        "space": {"continuous": {"mu_activation": "None", "sigma_activation": "None", "fixed_sigma": True,
                                 "mu_init": {"name": "default"},
                                 "sigma_init": {"name": "const_initializer", "val": 0}}},
        "mlp": {"units": [16, 8], "activation": "elu", "initializer": {"name": "default"}},
    }  # fmt: skip
    return {"params": {"seed": 5, "algo": {"name": "a2c_continuous"}, "model": {"name": "continuous_a2c_logstd"},
                       "network": network, "config": config}}  # fmt: skip


def test_registered_with_rl_games():
    """Importing the adapter registers the env name and its vecenv type with rl_games."""
    assert env_configurations.configurations[ENV_NAME]["vecenv_type"] == VECENV_TYPE
    assert VECENV_TYPE in vecenv.vecenv_config
    rlgames_adapter.register()  # idempotent
    assert VECENV_TYPE in vecenv.vecenv_config


def test_rl_games_is_imported_without_loading_the_compiler_and_torch_compile_is_restored():
    """Importing the trainer leaves torch's inductor compiler unloaded (half of rl_games' import time) and
    torch.compile as it was."""
    code = ("import sys, torch; before = torch.compile; import repro.experiments.training; "
            "print('torch._inductor.compile_fx' in sys.modules, torch.compile is before)")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "True"]


def test_the_adapter_takes_a_plan_and_refuses_another_robot_count_or_seed(tmp_path):
    """The env config is the plan itself; rl_games' robot count (num_actors) and seed must be the plan's."""
    with pytest.raises(TypeError, match="must be a RunPlan"):
        RlGamesVecEnv(ENV_NAME, ROBOTS, {"num_workers": 2})
    with pytest.raises(ValueError, match="3 robots.*the plan has 4"):
        RlGamesVecEnv(ENV_NAME, 3, plan(tmp_path))
    with pytest.raises(ValueError, match="seed 6 is not the plan's 5"):
        RlGamesVecEnv(ENV_NAME, ROBOTS, plan(tmp_path), seed=6)


def test_a_few_real_rl_games_epochs(tmp_path):
    """A real rl_games Runner trains a2c_continuous for a few epochs on the adapter; infos reach the observer."""
    observer = RecordingObserver()
    runner = Runner(algo_observer=observer)
    runner.load(params(tmp_path))
    runner.run({"train": True, "play": False, "checkpoint": None, "sigma": None})
    agent = observer.algo
    assert agent.ppo_device == "cpu" and agent.epoch_num == EPOCHS and observer.epochs == EPOCHS
    trained = [p.detach() for p in agent.model.parameters()]
    assert any(not torch.equal(a, b) for a, b in zip(observer.initial_weights, trained, strict=True))
    assert len(observer.infos) == EPOCHS * HORIZON
    first = observer.infos[0]
    assert first["time_outs"].dtype == torch.bool and first["time_outs"].shape == (ROBOTS,)
    assert first["skill_rewards"]["roll_over"].shape == (ROBOTS,)
    assert first["achievements"]["roll_over->kneel"].shape == (ROBOTS,)
    windows = [(i["episode_window"], i["window_step"]) for i in observer.infos]
    assert windows[WINDOW - 1] == (0, WINDOW) and windows[WINDOW] == (1, 1)
    at_window_end = [bool(i["time_outs"].all()) for i in observer.infos]
    assert at_window_end == [(n + 1) % WINDOW == 0 for n in range(EPOCHS * HORIZON)]
    assert not any(i["time_outs"].any() for n, i in enumerate(observer.infos) if (n + 1) % WINDOW)
    assert observer.done_indices[WINDOW - 1] == list(range(ROBOTS)), "every robot is done at the window end"
    assert np.all(np.isfinite(agent.experience_buffer.tensor_dict["rewards"].numpy()))
