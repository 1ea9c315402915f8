"""The learner's device (`repro run --device`): the CPU by default; a device this machine lacks refused in one line
before anything is written; CUDA's rl_games config, observations and checkpoints, checked on the CPU; and on a machine
with CUDA, a smoke training on it."""

import importlib.util
import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.serialization

from repro.cli import main
from repro.experiments import checkpoints, device, training
from repro.experiments.device import CPU, DeviceError, LearnerDevice, check_device, parse_device
from repro.experiments.plan import RunPlan
from repro.experiments.presets import SMOKE
from repro.experiments.registry import EXPERIMENTS
from repro.experiments.rlgames_adapter import RlGamesVecEnv
from repro.experiments.training import rl_games_params, run_fingerprint, run_metadata, train
from repro.results import load_results

REPO = Path(__file__).resolve().parents[2]
SMOKE_RUN = ["run", "full", "--preset", "smoke", "--quiet"]
CUDA = torch.cuda.is_available()


def smoke(results: Path) -> RunPlan:
    return RunPlan(EXPERIMENTS["full"], SMOKE, 0, results)


def last_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err.strip().splitlines()[-1]


def test_the_learner_is_on_the_cpu_unless_asked(tmp_path):
    """Without --device, rl_games trains on the CPU, compiles nothing and never autocasts; the env hands it CPU
    tensors."""
    assert check_device("cpu") == CPU and device.DEFAULT_DEVICE == "cpu"
    config = rl_games_params(smoke(tmp_path))["config"]
    assert (config["device"], config["device_name"], config["torch_compile"], config["mixed_precision"]) == (
        "cpu", "cpu", False, False)  # fmt: skip
    assert config["env_config"]["device"] == "cpu"


@pytest.mark.parametrize(
    "text, problem",
    [
        ("gpu", r"--device 'gpu' is not a device; valid: cpu, cuda, cuda:N \(N a GPU index from 0\)"),
        ("cuda:-1", r"--device 'cuda:-1' is not a device; valid: cpu, cuda, cuda:N"),
        ("CPU", r"--device 'CPU' is not a device; valid: cpu, cuda, cuda:N"),
        pytest.param("cuda", r"--device cuda: this machine cannot train on CUDA: .*; valid here: cpu",
                     marks=pytest.mark.skipif(CUDA, reason="this machine has CUDA")),  # fmt: skip
        pytest.param("cuda:0", r"--device cuda:0: this machine cannot train on CUDA: .*; valid here: cpu",
                     marks=pytest.mark.skipif(CUDA, reason="this machine has CUDA")),  # fmt: skip
        ("cuda:99", r"--device cuda:99: this machine (cannot train on CUDA: .*; valid here: cpu|has \d+ CUDA device)"),
    ],
)
def test_an_unusable_device_is_one_line_exit_1_and_writes_nothing(capsys, tmp_path, text, problem):
    """No CUDA, no GPU of that index, or no device at all: `repro run` says which and what is valid, exit 1, and no
    results folder is made."""
    assert main([*SMOKE_RUN, "--results", str(tmp_path / "results"), "--device", text]) == 1
    assert re.match(rf"repro run: {problem}", last_line(capsys))
    assert not (tmp_path / "results").exists()
    with pytest.raises(DeviceError):
        check_device(text)


def test_cuda_devices_as_torch_reports_them(monkeypatch):
    """`cuda` is `cuda:0`; an index past the GPUs is refused naming those there are; bfloat16 autocast (HumanoidPPO's
    mixed precision) is on from compute capability 8.0, off below (torch.cuda faked: no GPU here)."""
    capabilities = {0: (8, 0), 1: (7, 5)}
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    monkeypatch.setattr(torch.cuda, "get_device_capability", lambda index: capabilities[index])
    monkeypatch.setattr(torch.cuda, "get_device_name", lambda index: f"GPU {index}")
    assert check_device("cuda") == LearnerDevice("cuda:0", mixed_precision=True, gpu="GPU 0")
    assert check_device("cuda:1") == LearnerDevice("cuda:1", mixed_precision=False, gpu="GPU 1")
    with pytest.raises(DeviceError, match=r"--device cuda:2: this machine has 2 CUDA devices; valid here: cpu, cuda, "
                       r"cuda:0, cuda:1$"):  # fmt: skip
        check_device("cuda:2")
    assert parse_device("cuda:12") == "cuda:12"  # spelling only: `repro plan` checks no hardware


