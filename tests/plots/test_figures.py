"""Figures drawn from a fixture results folder: every file is written and the drawn data are the fixture's."""

from __future__ import annotations

import shutil

import numpy as np
import pandas as pd
import pytest
from matplotlib.axes import Axes
from results_fixture import FIXTURE_EPISODES, FIXTURE_EPOCHS, FIXTURE_ROBOTS, fake_run

from repro.plots import figures
from repro.results import POSE_ORDER, SKILL_ORDER, ResultsError, RunWriter, load_results, record_poses

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def raw(results_dir, experiment: str, name: str) -> pd.DataFrame:
    """A fixture CSV read directly with pandas (not through repro.results)."""
    return pd.read_csv(results_dir / experiment / "smoke-seed0" / name)


def lines_by_gid(ax: Axes) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Median lines of an Axes by gid, as (x, y) arrays (the untrained floor's lines left out)."""
    return {
        line.get_gid(): (np.asarray(line.get_xdata()), np.asarray(line.get_ydata()))
        for line in ax.lines
        if not str(line.get_gid()).startswith("floor")
    }


def floor_by_skill(ax: Axes) -> dict[str, float]:
    """The untrained floor's horizontal lines by skill."""
    return {
        line.get_gid().removeprefix("floor:"): float(np.asarray(line.get_ydata())[0])
        for line in ax.lines
        if str(line.get_gid()).startswith("floor:")
    }


def bands_by_gid(ax: Axes) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Shaded bands of an Axes by gid, as (x, lowest y, highest y) of their polygons at each x."""
    out = {}
    for collection in ax.collections:
        vertices = np.concatenate([path.vertices for path in collection.get_paths()])
        xs = np.unique(vertices[:, 0])
        low = np.array([vertices[vertices[:, 0] == x, 1].min() for x in xs])
        high = np.array([vertices[vertices[:, 0] == x, 1].max() for x in xs])
        out[collection.get_gid()] = (xs, low, high)
    return out


def assert_curves(ax: Axes, expected: dict[str, pd.DataFrame], x: str) -> None:
    """Each gid's line is the expected median and its band spans the expected q1 to q3."""
    lines, bands = lines_by_gid(ax), bands_by_gid(ax)
    assert set(lines) == set(expected) == set(bands)
    for gid, want in expected.items():
        want = want.sort_values(x)
        np.testing.assert_array_equal(lines[gid][0], want[x])
        np.testing.assert_allclose(lines[gid][1], want["median"], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(bands[gid][0], want[x])
        np.testing.assert_allclose(bands[gid][1], want["q1"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(bands[gid][2], want["q3"], rtol=0, atol=1e-12)


def quartiles_by_episode(episodes: pd.DataFrame) -> pd.DataFrame:
    """Independent quartiles of max_reward across robots per episode (numpy percentiles), episodes counted from 1
    as the figures show them."""
    rows = [
        {"episode": e + 1, "q1": np.percentile(v, 25), "median": np.percentile(v, 50), "q3": np.percentile(v, 75)}
        for e, v in episodes.groupby("episode")["max_reward"]
    ]
    return pd.DataFrame(rows)


@pytest.fixture(scope="module")
def results(results_dir):
    """The fixture results, loaded."""
    return load_results(results_dir)


def test_main_writes_every_figure_it_has_data_for(results_dir, tmp_path):
    """main writes the PNGs and the Markdown table for the fixture's experiments and says what it skipped."""
    messages = []
    written = figures.main(results_dir, tmp_path / "figures", log=messages.append)
    names = sorted(p.name for p in written)
    trained = ("full", "single", "linear", "no-cpg", "untrained")
    expected = [f"training_{n}.png" for n in trained] + [f"diagnostics_{n}_seed0.png" for n in trained]
    expected += ["ablation_structures.png", "deployment.png", "skill_acquisition.md", "success_rates.md", "claims.md"]
    expected += ["pass_times.md"]
    assert [n for n in names if n in expected] == sorted(expected)
    for path in written:
        assert path.exists() and path.stat().st_size > 0
        if path.suffix == ".png":
            assert path.read_bytes()[:8] == PNG_MAGIC
    assert any("skipped poses.md: no policy inspected" in m for m in messages)  # the fixture inspected none
    for missing in ("sum", "tree", "no-ego", "no-clamp"):
        assert any(f"training_{missing}.png" in m for m in messages)
        assert not (tmp_path / "figures" / f"training_{missing}.png").exists()


def test_training_figure_draws_the_fixture(results_dir, results):
    """Panels (a)-(d) of the training figure plot the fixture's quartiles over episodes and within the best one."""
    fig = figures.training_figure(results, "full")
    ax_a, ax_b, ax_c, ax_d = fig.axes[:4]
    episodes, epochs = raw(results_dir, "full", "episodes.csv"), raw(results_dir, "full", "epochs.csv")
    per_skill = {s: quartiles_by_episode(episodes[episodes["skill"] == s]) for s in SKILL_ORDER}
    assert_curves(ax_a, per_skill, "episode")
    assert_curves(ax_c, {s: q[q["episode"] <= 10] for s, q in per_skill.items()}, "episode")
    assert ax_c.get_xlim() == (1, 10) and ax_c.get_title().endswith("episodes 1-10")

    untrained = raw(results_dir, "untrained", "episodes.csv")
    floor = untrained.groupby("skill")["max_reward"].median()
    for ax in (ax_a, ax_c):
        got = floor_by_skill(ax)
        assert set(got) == set(SKILL_ORDER)
        assert all(got[s] == pytest.approx(floor[s]) for s in SKILL_ORDER)
    scores = episodes.groupby(["episode", "skill"])["max_reward"].median().groupby("episode").sum()
    best = int(scores.idxmax())
    assert best != episodes["episode"].max()  # the fixture peaks mid-run, so "best" differs from "last"
    assert f"episode {best + 1} " in ax_b.get_title()
    within = epochs[epochs["episode"] == best]
    assert_curves(ax_b, {s: within[within["skill"] == s] for s in SKILL_ORDER}, "epoch")
    first, last = (int(round(v)) for v in ax_d.get_xlim())
    assert f"epochs {first}-{last}" in ax_d.get_title()
    assert 0 <= first <= last < FIXTURE_EPOCHS
    window = within[within["epoch"].between(first, last)]
    assert_curves(ax_d, {s: window[window["skill"] == s] for s in SKILL_ORDER}, "epoch")


def test_every_figure_states_preset_and_robots(results):
    """Each figure's title (and the table's caption) states the preset and the number of robots."""
    drawn = [figures.training_figure(results, "no-cpg"), figures.ablation_figure(results)]
    drawn.append(figures.deployment_figure(results))
    for fig in drawn:
        title = fig.get_suptitle()
        assert "preset smoke" in title and f"{FIXTURE_ROBOTS} robots" in title and "not paper scale" in title
    caption = figures.skill_acquisition_markdown(results)
    assert "preset smoke" in caption and f"{FIXTURE_ROBOTS} robots" in caption


def test_ablation_figure_compares_structures_per_skill(results_dir, results):
    """Each skill panel of the ablation figure plots full and every structure ablation present, on shared axes."""
    fig = figures.ablation_figure(results)
    axes = fig.axes[: len(SKILL_ORDER)]
    for ax, skill in zip(axes, SKILL_ORDER, strict=True):
        expected = {}
        for name in ("full", "single", "linear"):
            episodes = raw(results_dir, name, "episodes.csv")
            expected[name] = quartiles_by_episode(episodes[episodes["skill"] == skill])
        assert_curves(ax, expected, "episode")
        assert ax.get_title() == skill.replace("_", " ")
        assert ax.get_ylim() == axes[0].get_ylim() and ax.get_xlim() == axes[0].get_xlim()
    handles, labels = axes[0].get_legend_handles_labels()
    assert labels == ["full", "single", "linear"]


def test_deployment_figure_ratios_and_progressions(results_dir, results):
    """Deployment bars are deployed/deploy-full median max reward per skill; top panels show each run's last
    episode."""
    fig = figures.deployment_figure(results)
    top, bottom = fig.axes[:4], fig.axes[4]
    reference = raw(results_dir, "deploy-full", "episodes.csv")
    assert "deploy-full (control)" in bottom.get_title()
    assert not [p for p in bottom.patches if p.get_gid() == "deploy-full"]
    for name in ("deploy-no-cpg", "deploy-no-clamp"):
        deployed = raw(results_dir, name, "episodes.csv")
        bars = [p for p in bottom.patches if p.get_gid() == name]
        assert len(bars) == len(SKILL_ORDER)
        for bar, skill in zip(bars, SKILL_ORDER, strict=True):
            want = np.median(deployed[deployed["skill"] == skill]["max_reward"]) / np.median(
                reference[reference["skill"] == skill]["max_reward"]
            )
            assert bar.get_height() == pytest.approx(want)
    stars = [line for line in bottom.lines if line.get_gid() == "paper:deploy-no-clamp"]
    assert sorted(float(s.get_ydata()[0]) for s in stars) == [0.83, 0.90]
    for ax, name in zip(top, ("full", "deploy-full", "deploy-no-cpg", "deploy-no-clamp"), strict=True):
        epochs = raw(results_dir, name, "epochs.csv")
        last = epochs[epochs["episode"] == epochs["episode"].max()]
        assert_curves(ax, {s: last[last["skill"] == s] for s in SKILL_ORDER}, "epoch")
        assert ax.get_title().startswith(name)


def test_skill_acquisition_table_matches_fixture(results_dir, results):
    """The Markdown table gives, per experiment and skill, the first episode where half the robots passed."""
    text = figures.skill_acquisition_markdown(results)
    rows = [line.strip("|").split("|") for line in text.splitlines() if line.startswith("| ")]
    header = [c.strip() for c in rows[0]]
    assert header == ["skill", "paper (full)", "full", "single", "linear", "no-cpg", "untrained"]
    body = {r[0].strip(): [c.strip() for c in r[1:]] for r in rows[1:]}
    assert [body[s.replace("_", " ")][0] for s in SKILL_ORDER] == ["2", "4", "5", "5", "10", "15-53 (refined)"]
    for column, name in enumerate(header[2:], start=1):
        episodes = raw(results_dir, name, "episodes.csv")
        for skill in SKILL_ORDER:
            share = episodes[episodes["skill"] == skill].groupby("episode")["passed"].mean()
            reached = share.index[share.to_numpy() >= 0.5]
            want = str(int(reached.min()) + 1) if len(reached) else "never"  # counted from 1, as the paper
            assert body[skill.replace("_", " ")][column] == want
        assert body["episodes recorded"][column] == str(FIXTURE_EPISODES)


def test_run_in_progress_draws_the_episodes_it_has(tmp_path):
    """A running run with epoch rows only, and one with a half-written last line, still get their figures."""
    rng = np.random.default_rng(7)
    starting = RunWriter(tmp_path, "full", "smoke", 0)
    fake_run(starting, rng, episodes=1, robots=3, epochs=4)
    episodes_csv = starting.episodes_path
    episodes_csv.write_text(episodes_csv.read_text().splitlines()[0] + "\n")  # episode 0 not finished yet
    starting.update_run(status="running")
    fig = figures.training_figure(load_results(tmp_path), "full")
    ax_a, ax_b = fig.axes[:2]
    assert not ax_a.lines and "in progress" in ax_b.get_title() and len(ax_b.lines) == len(SKILL_ORDER)
    assert "[running]" in fig.get_suptitle()

    other = RunWriter(tmp_path, "no-cpg", "smoke", 0)
    fake_run(other, rng, episodes=3, robots=3, epochs=4)
    other.update_run(status="running")
    with open(other.episodes_path, "a") as handle:
        handle.write("no-cpg,smoke,0,3,0,roll_")
    written = figures.main(tmp_path, tmp_path / "out", log=lambda m: None)
    assert {"training_full.png", "training_no-cpg.png"} <= {p.name for p in written}
    no_cpg = figures.training_figure(load_results(tmp_path), "no-cpg")
    np.testing.assert_array_equal(lines_by_gid(no_cpg.axes[0])["walk"][0], [1, 2, 3])


def test_tables_and_titles_count_only_seeds_with_a_recorded_episode(tmp_path):
    """A second seed still in its first episode adds no robots to the tables of episodes, and no seed to the
    training figure's title (which says it is waiting), until it records one."""
    rng = np.random.default_rng(3)
    fake_run(RunWriter(tmp_path, "full", "smoke", 0), rng, episodes=2, robots=3, epochs=4)
    starting = RunWriter(tmp_path, "full", "smoke", 1)
    fake_run(starting, rng, episodes=1, robots=3, epochs=4)
    finished_episode = starting.episodes_path.read_text()

    def robots_row(table) -> str:
        return next(line for line in table(load_results(tmp_path)).splitlines() if line.startswith("| robots"))

    starting.episodes_path.write_text(finished_episode.splitlines()[0] + "\n")
    for table in (figures.success_markdown, figures.skill_acquisition_markdown):
        assert robots_row(table).endswith("| 3 robots |"), robots_row(table)
    title = figures.training_figure(load_results(tmp_path), "full").get_suptitle()
    assert ", seed 0 " in title and "seed 1: no complete episode yet" in title, title
    starting.episodes_path.write_text(finished_episode)
    for table in (figures.success_markdown, figures.skill_acquisition_markdown):
        assert robots_row(table).endswith("| 6 robots (2 seeds) |"), robots_row(table)
    title = figures.training_figure(load_results(tmp_path), "full").get_suptitle()
    assert ", seeds 0,1 " in title and "no complete episode" not in title, title


def test_poses_table_shows_each_inspected_runs_newest_policy(tmp_path):
    """figures/poses.md has a row per inspected run (its newest checkpoint played with sampled actions): the share
    of the second half in each pose with the robots ending in it; a run nobody inspected has none."""
    rng = np.random.default_rng(5)
    for experiment, seed in (("full", 0), ("single", 0), ("single", 1)):
        fake_run(RunWriter(tmp_path, experiment, "smoke", seed), rng, episodes=2, robots=3, epochs=4)

    def inspection(experiment, seed, checkpoint, steps, actions="sampled"):  # two robots, ending in the first pose
        record_poses(tmp_path / experiment / f"smoke-seed{seed}", [
            {"experiment": experiment, "preset": "smoke", "seed": seed, "checkpoint": checkpoint, "actions": actions,
             "robot_seed": robot, "pose": pose, "pose_steps": steps.get(pose, 0), "final": pose == next(iter(steps))}
            for robot in (seed, seed + 1) for pose in POSE_ORDER])  # fmt: skip

    inspection("single", 1, "episode0001.pth", {"prone": 9, "sitting": 3})
    inspection("single", 1, "episode0002.pth", {"sitting": 9, "supine": 3})
    inspection("single", 1, "episode0002.pth", {"standing": 12}, actions="mean")
    inspection("full", 0, "episode0002.pth", {"hands_and_knees": 12})
    written = figures.main(tmp_path, tmp_path / "figures", log=lambda message: None)
    table = (tmp_path / "figures" / "poses.md").read_text()
    assert tmp_path / "figures" / "poses.md" in written
    rows = [line for line in table.splitlines() if line.startswith("| full |") or line.startswith("| single |")]
    assert rows == ["| full | 0 | episode 2 | 2 | - | - | - | 100% (2) | - | - | - | - |",
                    "| single | 1 | episode 2 | 2 | 25% (0) | - | - | - | 75% (2) | - | - | - |"]  # fmt: skip


def test_pass_times_give_the_torque_the_clamp_allowed_at_each_first_pass(tmp_path):
    """Each run's clamp is read from its fingerprint: on a 100-step episode clamped over its first half, a pass at
    step 25 had half the torque and one at step 75 full torque; every pass of an unclamped run had full torque. A
    robot that never passed is not counted. A run.json without a fingerprint gives "n/a" for the clamp."""

    def run(experiment: str, clamp: bool | None, first_passes: list[int | None]) -> None:
        writer = RunWriter(tmp_path, experiment, "smoke", 0)
        fingerprint = {"env.episode_steps": 100, "env.clamp_ramp_fraction": 0.5, "env.clamp": clamp}
        meta = {} if clamp is None else {"fingerprint": fingerprint}
        writer.write_run({"status": "finished", "num_robots": len(first_passes), **meta,
                          "config": {"simulation": {"physics_dt": 0.005, "substeps": 4}},  # 0.02 s per step
                          "git_commit": None, "versions": {}, "machine": "test", "wall_time": None,
                          "steps_per_second": None})  # fmt: skip
        writer.append_episodes([
            {"episode": 0, "robot": robot, "skill": skill, "max_reward": 0.9 if passes else 0.1, "passed": passes,
             "global_step": 100 * len(first_passes), "max_gated": 0.0, "first_pass_step": step if passes else None}
            for robot, step in enumerate(first_passes) for skill in SKILL_ORDER
            for passes in [step is not None and skill == "roll_over"]
        ])  # fmt: skip

    run("full", clamp=True, first_passes=[25, 75, None])
    run("no-clamp", clamp=False, first_passes=[25])
    run("sum", clamp=None, first_passes=[25])
    table = figures.pass_times_markdown(load_results(tmp_path))
    rows = [line for line in table.splitlines() if line.startswith(("| full", "| no-clamp", "| sum"))]
    assert rows == ["| full | roll over | 2 | 0.8 / 1.0 / 1.2 | 0.50, 0.75 | 50% |",
                    "| sum | roll over | 1 | 0.5 / 0.5 / 0.5 | n/a | n/a |",
                    "| no-clamp | roll over | 1 | 0.5 / 0.5 / 0.5 | 1.00, 1.00 | 100% |"]  # fmt: skip


def test_bad_input_raises_naming_file(results_dir, tmp_path):
    """A missing folder, a malformed CSV or a missing column stops main with a ResultsError naming the file."""
    with pytest.raises(ResultsError, match="does not exist"):
        figures.main(tmp_path / "missing", tmp_path / "out")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ResultsError, match="no runs found"):
        figures.main(tmp_path / "empty", tmp_path / "out")
    broken = tmp_path / "broken"
    shutil.copytree(results_dir, broken)
    path = broken / "single" / "smoke-seed0" / "episodes.csv"
    path.write_text(path.read_text() + '"unterminated,1\n')
    with pytest.raises(ResultsError, match=f"{path}: malformed CSV"):
        figures.main(broken, tmp_path / "out")
    path.write_text(
        pd.read_csv(results_dir / "single" / "smoke-seed0" / "episodes.csv").drop(columns="passed").to_csv()
    )
    with pytest.raises(ResultsError, match=rf"{path}: missing column\(s\) \['passed'\]"):
        figures.main(broken, tmp_path / "out")


def test_one_preset_is_drawn(results_dir, tmp_path):
    """With runs at several presets, the largest-scale one is drawn and the others are named; unknown ones raise."""
    mixed = tmp_path / "mixed"
    for name in ("full", "deploy-full", "deploy-no-cpg"):  # enough for a deployment figure, quick to draw
        shutil.copytree(results_dir / name, mixed / name)
    fake_run(RunWriter(mixed, "full", "cpu", 0), np.random.default_rng(8), episodes=2, robots=7, epochs=3)
    messages = []
    written = figures.main(mixed, tmp_path / "out", log=messages.append)
    ours = [p.name for p in written if p.name.startswith(("training_", "ablation_", "deployment"))]
    assert ours == ["training_full.png"]
    assert any("preset(s) ['smoke']" in m for m in messages)
    with pytest.raises(ResultsError, match=r"no runs at preset 'paper'; presets with runs: \['cpu', 'smoke'\]"):
        figures.main(mixed, tmp_path / "out", preset="paper")
    figures.main(mixed, tmp_path / "smoke", preset="smoke", log=messages.append)
    assert (tmp_path / "smoke" / "deployment.png").exists()


def test_drawing_functions_make_their_own_axes(results):
    """Called without ax, each drawing function returns a new Axes holding its curves."""
    from repro.plots import stats

    quartiles = stats.episode_quartiles(results.select(experiment="full").episodes)
    assert len(figures.plot_max_reward(quartiles).lines) == len(SKILL_ORDER)
    assert len(figures.plot_skill_comparison(quartiles, skill="stand").lines) == 1
    progression = stats.epoch_progression(results.epochs[results.epochs["experiment"] == "full"], 0, 0)
    assert len(figures.plot_progression(progression).lines) == len(SKILL_ORDER)
    ratio = stats.deployment_ratio(results.select(experiment="full").episodes, results.episodes)
    assert len(figures.plot_deployment_ratio({"deploy-no-cpg": ratio}).patches) == len(SKILL_ORDER)
    with pytest.raises(ValueError, match="unknown skill 'jump'"):
        figures.plot_skill_comparison(quartiles, skill="jump")


def test_figures_do_not_import_simulator_or_trainer(modules_loaded_by):
    """Importing repro.plots.figures loads no simulator, env, torch, trainer or GUI backend: of repro.experiments only
    the registry (the experiments' one home, import-light), none of the modules that build runs or train."""
    forbidden = {"repro.envs.simulation", "repro.envs.icub_env", "repro.envs.vector", "pybullet", "torch", "rl_games"}
    forbidden |= {"matplotlib.pyplot", "gymnasium"}
    loaded = modules_loaded_by("repro.plots.figures")
    assert not loaded & forbidden
    assert {m for m in loaded if m.startswith("repro.experiments.")} == {"repro.experiments.registry"}


def test_the_gallery_names_the_command_that_drew_each_other_folder(tmp_path):
    """A preset's pass, a study alone (`repro figures --study`), or both: each subfolder says which drew it."""
    from repro.plots.drawing import write_gallery

    out = tmp_path / "figures"
    for folder, files in {"cpu-x": ["training_full.png"], "cpu-y": ["study_cpu-y.png", "study_cpu-y.md"],
                          "cpu-z": ["training_full.png", "study_cpu-z.png"]}.items():  # fmt: skip
        (out / folder).mkdir(parents=True)
        for name in files:
            (out / folder / name).write_bytes(b"")
    lines = set(write_gallery(out, [], "preset cpu").read_text().splitlines())
    assert "- [cpu-x/](cpu-x/): drawn by `repro figures --preset cpu-x --out figures/cpu-x`" in lines
    assert "- [cpu-y/](cpu-y/): drawn by `repro figures --study cpu-y --out figures/cpu-y`" in lines
    assert ("- [cpu-z/](cpu-z/): drawn by `repro figures --preset cpu-z --out figures/cpu-z` and "
            "`repro figures --study cpu-z --out figures/cpu-z`") in lines
