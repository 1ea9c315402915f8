"""Every error a user can cause ends in one clear line and exit status 1 (2 for a bad argument), never a traceback;
and the env is usable from Python after a plain `import repro`."""

import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from repro.cli import main
from repro.envs.observation import OBSERVATION_SIZE

REPO = Path(__file__).resolve().parents[1]
SMOKE = ["run", "full", "--preset", "smoke", "--quiet"]


def last_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err.strip().splitlines()[-1]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--robots", "0"], "argument --robots: must be at least 1, got 0"),
        (["--robots", "many"], "argument --robots: 'many' is not an integer"),
        (["--seed", "-1"], "argument --seed: must be at least 0, got -1"),
        (["--episodes", "0"], "argument --episodes: must be at least 1, got 0"),
        (["--workers", "0"], "argument --workers: must be at least 1, got 0"),
    ],
)
def test_bad_argument_exits_2_in_one_line(capsys, args, message):
    """argparse's own checks, each one line naming the argument, exit status 2."""
    with pytest.raises(SystemExit) as stop:
        main([*SMOKE, *args])
    assert stop.value.code == 2
    line = last_line(capsys)
    assert line == f"repro run: error: {message} (see repro run --help)"


def test_render_steps_must_be_positive(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["render", "--checkpoint", "x.pth", "--steps", "0"])
    assert stop.value.code == 2 and "argument --steps: must be at least 1, got 0" in last_line(capsys)


@pytest.mark.parametrize(
    "args, status, pattern",
    [
        (["--workers", "3", "--robots", "2"], 2, r"--workers 3 is more than the 2 robots: .* use --workers 1 to 2"),
        (["--robots", "100000"], 1, r"100000 robots need about 3\.\d TB of memory .* this machine has .* available"),
        (["--set", "ppo.bogus=1"], 2, r"--set: unknown field 'ppo.bogus'; valid: ppo.bounds_loss_coef, .*ppo.tau"),
        (["--set", "minibatch_size=1000"], 2, r"--set: preset 'smoke': .* not a multiple of minibatch_size 1000"),
    ],
)
def test_impossible_combinations_are_refused_before_anything_runs(capsys, tmp_path, args, status, pattern):
    """Robots fewer than workers, or more robots than memory holds, are refused at once, creating nothing."""
    assert main([*SMOKE, "--results", str(tmp_path / "results"), *args]) == status
    assert re.search(pattern, last_line(capsys))
    assert not (tmp_path / "results").exists()


def test_flags_equal_to_the_preset_do_not_rename_it_and_workers_fit_the_robots():
    """`--robots 4` at smoke is smoke itself; `--robots 1` (the preset has 2 workers) runs one worker; `--workers`
    never renames (it changes where robots run, not what they compute)."""
    from repro.cli import _preset, build_parser
    from repro.experiments.presets import SMOKE as PRESET

    def preset(*flags):
        return _preset(build_parser().parse_args([*SMOKE, *flags]))

    assert preset("--robots", "4", "--episodes", "2") == PRESET
    assert preset("--workers", "1") == dataclasses.replace(PRESET, num_workers=1)
    one = preset("--robots", "1", "--episodes", "2")
    assert (one.name, one.num_robots, one.num_workers, one.minibatch_size) == ("smoke-robots1", 1, 1, 16)
    assert preset("--robots", "4", "--episodes", "3").name == "smoke-episodes3"


def test_results_path_that_is_a_file_or_cannot_be_written(capsys, tmp_path):
    """A results path that is a file, under a file, or where nothing can be created: one line, exit 1."""
    afile = tmp_path / "afile"
    afile.write_text("not a folder")
    assert main([*SMOKE, "--results", str(afile)]) == 1
    assert last_line(capsys) == f"repro run: results {afile} is a file, not a folder: pass another path"
    assert main([*SMOKE, "--results", str(afile / "sub")]) == 1
    assert last_line(capsys) == f"repro run: cannot write results in {afile / 'sub'}: Not a directory"
    assert main([*SMOKE, "--results", "/proc/repro-results"]) == 1  # a file system nothing can be created on
    assert last_line(capsys).startswith("repro run: cannot write results in /proc/repro-results: ")


def test_read_only_results_folder(capsys, tmp_path):
    """A folder without write permission is refused up front, naming it (root ignores permissions: skipped)."""
    if os.geteuid() == 0:
        pytest.skip("root can write a read-only folder; covered above by /proc")
    folder = tmp_path / "ro"
    folder.mkdir(mode=0o555)
    assert main([*SMOKE, "--results", str(folder)]) == 1
    assert last_line(capsys) == f"repro run: cannot write results in {folder}: Permission denied"