def test_the_rl_games_config_of_a_cuda_learner(tmp_path):
    """On a GPU, rl_games gets the device as its device and device_name, mixed precision where the GPU has bfloat16,
    still no torch.compile; the env is told the device, the robots' plan is unchanged."""
    plan = smoke(tmp_path)
    on_gpu = rl_games_params(plan, device=LearnerDevice("cuda:1", mixed_precision=True, gpu="GPU 1"))
    on_cpu = rl_games_params(plan)
    config = on_gpu["config"]
    assert (config["device"], config["device_name"], config["torch_compile"], config["mixed_precision"]) == (
        "cuda:1", "cuda:1", False, True)  # fmt: skip
    assert config["env_config"] == {**on_cpu["config"]["env_config"], "device": "cuda:1"}
    differing = {k for k in config if config[k] != on_cpu["config"][k]}
    assert differing == {"device", "device_name", "mixed_precision", "env_config"}


class FakeVectorEnv:
    """Two robots' numpy arrays, as `VectorEnv` returns them."""

    single_observation_space = single_action_space = None

    def reset(self):
        return np.zeros((2, 3), np.float32)

    def step(self, actions):
        assert isinstance(actions, np.ndarray)
        info = {"time_outs": np.array([True, False]), "skill_rewards": {"roll_over": np.ones(2)}, "episode": 0,
                "window_step": 1}  # fmt: skip
        return np.ones((2, 3), np.float32), np.ones(2), np.zeros(2, bool), np.array([True, False]), info


def test_the_env_hands_observations_and_time_outs_to_the_learner_on_its_device():
    """rl_games takes an env's observation tensors and time-outs as they come (an IsaacGym env's are on the GPU), so
    the adapter moves those two to the learner's device; the infos the observer reads stay on the CPU. (The meta
    device stands in for a GPU.)"""
    env = RlGamesVecEnv.__new__(RlGamesVecEnv)
    env.env, env.device = FakeVectorEnv(), torch.device("meta")
    assert env.reset().device.type == "meta"
    obs, reward, dones, infos = env.step(torch.zeros(2, 32))
    assert obs.device.type == "meta" and infos["time_outs"].device.type == "meta"
    assert reward.device.type == dones.device.type == infos["skill_rewards"]["roll_over"].device.type == "cpu"


@pytest.fixture
def saved_on_cuda(monkeypatch):
    """torch.save as on a GPU: every CPU storage recorded as cuda:0 (torch.load without map_location then needs
    CUDA)."""
    tagged = [(1, lambda obj: "cuda:0" if obj.device.type == "cpu" else None, lambda obj, location: None)]
    monkeypatch.setattr(torch.serialization, "_package_registry", tagged + torch.serialization._package_registry)


def _state() -> dict:
    return {"model": {"a2c_network.sigma": torch.full((32,), -1.0)}, "optimizer": {"state": {}, "param_groups": []},
            "epoch": 4, "frame": 256}  # fmt: skip


@pytest.mark.skipif(CUDA, reason="with CUDA, a CUDA checkpoint loads without map_location")
def test_a_checkpoint_saved_on_a_gpu_resumes_on_the_cpu(tmp_path, saved_on_cuda):
    """A training checkpoint whose tensors were on cuda:0 is restored onto a CPU learner (map_location), where
    rl_games' own load fails."""
    path = tmp_path / "episode0001.pth"
    torch.save(_state(), path)
    with pytest.raises(RuntimeError, match="CUDA"):
        torch.load(path, weights_only=False)

    class Algo:
        ppo_device = "cpu"

        def set_full_state_weights(self, weights, set_epoch=True):
            self.weights, self.set_epoch = weights, set_epoch

    algo = Algo()
    training.restore(algo, path)
    assert algo.set_epoch and algo.weights["epoch"] == 4
    assert algo.weights["model"]["a2c_network.sigma"].device.type == "cpu"
    assert torch.equal(checkpoints.load(path)["model"]["a2c_network.sigma"], torch.full((32,), -1.0))