@pytest.mark.parametrize("content, reason", [(b"garbage\n", "invalid literal"), (b"PK\x03\x04trunc", "zip archive")])
def test_render_refuses_a_garbage_or_truncated_checkpoint(capsys, tmp_path, content, reason):
    checkpoint = tmp_path / "episode0001.pth"
    checkpoint.write_bytes(content)
    assert main(["render", "--checkpoint", str(checkpoint), "--out", str(tmp_path)]) == 1
    line = last_line(capsys)
    assert line.startswith(f"repro render: {checkpoint} is not a readable checkpoint (truncated, or not a .pth file)")
    assert reason in line
    assert main(["render", "--checkpoint", str(tmp_path / "none.pth")]) == 1
    assert last_line(capsys) == f"repro render: checkpoint {tmp_path / 'none.pth'} does not exist"


def test_deployment_without_a_trained_policy_names_the_command_with_the_users_results(capsys, tmp_path):
    results = tmp_path / "mine"
    assert main(["run", "deploy-no-cpg", "--preset", "smoke", "--seed", "3", "--results", str(results)]) == 1
    line = last_line(capsys)
    assert line.endswith(f"run `repro run full --preset smoke --seed 3 --results {results}` first")
    assert not results.exists()


def test_figures_of_a_missing_preset_or_folder(capsys, tmp_path):
    assert main(["figures", "--results", str(tmp_path / "none"), "--out", str(tmp_path / "f")]) == 1
    assert "results folder does not exist" in last_line(capsys)


def workers(pid: int) -> list[int]:
    """The simulation workers among a process's children (not multiprocessing's resource tracker)."""
    found = [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    return [p for p in found if b"spawn_main" in Path(f"/proc/{p}/cmdline").read_bytes()]


def test_a_killed_worker_ends_the_run_in_one_line(tmp_path):
    """A worker killed by the system (the OOM killer, say) fails the run with one line naming it; run.json: failed."""
    process = subprocess.Popen([sys.executable, "-m", "repro.cli", *SMOKE, "--results", str(tmp_path)], cwd=REPO,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    epoch = tmp_path / "full" / "smoke-seed0" / "epochs.csv"  # the workers are stepping
    deadline = time.monotonic() + 300
    while not epoch.exists():
        assert process.poll() is None and time.monotonic() < deadline, process.communicate()[1]
        time.sleep(0.05)
    worker = workers(process.pid)[0]
    os.kill(worker, signal.SIGKILL)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 1, err
    assert "Traceback" not in err
    line = err.strip().splitlines()[-1]
    assert re.fullmatch(rf"repro run: worker \d \(pid {worker}\b.* was killed by SIGKILL (while|before) .*", line), line
    assert json.loads((tmp_path / "full" / "smoke-seed0" / "run.json").read_text())["status"] == "failed"


def test_stepping_a_closed_vector_env_says_it_is_closed():
    from repro.envs.icub_env import EnvConfig
    from repro.envs.vector import VectorEnv
    from repro.errors import EnvClosedError, ReproError

    env = VectorEnv(1, 1, EnvConfig(episode_steps=4))
    env.reset()
    env.close()
    with pytest.raises(EnvClosedError, match="the vector env is closed") as error:
        env.step(np.zeros((1, 32)))
    assert isinstance(error.value, ReproError) and isinstance(error.value, RuntimeError)


def run_python(code: str) -> str:
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_import_repro_registers_the_env_lazily():
    """A fresh interpreter: `import repro` loads nothing heavy, then gymnasium knows `repro/ICubDevelop-v0`."""
    out = run_python(
        "import sys, repro\n"
        "print([m for m in ('gymnasium', 'pybullet', 'torch', 'numpy') if m in sys.modules])\n"
        "import gymnasium as gym\n"
        "env = gym.make('repro/ICubDevelop-v0')\n"
        "obs, _ = env.reset(seed=0)\n"
        "obs, reward, terminated, truncated, info = env.step(env.action_space.sample())\n"
        "print(obs.shape, sorted(info['skill_rewards']))\n"
    )
    skills = "['crawl', 'crouch', 'kneel', 'roll_over', 'stand', 'walk']"
    assert out.splitlines() == ["[]", f"({OBSERVATION_SIZE},) {skills}"]
    module_form = run_python(
        "import gymnasium as gym\n"
        "env = gym.make('repro.envs:repro/ICubDevelop-v0')\n"  # gymnasium imports the module itself
        "print(env.reset(seed=0)[0].shape)\n"
    )
    assert module_form.strip() == f"({OBSERVATION_SIZE},)"


def test_the_readme_python_example_runs():
    """The README's "Using the env from Python" example, run as it is written."""
    readme = (REPO / "README.md").read_text()
    section = readme.split("## Using the env from Python", 1)[1].split("\n## ", 1)[0]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    assert len(code.strip().splitlines()) <= 12
    out = run_python(code)
    assert "roll_over" in out