def test_checkpoints_are_written_with_cpu_tensors_and_policy_only_keeps_that(tmp_path):
    """A checkpoint written by `checkpoints.save` loads with torch's plain load on any machine, and so does its
    policy-only rewrite (the file a finished run keeps)."""
    path = checkpoints.save(_state(), tmp_path / "episode0001.pth")
    assert torch.load(path, weights_only=False)["epoch"] == 4
    checkpoints.policy_only(path)
    assert set(torch.load(path, weights_only=False)) == set(checkpoints.POLICY_KEYS)


def test_run_json_records_the_device_and_a_resume_on_another_one(tmp_path, monkeypatch):
    """run.json says which device trained; a run resumed on another device (its checkpoint loads on either) records
    from which episode each device trained. (The training itself is stubbed: this checks what train() records.)"""
    recorded = []
    monkeypatch.setattr(training, "_train_from", lambda plan, start, checkpoint, progress, extra, device:
                        recorded.append((start, extra, device)) or extra)  # fmt: skip
    plan = smoke(tmp_path)
    train(plan, progress=False)
    assert recorded[-1][1]["device"] == "cpu" and "device_history" not in recorded[-1][1]
    meta = run_metadata(plan, rl_games_params(plan), "interrupted", fingerprint=run_fingerprint(plan),
                        device="cuda:0", gpu="GPU 0")  # fmt: skip
    plan.writer.write_run(meta)
    plan.checkpoint_dir.mkdir(parents=True, exist_ok=True)
    checkpoints.save(_state(), plan.checkpoint_dir / checkpoints.checkpoint_name(1))
    train(plan, resume=True, progress=False)
    start, extra, on = recorded[-1]
    assert (start, on, extra["device"]) == (1, CPU, "cpu") and "gpu" not in extra
    assert extra["device_history"] == [{"from_episode": 0, "device": "cuda:0"}, {"from_episode": 1, "device": "cpu"}]


def _gpu_check():
    spec = importlib.util.spec_from_file_location("gpu_check", REPO / "scripts" / "gpu_check.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.skipif(CUDA, reason="this machine has CUDA")
def test_the_gpu_script_says_in_one_line_that_there_is_no_gpu(capsys):
    """scripts/gpu_check.py on a machine without CUDA: exit 1 and the device's one line."""
    assert _gpu_check().main([]) == 1
    assert re.fullmatch(r"gpu_check: --device cuda: this machine cannot train on CUDA: .*; valid here: cpu",
                        last_line(capsys))  # fmt: skip


def test_the_gpu_script_measures_the_learner_on_the_device_it_is_given(capsys, tmp_path):
    """The script's measurement, run on the CPU: the learner's share and its update time per sample, and the
    `repro plan` line that uses it; --json writes the row."""
    out = tmp_path / "gpu_check.json"
    assert _gpu_check().main(["--device", "cpu", "--workers", "1", "--robots", "2", "--epochs", "2",
                              "--json", str(out)]) == 0  # fmt: skip
    printed = capsys.readouterr().out
    assert re.search(r"learner on cpu: 1 epoch of the cpu preset, 2 robots on 1 worker: .* learner share "
                     r"\d+\.\d%, \d+\.\d+ ms of update per sample", printed), printed  # fmt: skip
    (row,) = json.loads(out.read_text())
    assert row["device"] == "cpu" and 0 < row["learner_share"] < 1 and row["update_ms_per_sample"] > 0
    assert f"--learner-ms {row['update_ms_per_sample']:.4f}" in printed


@pytest.mark.skipif(not CUDA, reason="needs CUDA")
def test_smoke_trains_on_cuda_and_its_policy_loads_on_the_cpu(tmp_path):
    """On a GPU machine: the smoke training with its learner on cuda finishes, run.json names the device and GPU,
    rl_games autocasts where the GPU has bfloat16, and the policy it keeps holds CPU tensors."""
    found = check_device("cuda")
    meta = train(smoke(tmp_path), progress=False, device="cuda")
    assert meta["status"] == "finished" and meta["device"] == found.name and meta["gpu"] == found.gpu
    config = meta["config"]["rl_games"]["config"]
    assert (config["device"], config["mixed_precision"]) == (found.name, found.mixed_precision)
    assert load_results(tmp_path, ["full"]).episodes["max_reward"].between(0, 1).all()
    (policy,) = checkpoints.checkpoints(smoke(tmp_path).checkpoint_dir)
    assert all(t.device.type == "cpu" for t in torch.load(policy, weights_only=False)["model"].values())
